"""Scripted drivers that stand in for the data of the paper (IV-A): a person teleoperating,
and the random walks of the prior offline data.

The teleop driver plays a human who can see where the robot is: it plans on the true
free-space map (that is its eyes, not the method's) and drives with a person's habits:
speeds that vary from route to route, wobbly steering, pauses, backing off after a bump.
The random walker sees only the bump sensor.
"""

from __future__ import annotations

import math

import numpy as np

from sim.config import RobotConfig
from sim.world import GroundTruth, Observation


class TeleopDriver:
    """Drives routes between random free points, like a person with a joystick."""

    def __init__(
        self,
        ground_truth: GroundTruth,
        robot: RobotConfig,
        rng: np.random.Generator,
        route_length=(8.0, 45.0),
        lookahead: float = 1.5,
        weave: float = 0.0,
        weave_period: int = 40,
        drive_back: float = 0.0,
        spin_every: float = 0.0,
    ):
        """`weave` (m): swing this far to either side of the route and back every
        `weave_period` steps, so that one episode sees places a little offset and turned.
        `drive_back`: the share of finished routes that the driver then drives back the
        way it came (turning round at the end), as a person showing a robot a place would
        drive a street both ways; a route driven back is not driven back again.
        `spin_every` (m): after driving this far, stop and turn a full turn on the spot
        (either way), as a person showing a robot a place would have it look round now and
        then; one episode then has views of that spot facing every way, which the graph
        joins by turn edges, so that a route can turn round there (0: never)."""
        self.gt, self.robot, self.rng = ground_truth, robot, rng
        self.route_length, self.lookahead = route_length, lookahead
        self.weave, self.weave_period, self.t = weave, weave_period, 0
        self.drive_back = drive_back
        self.spin_every = spin_every
        self.reset()

    def reset(self) -> None:
        self.path = np.zeros((0, 2))
        self.progress = 0
        self.speed = 0.8
        self.steer_noise = 0.0
        self.pause = 0
        self.backing = 0
        self.best = 0
        self.since_progress = 0
        self.routes = 0
        self.back = False  # the route now driven is the last one, driven back
        self.driven, self.last_xy = 0.0, None  # m driven since the last full turn (spin_every)
        self.spinning, self.spin_rate = 0, 0.0  # control periods of the turn left, its rad/s

    def _new_route(self, pose, finished: bool = False) -> None:
        free = self.gt.free_space
        if (
            finished
            and not self.back
            and self.drive_back > 0
            and len(self.path) >= 2
            and self.rng.random() < self.drive_back
        ):
            self.path = self.path[::-1].copy()
            self.progress = self.best = self.since_progress = 0
            self.back = True
            self.routes += 1
            return
        self.back = False
        lo, hi = self.route_length
        for _ in range(30):
            goal = free.sample(self.rng)[0]
            path = free.shortest_path(pose[:2], goal, comfort=True)
            if len(path) < 2:
                continue
            length = float(np.sum(np.hypot(*np.diff(path, axis=0).T)))
            if lo <= length <= hi or _ == 29:
                break
        # keep a point every ~0.6 m: enough for pursuit, cheap to search
        keep = max(1, int(round(0.6 / free.grid.res)))
        self.path = np.vstack([path[::keep], path[-1:]]) if len(path) else np.zeros((0, 2))
        self.progress = 0
        self.best = 0
        self.since_progress = 0
        self.speed = float(self.rng.uniform(0.55, 1.0))
        self.routes += 1

    def act(self, obs: Observation) -> tuple[float, float]:
        rb = self.robot
        pose = self.gt.pose()
        if obs.collision and self.backing == 0:
            self.backing = int(self.rng.integers(3, 7))
            self._turn = float(self.rng.choice([-1.0, 1.0])) * 0.6 * rb.max_angular
        if self.backing > 0:
            self.backing -= 1
            if self.backing == 0:
                self.path = np.zeros((0, 2))  # replan after backing off
            return -0.3 * rb.max_linear, self._turn
        if self.pause > 0:
            self.pause -= 1
            return 0.0, 0.0
        if self.rng.random() < 0.006:  # a person stops now and then
            self.pause = int(self.rng.integers(3, 15))
        if self.last_xy is not None:
            self.driven += float(np.hypot(*(pose[:2] - self.last_xy)))
        self.last_xy = pose[:2].copy()
        if self.spinning > 0:
            self.spinning -= 1
            return 0.0, self.spin_rate
        if self.spin_every > 0 and self.driven >= self.spin_every:
            self.driven = 0.0
            self.spin_rate = float(self.rng.choice([-1.0, 1.0])) * 0.7 * rb.max_angular
            # the periods after this one: a full turn at that rate, plus one for each way of
            # the angular acceleration limit, less this one
            self.spinning = int(math.ceil(2 * math.pi / abs(self.spin_rate) * rb.control_hz)) + 1
            return 0.0, self.spin_rate
        arrived = len(self.path) >= 2 and np.hypot(*(self.path[-1] - pose[:2])) < 1.0
        if len(self.path) < 2 or arrived or self.since_progress > 25:
            self._new_route(pose, finished=arrived)
            if len(self.path) < 2:
                return 0.0, rb.max_angular * 0.5
        # closest path point ahead of the last one, then the lookahead point beyond it
        window = self.path[self.progress : self.progress + 15]
        self.progress += int(np.argmin(np.hypot(*(window - pose[:2]).T)))
        if self.progress > self.best:
            self.best, self.since_progress = self.progress, 0
        else:
            self.since_progress += 1
        ahead = self.path[self.progress :]
        far = np.nonzero(np.hypot(*(ahead - pose[:2]).T) >= self.lookahead)[0]
        target = ahead[far[0]] if len(far) else ahead[-1]
        self.t += 1
        if self.weave > 0 and len(ahead) >= 2:
            along = ahead[1] - ahead[0]
            normal = np.array([-along[1], along[0]]) / (np.hypot(*along) + 1e-9)
            swing = math.sin(2 * math.pi * self.t / self.weave_period)
            aside = target + normal * self.weave * swing
            if self.gt.free_space.is_free(aside[0], aside[1]):
                target = aside
        alpha = math.remainder(
            math.atan2(target[1] - pose[1], target[0] - pose[0]) - pose[2], 2 * math.pi
        )
        self.steer_noise += -0.3 * self.steer_noise + self.rng.normal(0.0, 0.12)
        v = self.speed * rb.max_linear * max(0.0, math.cos(alpha)) ** 2
        w = 2.0 * max(v, 0.3) * math.sin(alpha) / self.lookahead + self.steer_noise
        if abs(alpha) > math.radians(70):  # turn on the spot towards the route
            v, w = 0.0, math.copysign(0.7 * rb.max_angular, alpha)
        return float(v), float(np.clip(w, -rb.max_angular, rb.max_angular))


class RandomWalkDriver:
    """Random constant commands for random durations; backs off and turns after a bump."""

    def __init__(self, robot: RobotConfig, rng: np.random.Generator):
        self.robot, self.rng = robot, rng
        self.reset()

    def reset(self) -> None:
        self.left = 0
        self.cmd = (0.0, 0.0)
        self.recovering = 0

    def act(self, obs: Observation) -> tuple[float, float]:
        rb = self.robot
        if obs.collision and self.recovering == 0:
            self.recovering = int(self.rng.integers(4, 8))
            self.cmd = (-0.4 * rb.max_linear, float(self.rng.uniform(-1, 1)) * rb.max_angular)
            self.left = 0
        if self.recovering > 0:
            self.recovering -= 1
            return self.cmd
        if self.left <= 0:
            self.left = int(self.rng.integers(5, 20))
            self.cmd = (
                float(self.rng.uniform(0.3, 1.0)) * rb.max_linear,
                float(self.rng.uniform(-0.6, 0.6)) * rb.max_angular,
            )
        self.left -= 1
        return self.cmd
