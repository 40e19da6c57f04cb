"""Collect exploration episodes into a site: the teleop or random-walk data of the paper."""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from agent.review import Recorder
from agent.robot import SimRobot
from configs.schema import VingConfig
from memory.episodes import EpisodeStore
from memory.index import Index
from memory.site import Site, SiteError

DRIVERS = ("teleop", "random")


@dataclass
class SiteHandle:
    site: Site
    index: Index
    store: EpisodeStore


def open_site(root, robot, config: VingConfig, create: bool = True) -> SiteHandle:
    """Open (or create) a site for this robot; settle anything a killed writer left."""
    site = Site.create(root) if create else Site.open(root)
    index = Index(site.index_path)
    row = index.site()
    place = getattr(robot, "place", None)
    if row is not None and place is not None and row["place"] not in (None, place):
        raise SiteError(f"site {root} is for place '{row['place']}', not '{place}'")
    was = (row or {}).get("robot") or ""
    if was and was != "import" and was.startswith("sim:") != robot.name.startswith("sim:"):
        raise SiteError(f"site {root} was recorded with {was}, not the {robot.name}")
    index.set_site(
        name=site.name,
        place=place,
        seed=getattr(robot, "seed", None),
        robot=robot.name,
        image_width=robot.image_size[0],
        image_height=robot.image_size[1],
        fps=robot.rate_hz,
    )
    store = EpisodeStore(site, index, config.memory, robot.image_size, robot.rate_hz)
    store.recover()
    return SiteHandle(site, index, store)


def open_import_site(root, config: VingConfig) -> SiteHandle:
    """Open (or create) a site for imported data, at the configured camera size and rate."""
    site = Site.create(root)
    index = Index(site.index_path)
    cam = config.sim.camera
    if index.site() is None:
        index.set_site(
            name=site.name,
            place=None,
            seed=None,
            robot="import",
            image_width=cam.width,
            image_height=cam.height,
            fps=config.sim.robot.control_hz,
        )
    store = EpisodeStore.open(site, index, config.memory)
    store.recover()
    return SiteHandle(site, index, store)


def save_truth(handle: SiteHandle, episode_id: int, poses: np.ndarray) -> None:
    """The sim's true poses of an episode's frames, for maps and evaluation only (the method
    never reads site/truth/). Written after the episode is saved; a kill in between only
    loses the drawing."""
    row = handle.index.episode(episode_id)
    d = handle.site.root / "truth"
    d.mkdir(exist_ok=True)
    tmp = d / f".{row['dataset_episode']}.npy"
    np.save(tmp, poses.astype(np.float32))
    tmp.rename(d / f"{row['dataset_episode']}.npy")


def load_truth(site: Site, dataset_episode: int) -> np.ndarray | None:
    p = site.root / "truth" / f"{dataset_episode}.npy"
    return np.load(p) if p.exists() else None


def make_driver(name: str, robot: SimRobot, config: VingConfig, rng: np.random.Generator):
    from sim.drivers import RandomWalkDriver, TeleopDriver

    if name == "teleop":
        c = config.collect
        return TeleopDriver(
            robot.ground_truth(),
            config.sim.robot,
            rng,
            route_length=(c.route_min, c.route_max),
            weave=c.weave,
            drive_back=c.drive_back,
            spin_every=c.spin_every,
        )
    if name == "random":
        return RandomWalkDriver(config.sim.robot, rng)
    raise ValueError(f"unknown driver '{name}' (one of {', '.join(DRIVERS)})")


def went_on_from(episode_id: int, odometry) -> dict:
    """The index row's `info` of an episode that goes on where episode `episode_id`
    stopped, its odometry there `odometry` (where the new one's odometry zero is in the
    last one's frame): `graph.chain_episodes` links them as one drive."""
    return {"continues": episode_id, "from_last": [round(float(x), 4) for x in odometry]}


def collect(
    handle: SiteHandle,
    robot: SimRobot,
    driver_name: str,
    minutes: float,
    config: VingConfig,
    progress: bool = True,
) -> list[int]:
    """Drive for `minutes` of robot time, saving episodes of at most `collect.episode_minutes`.
    One collection is one outing: its episodes share a season and the time of day advances
    with robot time, as when a person drives a robot around for an afternoon."""
    if driver_name not in DRIVERS:
        raise ValueError(f"unknown driver '{driver_name}' (one of {', '.join(DRIVERS)})")
    total = int(round(minutes * 60 * robot.rate_hz))
    per_episode = max(1, int(round(config.collect.episode_minutes * 60 * robot.rate_hz)))
    # a resumed collection continues the random stream instead of repeating it
    start = len(handle.index.episodes(status=None))
    rng = np.random.default_rng([robot.seed, start, 0x5EED])
    saved: list[int] = []
    # one collection is one outing: a season, and a clock that runs with robot time
    from sim.conditions import Conditions, later

    outing = Conditions.sample(rng, config.sim.conditions).to_dict()
    # collect.relight_s (source data only): frames between new lights, at least one; 0: off
    relight_s = config.collect.relight_s
    relight = max(1, round(relight_s * robot.rate_hz)) if relight_s > 0 else 0
    bar = tqdm(
        total=total, unit="step", desc=f"collect {driver_name}", disable=not progress, leave=False
    )
    done = 0
    follows = None  # collect.continuous: `went_on_from` the last episode
    try:
        while done < total:
            n = min(per_episode, total - done)
            obs = robot.start_episode(
                seed=int(rng.integers(2**31)),
                pose=robot.ground_truth().pose() if follows is not None else None,
                conditions=later(outing, done / robot.rate_hz, config.sim.conditions.hours),
            )
            driver = make_driver(driver_name, robot, config, rng)
            ep = handle.store.begin(
                "explore",
                place=robot.place,
                seed=robot.seed,
                driver=driver_name,
                conditions=robot.conditions,
            )
            path, collisions, last = 0.0, 0, obs.odometry
            truth, lights = [], [robot.conditions]
            rec = Recorder(handle.site.recordings, f"explore ({driver_name})")
            for k in range(n):
                if relight > 0 and k > 0 and k % relight == 0:
                    obs = robot.relight(Conditions.sample(rng, config.sim.conditions).to_dict())
                    lights.append(robot.conditions)
                v, w = driver.act(obs)
                ep.add(obs.image, obs.odometry, (v, w))
                truth.append(robot.ground_truth().pose())
                rec.step(obs, command=(v, w), truth_pose=truth[-1])
                robot.act(v, w)
                obs = robot.observe()
                collisions += int(obs.collision)
                path += math.hypot(*(obs.odometry[:2] - last[:2]))
                last = obs.odometry
                bar.update(1)
            done += n
            info = {"relit_every_s": relight / robot.rate_hz, "lights": lights} if relight else {}
            info |= follows or {}
            saved.append(
                ep.save(
                    path_length=round(path, 2),
                    collisions=collisions,
                    outcome="completed",
                    **({"info": info} if info else {}),
                )
            )
            if config.collect.continuous:
                follows = went_on_from(saved[-1], obs.odometry)
            save_truth(handle, saved[-1], np.array(truth))
            rec.finish("completed")
            handle.index.update_episode(saved[-1], recording=str(rec.close(saved[-1])))
            bar.set_postfix(episodes=len(saved))
    finally:
        robot.stop()
        bar.close()
    return saved


# real robots --------------------------------------------------------------------------------
TELEOPS = ("keyboard", "gamepad", "random")


class LeRobotTeleop:
    """A LeRobot teleoperator as (linear m/s, angular rad/s): the keyboard's rover
    teleoperator (W/S forward and back, A/D turn, Q/E spin, X stop) or a gamepad (left stick:
    forward and turn). Its commands are fractions of the robot's top speeds."""

    def __init__(self, kind: str, max_linear: float, max_angular: float):
        if kind == "keyboard":
            from lerobot.teleoperators.keyboard import (
                KeyboardRoverTeleop,
                KeyboardRoverTeleopConfig,
            )

            self.t = KeyboardRoverTeleop(KeyboardRoverTeleopConfig())
        else:
            from lerobot.teleoperators.gamepad import GamepadTeleop, GamepadTeleopConfig

            self.t = GamepadTeleop(GamepadTeleopConfig())
        self.kind, self.vmax, self.wmax = kind, max_linear, max_angular
        try:
            self.t.connect()
        except Exception as e:
            raise SiteError(f"cannot start the {kind} teleoperator: {e}") from None

    def act(self, obs) -> tuple[float, float]:
        a = self.t.get_action()
        if self.kind == "keyboard":
            lin, ang = a.get("linear_velocity", 0.0), a.get("angular_velocity", 0.0)
        else:
            lin, ang = a.get("delta_x", 0.0), a.get("delta_y", 0.0)
        lin = float(np.clip(lin, -1, 1)) * self.vmax
        ang = float(np.clip(ang, -1, 1)) * self.wmax
        return lin, ang

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.t.disconnect()


def record(handle: SiteHandle, robot, teleop: str, minutes: float, config: VingConfig) -> list[int]:
    """Teleoperated exploration with a real robot, saved like the sim's (`kind` explore,
    episodes of at most `collect.episode_minutes`). A robot fault saves what was driven and
    then stops the recording with the fault."""
    from agent.robot import RobotFault

    if teleop not in TELEOPS:
        raise SiteError(f"unknown teleoperator '{teleop}' (one of {', '.join(TELEOPS)})")
    rb = config.sim.robot
    if teleop == "random":
        from sim.drivers import RandomWalkDriver

        driver = RandomWalkDriver(
            rb, np.random.default_rng(len(handle.index.episodes(status=None)))
        )
    else:
        driver = LeRobotTeleop(teleop, rb.max_linear, rb.max_angular)
    total = int(round(minutes * 60 * robot.rate_hz))
    per_episode = max(1, int(round(config.collect.episode_minutes * 60 * robot.rate_hz)))
    saved, done, fault = [], 0, None
    follows = None  # `went_on_from` the last episode: one drive
    try:
        while done < total and fault is None:
            obs = robot.start_episode()
            ep = handle.store.begin("explore", driver=teleop, place=None, seed=None)
            rec = Recorder(handle.site.recordings, f"explore ({teleop}, {robot.name})")
            path, last = 0.0, obs.odometry
            try:
                for _ in range(min(per_episode, total - done)):
                    v, w = driver.act(obs)
                    ep.add(obs.image, obs.odometry, (v, w))
                    rec.step(obs, command=(v, w))
                    robot.act(v, w)
                    obs = robot.observe()
                    path += math.hypot(*(obs.odometry[:2] - last[:2]))
                    last = obs.odometry
                    done += 1
            except RobotFault as e:
                fault = e
            robot.stop()  # not driven while the episode is saved: the next goes on from here
            if len(ep):
                outcome = fault.outcome if fault else "completed"
                saved.append(
                    ep.save(
                        path_length=round(path, 2),
                        collisions=0,
                        outcome=outcome,
                        info={
                            "robot": robot.name,
                            **({"fault": str(fault)} if fault else {}),
                            **(follows or {}),
                        },
                    )
                )
                follows = went_on_from(saved[-1], obs.odometry)
                rec.finish(outcome)
                handle.index.update_episode(saved[-1], recording=str(rec.close(saved[-1])))
            else:
                ep.discard()
                rec.discard()
    finally:
        robot.stop()
        if hasattr(driver, "close"):
            driver.close()
    if fault is not None:
        raise type(fault)(f"{fault} ({len(saved)} episode(s) saved)")
    return saved
