"""Goals, missions (both clocks), inspection reports, episode filters."""

import json
import math
import sqlite3
import time
from datetime import datetime, timedelta
from zoneinfo import ZoneInfo

import cv2
import numpy as np
import pytest

from agent import missions
from agent.cli import main
from memory.index import Index
from tests.conftest import MISSION_CONFIG
from tests.helpers import BAD_IMAGES, write_bad_image, write_config
from tests.test_cli import one_line_error, run

UTC = ZoneInfo("UTC")
SMALL = MISSION_CONFIG


@pytest.fixture(scope="module")
def site(mission_site):
    return mission_site


def write(path, text):
    path.write_text(text)
    return str(path)


# mission files ---------------------------------------------------------------------------
@pytest.mark.parametrize(
    "text, line, words",
    [
        ("kind: patrol\ngoals: [a]\nevery: 30m\nevrey: 5m\n", 4, "'evrey' is not a patrol key"),
        ("kind: patrol\ngoals: [a]\nevery: soon\n", 3, "not a duration"),
        ("kind: patrol\ngoals: []\nevery: 30m\n", 2, "non-empty list"),
        ("kind: patrol\ngoals: [a]\nevery: 30m\nbetween: [18, 8]\n", 4, "two whole hours"),
        ("kind: patrol\ngoals: [a]\nevery: 7m\nbetween: [8, 18]\n", 3, "must divide"),
        ("kind: patrol\ngoals: [a]\ncron: '61 * * * *'\n", 3, "not a cron expression"),
        ("kind: patrol\ngoals: [a]\n", 1, "needs one of 'every' or 'cron'"),
        ("kind: delivery\ndestinations: [a]\norder: random\n", 3, "'given' or 'shortest'"),
        ("kind: tour\ngoals: [a]\n", 1, "one of patrol, delivery"),
        ("kind: patrol\ngoals: [a]\nevery: 30m\nstart: tomorrow\n", 4, "date and time"),
        ("kind: patrol\ngoals: [a\n", 3, "not valid YAML"),
    ],
)
def test_mission_file_errors_name_line_and_key(tmp_path, text, line, words):
    path = write(tmp_path / "m.yaml", text)
    with pytest.raises(missions.MissionError) as e:
        missions.load(path)
    msg = str(e.value)
    assert f"line {line}" in msg and words in msg and str(path) in msg


def test_bad_mission_file_on_the_command_line(capsys, site, tmp_path):
    _, s, cfg = site
    path = write(tmp_path / "m.yaml", "kind: patrol\ngoals: [gate]\nevery: 30m\nspeed: 2\n")
    rc, _, err = run(capsys, "mission", "run", path, "--site", s, "--config", cfg)
    assert rc == 2
    one_line_error(err, "line 4", "'speed'")
    path = write(tmp_path / "u.yaml", "kind: patrol\ngoals: [gate, moon]\nevery: 30m\n")
    rc, _, err = run(capsys, "mission", "run", path, "--site", s, "--config", cfg)
    assert rc == 2
    one_line_error(err, "unknown goal 'moon'", "gate")


def test_schedules_are_apscheduler_triggers(tmp_path):
    day = datetime(2026, 12, 15, tzinfo=UTC)
    interval = missions.load(
        write(
            tmp_path / "a.yaml",
            "kind: patrol\ngoals: [a]\nevery: 30m\nbetween: [8, 18]\nstart: 2026-12-15T00:00\n",
        )
    ).trigger(UTC)
    cron = missions.load(
        write(tmp_path / "b.yaml", "kind: patrol\ngoals: [a]\ncron: '*/30 8-17 * * *'\n")
    ).trigger(UTC)
    for trig in (interval, cron):
        times = missions.fire_times_between(trig, day, day + timedelta(hours=24))
        assert len(times) == 20  # every 30 minutes from 08:00 up to 18:00
        assert times[0] == day.replace(hour=8) and times[-1] == day.replace(hour=17, minute=30)
    plain = missions.load(
        write(tmp_path / "c.yaml", "kind: patrol\ngoals: [a]\nevery: 2h\nstart: 2026-12-15T01:00\n")
    ).trigger(UTC)
    assert len(missions.fire_times_between(plain, day, day + timedelta(hours=24))) == 12


def test_shortest_order_is_exact():
    # start 0; destinations 1..3 on a line 0 - 2 - 3 - 1 (directed distances)
    pos = np.array([0.0, 9.0, 3.0, 6.0])
    d = np.abs(pos[:, None] - pos[None, :])
    assert missions.shortest_order(d) == [2, 3, 1]
    rng = np.random.default_rng(0)
    d = rng.uniform(1, 10, (6, 6))
    order = missions.shortest_order(d)

    def cost(p):
        return sum(d[a, b] for a, b in zip((0, *p), p, strict=False))

    import itertools

    assert cost(order) == min(cost(p) for p in itertools.permutations(range(1, 6)))


# goals -----------------------------------------------------------------------------------
def test_goals_add_list_remove(capsys, site, tmp_path):
    root, s, cfg = site
    from agent import goals

    _, gate = goals.load(Index(root / "site" / "index.db"), "gate")  # stored in the index
    assert gate.shape == (120, 160, 3)
    photo = tmp_path / "door.jpg"  # a photo of another size than the camera's
    cv2.imwrite(str(photo), cv2.resize(gate, (640, 480))[..., ::-1])
    rc, out, err = run(capsys, "goals", "add", "--site", s, "door", str(photo))
    assert rc == 0, err
    assert "640x480" in out
    rc, out, _ = run(capsys, "goals", "list", "--site", s)
    assert "door" in out and "gate" in out and "node 3 of graph" in out
    rc, _, err = run(capsys, "goals", "add", "--site", s, "door", str(photo))
    assert rc == 2
    one_line_error(err, "exists already")
    rc, out, _ = run(capsys, "goals", "remove", "--site", s, "door")
    assert rc == 0 and "removed" in out
    rc, out, _ = run(capsys, "goals", "list", "--site", s)
    assert "door" not in out
    rc, _, err = run(capsys, "goals", "remove", "--site", s, "door")
    assert rc == 2
    one_line_error(err, "unknown goal 'door'")


@pytest.mark.parametrize("content, words", BAD_IMAGES)
def test_bad_goal_photos_are_refused(capsys, site, tmp_path, content, words):
    _, s, _ = site
    path = write_bad_image(tmp_path / "g.png", content)
    before = len(Index(f"{s}/index.db").goals())
    rc, _, err = run(capsys, "goals", "add", "--site", s, "bad", str(path))
    assert rc == 2
    one_line_error(err, words)
    assert len(Index(f"{s}/index.db").goals()) == before


# running missions --------------------------------------------------------------------------
def runs_of(s, name):
    index = Index(f"{s}/index.db")
    return index.mission_runs(index.mission(name)["id"])


def test_patrol_on_the_sim_clock_with_a_change(capsys, site, tmp_path):
    root, s, cfg = site
    # every 2 s while one run takes 2 trips of 6 s: fire times during a run are skipped
    path = write(
        tmp_path / "p.yaml",
        "kind: patrol\nname: rounds\ngoals: [gate, shed]\nevery: 2s\nstart: 2026-12-15T08:00\nruns: 3\n"
        "sim:\n  changes:\n    - before_run: 2\n      obstacles: [[1.0, 1.0, 0.4]]\n",
    )
    rc, out, err = run(capsys, "mission", "run", path, "--site", s, "--config", cfg, "--runs", "2")
    assert rc == 0, err
    assert "2 run(s) of 'rounds'" in out and "1 added obstacle" in out
    rows = runs_of(s, "rounds")
    done = [r for r in rows if r["status"] == "done"]
    skipped = [r for r in rows if r["status"] == "skipped"]
    assert len(done) == 2
    first_end = datetime.fromisoformat(done[0]["ended_at"])
    t0 = datetime.fromisoformat(done[0]["scheduled_for"])
    expect = math.floor((first_end - t0).total_seconds() / 2.0 + 1e-9)
    assert expect >= 2
    between = [r for r in skipped if r["scheduled_for"] < done[1]["scheduled_for"]]
    assert len(between) == expect  # every fire time during run 1, and none twice
    # run 2 starts at the first fire time after run 1 ended, not when run 1 started
    assert datetime.fromisoformat(done[1]["scheduled_for"]) > first_end - timedelta(seconds=2)
    # the report: a row per goal with thumbnails and a discrepancy
    for r in done:
        report = root / "site" / "reports" / "rounds" / f"run-{r['id']}.md"
        text = report.read_text()
        assert "| gate |" in text and "| shed |" in text
        info = json.loads(r["info"])["rows"]
        assert all(0.0 <= row["discrepancy"] <= 2.0 for row in info)
        assert (report.parent / f"run-{r['id']}" / "arrival-0.png").is_file()
    assert json.loads(done[1]["info"])["rows"][0]["change"] is not None
    # each trip is a patrol episode of this mission, with its recording
    index = Index(f"{s}/index.db")
    mid = index.mission("rounds")["id"]
    eps = index.episodes(kind="patrol", mission=mid)
    assert len(eps) == 4 and all(e["recording"] for e in eps)
    rc, out, _ = run(capsys, "episodes", "--site", s, "--mission", "rounds")
    assert out.count("patrol") == 4
    # a restart resumes the saved clock: run 3 comes after run 2, and then the file's runs: 3 ends it
    rc, out, err = run(capsys, "mission", "run", path, "--site", s, "--config", cfg)
    assert rc == 0, err
    done = [r for r in runs_of(s, "rounds") if r["status"] == "done"]
    assert len(done) == 3 and done[2]["scheduled_for"] > done[1]["ended_at"]
    rc, out, _ = run(capsys, "mission", "status", "--site", s, "rounds")
    assert "3 run(s) done" in out and "next (sim clock): none" in out


def test_delivery_visits_each_destination_once(capsys, site, tmp_path):
    _, s, cfg = site
    path = write(
        tmp_path / "d.yaml",
        "kind: delivery\nname: parcels\ndestinations: [shed, gate]\norder: shortest\n",
    )
    rc, out, err = run(capsys, "mission", "run", path, "--site", s, "--config", cfg)
    assert rc == 0, err
    rows = runs_of(s, "parcels")
    assert [r["status"] for r in rows] == ["done"]
    assert sorted(x["goal"] for x in json.loads(rows[0]["info"])["rows"]) == ["gate", "shed"]
    rc, out, err = run(capsys, "mission", "run", path, "--site", s, "--config", cfg)
    assert rc == 0 and "0 run(s)" in out  # delivered once


def test_realtime_schedule_persists_and_coalesces(capsys, site, tmp_path):
    root, s, cfg = site
    path = write(tmp_path / "q.yaml", "kind: patrol\nname: quick\ngoals: [gate]\nevery: 2s\n")
    rc, out, err = run(
        capsys, "mission", "run", path, "--site", s, "--config", cfg, "--realtime", "--runs", "1"
    )
    assert rc == 0, err
    con = sqlite3.connect(root / "site" / "schedule.db")  # APScheduler's own job store
    (next_run,) = con.execute(
        "select next_run_time from apscheduler_jobs where id = 'mission:quick'"
    ).fetchone()
    con.close()
    time.sleep(5.0)  # ving is down: two or more fire times pass
    assert time.time() - next_run > 2.0
    t0 = time.monotonic()
    rc, out, err = run(
        capsys, "mission", "run", path, "--site", s, "--config", cfg, "--realtime", "--runs", "1"
    )
    assert rc == 0, err
    # the missed fire times became one run, at once (not one per missed time, not skipped)
    assert time.monotonic() - t0 < 15.0
    done = [r for r in runs_of(s, "quick") if r["status"] == "done"]
    assert len(done) == 2
    rc, out, _ = run(capsys, "mission", "status", "--site", s, "quick")
    assert "next (job store)" in out


def test_realtime_misfire_grace(capsys, site, tmp_path):
    root, s, _ = site
    cfg = write_config(tmp_path, SMALL + "mission: {misfire_grace_s: 1.0}\n")
    path = write(tmp_path / "g.yaml", "kind: patrol\nname: strict\ngoals: [gate]\nevery: 10s\n")
    argv = ["mission", "run", path, "--site", s, "--config", cfg, "--realtime", "--runs", "1"]
    assert main(argv) == 0
    con = sqlite3.connect(root / "site" / "schedule.db")
    (next_run,) = con.execute(
        "select next_run_time from apscheduler_jobs where id = 'mission:strict'"
    ).fetchone()
    con.close()
    time.sleep(max(0.0, next_run + 2.0 - time.time()))  # that run is now 2 s late, grace 1 s
    assert main(argv) == 0  # the late one is missed; the one after runs on time
    statuses = [r["status"] for r in runs_of(s, "strict")]
    assert statuses == ["done", "missed", "done"]


def test_a_patrol_reports_an_obstacle_put_at_a_goal(capsys, site, tmp_path):
    """Runs start at a dock that is the goal's own pose and last one control step, so the
    arrival view is the dock view: what changes between runs is the light and the box."""
    import math

    from agent.collect import load_truth
    from memory.site import Site
    from sim.places import load_place_config
    from sim.world import SimWorld

    root, s, _ = site
    cfg = write_config(tmp_path, SMALL + "nav: {timeout_s: 0.2}\n")
    index = Index(f"{s}/index.db")
    row = index.goal("gate")
    from learner.graphs import graph_path
    from memory import graph as graph_io

    g, _, _ = graph_io.load(graph_path(s))
    node = g.nodes[row["node_id"]]
    x, y, yaw = (float(v) for v in load_truth(Site.open(s), node["dataset_episode"])[node["frame"]])
    world = SimWorld(
        "urban", 0, load_config_sim(), load_place_config("urban", {"size": 24.0, "density": 0.5})
    )
    ahead = next(
        (x + d * math.cos(yaw), y + d * math.sin(yaw))
        for d in (1.8, 2.2, 2.6, 1.4)
        if bool(world.free.is_free(x + d * math.cos(yaw), y + d * math.sin(yaw)))
    )
    world.close()
    path = write(
        tmp_path / "i.yaml",
        f"kind: patrol\nname: inspect\ngoals: [gate]\nevery: 1h\nstart: 2026-12-15T09:00\nruns: 3\n"
        f"sim:\n  dock: [{x}, {y}, {yaw}]\n  changes:\n"
        f"    - {{before_run: 2, obstacles: [[{ahead[0]}, {ahead[1]}, 0.5]]}}\n"
        f"    - {{before_run: 3, obstacles: []}}\n",
    )
    rc, out, err = run(capsys, "mission", "run", path, "--site", s, "--config", cfg)
    assert rc == 0, err
    runs = [r for r in runs_of(s, "inspect") if r["status"] == "done"]
    d = [json.loads(r["info"])["rows"][0]["discrepancy"] for r in runs]
    assert len(d) == 3
    assert d[1] > d[0] + 0.03 and d[1] > d[2] + 0.03, d  # the box shows, and its removal
    assert json.loads(runs[1]["info"])["rows"][0]["change"] > 0.03


def load_config_sim():
    from configs.schema import load_config

    return load_config().sim
