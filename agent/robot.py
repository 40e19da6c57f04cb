"""The robot interface: what the agent may do with a robot, sim or real.

    observe() -> Observation      camera image, wheel odometry, bump sensor
    act(linear, angular)          a velocity command for one control period
    stop()                        zero velocity now

`SimRobot` puts the embedded MuJoCo world behind it. A real robot (LeRobot's mobile bases)
implements the same three calls. Ground truth is not part of the interface; the sim's
evaluation interface is reached through `SimRobot.ground_truth()` by evaluation code and the
scripted teleoperator only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from configs.schema import VingConfig


class RobotFault(Exception):
    """The robot cannot go on (a lost link, a stale camera): it has been stopped."""

    outcome = "robot_fault"


@dataclass
class Observation:
    image: np.ndarray  # H x W x 3 uint8 RGB
    odometry: np.ndarray  # (x, y, theta), metres / radians, in this episode's odometry frame
    collision: bool
    stamp: float  # seconds since the episode started


class Robot(Protocol):
    rate_hz: float
    image_size: tuple[int, int]  # (width, height)
    name: str

    def observe(self) -> Observation: ...

    def act(self, linear: float, angular: float) -> None: ...

    def stop(self) -> None: ...


class SimRobot:
    """The embedded world's robot. Time advances one control period per `act`."""

    def __init__(self, place: str, seed: int, config: VingConfig):
        from sim.envs import VingWorldEnv
        from sim.places import load_place_config

        self.env = VingWorldEnv(place, seed, config.sim, load_place_config(place, config.place))
        cam = config.sim.camera
        self.rate_hz = config.sim.robot.control_hz
        self.image_size = (cam.width, cam.height)
        self.name = f"sim:{place}"
        self.place, self.seed = place, seed
        self._obs: Observation | None = None

    def _wrap(self, obs: dict, info: dict) -> Observation:
        self._obs = Observation(
            obs["image"], obs["odometry"].copy(), bool(info["collision"]), float(info["time"])
        )
        self.conditions = info["conditions"]
        return self._obs

    def start_episode(self, seed: int, pose=None, conditions: dict | None = None) -> Observation:
        """Place the robot (random free pose unless given) under new conditions."""
        obs, info = self.env.reset(seed=seed, options={"pose": pose, "conditions": conditions})
        return self._wrap(obs, info)

    def relight(self, conditions: dict) -> Observation:
        """Sim only: the robot where it is, seen under other conditions (`SimWorld.relight`)."""
        return self._wrap(*self.env.relight(conditions))

    def observe(self) -> Observation:
        if self._obs is None:
            raise RuntimeError("start_episode() first")
        return self._obs

    def act(self, linear: float, angular: float) -> None:
        obs, _, _, _, info = self.env.step([linear, angular])
        self._wrap(obs, info)

    def stop(self) -> None:
        pass  # the simulated robot only moves inside act()

    def set_obstacles(self, obstacles) -> None:
        """Sim only: boxes (x, y, half size) added to the place from the next episode on."""
        self.env.world.set_obstacles(obstacles)

    def ground_truth(self):
        return self.env.ground_truth()

    def close(self) -> None:
        self.env.close()
