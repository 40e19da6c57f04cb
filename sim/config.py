"""Configuration of the embedded world: section `sim` of configs/ving.yaml.

The values live in YAML; these dataclasses say what each part needs.
"""

from __future__ import annotations

from dataclasses import dataclass

import configs

PLACES = ("urban", "barracks", "industrial", "park", "tall_grass")
SEASONS = ("spring", "summer", "autumn", "winter")
PROJECTIONS = ("pinhole", "fisheye")


@dataclass
class RobotConfig:
    """A Jackal-like differential-drive base."""

    max_linear: float  # m/s, commands are clipped to +-this
    max_angular: float  # rad/s
    max_linear_accel: float  # m/s^2, commanded velocity is rate limited
    max_angular_accel: float  # rad/s^2
    wheel_base: float  # m, distance between left and right wheels
    length: float  # m, chassis
    width: float  # m
    height: float  # m
    mass: float  # kg
    control_hz: float  # commands per second
    physics_timestep: float  # s, MuJoCo step
    grass_drag: float  # speed factor while pushing through tall grass (1 = none)


@dataclass
class CameraConfig:
    width: int  # pixels
    height: int
    fovy: float  # vertical field of view, degrees (MuJoCo cameras are pinhole)
    mount_height: float  # m above ground
    mount_forward: float  # m ahead of the base centre
    projection: str = "pinhole"  # or "fisheye": the paper's wide lens, composed (sim.camera)
    fisheye_hfov: float = 170.0  # degrees across the image's width, fisheye only (paper: 170)

    def __post_init__(self):
        if self.projection not in PROJECTIONS:
            raise ValueError(
                f"projection: '{self.projection}' is not one of {', '.join(PROJECTIONS)}"
            )
        if not 0.0 < self.fisheye_hfov <= 170.0:
            raise ValueError("fisheye_hfov must be in (0, 170] degrees")


@dataclass
class OdometryConfig:
    """Wheel odometry: integrated from wheel speeds, with the errors that make it drift."""

    wheel_gain_std: float  # per-episode scale error of each wheel's encoder
    wheel_base_error_std: float  # per-episode relative error of the wheel base used to integrate
    speed_noise_std: float  # per-step noise, as a fraction of wheel speed
    speed_noise_floor: float  # m/s, per-step noise when standing
    slip_spin: float  # share of (commanded - achieved) wheel speed lost to spinning in place


@dataclass
class ConditionsConfig:
    """Appearance drawn per episode: time of day and season."""

    hours: list[float]  # [earliest, latest] local hour drawn uniformly
    seasons: list[str]  # drawn uniformly from these


@dataclass
class RenderConfig:
    shadows: bool
    fog: bool
    visibility: float  # m, where fog is complete
    numslices: int
    numstacks: int


@dataclass
class SimConfig:
    robot: RobotConfig
    camera: CameraConfig
    odometry: OdometryConfig
    conditions: ConditionsConfig
    render: RenderConfig
    map_resolution: float  # m per cell of the ground-truth free-space grid
    clearance: float  # m, obstacles are inflated by this for planning the scripted driver

    def __post_init__(self):
        for s in self.conditions.seasons:
            if s not in SEASONS:
                raise ValueError(
                    f"conditions.seasons: unknown season '{s}' (one of {', '.join(SEASONS)})"
                )
        lo, hi = self.conditions.hours
        if not 0 <= lo <= hi <= 24:
            raise ValueError("conditions.hours: need 0 <= earliest <= latest <= 24")


def load_sim_config(overrides: dict | None = None) -> SimConfig:
    """The `sim` section of configs/ving.yaml, with optional overrides merged on top."""
    return configs.load("sim", SimConfig, overrides)
