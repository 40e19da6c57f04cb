"""The embedded world as Gymnasium environments: `ving/Urban-v0`, `ving/Park-v0`, ...

    import gymnasium as gym
    import sim.envs  # registers the ids, as Gymnasium plugins do
    env = gym.make("ving/Park-v0", place_seed=3)
    obs, info = env.reset(seed=0)           # obs: {"image": HxWx3 uint8, "odometry": (x, y, theta)}
    obs, reward, terminated, truncated, info = env.step([0.5, 0.0])   # linear m/s, angular rad/s

The world has no task of its own (reward 0, never terminated); ving's agent sets goals.
`info["collision"]` is the bump sensor. Ground truth is `env.unwrapped.ground_truth()`.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sim.conditions import Conditions
from sim.config import PLACES, SimConfig, load_sim_config
from sim.places import PlaceConfig, load_place_config
from sim.world import GroundTruth, Observation, SimWorld

ENV_IDS = {p: f"ving/{''.join(w.capitalize() for w in p.split('_'))}-v0" for p in PLACES}


class VingWorldEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 5}

    def __init__(
        self,
        place: str = "urban",
        place_seed: int = 0,
        config: SimConfig | None = None,
        place_config: PlaceConfig | None = None,
        render_mode: str | None = "rgb_array",
    ):
        self.world = SimWorld(
            place, place_seed, config or load_sim_config(), place_config or load_place_config(place)
        )
        cfg = self.world.config
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": cfg.robot.control_hz}
        self.observation_space = spaces.Dict(
            {
                "image": spaces.Box(0, 255, (cfg.camera.height, cfg.camera.width, 3), np.uint8),
                "odometry": spaces.Box(-np.inf, np.inf, (3,), np.float64),
            }
        )
        hi = np.array([cfg.robot.max_linear, cfg.robot.max_angular], np.float32)
        self.action_space = spaces.Box(-hi, hi, dtype=np.float32)
        self._last: Observation | None = None

    def _obs(self, o: Observation) -> dict:
        self._last = o
        return {"image": o.image, "odometry": o.odometry.astype(np.float64)}

    def _info(self, o: Observation) -> dict:
        return {
            "collision": o.collision,
            "time": o.time,
            "conditions": self.world.conditions.to_dict(),
        }

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = options or {}
        cond = options.get("conditions")
        if isinstance(cond, dict):
            cond = Conditions(**cond)
        o = self.world.reset(self.np_random, pose=options.get("pose"), conditions=cond)
        return self._obs(o), self._info(o)

    def step(self, action):
        a = np.asarray(action, np.float64).reshape(2)
        o = self.world.step(float(a[0]), float(a[1]))
        return self._obs(o), 0.0, False, False, self._info(o)

    def relight(self, conditions: dict):
        """The robot where it is, under other conditions (`SimWorld.relight`): (obs, info)."""
        o = self.world.relight(Conditions(**conditions))
        return self._obs(o), self._info(o)

    def render(self):
        return None if self._last is None else self._last.image

    def ground_truth(self) -> GroundTruth:
        """The evaluation interface: true pose, free space, shortest paths."""
        return self.world.ground_truth()

    def close(self):
        self.world.close()


def register_envs() -> None:
    """Register `ving/<Place>-v0` for each place (idempotent)."""
    for place, env_id in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point="sim.envs:VingWorldEnv",
                kwargs={"place": place},
                max_episode_steps=None,
            )


register_envs()  # Gymnasium's convention: importing the module makes its ids available
