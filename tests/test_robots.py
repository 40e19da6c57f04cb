"""Real robots through LeRobot, end to end without hardware: LeRobot's own EarthRover client
talks HTTP to a stand-in for the Frodobots SDK that is backed by the MuJoCo sim."""

import json
import math
import threading
import time

import numpy as np
import pytest

from agent.cli import main
from agent.lerobot_robots import EarthRover, LeKiwi, RobotLinkLost, StaleCamera
from configs.schema import load_config
from memory.index import Index
from sim.earthrover_sdk import EarthRoverSDK
from tests.helpers import write_config
from tests.test_cli import one_line_error, run

PLACE = {"size": 24.0, "density": 0.5}


@pytest.fixture(scope="module")
def rover():
    config = load_config(overrides={"place": PLACE})
    with EarthRoverSDK("urban", 0, config, episode_seed=3) as sdk:
        yield sdk


def rover_config(root, sdk, extra=""):
    return write_config(
        root,
        "place: {size: 24.0, density: 0.5}\ncollect: {episode_minutes: 0.1}\n"
        "train: {batch: 32, eval_pairs: 100}\nnav: {timeout_s: 3.0, max_collisions: 1000}\n"
        f"robots: {{earthrover: {{sdk_url: '{sdk.url}'}}}}\n" + extra,
    )


def test_odometry_from_the_rovers_telemetry(rover):
    config = load_config(
        overrides={"place": PLACE, "robots": {"earthrover": {"sdk_url": rover.url}}}
    )
    r = EarthRover(config.robots, (160, 120)).connect()
    try:
        o = r.start_episode()
        assert o.image.shape == (120, 160, 3) and np.allclose(o.odometry, 0)
        p0 = rover.true_pose.copy()
        for _ in range(10):
            r.act(0.6, 0.4)
            o = r.observe()
        r.stop()
        true_d = float(np.hypot(*(rover.true_pose[:2] - p0[:2])))
        true_turn = math.remainder(rover.true_pose[2] - p0[2], 2 * math.pi)
        odo_d = float(np.hypot(*o.odometry[:2]))
        assert true_d > 0.5  # it drove: the commands went through LeRobot's client
        assert abs(odo_d - true_d) < 0.35 * true_d + 0.2
        assert (
            abs(math.remainder(o.odometry[2] - true_turn, 2 * math.pi))
            < 0.35 * abs(true_turn) + 0.2
        )
        assert o.odometry[2] > 0  # a positive angular command turns left, as ving means it
    finally:
        r.close()


@pytest.fixture(scope="module")
def rover_site(rover, tmp_path_factory):
    """A site recorded through LeRobot's EarthRover client, with a model and a graph."""
    root = tmp_path_factory.mktemp("rover")
    cfg = rover_config(root, rover)
    s = str(root / "site")
    argv = ["record", "--robot", "earthrover", "--site", s, "--teleop", "random"]
    assert main([*argv, "--minutes", "0.2", "--config", cfg]) == 0
    assert main(["train", "--site", s, "--steps", "3", "--config", cfg, "--quiet"]) == 0
    assert main(["graph", "build", "--site", s, "--config", cfg]) == 0
    return root, s, cfg


def test_record_and_navigate_through_lerobot(capsys, rover_site):
    root, s, cfg = rover_site
    index = Index(root / "site" / "index.db")
    assert index.site()["robot"] == "earthrover" and index.site()["place"] is None
    eps = index.episodes(kind="explore")
    assert len(eps) == 2 and sum(e["steps"] for e in eps) == 60 and eps[0]["driver"] == "random"
    from learner.session import open_store

    ds = open_store(s, load_config(cfg)).dataset()  # LeRobot's own class reads it
    assert ds.meta.total_episodes == 2 and ds.meta.total_frames == 60
    states = np.stack([ds[i]["observation.state"].numpy() for i in range(0, 30, 5)])
    assert np.abs(states[:, :2]).max() > 0.05  # odometry integrated from the telemetry
    # one drive cut into two episodes: the second goes on from where the first stopped
    # (graph.chain_episodes), by the first one's odometry
    first, second = (json.loads(e["info"]) for e in eps)
    assert "continues" not in first and second["continues"] == eps[0]["id"]
    end = ds[29]["observation.state"].numpy()  # the first episode's last frame
    assert np.hypot(*(np.asarray(second["from_last"][:2]) - end[:2])) < 0.3
    nav = ["navigate", "--robot", "earthrover", "--site", s, "--goal", "5", "--config", cfg]
    rc, out, err = run(capsys, *nav)
    assert rc in (0, 1), err
    eps = Index(root / "site" / "index.db").episodes(kind="navigate")
    assert len(eps) == 1 and eps[0]["steps"] >= 5 and eps[0]["recording"]
    rc, out, err = run(capsys, *nav, "--start", "0,0,0")
    assert rc == 2
    one_line_error(err, "real robot starts where it stands")
    rc, out, err = run(capsys, "collect", "--site", s, "--place", "urban", "--minutes", "0.1")
    assert rc == 2
    one_line_error(err, "recorded with earthrover")


def _navigate_while(capsys, rover, rover_site, tmp_path, fault):
    """Navigate, and after 1.5 s break the rover with `fault`; returns (rc, err, new episodes)."""
    root, s, _ = rover_site
    cfg = rover_config(tmp_path, rover, "nav: {timeout_s: 30.0, max_collisions: 1000}\n")
    before = {e["id"] for e in Index(root / "site" / "index.db").episodes(status=None)}
    timer = threading.Timer(1.5, fault)
    timer.start()
    try:
        rc, _, err = run(
            capsys, "navigate", "--robot", "earthrover", "--site", s, "--goal", "3", "--config", cfg
        )
    finally:
        timer.cancel()
    new = [e for e in Index(root / "site" / "index.db").episodes() if e["id"] not in before]
    return rc, err, new


def test_a_dropped_connection_stops_the_robot(capsys, rover, rover_site, tmp_path):
    try:
        t0 = time.monotonic()
        rc, err, nav = _navigate_while(capsys, rover, rover_site, tmp_path, rover.drop)
        assert rc == 2
        one_line_error(err, "lost connection to the earthrover", "robot stopped")
        # the frames driven before the link went are kept, as a failed episode
        assert len(nav) == 1 and nav[0]["outcome"] == "link_lost" and nav[0]["steps"] >= 3
        assert "fault" in json.loads(nav[0]["info"])
        assert time.monotonic() - t0 < 60
        time.sleep(rover.command_timeout_s + 0.5)
        pose = rover.true_pose.copy()
        time.sleep(1.0)
        assert not rover.moving  # no command reaches it: it has stopped ...
        assert np.hypot(*(rover.true_pose[:2] - pose[:2])) < 0.02  # ... and stays put
    finally:
        rover.restore()


def test_a_stale_camera_stops_the_robot(capsys, rover, rover_site, tmp_path):
    try:
        rc, err, nav = _navigate_while(capsys, rover, rover_site, tmp_path, rover.freeze_camera)
        assert rc == 2
        one_line_error(err, "same frame", "robot stopped")
        assert len(nav) == 1 and nav[0]["outcome"] == "stale_camera"
        time.sleep(0.5)
        assert not rover.moving  # ving sent the stop over the live link
    finally:
        rover.restore()


def test_unreachable_robot(capsys, tmp_path):
    cfg = write_config(tmp_path, "robots: {earthrover: {sdk_url: 'http://127.0.0.1:9'}}\n")
    rc, _, err = run(
        capsys,
        "record",
        "--robot",
        "earthrover",
        "--site",
        str(tmp_path / "s"),
        "--minutes",
        "0.1",
        "--config",
        cfg,
    )
    assert rc == 2
    one_line_error(err, "cannot connect to the earthrover")
    rc, _, err = run(
        capsys, "record", "--robot", "roomba", "--site", str(tmp_path / "s"), "--minutes", "0.1"
    )
    assert rc == 2
    one_line_error(err, "unknown robot 'roomba'")


class _Base:
    """Answers as LeKiwi's host would, for the adapter's arithmetic (no network)."""

    fresh = 0

    def __init__(self):
        self.sent = []
        self.vel = {"x.vel": 0.2, "y.vel": 0.0, "theta.vel": 45.0}

    def get_observation(self):
        self.fresh += 1
        return {
            **self.vel,
            "arm_gripper.pos": 12.0,
            "front": np.random.default_rng(self.fresh).integers(0, 255, (480, 640, 3), np.uint8),
        }

    def send_action(self, a):
        self.sent.append(a)
        return a


def test_lekiwi_units_and_odometry():
    config = load_config()
    k = LeKiwi.__new__(LeKiwi)  # the adapter without its ZMQ client
    from agent.lerobot_robots import LeRobotBase

    LeRobotBase.__init__(k, _Base(), config.robots, (160, 120), "lekiwi")
    k.k, k._seen, k._arm = config.robots.lekiwi, 0, {}
    k.connected = True
    k._fresh = time.monotonic()
    k.start_episode()
    for _ in range(5):
        k.act(1.0, 3.0)  # beyond LeKiwi's limits: clipped
        o = k.observe()
    sent = k.lr.sent[-1]
    assert sent["x.vel"] == pytest.approx(config.robots.lekiwi.max_linear)
    assert sent["theta.vel"] == pytest.approx(math.degrees(config.robots.lekiwi.max_angular))
    assert sent["arm_gripper.pos"] == 12.0  # the arm is held where it is
    elapsed = 5 / config.robots.rate_hz
    assert o.odometry[2] == pytest.approx(math.radians(45.0) * elapsed, rel=0.3)
    assert np.hypot(*o.odometry[:2]) == pytest.approx(0.2 * elapsed, rel=0.3)
    k.lr.get_observation = lambda: {**k.lr.vel, "front": np.zeros((480, 640, 3), np.uint8)}
    with pytest.raises(RobotLinkLost):  # no fresh message for longer than link_timeout_s
        k._is_fresh = lambda: False
        k._fresh -= 10
        k.observe()
    k._is_fresh = lambda: True
    with pytest.raises(StaleCamera):
        k._frame_since = None
        k.observe()
        k._frame_since -= 10
        k.observe()
