"""`ving eval` end to end on a tiny place: every variant drives, and the table is written."""

import csv
import math

import numpy as np
import pytest

from agent.cli import main
from agent.evaluate import VARIANTS, _arrival_off, _RandomNav
from agent.run import drive
from configs.schema import load_config
from models.config import ModelConfig
from models.networks import ViNGNet
from tests.helpers import write_config
from tests.test_navigate import FakeRobot

TINY = """
place: {size: 24.0, density: 0.5}
collect: {episode_minutes: 0.3, route_min: 3.0, route_max: 12.0}
eval: {explore_minutes: 0.9, finetune_steps: 4, policy_steps: 4, timeout_base_s: 6.0,
       timeout_per_m_s: 0.5, arrival_deg: 180.0}
train: {batch: 32, span: 40, eval_pairs: 50}
"""


def test_eval_runs_every_variant_and_writes_the_table(tmp_path):
    cfg = write_config(tmp_path, TINY)
    out = tmp_path / "out"
    rc = main(
        ["eval", "--place", "urban", "--distances", "3", "--trials", "1", "--seeds", "11"]
        + ["--out", str(out), "--config", cfg]
    )
    assert rc == 0
    with open(out / "eval_urban.csv") as f:
        rows = list(csv.DictReader(f))
    assert {r["variant"] for r in rows} == set(VARIANTS)  # each variant drove its trial
    assert all(0.0 <= float(r["completion"]) <= 1.0 for r in rows)
    table = (out / "eval_urban.md").read_text()
    assert all(v in table for v in VARIANTS) and (out / "eval_urban.png").stat().st_size > 0


def test_a_variant_without_a_graph_runs_alone(tmp_path):
    """Random walk (or direct actions) alone still has the ViNG model to say "reached"."""
    cfg = write_config(tmp_path, TINY)
    out = tmp_path / "out"
    rc = main(
        ["eval", "--place", "urban", "--distances", "3", "--trials", "1", "--seeds", "11"]
        + ["--variants", "Random walk", "--out", str(out), "--config", cfg]
    )
    assert rc == 0
    with open(out / "eval_urban.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["variant"] for r in rows] == ["Random walk"]


class Line:
    """Free space shaped as one straight east-west corridor (for the arrival check)."""

    def shortest_path(self, a, b):
        return np.linspace(np.asarray(a, float), np.asarray(b, float), 20)


def test_goals_can_be_made_to_face_the_way_in():
    start, goal_east, goal_west = (
        np.array([0.0, 0.0, 0.0]),
        np.array([10.0, 0.0, 0.0]),
        np.array([10.0, 0.0, math.pi]),
    )
    assert _arrival_off(Line(), start, goal_east) < 1e-6  # arriving eastwards, facing east
    assert abs(_arrival_off(Line(), start, goal_west) - math.pi) < 1e-6  # looking back


def test_navigators_without_a_graph_take_bumps_too():
    """drive() tells every navigator about a bump; the random walk (and the direct-actions
    policy it derives from) has no graph to plan round it, and must not fall over."""

    class Ahead:
        def act(self, obs):
            return 0.5, 0.0

    detector = ViNGNet(ModelConfig("compact", "late", 48, 36, 16, 16, 20, [8, 8, 8, 16])).eval()
    nav = _RandomNav(Ahead(), detector, np.zeros((36, 48, 3), np.uint8))
    nav_config = load_config().nav
    r = drive(FakeRobot(bump_every=3), nav, nav_config)
    assert r.outcome in ("collisions", "stuck") and r.collisions >= 1


GEN = (
    TINY
    + """
learner: {finetune_steps: 4}
"""
)


def test_generalization_table_from_practice_in_a_new_place(tmp_path):
    """`ving eval --generalization`: each variant practises in a copy of the same explored
    site, with its own learner mode, and is evaluated on the same trials at each mark; the
    adapted model is also tried in the source place."""
    from memory.index import Index

    cfg = write_config(tmp_path, GEN)
    out = tmp_path / "out"
    rc = main(
        ["eval", "--generalization", "--places", "park", "--minutes", "0.6", "--marks", "0", "0.6"]
        + ["--distances", "3", "--trials", "1", "--seeds", "5", "--out", str(out), "--config", cfg]
    )
    assert rc == 0
    with open(out / "eval_generalization.csv") as f:
        rows = list(csv.DictReader(f))
    park = [r for r in rows if r["place"] == "park"]
    got = {(r["variant"], float(r["minutes"])) for r in park}
    assert got == {
        (v, m) for v in ("ViNG-Source", "ViNG-Target", "ViNG-Finetune") for m in (0, 0.6)
    }
    # the same trial for every variant and mark
    assert len({(r["distance"], r["expert_m"]) for r in park}) == 1
    sites = out / "eval" / "sites"
    models = {
        mode: list(Index(sites / f"park-5-{mode}" / "index.db").db["models"].rows)
        for mode in ("source", "target", "finetune")
    }
    assert len(models["source"]) == 1  # never finetuned
    assert len(models["finetune"]) >= 2 and len(models["target"]) >= 2  # trained after practice
    ck = {(r["variant"], float(r["minutes"])): r["checkpoint"] for r in park}
    assert ck[("ViNG-Source", 0)] == ck[("ViNG-Source", 0.6)] == models["source"][0]["id"]

    def weights(i):  # a checkpoint id ends with its weights' hash
        return i.rsplit("-", 1)[1]

    # both start from the source model; target never sees it
    assert weights(ck[("ViNG-Finetune", 0)]) == weights(ck[("ViNG-Source", 0)])
    assert weights(ck[("ViNG-Source", 0)]) not in {weights(m["id"]) for m in models["target"]}
    # every variant drove on its own copy, beyond the shared exploration
    explored = len(Index(sites / "park-5-explore" / "index.db").episodes())
    for mode in ("source", "target", "finetune"):
        assert len(Index(sites / f"park-5-{mode}" / "index.db").episodes()) > explored
    assert {r["variant"] for r in rows if r["place"] == "urban"} == {"source model", "after park"}
    table = (out / "eval_generalization.md").read_text()
    assert "ViNG-Finetune" in table and "Forgetting" in table
    assert (out / "eval_generalization.png").stat().st_size > 0


def _explored_at_nine_in_winter(tmp_path):
    """Urban seed 11's free space, 300 goal poses in it, and a site whose one exploration
    episode was recorded at 9 h in winter."""
    from memory.index import Index
    from memory.site import Site
    from sim.world import SimWorld

    w = SimWorld("urban", 11)
    free = w.ground_truth().free_space
    rng = np.random.default_rng(0)
    goals = np.array([[*free.sample(rng)[0], rng.uniform(-3, 3)] for _ in range(300)])
    w.close()
    site = Site.create(tmp_path / "site")
    Index(site.index_path).add_episode(
        {"kind": "explore", "status": "saved", "conditions": {"hour": 9.0, "season": "winter"}}
    )
    return free, goals, site


def test_trials_can_keep_the_season_of_the_exploration(tmp_path):
    """`eval.season: explored`: every trial in the season the site was explored in; the
    tasks and hours are those of drawn seasons, so the two compare trial by trial."""
    from dataclasses import replace

    from agent.evaluate import draw_trial, trial_season

    free, goals, site = _explored_at_nine_in_winter(tmp_path)
    cfg = load_config()
    assert trial_season(site.root, cfg.eval) is None  # drawn, the default
    explored = replace(cfg.eval, season="explored")
    assert trial_season(site.root, explored) == "winter"
    a, b = np.random.default_rng(3), np.random.default_rng(3)
    drawn = [draw_trial(free, goals, 10.0, a, cfg, cfg.eval) for _ in range(6)]
    kept = [draw_trial(free, goals, 10.0, b, cfg, explored, "winter") for _ in range(6)]
    assert len({c["season"] for _, c in drawn}) > 1 and {c["season"] for _, c in kept} == {"winter"}
    for (t1, c1), (t2, c2) in zip(drawn, kept, strict=True):
        assert np.allclose(t1[0], t2[0]) and np.allclose(t1[1], t2[1]) and c1["hour"] == c2["hour"]


def test_trials_can_keep_the_hour_of_the_exploration(tmp_path):
    """`eval.hour_window`: every trial's hour within the window of the exploration's, the
    drawn hour's place in the day kept (an earlier drawn hour stays earlier), the tasks
    those of drawn hours; a negative window is refused."""
    from dataclasses import replace

    from agent.evaluate import draw_trial, trial_hour

    free, goals, site = _explored_at_nine_in_winter(tmp_path)
    cfg = load_config()
    assert trial_hour(site.root, cfg.eval) is None  # drawn, the default
    near = replace(cfg.eval, hour_window=1.5)
    assert trial_hour(site.root, near) == 9.0
    a, b = np.random.default_rng(3), np.random.default_rng(3)
    drawn = [draw_trial(free, goals, 10.0, a, cfg, cfg.eval) for _ in range(8)]
    kept = [draw_trial(free, goals, 10.0, b, cfg, near, None, 9.0) for _ in range(8)]
    hours = np.array([c["hour"] for _, c in drawn])
    near_hours = np.array([c["hour"] for _, c in kept])
    assert np.ptp(hours) > 3.0 and np.all(np.abs(near_hours - 9.0) <= 1.5)
    assert np.array_equal(np.argsort(hours), np.argsort(near_hours))
    for (t1, c1), (t2, c2) in zip(drawn, kept, strict=True):
        assert np.allclose(t1[0], t2[0]) and np.allclose(t1[1], t2[1])
        assert c1["season"] == c2["season"]
    with pytest.raises(ValueError, match="hour_window"):
        replace(cfg.eval, hour_window=-1.0)


def test_trials_can_keep_to_ways_the_robot_has_seen():
    """`eval.way_seen`: a trip only along a way the robot's memory shows the right way
    round. Frames along one street facing one way give trips that go that way; the same
    frames turned round give trips the other way; without it, trips go either way."""
    from dataclasses import replace

    from agent.evaluate import sample_task, seen_this_way
    from sim.world import SimWorld

    w = SimWorld("urban", 11)
    free = w.ground_truth().free_space
    w.close()
    rng = np.random.default_rng(1)
    for _ in range(50):  # a long street: the shortest path between two free points
        a, b = free.sample(rng, 2)
        path = free.shortest_path(a, b)
        if len(path) > 2 and np.sum(np.hypot(*np.diff(path, axis=0).T)) > 40:
            break
    run = np.r_[0.0, np.cumsum(np.hypot(*np.diff(path, axis=0).T))]
    at = np.arange(0.0, run[-1], 0.4)
    xy = np.stack([np.interp(at, run, path[:, 0]), np.interp(at, run, path[:, 1])], 1)
    ahead = np.stack(
        [np.interp(at + 0.5, run, path[:, 0]), np.interp(at + 0.5, run, path[:, 1])], 1
    )
    heading = np.arctan2(*(ahead - xy)[:, ::-1].T)
    forward = np.column_stack([xy, heading])
    back = np.column_stack([xy, heading + np.pi])
    cfg = load_config()
    ec = replace(cfg.eval, way_seen=0.8)

    def along(p):  # where a point lies along the street (m from its start)
        return at[int(np.argmin(np.hypot(*(xy - np.asarray(p[:2])).T)))]

    for frames, sign in ((forward, 1), (back, -1)):
        r = np.random.default_rng(2)
        for _ in range(4):
            start, goal, _ = sample_task(free, frames, 10.0, ec.tolerance, r, 180.0, ec.way_seen)
            assert seen_this_way(free, start, goal, frames) >= 0.8
            assert sign * (along(goal) - along(start)) > 5.0
    r = np.random.default_rng(2)
    ways = [
        np.sign(along(t[1]) - along(t[0]))
        for t in (sample_task(free, forward, 10.0, ec.tolerance, r, 180.0) for _ in range(12))
    ]
    assert set(ways) == {-1.0, 1.0}  # unrestricted, the trips go both ways
    with pytest.raises(ValueError, match="way_seen"):
        replace(cfg.eval, way_seen=1.5)


def test_trials_do_not_depend_on_the_variants_run(tmp_path, monkeypatch):
    """Every variant of a trial starts alike (one seed per trial), and running fewer
    variants draws the same trials, so rows from separate runs compare."""
    import agent.evaluate as ev
    from sim.world import SimWorld

    w = SimWorld("urban", 11)
    free = w.ground_truth().free_space
    rng = np.random.default_rng(0)
    goals = np.array([[*free.sample(rng)[0], rng.uniform(-3, 3)] for _ in range(300)])
    w.close()
    calls = []

    def fake_prepare(out, place, seed, config, ec, variants):
        return ev.Setup(site=out, goals=goals, models={}, graphs={}, geometry={}, policy=None)

    def fake_trial(variant, robot, setup, task, cond, config, ec, trial_seed):
        calls.append((variant, tuple(np.round(task[0], 3)), round(task[2], 3), trial_seed))
        res = {"declared": False, "final": np.asarray(task[0]), "steps": 0, "collisions": 0}
        return {**res, "step_ms": []}

    monkeypatch.setattr(ev, "prepare", fake_prepare)
    monkeypatch.setattr(ev, "run_trial", fake_trial)
    cfg = load_config()
    runs = {}
    for variants in (("ViNG",), ("ViNG", "No pruning", "Random walk")):
        calls.clear()
        ev.evaluate("urban", [10.0, 20.0], 3, [11], cfg, cfg.eval, tmp_path, variants)
        runs[variants] = list(calls)
    alone, together = runs[("ViNG",)], runs[("ViNG", "No pruning", "Random walk")]
    assert len(alone) == 6 and len(together) == 18
    assert [c[1:] for c in together if c[0] == "ViNG"] == [c[1:] for c in alone]
    for k in range(6):  # the three variants of one trial: one task, one seed
        assert len({c[1:] for c in together[3 * k : 3 * k + 3]}) == 1
