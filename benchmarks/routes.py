"""How long the graph's routes are between the diagnosis trials' starts and goals, by the truth.

    python benchmarks/routes.py --site DIR [--place urban] [--seed 10] [--graph DIR]
        [--draws 7 8 9] [--distances 10 20 30] [--trials 5] [--name routes]

For each trial of `nav_diagnosis.py`'s draws (the same starts and goals: its random stream
is replayed), the true length of the graph's shortest route from the node recorded
nearest the start (position, and heading at 2 m a radian) to the one nearest the goal,
over the expert path's length (`route_by_truth`, as the diagnosis reports it), on:

- `own`: the site's graph as built (the newest published, or `--graph`);
- `any heading`: the best of the routes from every node within 1.5 m of the start,
  whatever way it faces (what turning on the spot at the start could give);
- `+ turns`: the graph with a turn edge between every two nodes within 1 m of each other
  facing more than 45 deg apart, by the truth (`truth_links`' turns: a route can turn
  round wherever the robot could), and `+ drives`: with its drivable links instead;
- `+ both`: with both (the diagnosis's `--truth-graph`).

A route of more than 1.5 times the expert path mostly fails: over the diagnosis draws 7-12
(as shipped then, NAVIGATION.md), trials with one reached 4 of 49 goals, the others 17 of
41. The method never sees the truth; this says what the graph, as exploration made it,
allows. Nothing is driven. Writes benchmarks/results/<NAME>.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import publish, setup  # noqa: E402

setup()

import networkx as nx  # noqa: E402
import numpy as np  # noqa: E402

VARIANTS = ("own", "any heading", "+ turns", "+ drives", "+ both")


def best_from_near(g, node_poses: np.ndarray, start, goal, expert: float, near: float = 1.5):
    """The shortest true route length (over `expert`) from any node within `near` m of the
    start, facing any way, to the node nearest the goal (inf: none has a route)."""
    from nav_diagnosis import nearest_node

    b = nearest_node(node_poses, goal, per_radian=2.0)
    _, paths = nx.single_source_dijkstra(g.reverse(copy=False), b)
    best = float("inf")
    for a in np.nonzero(np.hypot(*(node_poses[:, :2] - np.asarray(start[:2])).T) <= near)[0]:
        if int(a) in paths:
            path = paths[int(a)][::-1]
            hops = np.hypot(*np.diff(node_poses[path, :2], axis=0).T)
            best = min(best, float(hops.sum() / expert))
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--site", type=Path, required=True)
    ap.add_argument("--place", default="urban")
    ap.add_argument("--seed", type=int, default=10, help="the site's place seed")
    ap.add_argument("--graph", type=Path, help="a graph directory (default: the newest)")
    ap.add_argument("--draws", type=int, nargs="+", default=[7, 8, 9])
    ap.add_argument("--distances", type=float, nargs="+", default=[10.0, 20.0, 30.0])
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--name", default="routes")
    args = ap.parse_args()

    from nav_diagnosis import route_by_truth, truth_links

    from agent.collect import load_truth, open_site
    from agent.evaluate import draw_trial, trial_hour, trial_season
    from agent.robot import SimRobot
    from configs.schema import load_config
    from memory import graph as graph_io

    cfg = load_config()
    robot = SimRobot(args.place, args.seed, cfg)
    h = open_site(args.site, robot, cfg)
    if args.graph is None:
        built = sorted(p for p in (args.site / "graph").glob("*") if p.is_dir())
        if not built:
            raise SystemExit(f"site {args.site} has no graph: run `ving graph build` first")
        args.graph = built[-1]
    g, _, _ = graph_io.load(args.graph)
    truth = {}
    for _, a in g.nodes(data=True):
        de = a["dataset_episode"]
        truth.setdefault(de, load_truth(h.site, de))
    if any(t is None for t in truth.values()):
        raise SystemExit(f"site {args.site} has episodes without the sim's truth")
    pos = {n: truth[a["dataset_episode"]][a["frame"]] for n, a in g.nodes(data=True)}
    node_poses = np.array([pos[n] for n in range(g.number_of_nodes())])
    free = robot.ground_truth().free_space
    full = g.copy()
    added = truth_links(full, pos, free)
    kinds = {"+ turns": "turn", "+ drives": "truth"}
    graphs = {"own": g, "+ both": full}
    for name, kind in kinds.items():
        graphs[name] = g.copy()
        graphs[name].add_edges_from(
            (u, v, a) for u, v, a in full.edges(data=True) if a.get("kind") == kind
        )
    observed = np.concatenate(list(truth.values()))
    season, hour = trial_season(args.site, cfg.eval), trial_hour(args.site, cfg.eval)
    rows = []  # per trial, {variant: route over the expert path}
    for draw in args.draws:
        rng = np.random.default_rng([args.seed, draw])  # nav_diagnosis.py's stream
        for d in args.distances:
            for _ in range(args.trials):
                (start, goal, expert), _ = draw_trial(
                    free, observed, d, rng, cfg, cfg.eval, season, hour
                )
                rng.integers(1 << 30)  # the diagnosis draws its episode's seed here
                r = {
                    v: route_by_truth(x, node_poses, start, goal, expert) for v, x in graphs.items()
                }
                r["any heading"] = best_from_near(g, node_poses, start, goal, expert)
                rows.append(r)
    lines = [
        f"## Graph routes against the expert path ({args.place} {args.seed}, graph "
        f"{args.graph.name}: {g.number_of_nodes()} nodes, {g.number_of_edges()} edges; "
        f"the truth's links: {added['turn']} turns, {added['drive']} drives; draws "
        f"{', '.join(map(str, args.draws))}, {len(rows)} trials)",
        "",
        "| graph | routes within 1.5x | within 2x | median | no route |",
        "|---|---|---|---|---|",
    ]
    for v in VARIANTS:
        x = np.array([r[v] for r in rows])
        lines.append(
            f"| {v} | {np.mean(x <= 1.5):.0%} | {np.mean(x <= 2.0):.0%} "
            f"| {np.median(x):.1f}x | {int(np.sum(~np.isfinite(x)))} |"
        )
    publish(args.name, lines)


if __name__ == "__main__":
    main()
