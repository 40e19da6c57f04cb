"""Self-practice: self-goals, graph repair, promotion, the learner process, and being killed."""

import json
import os
import signal
import subprocess
import sys
import time

import networkx as nx
import numpy as np

from agent import review
from agent.config import PracticeConfig
from agent.selfgoals import GoalProposer, GoalStats, obs_key
from learner.daemon import decide
from memory.graph import apply_failures
from memory.index import Index
from tests.helpers import write_config

PRACTICE = dict(
    explore_minutes=0.0,
    goal_strategy=["uniform"],
    min_steps=2.0,
    curriculum_start=3.0,
    curriculum_max=20.0,
    curriculum_growth=2.0,
    curriculum_up=0.6,
    curriculum_down=0.3,
    rolling=4,
    weak_power=1.0,
    swap_check=True,
    learner_restarts=1,
    max_speed=0.0,
)


def chain(n=12, episode=0, start=0):
    """Nodes start..start+n-1 in a line, both ways, weight 1 per hop."""
    g = nx.DiGraph()
    for k in range(n):
        g.add_node(start + k, dataset_episode=episode, frame=10 * k, episode=episode)
    for k in range(n - 1):
        g.add_edge(start + k, start + k + 1, weight=1.0)
        g.add_edge(start + k + 1, start + k, weight=1.0)
    return g


# self-goals ------------------------------------------------------------------------------
def test_goals_are_reachable_and_far_enough():
    g = nx.union(chain(10), chain(5, episode=1, start=100))  # two islands
    p = GoalProposer(PracticeConfig(**PRACTICE), np.random.default_rng(0))
    picks = [p.propose(g, 0, GoalStats()) for _ in range(200)]
    nodes = {c.node for c in picks}
    assert nodes <= set(range(2, 10))  # never the other island, never within min_steps
    assert len(nodes) == 8  # uniform over what is left (the paper's choice)
    c = picks[0]
    assert c.why["strategy"] == "uniform" and c.why["reachable"] == 8
    assert c.why["graph_steps"] >= 2 and c.why["observation"] == list(obs_key(g, c.node))
    assert p.propose(chain(2), 0, GoalStats()) is None  # nothing far enough


def test_no_goal_from_a_corner_of_the_graph():
    # a chain of 20 and a corner of 4 nodes that the chain leads into but not back out of
    g = nx.union(chain(20), chain(4, episode=1, start=100))
    g.add_edge(19, 100, weight=1.0)
    cfg = PracticeConfig(**{**PRACTICE, "min_reachable": 0.25})
    p = GoalProposer(cfg, np.random.default_rng(0))
    assert p.propose(g, 101, GoalStats()) is None  # reaches 4 of 24 nodes: drive about first
    c = p.propose(g, 0, GoalStats())  # the chain reaches everything
    assert c is not None and c.why["reachable"] == 22
    # without the share, the corner's own nodes are goals (the paper's rule: reachable)
    free = GoalProposer(PracticeConfig(**PRACTICE), np.random.default_rng(0))
    assert {free.propose(g, 100, GoalStats()).node for _ in range(20)} <= {102, 103}


def test_curriculum_band_widens_with_success_and_narrows_after_failure():
    g = chain(40)
    p = GoalProposer(
        PracticeConfig(**{**PRACTICE, "goal_strategy": ["curriculum"]}), np.random.default_rng(1)
    )
    stats = GoalStats()
    assert max(p.propose(g, 0, stats).why["graph_steps"] for _ in range(50)) <= 3.0
    for _ in range(4):
        stats.record((0, 0), True)
        p.update_band(stats)
    assert p.band == 6.0  # one window of 4 good trips
    for _ in range(8):
        stats.record((0, 0), True)
        p.update_band(stats)
    assert p.band == 20.0  # 6 -> 12 -> 20 (the cap)
    far = [p.propose(g, 0, stats).why["graph_steps"] for _ in range(100)]
    assert max(far) > 12 and max(far) <= 20
    for _ in range(4):
        stats.record((0, 0), False)
        p.update_band(stats)
    assert p.band < 20.0


def test_weak_prefers_failed_and_unvisited_goals():
    g = chain(6)
    p = GoalProposer(
        PracticeConfig(**{**PRACTICE, "goal_strategy": ["weak"], "min_steps": 1.0}),
        np.random.default_rng(2),
    )
    stats = GoalStats()
    for _ in range(5):
        stats.record(obs_key(g, 5), False)  # node 5 failed five times
    for _ in range(20):
        stats.record(obs_key(g, 1), True, visited=[obs_key(g, 1)])  # node 1: easy, well known
    picks = [p.propose(g, 0, stats).node for _ in range(400)]
    assert picks.count(5) > 2 * picks.count(3) > 4 * picks.count(1)


# graph repair ----------------------------------------------------------------------------
def test_failed_edges_are_penalised_then_removed_and_follow_a_rebuild():
    g = chain(5)
    fail = [{"u": (0, 10), "v": (0, 20), "failures": 2}]
    out = apply_failures(g, fail, penalty=10.0, remove_after=3)
    assert out == {"penalised": 1, "removed": 0} and g[1][2]["weight"] == 21.0
    assert g[2][1]["weight"] == 1.0  # the other way was not tried
    rebuilt = chain(5)  # a rebuild kept frames 11 and 19 instead of 10 and 20
    for n, f in ((1, 11), (2, 19)):
        rebuilt.nodes[n]["frame"] = f
    out = apply_failures(rebuilt, [{**fail[0], "failures": 3}], 10.0, 3, frames=3)
    assert out["removed"] == 1 and not rebuilt.has_edge(1, 2)
    untouched = chain(5)
    apply_failures(untouched, [{"u": (7, 10), "v": (7, 20), "failures": 9}], 10.0, 3)
    assert untouched.number_of_edges() == 8


# promotion -------------------------------------------------------------------------------
def test_the_success_curve_is_a_trailing_mean():
    from agent.practice import trailing

    v = np.array([0, 0, 1, 1, 1, 0], float)
    assert np.allclose(trailing(v, 3), [0, 0, 1 / 3, 2 / 3, 1, 2 / 3])
    assert np.allclose(trailing(v, 1), v)


def test_promotion_decision():
    cur = {"ordering_acc": 0.80, "bin_acc_pm2": 0.40}
    keys = ["ordering_acc", "bin_acc_pm2"]
    assert decide(None, cur, True, keys, 0.02)["promote"]
    assert decide(cur, {"ordering_acc": 0.79, "bin_acc_pm2": 0.39}, True, keys, 0.02)["promote"]
    no = decide(cur, {"ordering_acc": 0.70, "bin_acc_pm2": 0.45}, True, keys, 0.02)
    assert not no["promote"] and "ordering_acc 0.700 < 0.800" in no["why"]
    assert not decide(cur, {"ordering_acc": 0.9, "bin_acc_pm2": 0.9}, False, keys, 0.02)["promote"]


# processes -------------------------------------------------------------------------------
SMALL = (
    "place: {size: 24.0, density: 0.5}\ncollect: {episode_minutes: 0.25}\n"
    "train: {batch: 32, eval_pairs: 100}\n"
    "nav: {timeout_s: 8.0, stuck_s: 6.0}\n"
    "learner: {check_s: 1.0, min_new_frames: 40, finetune_steps: 6, rebuild_new_frames: 40}\n"
    "practice: {explore_minutes: 0.5}\n"
)


def ving(*argv, cfg=None, **kw):
    cmd = [sys.executable, "-m", "agent.cli", *argv] + (["--config", cfg] if cfg else [])
    env = {**os.environ, "MUJOCO_GL": "egl", "HF_HUB_OFFLINE": "1"}
    return subprocess.Popen(
        cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **kw
    )


def test_the_learner_takes_only_the_cpu_time_the_robot_leaves():
    """`learner.scheduling: normal` applies `nice`; `idle` puts the learner process under
    SCHED_IDLE. In a child, normal first: a process cannot always leave SCHED_IDLE again."""
    code = (
        "import os; from configs.schema import load_config; from learner.daemon import prioritise\n"
        "for mode in ('normal', 'idle'):\n"
        "    c = load_config(overrides={'learner': {'scheduling': mode}})\n"
        "    print(prioritise(c.learner), os.sched_getscheduler(0) == os.SCHED_IDLE, os.nice(0))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.splitlines()
    nice = min(19, os.nice(0) + 10)  # from the tests' own niceness, which the child starts at
    assert out == [f"nice 10 False {nice}", f"idle True {nice}"]


def test_practice_with_its_learner(tmp_path):
    # at most 3x real time, so that the learner (in wall time) gets through a finetune
    cfg = write_config(
        tmp_path,
        SMALL.replace("explore_minutes: 0.5", "explore_minutes: 0.5, max_speed: 3.0")
        .replace("rebuild_new_frames: 40", "rebuild_new_frames: 40, keep_graphs: 2")
        # trips of 8 s: a look around (28 control periods and the turn back) may take them all
        .replace("stuck_s: 6.0}", "stuck_s: 6.0, look_share: 1.0}"),
    )
    s = str(tmp_path / "site")
    # 2.5 robot minutes: at 1.5 the learner on 2 cores had trained a candidate but not yet
    # judged it when practice ended, in the last two full runs here (not on CI)
    minutes = 2.5
    p = ving("practice", "--site", s, "--place", "urban", "--minutes", str(minutes), cfg=cfg)
    out, _ = p.communicate(timeout=600)
    assert p.returncode == 0, out
    index = Index(tmp_path / "site" / "index.db")
    eps = index.episodes(kind="practice")
    assert len(eps) >= 3
    info = json.loads(eps[0]["info"])
    assert (
        info["why"]["strategy"] == "uniform"
        and "graph_steps" in info["why"]
        and "true_success" in info
    )
    # the self-goal was chosen from the node the navigator then set out from (the start
    # localized as its first step does, verified by the view's features), unless no goal
    # would do from there (from_rank > 0: the chooser went on to the next best match)
    infos = [json.loads(e["info"]) for e in eps]
    same = [i["from_node"] == i["start_node"] for i in infos if i["from_rank"] == 0]
    assert same and all(same), infos
    # practice goes on in the exploration's outing: its season, the clock running on
    conds = [
        json.loads(e["conditions"])
        for e in sorted(index.episodes(), key=lambda e: e["id"])
        if e["conditions"] and e["conditions"] != "null"
    ]
    assert len(conds) > len(eps) and len({c["season"] for c in conds}) == 1, conds
    steps = [(b["hour"] - a["hour"]) % 12.0 for a, b in zip(conds, conds[1:], strict=False)]
    assert all(0.0 <= d <= 0.1 for d in steps) and conds[-1]["hour"] != conds[0]["hour"], conds
    # robot minutes practised: the budget also pays for backing out after each bump (about
    # 1.5 s a trip) and for wandering when no self-goal is reachable; and for looking around
    # before a trip (`nav.look_around`), which its info says
    looked = [i["looked"]["seconds"] for i in infos if i["looked"]]
    assert looked and all(0 < s <= 12.0 for s in looked), infos
    e = next(e for e, i in zip(eps, infos, strict=True) if i["looked"])
    assert any(
        x.startswith("looked around first:") for x in review.events(review.read(e["recording"]))
    )
    wandered = [
        e["duration_s"]
        for e in index.episodes(kind="explore")
        if json.loads(e["info"] or "{}").get("why") == "no reachable self-goal"
    ]
    spent = sum(e["duration_s"] for e in eps) + sum(looked) + sum(wandered)
    # the sim's truth for every saved episode, the wanders' too (maps, review, diagnosis)
    saved = index.episodes()
    assert saved and all(
        (tmp_path / "site" / "truth" / f"{e['dataset_episode']}.npy").exists() for e in saved
    ), [e["dataset_episode"] for e in saved]
    assert spent >= 0.75 * minutes * 60, out
    # the learner trained and its decisions are in the index
    models = list(index.db["models"].rows)
    assert models[0]["decision"] == "start: pretrained" and models[0]["promoted"] == 1
    decided = [m for m in models[1:] if m["decision"].startswith(("promoted", "rejected"))]
    assert decided, models
    # practice.adapt_first: the first finetune was judged before the first trip set out, and
    # that trip drove with its verdict (the candidate if promoted, else the start)
    assert "practice: adapting to this place first" in out
    first = min(eps, key=lambda e: e["id"])
    # (both stamped to the second: a verdict and the trip it let out can share one)
    assert decided[0]["created_at"] <= first["started_at"], (decided[0], first)
    expect = decided[0]["id"] if decided[0]["promoted"] else models[0]["id"]
    assert first["model_id"] == expect, (first["model_id"], models)
    assert "trip 1:" in out and "rolling success" in out and "| practice min" in out
    report = next((tmp_path / "site" / "reports" / "practice").glob("*.md"))
    assert report.with_suffix(".png").is_file()
    assert index.learner()["state"] == "stopped"  # the learner went with it
    # the learner keeps the newest graph builds only (learner.keep_graphs), the rows stay
    dirs = [d for d in (tmp_path / "site" / "graph").iterdir() if not d.name.startswith(".")]
    assert 1 <= len(dirs) <= 2 and index.db["graph_builds"].count >= len(dirs)


def _wait(pred, timeout, what):
    t0 = time.time()
    while time.time() - t0 < timeout:
        v = pred()
        if v:
            return v
        time.sleep(0.2)
    raise AssertionError(f"timed out waiting for {what}")


def test_killed_learner_and_killed_practice(tmp_path):
    # practice.adapt_first off: the first finetune would run inside `ving practice` itself,
    # and the learner that this test kills mid-training is the background process
    cfg = write_config(
        tmp_path,
        SMALL.replace("finetune_steps: 6", "finetune_steps: 200").replace(
            "explore_minutes: 0.5", "explore_minutes: 0.5, adapt_first: false"
        ),
    )
    s = str(tmp_path / "site")
    db = tmp_path / "site" / "index.db"
    p = ving("practice", "--site", s, "--place", "urban", "--minutes", "6", cfg=cfg)
    try:
        # kill the learner mid-training: practice goes on with the last promoted model, says so
        state = _wait(
            lambda: (
                db.exists()
                and (lambda r: r if r and r["state"] == "training" else None)(Index(db).learner())
            ),
            300,
            "the learner to train",
        )
        os.kill(state["pid"], signal.SIGKILL)
        n = len(Index(db).episodes(kind="practice"))
        _wait(lambda: len(Index(db).episodes(kind="practice")) >= n + 2, 300, "practice to go on")
        # kill practice itself, mid-run
        os.kill(p.pid, signal.SIGKILL)
        out = p.stdout.read()
        p.wait()
    finally:
        if p.poll() is None:
            p.kill()
    assert "learner stopped (exit -9); going on with checkpoint" in out, out
    saved = {e["id"] for e in Index(db).episodes()}
    # the orphaned learner notices and leaves
    _wait(
        lambda: (Index(db).learner() or {}).get("state") == "stopped",
        60,
        "the orphan learner to stop",
    )
    # start again on the same site: it resumes; nothing saved is lost; no half-written model
    p = ving("practice", "--site", s, "--minutes", "0.5", "--no-learner", cfg=cfg)
    out2, _ = p.communicate(timeout=600)
    assert p.returncode == 0, out2
    after = {e["id"] for e in Index(db).episodes()}
    assert saved <= after and len(after) > len(saved)
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from configs.schema import load_config
    from learner.session import open_store

    ds = open_store(s, load_config(cfg)).dataset()
    assert isinstance(ds, LeRobotDataset) and ds.meta.total_episodes == len(after)
    for e in Index(db).episodes(kind="practice")[-1:]:
        row = Index(db).episode(e["id"])
        assert row["model_id"] and not row["model_id"].startswith(".")
        assert (tmp_path / "site" / "checkpoints" / row["model_id"]).is_dir()
