"""Real robots through LeRobot: ving's Robot interface over LeRobot's mobile-base `Robot`s.

    EarthRover Mini Plus  LeRobot `EarthRoverMiniPlus` (Frodobots SDK over HTTP): front camera,
                          commands linear/angular in [-1, 1], telemetry with speed, compass
                          orientation and wheel RPMs
    LeKiwi                LeRobot `LeKiwiClient` (ZMQ to the host on the robot): base
                          velocities x.vel (m/s), theta.vel (deg/s), its front camera

What ving adds around them (`robots:` in the config):
- units: ving commands m/s and rad/s; each robot's scale maps them to its own and clips to
  the velocity limits;
- odometry, integrated from the robot's own telemetry (EarthRover: heading from the compass
  orientation, distance from the mean wheel RPM; LeKiwi: its measured body velocities), zero
  at the start of each episode;
- pacing: `act()` holds the command for one control period (real time);
- safety: stop on exit and on error (`close()`, `stop()`), a link that gives no fresh
  telemetry for `link_timeout_s` raises `RobotLinkLost`, a camera frame that has not changed
  for `stale_frame_s` raises `StaleCamera`; both stop the robot first. LeRobot's clients
  answer a failed request with the last good data and log it, so freshness is checked here:
  by the response object (a fresh one per answer) and by the frame's pixels (a real sensor
  never repeats a frame bit for bit).
The Navigator's own watchdog stops the robot when the control loop stalls.
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import math
import time

import cv2
import numpy as np

from agent.config import RobotsConfig
from agent.robot import Observation, RobotFault


class RobotLinkLost(RobotFault):
    """The robot stopped answering."""

    outcome = "link_lost"


class StaleCamera(RobotFault):
    """The camera keeps delivering the same frame."""

    outcome = "stale_camera"


ROBOTS = ("earthrover", "lekiwi")


class LeRobotBase:
    """The parts every LeRobot mobile base shares; subclasses read telemetry and command."""

    camera = "front"

    def __init__(self, robot, settings: RobotsConfig, image_size: tuple[int, int], name: str):
        self.lr = robot
        self.s = settings
        self.rate_hz = settings.rate_hz
        self.image_size = tuple(image_size)
        self.name = name
        self.odo = np.zeros(3)
        self._t = None
        self._next = None
        self._frame_hash = None
        self._frame_since = None
        self._obs: Observation | None = None
        self._t0 = time.monotonic()
        self.connected = False

    # lifecycle ---------------------------------------------------------------------------
    def connect(self) -> LeRobotBase:
        try:
            self.lr.connect()
        except Exception as e:
            raise RobotLinkLost(f"cannot connect to the {self.name}: {e}") from None
        self.connected = True
        self._fresh = time.monotonic()
        return self

    def close(self) -> None:
        if self.connected:
            self.stop()
            with contextlib.suppress(Exception):  # a lost link: the robot's watchdog stops it
                self.lr.disconnect()
            self.connected = False

    # ving's Robot interface --------------------------------------------------------------
    def start_episode(self, seed=None, pose=None, conditions=None) -> Observation:
        """A new episode where the robot stands: odometry starts again at zero."""
        self.odo = np.zeros(3)
        self._t = None
        self._heading0 = None
        self._t0 = time.monotonic()
        return self.observe()

    def observe(self) -> Observation:
        raw = self.lr.get_observation()
        now = time.monotonic()
        self._check_link(now)
        image = np.asarray(raw[self.camera])
        self._check_frame(image, now)
        self._integrate(raw, now)
        w, h = self.image_size
        small = cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA)
        self._obs = Observation(small, self.odo.copy(), False, now - self._t0)
        return self._obs

    def act(self, linear: float, angular: float) -> None:
        self._send(linear, angular)
        now = time.monotonic()
        self._next = (self._next or now) + 1.0 / self.rate_hz
        if self._next < now:  # fell behind: do not try to catch up
            self._next = now
        time.sleep(max(0.0, self._next - now))

    def stop(self) -> None:
        with contextlib.suppress(Exception):  # best effort: a lost link cannot carry it
            self._send(0.0, 0.0)

    # checks ------------------------------------------------------------------------------
    def _check_link(self, now: float) -> None:
        if self._is_fresh():
            self._fresh = now
        elif now - self._fresh > self.s.link_timeout_s:
            self.stop()
            raise RobotLinkLost(
                f"lost connection to the {self.name}: no telemetry for {now - self._fresh:.1f} s; robot stopped"
            )

    def _check_frame(self, image: np.ndarray, now: float) -> None:
        digest = hashlib.blake2b(np.ascontiguousarray(image).data, digest_size=8).digest()
        if digest != self._frame_hash:
            self._frame_hash, self._frame_since = digest, now
        elif now - self._frame_since > self.s.stale_frame_s:
            self.stop()
            raise StaleCamera(
                f"the {self.name}'s camera has sent the same frame for {now - self._frame_since:.1f} s; robot stopped"
            )


# EarthRover Mini Plus ----------------------------------------------------------------------
def _earthrover_class():
    from lerobot.robots.earthrover_mini_plus import EarthRoverMiniPlus

    class TrackedEarthRover(EarthRoverMiniPlus):
        """LeRobot's client, noting which telemetry answers were fresh (its own methods
        return the cached answer when a request fails)."""

        def __init__(self, config, url: str):
            super().__init__(config)
            self.sdk_base_url = url  # LeRobot 0.6.1 hard-codes localhost:8000
            self.fresh = 0

        def _get_robot_data(self) -> dict:
            before = self._last_robot_data
            data = super()._get_robot_data()
            if data is not before and data is self._last_robot_data:
                self.fresh += 1
            return data

    return TrackedEarthRover


class EarthRover(LeRobotBase):
    def __init__(self, settings: RobotsConfig, image_size):
        from lerobot.robots.earthrover_mini_plus import EarthRoverMiniPlusConfig

        logging.getLogger("lerobot.robots.earthrover_mini_plus").setLevel(logging.CRITICAL)
        e = settings.earthrover
        robot = _earthrover_class()(EarthRoverMiniPlusConfig(sdk_url=e.sdk_url), e.sdk_url)
        super().__init__(robot, settings, image_size, "earthrover")
        self.e = e
        self._seen = 0
        self._heading0 = None

    def _is_fresh(self) -> bool:
        fresh = self.lr.fresh != self._seen
        self._seen = self.lr.fresh
        return fresh

    def _integrate(self, raw: dict, now: float) -> None:
        heading = -math.radians(float(raw["orientation"]))  # compass (clockwise) -> CCW
        if self._heading0 is None:
            self._heading0 = heading
        theta = math.remainder(heading - self._heading0, 2 * math.pi)
        rpm = np.mean([raw[f"wheel_rpm_{i}"] for i in range(4)])
        v = rpm * math.pi * self.e.wheel_diameter / 60.0
        if self._t is not None:
            dt = now - self._t
            mid = self.odo[2] + 0.5 * math.remainder(theta - self.odo[2], 2 * math.pi)
            self.odo[0] += v * dt * math.cos(mid)
            self.odo[1] += v * dt * math.sin(mid)
        self.odo[2] = theta
        self._t = now

    def _send(self, linear: float, angular: float) -> None:
        e = self.e
        lin = float(np.clip(linear / e.max_linear, -1.0, 1.0))
        ang = float(np.clip(e.angular_sign * angular / e.max_angular, -1.0, 1.0))
        self.lr.send_action({"linear_velocity": lin, "angular_velocity": ang})


# LeKiwi -------------------------------------------------------------------------------------
def _lekiwi_class():
    from lerobot.robots.lekiwi import LeKiwiClient

    class TrackedLeKiwi(LeKiwiClient):
        def __init__(self, config):
            super().__init__(config)
            self.fresh = 0

        def _poll_and_get_latest_message(self):
            msg = super()._poll_and_get_latest_message()
            if msg is not None:
                self.fresh += 1
            return msg

    return TrackedLeKiwi


class LeKiwi(LeRobotBase):
    def __init__(self, settings: RobotsConfig, image_size):
        from lerobot.robots.lekiwi import LeKiwiClientConfig

        k = settings.lekiwi
        robot = _lekiwi_class()(LeKiwiClientConfig(remote_ip=k.remote_ip, id="ving"))
        super().__init__(robot, settings, image_size, "lekiwi")
        self.k = k
        self._seen = 0
        self._arm: dict = {}

    def _is_fresh(self) -> bool:
        fresh = self.lr.fresh != self._seen
        self._seen = self.lr.fresh
        return fresh

    def _integrate(self, raw: dict, now: float) -> None:
        self._arm = {k: float(v) for k, v in raw.items() if k.startswith("arm_")}
        vx, vy = float(raw.get("x.vel", 0.0)), float(raw.get("y.vel", 0.0))
        w = math.radians(float(raw.get("theta.vel", 0.0)))
        if self._t is not None:
            dt = now - self._t
            th = self.odo[2] + 0.5 * w * dt
            self.odo[0] += (vx * math.cos(th) - vy * math.sin(th)) * dt
            self.odo[1] += (vx * math.sin(th) + vy * math.cos(th)) * dt
            self.odo[2] = math.remainder(self.odo[2] + w * dt, 2 * math.pi)
        self._t = now

    def _send(self, linear: float, angular: float) -> None:
        k = self.k
        action = dict(self._arm)  # hold the arm where it is
        action.update(
            {
                "x.vel": float(np.clip(linear, -k.max_linear, k.max_linear)),
                "y.vel": 0.0,
                "theta.vel": math.degrees(float(np.clip(angular, -k.max_angular, k.max_angular))),
            }
        )
        self.lr.send_action(action)


def make_robot(name: str, config, image_size) -> LeRobotBase:
    """A connected robot by name; `RobotLinkLost` if it cannot be reached."""
    if name not in ROBOTS:
        raise ValueError(f"unknown robot '{name}' (one of {', '.join(ROBOTS)})")
    cls = EarthRover if name == "earthrover" else LeKiwi
    return cls(config.robots, image_size).connect()
