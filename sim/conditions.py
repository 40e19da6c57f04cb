"""Appearance that changes between episodes: time of day and season (paper Fig. 2).

The same position looks different at 7:00 in winter and at 17:00 in autumn: sun direction,
colour and strength, the sky, and the hue of foliage and ground all follow the conditions.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from sim.config import SEASONS, ConditionsConfig

# Season targets: colours blended into tinted materials with the given strength.
_TINT = {
    "foliage": {
        "spring": ((0.52, 0.78, 0.3), 0.35),
        "summer": ((0.22, 0.42, 0.16), 0.15),
        "autumn": ((0.78, 0.45, 0.12), 0.7),
        "winter": ((0.42, 0.37, 0.3), 0.7),
    },
    "lawn": {
        "spring": ((0.45, 0.68, 0.28), 0.35),
        "summer": ((0.36, 0.5, 0.22), 0.15),
        "autumn": ((0.58, 0.5, 0.27), 0.5),
        "winter": ((0.86, 0.88, 0.9), 0.6),
    },
    "ground": {
        "spring": ((0.5, 0.5, 0.5), 0.0),
        "summer": ((0.6, 0.55, 0.45), 0.08),
        "autumn": ((0.5, 0.4, 0.28), 0.12),
        "winter": ((0.86, 0.88, 0.9), 0.3),
    },
}


@dataclass(frozen=True)
class Conditions:
    hour: float  # local time, 0..24
    season: str  # spring | summer | autumn | winter

    def __post_init__(self):
        if self.season not in SEASONS:
            raise ValueError(f"unknown season '{self.season}' (one of {', '.join(SEASONS)})")
        if not 0.0 <= self.hour <= 24.0:
            raise ValueError(f"hour {self.hour} is not in 0..24")

    @classmethod
    def sample(cls, rng: np.random.Generator, config: ConditionsConfig) -> Conditions:
        lo, hi = config.hours
        return cls(
            hour=round(float(rng.uniform(lo, hi)), 2), season=str(rng.choice(config.seasons))
        )

    def to_dict(self) -> dict:
        return asdict(self)

    # what the conditions look like ---------------------------------------------------
    def sun_elevation(self) -> float:
        """Radians above the horizon; the sun is up 6:00-18:00, highest at noon."""
        peak = {"summer": 65.0, "spring": 50.0, "autumn": 40.0, "winter": 25.0}[self.season]
        return math.radians(max(4.0, peak * math.sin(math.pi * (self.hour - 6.0) / 12.0)))

    def sun_direction(self) -> tuple[float, float, float]:
        """Unit vector the sunlight travels along (world frame: x east, y north, z up)."""
        az = math.radians(90.0 + (self.hour - 6.0) * 15.0)  # from north, clockwise
        el = self.sun_elevation()
        to_sun = (math.sin(az) * math.cos(el), math.cos(az) * math.cos(el), math.sin(el))
        return tuple(-c for c in to_sun)

    def light(self) -> dict:
        s = math.sin(self.sun_elevation())
        warm = 1.0 - min(1.0, s / 0.6)  # 1 at sunrise/sunset, 0 from ~37 degrees up
        colour = np.array([1.0, 0.96, 0.9]) * (1 - warm) + np.array([1.0, 0.62, 0.38]) * warm
        zenith = np.array([0.32, 0.52, 0.85]) * (1 - warm) + np.array([0.28, 0.3, 0.5]) * warm
        horizon = np.array([0.75, 0.84, 0.95]) * (1 - warm) + np.array([0.95, 0.62, 0.42]) * warm
        if self.season == "winter":
            zenith, horizon = 0.6 * zenith + 0.4 * 0.75, 0.6 * horizon + 0.4 * 0.85
        return {
            "diffuse": tuple(colour * (0.45 + 0.45 * s)),
            "ambient": tuple(colour * (0.38 + 0.17 * s)),
            "sky_zenith": tuple(zenith),
            "sky_horizon": tuple(horizon),
        }

    def tint(self, rgb, kind: str) -> tuple[float, float, float]:
        """`rgb` as it looks in this season, for a material tinted as `kind`."""
        if kind not in _TINT:
            return tuple(rgb)
        target, a = _TINT[kind][self.season]
        return tuple(
            float(np.clip((1 - a) * c + a * t, 0.0, 1.0)) for c, t in zip(rgb, target, strict=True)
        )


def later(conditions: dict, seconds: float, hours: tuple[float, float]) -> dict:
    """The same outing `seconds` of robot time on: the season kept, the clock run on (and
    wrapped round within `hours`, the sim's day, as a collection's clock is)."""
    lo, hi = hours
    hour = lo + (float(conditions["hour"]) - lo + seconds / 3600.0) % max(hi - lo, 1e-6)
    return {"hour": round(hour, 2), "season": conditions["season"]}
