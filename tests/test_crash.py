"""A collecting process killed with SIGKILL loses no saved episode and never leaves the
dataset unreadable for LeRobot (the foundation issue's kill test)."""

import os
import signal
import sqlite3
import subprocess
import sys
import time

import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from memory.episodes import IMAGE_KEY

SMALL = """
place: {size: 24.0, density: 0.5}
collect: {episode_minutes: 0.1, route_min: 3.0, route_max: 15.0}
"""


def collect(site, config, minutes, crash_at=None, wait=True):
    env = {**os.environ, "MUJOCO_GL": "egl", "HF_HUB_OFFLINE": "1"}
    env.pop("VING_CRASH_AT", None)
    if crash_at:
        env["VING_CRASH_AT"] = crash_at
    cmd = [
        sys.executable,
        "-m",
        "agent.cli",
        "collect",
        "--site",
        str(site),
        "--place",
        "park",
        "--seed",
        "1",
        "--minutes",
        str(minutes),
        "--config",
        str(config),
        "--quiet",
    ]
    p = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if wait:
        p.communicate(timeout=300)
    return p


def saved_rows(site):
    con = sqlite3.connect(site / "index.db")
    rows = con.execute(
        "select id, status, steps, dataset_episode from episodes order by id"
    ).fetchall()
    con.close()
    return rows


def check_lerobot_reads_every_saved_episode(site):
    """Open the site with LeRobot's own class, as any LeRobot tool would, and read each
    saved episode's first and last frame (parquet and video)."""
    saved = [r for r in saved_rows(site) if r[1] == "saved"]
    if not saved:
        return 0, 0
    ds = LeRobotDataset("ving/site", root=site / "dataset", video_backend="pyav")
    for _, _, steps, ep in saved:
        meta = ds.meta.episodes[ep]
        assert meta["length"] == steps
        for idx in (meta["dataset_from_index"], meta["dataset_to_index"] - 1):
            item = ds[idx]
            assert int(item["episode_index"]) == ep
            assert item[IMAGE_KEY].shape == (3, 120, 160)
    return len(saved), ds.num_episodes


@pytest.fixture
def config(tmp_path):
    p = tmp_path / "small.yaml"
    p.write_text(SMALL)
    return p


@pytest.mark.parametrize(
    "point, saved_before, in_dataset",
    [
        ("mid_add:2", 1, 1),  # killed while handing the second episode's frames to LeRobot
        ("before_save:2", 1, 1),
        ("before_finalize:3", 2, 2),  # parquet written, footers not
        ("before_swap:2", 1, 1),  # finalized, index row 'committing', link not swapped
        ("after_swap:2", 1, 2),  # link swapped, index row still 'committing'
    ],
)
def test_kill_at_each_stage_of_a_save(tmp_path, config, point, saved_before, in_dataset):
    site = tmp_path / "site"
    p = collect(site, config, minutes=0.4, crash_at=point)
    assert p.returncode == -signal.SIGKILL
    n_saved, n_dataset = check_lerobot_reads_every_saved_episode(site)
    assert (n_saved, n_dataset) == (saved_before, in_dataset)
    # the next run settles what the killed one left and carries on
    p = collect(site, config, minutes=0.2)
    assert p.returncode == 0, p.stderr
    rows = saved_rows(site)
    assert all(r[1] == "saved" for r in rows)
    n_saved, n_dataset = check_lerobot_reads_every_saved_episode(site)
    assert n_saved == n_dataset == in_dataset + 2
    versions = sorted(d.name for d in (site / ".dataset").glob("v*"))
    assert versions[-1] == os.path.basename(os.readlink(site / "dataset"))


def wait_for_saved(site, n, timeout=120.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            if sum(r[1] == "saved" for r in saved_rows(site)) >= n:
                return
        except sqlite3.OperationalError:  # the index is not there yet
            pass
        time.sleep(0.1)
    raise AssertionError(f"no {n} saved episodes after {timeout} s")


def test_kill_at_random_moments(tmp_path, config):
    site = tmp_path / "site"
    total_saved = 0
    for delay in (0.3, 1.1):
        p = collect(site, config, minutes=2.0, wait=False)
        wait_for_saved(site, total_saved + 1)
        time.sleep(delay)  # somewhere in the next episode: driving, encoding or committing
        p.send_signal(signal.SIGKILL)
        p.wait()
        n_saved, n_dataset = check_lerobot_reads_every_saved_episode(site)
        assert n_saved >= total_saved + 1
        assert n_dataset in (n_saved, n_saved + 1)
        total_saved = n_saved
