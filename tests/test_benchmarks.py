"""The benchmark scripts' pure parts, on rows made by hand."""

import importlib.util
import json
from pathlib import Path

import networkx as nx
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent


def _script(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _row(trial, x, at_x, scope, unmatched=0, nearest=0.5, facing=0.5, matches=None):
    return {
        "d": 10.0,
        "trial": trial,
        "pose": [x, 0.0, 0.0],
        "at": [at_x, 0.0, 0.0],
        "scope": scope,
        "unmatched": unmatched,
        "nearest": nearest,
        "facing": facing,
        "at_matches": matches,
    }


def test_trace_summary_counts_who_lost_and_who_found_the_robot():
    ts = _script("trace_summary")
    rows = [
        _row(0, 0.0, 0.5, "global"),  # a trial's first step: found, no one to blame
        _row(0, 1.0, 1.5, "local"),
        _row(0, 2.0, 20.0, "global"),  # a look-alike: lost, a jump
        _row(0, 3.0, 21.0, "local", 1, facing=None),  # still lost, no node facing its way
        _row(0, 4.0, 4.5, "local", 3, matches=30),  # found again, by a jump, features agreeing
        _row(0, 5.0, 16.0, "local", 2, nearest=7.0, facing=9.0, matches=4),  # lost, off the graph
        _row(1, 0.0, 30.0, "global", facing=3.0),  # a new trial starts lost: not a loss
        _row(1, 1.0, 1.0, "global"),  # found
    ]
    c = ts.summarize(rows, lost_m=5.0)
    assert c["trials"] == 2 and c["steps"] == 8 and c["lost"] == 4
    assert (c["global_loses"], c["global_finds"], c["global_jumps"]) == (1, 1, 2)
    assert (c["local_loses"], c["local_finds"], c["local_jumps"]) == (1, 1, 2)
    assert (c["unmatched"], c["unmatched_loses"], c["unmatched_finds"]) == (3, 1, 1)
    assert (c["loses_agreeing"], c["finds_agreeing"]) == (0, 1)  # 10 agreeing features
    # of the 4 lost steps: 1 with no node within 5 m; 1 with one facing its way within 2 m
    assert (c["uncovered"], c["covered"]) == (1, 1)


def test_coverage_is_the_nearest_node_and_the_nearest_facing_the_robot_s_way():
    nd = _script("nav_diagnosis")
    nodes = np.array([[1.0, 0.0, np.pi], [3.0, 0.0, 0.3], [0.0, -6.0, 0.0]])
    assert nd.coverage(nodes, np.array([0.0, 0.0, 0.0])) == {"nearest": 1.0, "facing": 3.0}
    assert nd.coverage(nodes[:1], np.array([0.0, 0.0, 0.0])) == {"nearest": 1.0, "facing": None}


def test_the_diagnosis_splits_its_goals_by_the_exploration_s_light():
    nd = _script("nav_diagnosis")
    explored = {"hour": 13.6, "season": "autumn"}
    assert nd.alike_light({"hour": 14.9, "season": "autumn"}, explored)
    assert not nd.alike_light({"hour": 15.2, "season": "autumn"}, explored)  # 1.6 h later
    assert not nd.alike_light({"hour": 13.6, "season": "winter"}, explored)
    assert nd.alike_light({"hour": 9.0, "season": "autumn"}, None) is None
    res = [(True, 1.0, 1.0, 1.0, True), (False, 0.0, 1.0, 1.0, True), (True, 1.0, 1.0, 1.0, False)]
    res.append((False, 0.2, 1.0, 1.0, False))
    res.append((False, 0.2, 1.0, 1.0, False))
    assert nd.light_split(res, explored)[-1] == (
        "In the exploration's light (autumn, within 1.5 h of 13.6 h): 1 of 2 reached; "
        "in other light: 1 of 3."
    )
    assert nd.light_split(res, None) == []


def test_the_goals_only_summary_counts_each_light_s_photos():
    nd = _script("nav_diagnosis")
    at = {"at_goal": 3, "t_rank": 0, "nn_rank": 0, "agree": 80, "joined_m": 0.4}
    rows = [
        (True, at),
        (True, {**at, "t_rank": 2, "agree": 39, "joined_m": None}),  # not localized
        (False, {**at, "t_rank": 7, "nn_rank": 1, "joined_m": 12.0}),  # a look-alike joined
        (False, {"at_goal": 0, "joined_m": 3.0}),  # no node at the goal: joins only
    ]
    lines = nd.goals_summary(rows, {"hour": 13.6, "season": "autumn"})
    assert lines[2] == (
        "| in the exploration's light (2; 2 with a node at the goal) | 50% | 100% | 100% "
        "| 50% | 50% |"
    )
    assert lines[3] == (
        "| in other light (2; 1 with a node at the goal) | 0% | 0% | 100% | 100% | 50% |"
    )
    assert nd.goals_summary(rows, None)[2].startswith("| all (4; 3 with a node at the goal) | 33%")


def test_trace_summary_says_where_the_steps_went():
    ts = _script("trace_summary")

    def step(trial, x, at_x, remaining, cmd=(1.0, 0.0), waypoint=3, to_goal=30.0, **more):
        return {
            **_row(trial, x, at_x, "local"),
            "remaining": remaining,
            "cmd": list(cmd),
            "waypoint": waypoint,
            "to_goal": to_goal,
            "route": [] if waypoint == "goal" else [1, 2],
            **more,
        }

    rows = [
        step(0, 0.0, 0.5, 10.0),  # found, 0.2 m nearer by the next step
        step(0, 0.2, 0.4, 9.8, cmd=(0.0, 1.2), first_edge="turn"),  # found, turning: none
        step(0, 0.2, 3.0, 9.8),  # near (2.8 m off), 0.1 m further
        step(0, 0.2, 30.0, 9.9, waypoint="goal", to_goal=50.0),  # no route: 0.4 m nearer
        step(0, 0.5, 0.5, 9.5, waypoint="goal", to_goal=8.0),  # straight at it: 0.5 m
        step(0, 1.0, 1.0, 9.0),  # the trial's last step: no next one
        step(1, 0.0, 20.0, 5.0),  # lost, 1 m nearer
        step(1, 1.0, 20.0, 4.0),
    ]
    c = ts.progress(rows, covered_m=2.0, lost_m=5.0, cutoff=25.0)
    assert {k: v["steps"] for k, v in c.items()} == {
        "found": 2,
        "near": 1,
        "lost": 1,
        "no route": 1,
        "straight": 1,
    }
    assert c["found"]["metres"] == pytest.approx(0.2)
    assert (c["found"]["spins"], c["found"]["turn_first"]) == (1, 1)
    assert c["near"]["metres"] == pytest.approx(-0.1)
    assert c["no route"]["metres"] == pytest.approx(0.4)
    assert c["straight"]["metres"] == pytest.approx(0.5)
    assert c["lost"]["metres"] == pytest.approx(1.0)
    line = ts.progress_row("t", c)
    assert line.startswith("| t | 33%, +0.100 m, 50%, 50% | 17%, -0.100 m, 0%, 0% |")
    # at one spot: 12 steps within 1 m (found on the first 8), then 12 driving on
    still = [step(2, 0.05 * (k % 3), 0.5 if k < 8 else 9.0, 5.0) for k in range(12)]
    still += [step(2, 3.0 + k, 3.0 + k, 5.0) for k in range(12)]
    assert ts.at_one_spot(still, window=10) == {"steps": 12, "found": 8, "all": 24}
    assert ts.at_one_spot(still, window=13)["steps"] == 0  # no 13 steps at one spot


def test_trace_summary_refuses_a_line_that_is_not_json(tmp_path, capsys):
    ts = _script("trace_summary")
    bad = tmp_path / "t.jsonl"
    bad.write_text(json.dumps(_row(0, 0, 0, "local")) + "\n{half\n")
    with pytest.raises(SystemExit, match="t.jsonl:2: not a JSON line"):
        ts.read(bad)
    assert ts.main([str(tmp_path / "missing.jsonl")]) == 2
    assert "no such file" in capsys.readouterr().err
    old = tmp_path / "old.jsonl"  # steps without the figures `progress` reads
    old.write_text("\n".join(json.dumps(_row(0, x, x, "local")) for x in (0.0, 1.0)) + "\n")
    assert ts.main([str(old), "--name", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "old.jsonl: a step has no 'waypoint'" in err[0]


def test_t_turns_refuses_a_missing_site_or_checkpoint(tmp_path, capsys):
    from memory.index import Index
    from memory.site import Site

    tt = _script("t_turns")
    assert tt.main(["--site", str(tmp_path / "none"), "--checkpoint", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "none" in err[0]
    site = Site.create(tmp_path / "site")
    Index(site.index_path).add_episode({"kind": "explore", "status": "saved"})
    bad = tmp_path / "ckpt"
    bad.mkdir()
    (bad / "model.pt").write_bytes(b"not a checkpoint")
    assert tt.main(["--site", str(site.root), "--checkpoint", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: checkpoint {bad}")


def test_routes_from_any_heading_at_the_start_take_the_turn_the_graph_lacks():
    """A street driven east by one episode and west by another: from a start facing east,
    the graph's route to a goal 5 m west goes round the block; from the node beside the
    start facing west it is the 5 m themselves."""
    import networkx as nx

    routes = _script("routes")
    nd = _script("nav_diagnosis")
    poses = np.array(
        [
            [0.0, 0.0, 0.0],  # 0: the start's node, facing east
            [5.0, 0.0, 0.0],
            [10.0, 0.0, 1.57],
            [10.0, 10.0, 3.14],
            [-5.0, 10.0, -1.57],
            [0.2, 0.3, 3.14],  # 5: beside the start, facing west (another episode)
            [-5.0, 0.0, 3.14],  # 6: the goal's node
        ]
    )
    g = nx.DiGraph()
    for u, v in [(0, 1), (1, 2), (2, 3), (3, 4), (4, 6), (5, 6)]:
        g.add_edge(u, v, weight=float(np.hypot(*(poses[v, :2] - poses[u, :2]))))
    start, goal = (0.0, 0.0, 0.0), (-5.0, 0.0, 3.14)
    own = nd.route_by_truth(g, poses, start, goal, 5.0)
    assert own == pytest.approx((5 + 5 + 10 + 15 + 10) / 5.0)
    best = routes.best_from_near(g, poses, start, goal, 5.0)
    assert best == pytest.approx(np.hypot(5.2, 0.3) / 5.0)
    g.remove_edge(5, 6)  # no way from beside the start either: the start's own route
    assert routes.best_from_near(g, poses, start, goal, 5.0) == pytest.approx(own)
    g.remove_edge(4, 6)
    assert routes.best_from_near(g, poses, start, goal, 5.0) == float("inf")


def test_trace_summary_splits_the_steps_by_the_plan_s_first_edge():
    ts = _script("trace_summary")

    def step(trial, remaining, first_edge, back=False, cmd=(1.0, 0.0)):
        return {
            **_row(trial, 0.0, 0.0, "local"),
            "remaining": remaining,
            "cmd": list(cmd),
            "first_edge": first_edge,
            "first_back": back,
        }

    rows = [
        step(0, 10.0, "turn", cmd=(0.0, 1.2)),  # turning on the spot: no way made
        step(0, 10.0, "along"),  # ahead along an episode: 0.2 m
        step(0, 9.8, "along", back=True),  # back along it: 0.1 m further
        step(0, 9.9, "verified"),  # across episodes: 0.4 m
        step(0, 9.5, None),  # the goal: the trial's last step, no next one
        step(1, 5.0, None),  # straight at the goal: 0.5 m
        step(1, 4.5, "shortcut"),
    ]
    c = ts.by_first_edge(rows)
    assert {k: v["steps"] for k, v in c.items()} == {
        "turn": 1,
        "ahead": 1,
        "back": 1,
        "across": 1,
        "none": 1,
    }
    assert c["turn"]["spins"] == 1 and c["turn"]["metres"] == 0.0
    assert c["ahead"]["metres"] == pytest.approx(0.2)
    assert c["back"]["metres"] == pytest.approx(-0.1)
    assert c["across"]["metres"] == pytest.approx(0.4)
    assert c["none"]["metres"] == pytest.approx(0.5)
    assert ts.edge_row("t", c).startswith("| t | 20%, +0.000 m, 100% | 20%, +0.200 m, 0% |")
    without = [{k: v for k, v in r.items() if k != "first_back"} for r in rows]
    with pytest.raises(KeyError):  # an along step without the figure: not guessed
        ts.by_first_edge(without)


def test_trace_summary_splits_the_steps_by_the_route_s_first_edge_past_its_turns(tmp_path, capsys):
    ts = _script("trace_summary")
    g = nx.DiGraph()
    g.add_edge(1, 2, kind="turn", rel=[0.0, 0.0, 3.1])
    g.add_edge(2, 3, kind="along", rel=[-0.8, 0.1, 0.0])  # behind: back in time
    g.add_edge(3, 4, kind="along", rel=[0.8, 0.0, 0.0])
    g.add_edge(4, 5, kind="verified")
    g.add_edge(5, 6, kind="along")  # a merge: no odometry
    assert [
        ts.past_turns(g, r)
        for r in ([1, 2, 3], [3, 4], [1, 2], [4, 5], [5, 6], [2, "goal"], [7], [])
    ] == ["back", "ahead", "turns only", "across", "across", "goal", "none", "none"]

    def step(trial, remaining, route, at_x=0.0):
        return {
            **_row(trial, 0.0, at_x, "local"),
            "remaining": remaining,
            "cmd": [1.0, 0.0],
            "route": route,
            "waypoint": route[-1],
            "to_goal": 30.0,
        }

    rows = [
        step(0, 10.0, [1, 2, 3]),  # found, a turn then back: no way made
        step(0, 10.0, [3, 4]),  # found, ahead: 0.3 m
        step(0, 9.7, [3, 4], at_x=8.0),  # lost, ahead: 0.1 m further
        step(0, 9.8, [4, 5], at_x=3.0),  # the trial's last step: no next one
    ]
    c = ts.by_past_turns(rows, g, covered_m=2.0, lost_m=5.0)
    assert c[("back", "found")]["steps"] == 1 and c[("back", "found")]["metres"] == 0.0
    assert c[("ahead", "found")]["metres"] == pytest.approx(0.3)
    assert c[("ahead", "lost")]["metres"] == pytest.approx(-0.1)
    assert c[("across", "near")]["steps"] == 0
    lines = ts.past_turns_rows(c)
    assert lines[0] == "| ahead | 67% | 1, +0.300 m | 0, +0.000 m | 1, -0.100 m |"
    assert lines[1].startswith("| back | 33% | 1, +0.000 m |")
    # the script: a missing graph is refused with one line and exit 2
    trace = tmp_path / "t.jsonl"
    trace.write_text("\n".join(json.dumps({**r, "first_edge": None}) for r in rows))
    assert ts.main([str(trace), "--graph", str(tmp_path / "none")]) == 2
    assert "cannot be read" in capsys.readouterr().err
    # on a published graph (nodes 0..6 keep their ids), the table comes out
    from memory.graph import save

    g.add_node(0)
    _, saved = save(g, np.zeros((7, 4), np.float32), tmp_path / "graph", {})
    assert ts.main([str(trace), "--graph", str(saved), "--name", str(tmp_path / "out")]) == 0
    out = (tmp_path / "out.md").read_text()
    assert "| ahead | 67% | 1, +0.300 m | 0, +0.000 m | 1, -0.100 m |" in out


def test_the_diagnosis_says_whether_the_plan_starts_back_along_an_episode():
    nd = _script("nav_diagnosis")
    g = nx.DiGraph()
    g.add_edge(1, 2, kind="along", rel=[1.0, 0.0, 0.0])
    g.add_edge(2, 1, kind="along", rel=[-1.0, 0.0, 0.0])
    g.add_edge(2, 3, kind="turn", rel=[0.0, 0.0, 3.1])
    g.add_edge(3, 9, kind="shortcut")
    assert [nd.first_back(g, r) for r in ([1, 2], [2, 1], [2, 3], [3, 9], [1], [1, 9])] == [
        False,
        True,
        False,
        False,
        False,
        False,
    ]


def test_reach_replay_counts_the_trips_a_rule_would_end_near_and_far(tmp_path, capsys):
    rr = _script("reach_replay")
    head = "| d m | trial | outcome | goal joined | loc | closest m | final m | path |\n"
    table = tmp_path / "run.md"
    table.write_text(
        head
        + "|---|---|---|---|---|---|---|---|\n"
        + "| 10 | 0 | reached | 0.1 | 1.0 | 1.0 | 1.0 | 0.9 |\n"  # reached anyway
        + "| 10 | 1 | timeout | 0.1 | 1.0 | 2.0 | 4.0 | 0.5 |\n"  # passed 2.5 m off
        + "| 10 | 2 | reached | 0.1 | 1.0 | 1.0 | 2.0 | 0.8 |\n"  # the rule fires 8 m off
    )
    steps = []
    for trial, remaining in ((0, 2.0), (1, 2.5), (2, 8.0)):
        steps += [
            {"d": 10.0, "trial": trial, "goal_matches": 5, "plan_cost": 30.0, "remaining": 9.0}
        ]
        steps += [
            {
                "d": 10.0,
                "trial": trial,
                "goal_matches": 45,
                "plan_cost": 5.0,
                "remaining": remaining,
            }
        ] * 3
    trace = tmp_path / "trace.jsonl"
    trace.write_text("\n".join(json.dumps(s) for s in steps) + "\n")
    ok = rr.outcomes(table, 3.0)
    assert ok == {(10.0, 0): True, (10.0, 1): False, (10.0, 2): True}
    assert rr.replay(ok, rr.trips(trace), 40, 6.0, 3, 3.0) == (1, 1)
    assert rr.replay(ok, rr.trips(trace), 50, 6.0, 3, 3.0) == (0, 0)  # too few features
    assert rr.replay(ok, rr.trips(trace), 40, 5.0, 3, 3.0) == (0, 0)  # the plan not under
    assert rr.replay(ok, rr.trips(trace), 40, 6.0, 4, 3.0) == (0, 0)  # not 4 in a row
    out = tmp_path / "out"
    assert rr.main(["--run", str(table), str(trace), "--matches", "40", "--name", str(out)]) == 0
    assert "| 40 | 6 | +1 / -1 | +1 / -1 |" in (tmp_path / "out.md").read_text()
    capsys.readouterr()
    assert rr.main(["--run", str(table), str(tmp_path / "none.jsonl")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "none.jsonl: no such file" in err[0]
    empty = tmp_path / "empty.md"
    empty.write_text(head)
    assert rr.main(["--run", str(empty), str(trace)]) == 2
    assert "no trial rows" in capsys.readouterr().err
    torn = tmp_path / "torn.jsonl"  # a run killed mid-line
    torn.write_text(trace.read_text() + '{"d": 10')
    assert rr.main(["--run", str(table), str(torn)]) == 2
    assert "torn.jsonl:13: not a JSON line" in capsys.readouterr().err
