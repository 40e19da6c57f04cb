"""What a `nav_diagnosis.py --trace` says about being lost, by the kind of step.

    python benchmarks/trace_summary.py steps.jsonl [more.jsonl ...] [--lost-m 5]
        [--goal-cutoff 25] [--graph GRAPH_DIR] [--name NAME]

A step is lost where o_t's node (`at`, the sim's truth of where its frame was recorded)
is more than `--lost-m` from the robot's true pose. Per trace file and in all: the steps,
the share lost, and how often each scope (`local`: the temporal prior around the last
node; `global`: a search over all nodes) took a found robot to a lost place ("loses"), or
a lost robot back within reach ("finds"); and how many of the local steps jumped o_t more
than `--lost-m` at once. With the trace's `unmatched` (the steps in a row without a local
match under `nav.local_threshold`): the share of such steps, and how many of the local
losses came on one. With the trace's `nearest` and `facing` (the sim's truth: metres to the
nearest node, and to the nearest facing within 45 deg of the robot's heading), how many
of the lost steps had no node within `--lost-m` at all (the robot had left the graph's
coverage: no o_t would have been found) and how many had one within `--covered-m` facing
its way (a node o_t could have been); with `at_matches`, how many of the local losses and
finds on unmatched steps went to a node sharing `--agree` features with the view. A trial
is the run of steps with one (d, trial). Then where the steps went (`progress`): per kind
of step (o_t's node within `--covered-m` of the robot, within `--lost-m`, beyond; or headed
for the goal off the graph, with no route to it or straight at it), its share of the steps,
the metres each brought the robot nearer the goal by the truth's shortest path, and the
share turning on the spot; and the steps spent at one spot (`at_one_spot`: in a 10 s
stretch within 1 m of one spot). Reads only the trace: the figures the log's entries quote
from their runs. With `--graph` (the graph the trips planned on, a graph directory), also
the steps by their route's first edge past its turns on the spot (back: along an episode
against the way it drove), found, near or lost. Writes benchmarks/results/<NAME>.md
(default trace_summary).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import numpy as np  # noqa: E402
from common import publish, setup  # noqa: E402

SCOPES = ("local", "global")


def summarize(steps: list[dict], lost_m: float, covered_m: float = 2.0, agree: int = 10) -> dict:
    """Counts over `steps` (trace rows in order): steps, lost, and per scope the losses,
    finds and jumps beyond `lost_m`; of the lost steps, those with no node within `lost_m`
    (`uncovered`) and those with one facing the robot's way within `covered_m` (`covered`);
    of the local losses and finds on unmatched steps, those whose node shared at least
    `agree` features with the view (`at_matches`)."""
    out = {"steps": 0, "lost": 0, "trials": 0}
    for s in SCOPES:
        out |= {f"{s}_loses": 0, f"{s}_finds": 0, f"{s}_jumps": 0}
    out |= {"unmatched": 0, "unmatched_loses": 0}  # steps without a local match (`unmatched`)
    out |= {"unmatched_finds": 0, "loses_agreeing": 0, "finds_agreeing": 0}
    out |= {"uncovered": 0, "covered": 0}  # of the lost steps, by `nearest` and `facing`
    key, before, prev_at = None, None, None
    for row in steps:
        pose, at = np.asarray(row["pose"][:2]), np.asarray(row["at"][:2])
        lost = float(np.hypot(*(at - pose))) > lost_m
        if (row["d"], row["trial"]) != key:
            key, before, prev_at = (row["d"], row["trial"]), None, None
            out["trials"] += 1
        scope = row["scope"] if row["scope"] in SCOPES else None
        if scope is not None and before is not None:
            poor = scope == "local" and row.get("unmatched", 0) > 0
            agreeing = poor and (row.get("at_matches") or 0) >= agree
            if lost and not before:
                out[f"{scope}_loses"] += 1
                out["unmatched_loses"] += poor
                out["loses_agreeing"] += agreeing
            elif before and not lost:
                out[f"{scope}_finds"] += 1
                out["unmatched_finds"] += poor
                out["finds_agreeing"] += agreeing
            if float(np.hypot(*(at - prev_at))) > lost_m:
                out[f"{scope}_jumps"] += 1
        out["steps"] += 1
        out["unmatched"] += row.get("unmatched", 0) > 0
        out["lost"] += lost
        if lost and row.get("nearest") is not None:
            out["uncovered"] += row["nearest"] > lost_m
            facing = row.get("facing")
            out["covered"] += facing is not None and facing <= covered_m
        before, prev_at = lost, at
    return out


KINDS = ("found", "near", "lost", "no route", "straight")


def kind_of(row: dict, covered_m: float, lost_m: float, cutoff: float) -> str:
    """A step's kind: headed for the goal itself off the graph (no `route`), where no node
    around o_t reached the goal's nodes and T put the goal `cutoff` or more away (`no
    route`) or nearer (`straight`); else by how far o_t's node is from the robot: `found`
    within `covered_m`, `near` within `lost_m`, `lost` beyond."""
    if row["waypoint"] == "goal" and not row.get("route"):
        return "no route" if row["to_goal"] >= cutoff else "straight"
    gap = float(np.hypot(*(np.asarray(row["at"][:2]) - np.asarray(row["pose"][:2]))))
    return "found" if gap <= covered_m else "near" if gap <= lost_m else "lost"


def tally(steps: list[dict], kinds: tuple, kind_of_step) -> dict:
    """Per kind of step (`kind_of_step(row)`, one of `kinds`): the steps, the metres they
    brought the robot nearer the goal (the truth's shortest path, `remaining`, to the next
    step of the trial), the steps turning on the spot (under 5 cm/s forward, 0.3 rad/s or
    more turning) and those whose plan began with a turn edge (`first_edge`)."""
    out = {k: {"steps": 0, "metres": 0.0, "spins": 0, "turn_first": 0} for k in kinds}
    for a, b in zip(steps, steps[1:], strict=False):
        if (a["d"], a["trial"]) != (b["d"], b["trial"]):
            continue  # a trial's last step: no next one to measure
        c = out[kind_of_step(a)]
        c["steps"] += 1
        c["metres"] += a["remaining"] - b["remaining"]
        v, w = a["cmd"]
        c["spins"] += abs(v) < 0.05 and abs(w) >= 0.3
        c["turn_first"] += a.get("first_edge") == "turn"
    return out


def added(a: dict | None, b: dict) -> dict:
    """Two traces' `tally`s (or `progress` with its `spot`) summed, kind by kind."""
    return b if a is None else {n: {x: a[n][x] + b[n][x] for x in b[n]} for n in b}


def progress(steps: list[dict], covered_m: float, lost_m: float, cutoff: float) -> dict:
    """`tally` per step kind (`kind_of`)."""
    return tally(steps, KINDS, lambda r: kind_of(r, covered_m, lost_m, cutoff))


def shares(c: dict, kinds: tuple, turn_first: bool) -> list[str]:
    """Per kind of a `tally`: its share of the steps, the metres a step, the share
    turning on the spot (and, with `turn_first`, the share whose plan began with a turn)."""
    total = max(sum(c[k]["steps"] for k in kinds), 1)
    cells = []
    for k in kinds:
        n = max(c[k]["steps"], 1)
        cell = f"{100 * c[k]['steps'] / total:.0f}%, {c[k]['metres'] / n:+.3f} m, "
        cell += f"{100 * c[k]['spins'] / n:.0f}%"
        cells.append(cell + (f", {100 * c[k]['turn_first'] / n:.0f}%" if turn_first else ""))
    return cells


EDGES = ("turn", "ahead", "back", "across", "none")


def edge_of(row: dict) -> str:
    """The step's plan by its first edge: a turn on the spot (turn), along an episode the
    way it drove (ahead) or against it (back, `first_back`), across episodes (a merge, a
    shortcut or a verified one: across), or none (the route one node, or the goal)."""
    kind = row["first_edge"]
    if kind is None:
        return "none"
    if kind == "turn":
        return kind
    if kind == "along":
        return "back" if row["first_back"] else "ahead"
    return "across"


def by_first_edge(steps: list[dict]) -> dict:
    """`tally` per kind of the plan's first edge (`edge_of`)."""
    return tally(steps, EDGES, edge_of)


def edge_row(name: str, c: dict) -> str:
    return "| " + " | ".join([name, *shares(c, EDGES, turn_first=False)]) + " |"


PAST_TURNS = ("ahead", "back", "across", "goal", "turns only", "none")
PLACES = ("found", "near", "lost")


def past_turns(g, route: list) -> str:
    """The step's route (its nodes up to the waypoint, `route`) by its first edge that is
    not a turn on the spot, on graph `g`: along an episode the way it drove (ahead) or
    against it (back: its odometry puts the far node behind, as `first_back`), across
    episodes (a merge, a shortcut, a verified edge), into the goal; every edge a turn
    (turns only); or no edge (none: the route one node, or the goal straight)."""
    edges = [(u, v) for u, v in zip(route, route[1:], strict=False)]
    for u, v in edges:
        if v == "goal":
            return "goal"
        e = g.get_edge_data(u, v) or {}
        if e.get("kind") == "turn":
            continue
        rel = e.get("rel")
        if e.get("kind") == "along" and rel is not None:  # one episode's odometry
            return "back" if float(rel[0]) < 0 else "ahead"
        return "across"
    return "turns only" if edges else "none"


def by_past_turns(steps: list[dict], g, covered_m: float, lost_m: float) -> dict:
    """`tally` per (`past_turns`, found / near / lost) of the step: o_t's node within
    `covered_m` of the robot, within `lost_m`, beyond."""

    def kind(r):
        gap = float(np.hypot(*(np.asarray(r["at"][:2]) - np.asarray(r["pose"][:2]))))
        where = "found" if gap <= covered_m else "near" if gap <= lost_m else "lost"
        return (past_turns(g, r.get("route") or []), where)

    return tally(steps, tuple((k, w) for k in PAST_TURNS for w in PLACES), kind)


def past_turns_rows(c: dict) -> list[str]:
    """One row per kind: its share of all steps, then per found / near / lost its steps
    and the metres each brought the robot nearer the goal."""
    total = max(sum(v["steps"] for v in c.values()), 1)
    rows = []
    for k in PAST_TURNS:
        n = sum(c[(k, w)]["steps"] for w in PLACES)
        cells = [k, f"{100 * n / total:.0f}%"]
        for w in PLACES:
            x = c[(k, w)]
            cells.append(f"{x['steps']}, {x['metres'] / max(x['steps'], 1):+.3f} m")
        rows.append("| " + " | ".join(cells) + " |")
    return rows


def at_one_spot(
    steps: list[dict], window: int = 50, radius: float = 1.0, covered_m: float = 2.0
) -> dict:
    """Of the trace's steps (`all`), those in a stretch of `window` steps (10 s at 5 Hz)
    within `radius` m of one spot (`steps`; the truth's poses, each trial on its own), and
    of those, the ones found (`found`: o_t's node within `covered_m`)."""
    trials: dict = {}
    for r in steps:
        trials.setdefault((r["d"], r["trial"]), []).append(r)
    spot = found = 0
    for rows in trials.values():
        p = np.array([r["pose"][:2] for r in rows], float)
        mark = np.zeros(len(rows), bool)
        for i in range(len(rows) - window + 1):
            seg = p[i : i + window]
            if np.hypot(*(seg - seg.mean(axis=0)).T).max() < radius:
                mark[i : i + window] = True
        gap = np.array([np.hypot(*(np.subtract(r["at"][:2], r["pose"][:2]))) for r in rows])
        spot += int(mark.sum())
        found += int((mark & (gap <= covered_m)).sum())
    return {"steps": spot, "found": found, "all": len(steps)}


def progress_row(name: str, c: dict) -> str:
    cells = [name, *shares(c, KINDS, turn_first=True)]
    if "spot" in c:  # `at_one_spot`: of all the trace's steps, and how many of those found
        sp = c["spot"]
        cells.append(
            f"{100 * sp['steps'] / max(sp['all'], 1):.0f}%, "
            f"{100 * sp['found'] / max(sp['steps'], 1):.0f}% found"
        )
    return "| " + " | ".join(cells) + " |"


def read(path: Path) -> list[dict]:
    """The trace's rows; a clear exit where a line is not JSON."""
    rows = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            raise SystemExit(f"{path}:{n}: not a JSON line") from None
    return rows


def row(name: str, c: dict) -> str:
    share = 100 * c["lost"] / max(c["steps"], 1)
    unmatched = 100 * c["unmatched"] / max(c["steps"], 1)
    cells = [name, str(c["trials"]), str(c["steps"]), f"{share:.1f}%", f"{unmatched:.0f}%"]
    cells += [f"{c[f'{s}_loses']} / {c[f'{s}_finds']} / {c[f'{s}_jumps']}" for s in SCOPES]
    cells.append(f"{c['unmatched_loses']} / {c['unmatched_finds']}")
    cells.append(f"{c['loses_agreeing']} / {c['finds_agreeing']}")
    lost = max(c["lost"], 1)
    cells += [f"{100 * c['uncovered'] / lost:.0f}%", f"{100 * c['covered'] / lost:.0f}%"]
    return "| " + " | ".join(cells) + " |"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("traces", type=Path, nargs="+")
    ap.add_argument("--lost-m", type=float, default=5.0)
    ap.add_argument("--covered-m", type=float, default=2.0)
    ap.add_argument("--agree", type=int, default=10)
    ap.add_argument("--goal-cutoff", type=float, default=25.0, help="nav.goal_cutoff")
    ap.add_argument(
        "--graph", type=Path, help="the graph the traced trips planned on (a graph directory)"
    )
    ap.add_argument("--name", default="trace_summary")
    args = ap.parse_args(argv)
    for p in args.traces:
        if not p.is_file():
            print(f"trace_summary: {p}: no such file", file=sys.stderr)
            return 2
    graph = None
    if args.graph is not None:
        setup()  # the repository importable, for memory.graph
        from memory.graph import GraphError, load

        try:
            graph = load(args.graph)[0]
        except GraphError as e:
            print(f"trace_summary: {e}", file=sys.stderr)
            return 2
    lines = [
        f"lost: o_t's node more than {args.lost_m:g} m from the robot (the sim's truth); "
        "per scope: loses / finds / jumps; of the lost steps, those with no node within "
        f"{args.lost_m:g} m, and those with one within {args.covered_m:g} m facing within "
        "45 deg of the robot's heading; `agreeing`: o_t's node's frame shares that many "
        "ORB features with the view",
        "",
        "| trace | trials | steps | steps lost | steps unmatched | local | global "
        f"| local on unmatched: loses / finds | of those, {args.agree}+ agreeing "
        f"| lost, none within {args.lost_m:g} m | lost, one within {args.covered_m:g} m facing |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    total, kinds, every, edges, each, past = None, [], None, [], None, None
    for p in args.traces:
        steps = read(p)
        c = summarize(steps, args.lost_m, args.covered_m, args.agree)
        lines.append(row(p.stem, c))
        total = c if total is None else {k: total[k] + v for k, v in c.items()}
        try:
            k = progress(steps, args.covered_m, args.lost_m, args.goal_cutoff)
            f = by_first_edge(steps)
        except KeyError as e:  # a trace from before nav_diagnosis.py wrote that figure
            print(f"trace_summary: {p}: a step has no {e}", file=sys.stderr)
            return 2
        k["spot"] = at_one_spot(steps, covered_m=args.covered_m)
        kinds.append(progress_row(p.stem, k))
        every = added(every, k)
        edges.append(edge_row(p.stem, f))
        each = added(each, f)
        if graph is not None:
            past = added(past, by_past_turns(steps, graph, args.covered_m, args.lost_m))
    if len(args.traces) > 1:
        lines.append(row("all", total))
        kinds.append(progress_row("all", every))
        edges.append(edge_row("all", each))
    lines += [
        "",
        "Where the steps went. Per kind: its share of the steps, the metres each brought the "
        "robot nearer the goal (the truth's shortest path; at most 0.2 at 1 m/s and 5 Hz), "
        "the share turning on the spot, and the share whose plan began with a turn edge. "
        f"found / near / lost: o_t's node within {args.covered_m:g} m of the robot, within "
        f"{args.lost_m:g} m, beyond; no route: the waypoint the goal itself, no node around "
        f"o_t reaching it and T putting it {args.goal_cutoff:g} steps or more away; "
        "straight: the waypoint the goal, nearer. At one spot: the steps in a 10 s stretch "
        "within 1 m of one spot, and the share of those found",
        "",
        "| trace | " + " | ".join(KINDS) + " | at one spot |",
        "|---|" + "---|" * (len(KINDS) + 1),
        *kinds,
        "",
        "By the plan's first edge: per kind, its share of the steps, the metres each brought "
        "the robot nearer the goal, and the share turning on the spot. turn: a turn on the "
        "spot; ahead / back: along an episode the way it drove, or against it; across: a "
        "merge or a shortcut between episodes; none: the route one node, or the goal",
        "",
        "| trace | " + " | ".join(EDGES) + " |",
        "|---|" + "---|" * len(EDGES),
        *edges,
    ]
    if past is not None:
        lines += [
            "",
            f"By the route's first edge past its turns on the spot (graph {args.graph.name}; "
            "ahead / back: along an episode the way it drove, or against it; across: "
            "between episodes; goal: into the goal; turns only; none: the route one node, "
            "or the goal straight), all traces together: its share of the steps, then per "
            f"found / near / lost (o_t's node within {args.covered_m:g} m, within "
            f"{args.lost_m:g} m, beyond) the steps and the metres each brought the robot "
            "nearer the goal",
            "",
            "| first edge past the turns | steps | " + " | ".join(PLACES) + " |",
            "|---|---|" + "---|" * len(PLACES),
            *past_turns_rows(past),
        ]
    publish(args.name, lines)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
