"""One place with the robot in it: physics, camera, wheel odometry, collisions.

The robot is a planar body (x, y, yaw joints) driven by velocity servos in its own frame:
forward, lateral (held at 0, the wheels' side grip) and turn. It collides with whatever
blocks and passes through tall grass, which slows it down. Wheel odometry integrates wheel
speeds that include per-episode scale errors, per-step noise and slip: a wheel spins at part
of the speed the body could not make (pushing into a wall, through grass), so odometry drifts
the way a real Jackal's does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from sim import places
from sim.conditions import Conditions
from sim.config import SimConfig, load_sim_config
from sim.freespace import FreeSpace
from sim.layout import Layout, Material, Thing
from sim.mjcf import assets, build_xml, fisheye

_CHUNKS = 5  # odometry and contacts are sampled this many times per control step


@dataclass
class Observation:
    """What the robot senses after a step: camera image, wheel odometry, a bump."""

    image: np.ndarray  # H x W x 3, uint8 RGB
    odometry: np.ndarray  # (x, y, theta) from wheel odometry, metres / radians, episode frame
    collision: bool  # touched something that blocks since the last step
    time: float  # seconds since reset


class SimWorld:
    """A procedural place (by name and seed) with a simulated robot, rendered headless."""

    def __init__(
        self,
        place: str,
        seed: int = 0,
        config: SimConfig | None = None,
        place_config: places.PlaceConfig | None = None,
        layout: Layout | None = None,
    ):
        """The generated place `place`/`seed`, or a hand-made `layout` (tests, custom worlds)."""
        self.config = config or load_sim_config()
        self.layout: Layout = (
            layout if layout is not None else places.generate(place, seed, place_config)
        )
        self.free = FreeSpace(self.layout, self.config.map_resolution, self.config.clearance)
        self._base_things = list(self.layout.things)
        self.conditions: Conditions | None = None
        self._model = self._data = self._renderer = None
        self._substeps = max(
            _CHUNKS,
            round(1.0 / (self.config.robot.control_hz * self.config.robot.physics_timestep)),
        )
        self._rng = np.random.default_rng(seed)
        self._cmd = np.zeros(2)
        self._odo = np.zeros(3)
        self._gains = np.ones(2)
        self._base_scale = 1.0
        self._time = 0.0

    @property
    def place(self) -> str:
        return self.layout.place

    @property
    def seed(self) -> int:
        return self.layout.seed

    @property
    def dt(self) -> float:
        return 1.0 / self.config.robot.control_hz

    def set_obstacles(self, obstacles) -> None:
        """Change the place between episodes: `obstacles` is a list of (x, y, half size) boxes
        put on top of the generated place (an empty list removes them again). Free space is
        recomputed at once; the model is rebuilt at the next `reset()`."""
        mat = self.layout.add_material(Material("obstacle", (0.85, 0.35, 0.1, 1.0)))
        extra = [
            Thing("obstacle", "box", (float(x), float(y), 0.5), (float(r), float(r), 0.5), mat)
            for x, y, r in obstacles
        ]
        self.layout.things = [*self._base_things, *extra]
        self.free = FreeSpace(self.layout, self.config.map_resolution, self.config.clearance)
        self._model = None

    # episode ---------------------------------------------------------------------------
    def reset(
        self,
        rng: np.random.Generator | None = None,
        pose=None,
        conditions: Conditions | None = None,
    ) -> Observation:
        """Start an episode: new conditions (drawn if not given), a pose (random free one if
        not given), odometry at zero with this episode's encoder errors."""
        rng = rng if rng is not None else self._rng
        conditions = conditions or Conditions.sample(rng, self.config.conditions)
        if conditions != self.conditions or self._model is None:
            self._build(conditions)
        if pose is None:
            xy = self.free.sample(rng)[0]
            pose = (xy[0], xy[1], rng.uniform(-math.pi, math.pi))
        mujoco.mj_resetData(self._model, self._data)
        self._data.qpos[:3] = pose
        mujoco.mj_forward(self._model, self._data)
        od = self.config.odometry
        self._gains = 1.0 + rng.normal(0.0, od.wheel_gain_std, 2)
        self._base_scale = 1.0 + rng.normal(0.0, od.wheel_base_error_std)
        self._rng = rng
        self._cmd[:] = 0.0
        self._odo[:] = 0.0
        self._time = 0.0
        return Observation(self.render(), self._odo.copy(), False, 0.0)

    def relight(self, conditions: Conditions) -> Observation:
        """The same moment of the episode under other conditions: the model is rebuilt with
        them and the robot's state (pose, speeds, commands, odometry, clock) carried over, so
        only the picture changes. For source data that spans light within one trajectory
        (`collect.relight_s`); a real outing's light never jumps."""
        if self._model is None:
            raise RuntimeError("reset() the world before relighting it")
        d = self._data
        state = (d.qpos.copy(), d.qvel.copy(), d.act.copy(), d.ctrl.copy(), d.time)
        self._build(conditions)
        d = self._data
        d.qpos[:], d.qvel[:], d.act[:], d.ctrl[:], d.time = state
        mujoco.mj_forward(self._model, d)
        return Observation(self.render(), self._odo.copy(), False, self._time)

    def _build(self, conditions: Conditions) -> None:
        if self._renderer is not None:
            self._renderer.close()
        self._model = mujoco.MjModel.from_xml_string(
            build_xml(self.layout, self.config, conditions), assets(self.layout)
        )
        self._data = mujoco.MjData(self._model)
        cam = self.config.camera
        self._lens = fisheye(cam)
        if self._lens is None:
            self._renderer = mujoco.Renderer(self._model, cam.height, cam.width)
            cams = ["front"]
        else:
            lens = self._lens
            self._renderer = mujoco.Renderer(self._model, lens.sub_height, lens.sub_width)
            cams = [f"front{k}" for k in range(len(lens.yaws))]
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_FOG] = int(self.config.render.fog)
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = int(self.config.render.shadows)
        self._chassis = mujoco.mj_name2id(self._model, mujoco.mjtObj.mjOBJ_GEOM, "chassis")
        self._cameras = [
            mujoco.mj_name2id(self._model, mujoco.mjtObj.mjOBJ_CAMERA, c) for c in cams
        ]
        self.conditions = conditions

    def step(self, linear: float, angular: float) -> Observation:
        """Command (linear m/s, angular rad/s) for one control period, then observe."""
        if self._model is None:
            raise RuntimeError("reset() the world before stepping it")
        rb, od = self.config.robot, self.config.odometry
        target = np.array(
            [
                np.clip(linear, -rb.max_linear, rb.max_linear),
                np.clip(angular, -rb.max_angular, rb.max_angular),
            ]
        )
        limit = np.array([rb.max_linear_accel, rb.max_angular_accel]) * self.dt
        self._cmd += np.clip(np.nan_to_num(target) - self._cmd, -limit, limit)
        v_cmd, w_cmd = self._cmd
        d, m = self._data, self._model
        drag = rb.grass_drag if self.free.in_grass(d.qpos[0], d.qpos[1]) else 1.0
        d.ctrl[:] = (v_cmd * drag, 0.0, w_cmd * drag)
        n = self._substeps // _CHUNKS
        chunk_dt = n * m.opt.timestep
        half_base = rb.wheel_base / 2
        wheel_cmd = np.array([v_cmd - w_cmd * half_base, v_cmd + w_cmd * half_base])
        collided = False
        for _ in range(_CHUNKS):
            mujoco.mj_step(m, d, n)
            collided |= self._touching()
            th = d.qpos[2]
            v_body = d.qvel[0] * math.cos(th) + d.qvel[1] * math.sin(th)
            wheel_true = np.array([v_body - d.qvel[2] * half_base, v_body + d.qvel[2] * half_base])
            wheel = wheel_true + od.slip_spin * (wheel_cmd - wheel_true)
            wheel = wheel * self._gains + self._rng.normal(0.0, 1.0, 2) * (
                od.speed_noise_std * np.abs(wheel) + od.speed_noise_floor
            )
            v_o = wheel.mean()
            w_o = (wheel[1] - wheel[0]) / (rb.wheel_base * self._base_scale)
            mid = self._odo[2] + 0.5 * w_o * chunk_dt
            self._odo += (
                v_o * math.cos(mid) * chunk_dt,
                v_o * math.sin(mid) * chunk_dt,
                w_o * chunk_dt,
            )
        self._odo[2] = math.remainder(self._odo[2], 2 * math.pi)
        self._time += self._substeps * m.opt.timestep
        return Observation(self.render(), self._odo.copy(), bool(collided), self._time)

    def _touching(self) -> bool:
        d = self._data
        if d.ncon == 0:
            return False
        c = d.contact
        return bool(np.any((c.geom1 == self._chassis) | (c.geom2 == self._chassis)))

    def render(self) -> np.ndarray:
        views = []
        for cam in self._cameras:
            self._renderer.update_scene(self._data, camera=cam)
            views.append(self._renderer.render())
        return views[0] if self._lens is None else self._lens.compose(views)

    def render_from(self, pose, conditions: Conditions | None = None) -> np.ndarray:
        """The camera image at a given true pose (for pictures and goal images)."""
        if (conditions is not None and conditions != self.conditions) or self._model is None:
            self._build(conditions or self.conditions)  # set_obstacles() asked for a rebuild
        saved = self._data.qpos.copy()
        self._data.qpos[:3] = pose
        mujoco.mj_forward(self._model, self._data)
        img = self.render()
        self._data.qpos[:] = saved
        mujoco.mj_forward(self._model, self._data)
        return img

    def ground_truth(self) -> GroundTruth:
        """The evaluation interface. Nothing the method runs may call this."""
        return GroundTruth(self)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class GroundTruth:
    """True pose, free-space map and shortest paths: for evaluation and the scripted driver."""

    def __init__(self, world: SimWorld):
        self._world = world

    @property
    def layout(self) -> Layout:
        return self._world.layout

    @property
    def free_space(self) -> FreeSpace:
        return self._world.free

    def pose(self) -> np.ndarray:
        d = self._world._data
        return np.array([d.qpos[0], d.qpos[1], math.remainder(d.qpos[2], 2 * math.pi)])

    def shortest_path_distance(self, a, b) -> float:
        return self._world.free.shortest_path_distance(a, b)

    def shortest_path(self, a, b) -> np.ndarray:
        return self._world.free.shortest_path(a, b)
