"""Navigation with the sim's truth beside it: where each trial went wrong.

    python benchmarks/nav_diagnosis.py [--site DIR [--place park]] [--checkpoint CKPT]
        [--distances 10 20 30]
        [--trials 5] [--draw 7] [--set nav.bump_turn=0 --set nav.geometry=false ...]
        [--trace steps.jsonl] [--oracle] [--oracle-graph | --truth-graph] [--oracle-goal]
        [--oracle-pose] [--oracle-t | --oracle-weights | --oracle-asked]
        [--draw-episodes N] [--watch-trail K ...]
        [--watch-search]

The same trials for every setting (drawn as in `ving eval`: start and goal among the
explored places at true shortest-path distance d, the goal photo facing within
`eval.arrival_deg` of the way in). Per trial: the outcome, how far the goal's joined nodes
truly are from the goal, the median true error of o_t's localization, the closest the
robot came, the share of the way that exploration saw facing the way the trip goes
(`seen_this_way`), and how long, by the truth, the graph's route between the nodes truly
at the start and the goal is against the expert path (`route_by_truth`); then success
within `eval.radius` and the mean path completed. `--oracle` localizes o_t by the sim's
truth instead (the node recorded nearest the robot's true pose and heading; T still picks
o_t's edges among the nodes around it): what navigation would
do with perfect localization, to tell its share of the failures from the plan's and the
controller's. `--oracle-graph` drops the graph's false links by the sim's truth (edges
whose ends are more than 3 m apart, unless one episode drove straight between them): what
navigation would do if T and the features never linked two places apart.
`--truth-graph` drops them too and adds every link the truth allows (`truth_links`):
what it would do if the graph linked every place it should. `--oracle-goal` joins the
goal to the nodes truly at it, facing its way; `--oracle-pose` gives the waypoint's true
pose in the robot's frame instead of P's and the compass's. With all four, T is left to
weigh o_t's edges, pick the waypoint along the route and say when the goal is near;
`--oracle-t` answers those by the truth too (`steps_between`), and weighs the graph's
edges so: what is left is the navigator's own loop (`--oracle-weights`: only the graph's
weights so; `--oracle-asked`: only T's answers to the navigator). The default
site is 20 min of teleop in urban seed 10 with the shipped model finetuned there for 800
steps (as in benchmarks/NAVIGATION.md). `--place` names another place's site (a practice
site, say, with one of its checkpoints); `--set eval.season=explored` puts the trials in
its exploration's season. `--watch-trail K ...` asks `nav.relocalize_trail`'s question (does
the view from K steps back fit the new node's surroundings as well as o_t's?) at every
verified global relocalization away from o_t, and writes its figures into the trace
beside the truth (`trailed`: per K, T's best match for that view around each, the
check's answer, and the most agreeing ORB features of that view among T's 4 best nodes
around each), but lets every relocalization through: one run says which good and which
bad relocalizations the check would have refused. `--goals-only` drives no trip: for
each trial's goal photo it writes where the nodes truly at the goal stand for T, for the
embeddings' cosine and for the ORB features, and where the goal joins, and sums them up
for the photos in the exploration's light and the others
(benchmarks/results/nav_diagnosis_goals.md). `--watch-search` writes, at every step,
where the nodes truly at the robot (`search`: within 2 m, facing within 45 deg) stood for
the step's localization: the best one's rank by T among all nodes and by the embedding's
cosine (the global search's pool), whether one was among the global search's verified
candidates or among the nodes around the last node (and its rank by T there), the most
agreeing ORB features between the view and the three nearest of them, and the nodes the
step matched the view with (their agreeing features and true distance); it changes no
trip. Each trace step also has `unmatched`: the steps in a row without a local match
under `nav.local_threshold` (0: matched), and `nearest` and `facing`: how far (m) the
robot is from the nearest node, and from the nearest facing within 45 deg of its heading
(null where none does), by the sim's truth: a robot that has left the graph's coverage is
lost wherever o_t goes; and `at_matches`, the agreeing ORB features between the view and
o_t's node's frame (asked beside the trip). Each trial's `light` is its hour and season;
the summary says how many goals the trials in the exploration's light reached (its
season, within 1.5 h of its hour) and how many the others did. Writes
benchmarks/results/nav_diagnosis.md.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import collect, publish, setup  # noqa: E402

setup()

import networkx as nx  # noqa: E402
import numpy as np  # noqa: E402
import yaml  # noqa: E402

from agent.evaluate import seen_this_way  # noqa: E402
from agent.navigate import steps_between  # noqa: E402
from learner.pairs import relative_pose, wrap  # noqa: E402


def overridden(config, sets: list[str]):
    """`section.key=value` pairs (YAML values) laid over the config."""
    for item in sets:
        key, _, value = item.partition("=")
        config = _set(config, key.split("."), yaml.safe_load(value), item)
    return config


def _set(obj, path: list[str], value, item: str):
    """`obj` with the key at `path` (e.g. sim.camera.projection) replaced by `value`."""
    name = path[0]
    if isinstance(obj, dict):  # `place`: the generator's overrides, e.g. place.facades
        return {**obj, name: value}
    if not hasattr(obj, name):
        raise SystemExit(f"--set {item}: no key {name}")
    inner = value if len(path) == 1 else _set(getattr(obj, name), path[1:], value, item)
    return replace(obj, **{name: inner})


def counting(method, count: list):
    """`method`, counting its calls in count[0]."""

    def counted(*a, **k):
        count[0] += 1
        return method(*a, **k)

    return counted


def watched(nav, check, ks: list[int], seen: list):
    """For `nav._trailed` (`check`): for a node away from o_t's, appends (node, [[T's
    best match for the view k steps back around the node, around o_t's, the check's
    answer, the most agreeing features of that view around the node, around o_t's] for
    each k of `ks`]) to `seen`, and always lets the relocalization through."""

    def through(at, around):
        if at not in around:
            fits = []
            for k in ks:
                if len(nav._views) > k:
                    there, mine = nav.trail_fit(at, k)
                    feats = nav.trail_features(at, k) if nav.geo is not None else (0, 0)
                    fits.append([round(there, 2), round(mine, 2), check(at, around, k), *feats])
                else:
                    fits.append(None)
            seen.append((int(at), fits))
        return True

    return through


AT_M, AT_TURN = 2.0, np.pi / 4  # a node truly at a pose: this near, facing this near its way


def truly_at(node_poses: np.ndarray, pose) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The nodes truly at `pose` (within AT_M, facing within AT_TURN of its heading),
    nearest first, and every node's distance (m) and turn (rad) from it."""
    pose = np.asarray(pose, float)
    gap = np.hypot(*(node_poses[:, :2] - pose[:2]).T)
    turn = np.abs(wrap(node_poses[:, 2] - pose[2]))
    at = np.nonzero((gap <= AT_M) & (turn <= AT_TURN))[0]
    return at[np.argsort(gap[at], kind="stable")], gap, turn


def ranks(d: np.ndarray, sim: np.ndarray, right: np.ndarray) -> tuple[int, int]:
    """How many nodes T's distances `d` put nearer than the best of the nodes `right`,
    and how many the embeddings' cosines `sim` put more alike than the most alike of them."""
    return int((d < d[right].min()).sum()), int((sim > sim[right].max()).sum())


def searched(nav, localize, robot, node_poses: np.ndarray, seen: dict, n_agree: int = 3):
    """For `--watch-search`: `localize` (the navigator's), which after each call sets
    `seen["search"]` to where the nodes truly at the robot (within 2 m, facing within 45
    deg; None where none is) stood for it: `t_rank`, how many nodes T put nearer the view
    than the best of them; `nn_rank`, the same by the embedding's cosine (the global
    search draws its `nav.candidates` so); `in_global`, whether one was among the global
    search's `nav.verify` candidates; `in_local` and `local_rank`, whether one was among
    the nodes around the last node and T's rank of the best there; `agree`, the most
    agreeing ORB features between the view and the `n_agree` nearest of them; `t`, T's
    distance to the best; `asked`, [node, agreeing features, true m] for each node the
    step's localization matched the view with. Matches the view outside the navigator's
    memo and budget."""
    c = nav.c

    def watch(e, here=None):
        before = nav.last
        out = localize(e, here)
        right, gap, _ = truly_at(node_poses, robot.ground_truth().pose())
        if right.size == 0:
            seen["search"] = None
            return out
        d = nav._t_to_nodes(e, np.arange(nav.n))
        best = right[np.argmin(d[right])]
        sim = nav._cosine(e, np.arange(nav.n))
        pool = nav._nearest(e, c.candidates)  # the global search's, as localize_once asks it
        pool = pool[nav.to_verify(pool, d[pool], c.goal_cutoff, e)]
        local = nav.local_nodes(before) if before is not None else np.zeros(0, int)
        mine = right[np.isin(right, local)]
        agree = 0
        if nav.geo is not None and here is not None:
            for n in right[:n_agree]:
                rel = nav.geo.relative(here, nav._node_features(int(n)))
                agree = max(agree, rel.inliers if rel is not None else 0)
        t_rank, nn_rank = ranks(d, sim, right)
        seen["search"] = {
            "t_rank": t_rank,
            "nn_rank": nn_rank,
            "in_global": bool(np.isin(right, pool).any()),
            "in_local": bool(mine.size),
            "local_rank": int((d[local] < d[mine].min()).sum()) if mine.size else None,
            "agree": int(agree),
            "t": round(float(d[best]), 2),
            "asked": [  # the nodes the step matched the view with: agreeing features, true m
                [int(n), rel.inliers if rel is not None else 0, round(float(gap[n]), 1)]
                for n, rel in nav._rels.items()
            ],
        }
        return out

    return watch


def nearest_node(node_poses: np.ndarray, pose, per_radian: float = 1.0) -> int:
    """The node recorded nearest a true pose: metres apart plus `per_radian` metres per
    radian of heading apart."""
    x, y, th = np.asarray(pose, float)[:3]
    turn = np.abs(wrap(node_poses[:, 2] - th))
    return int(np.argmin(np.hypot(node_poses[:, 0] - x, node_poses[:, 1] - y) + per_radian * turn))


def oracle(nav, robot, node_poses: np.ndarray):
    """A `Navigator.localize` that cheats: o_t is the node recorded nearest the robot's
    true pose (metres, plus a metre per radian of heading apart); its edges go to the nodes
    around that one, as the temporal prior's do."""

    def localize(e, here=None):
        at = nearest_node(node_poses, robot.ground_truth().pose())
        nodes = nav.local_nodes(at)
        return nodes, nav._t_to_nodes(e, nodes), "oracle", at

    return localize


def oracle_pose(nav, robot, node_poses: np.ndarray, goal: np.ndarray):
    """A P that cheats: the waypoint's (or the goal's) true pose in the robot's frame,
    whatever the two embeddings; with `blend` made a no-op, the compass does not override
    it. What the plan and the controller would do with perfect relative poses."""
    import torch

    base, row = nav.emb.data_ptr(), nav.emb.stride(0) * nav.emb.element_size()

    def head(e, target):
        ptr = target.data_ptr()
        if ptr == nav.goal_emb.data_ptr():
            w = goal
        else:
            w = node_poses[(ptr - base) // row]
        rel = relative_pose(np.asarray(robot.ground_truth().pose()), np.asarray(w))
        return torch.tensor(rel, dtype=torch.float32)

    return head


def oracle_t(nav, robot, node_poses: np.ndarray, goal: np.ndarray, spm: float, cap: float):
    """A T that cheats wherever the navigator asks it: `steps_between` the robot's true
    pose (or the goal's, for the goal's embedding) and the nodes', capped at d_max as T
    is. With the graph's weights from the truth too, what is left is the navigator's own
    logic: the plan, the waypoint rule, the controller and the "reached" rule."""

    def pose_of(e):
        same = nav.goal_emb is not None and e.data_ptr() == nav.goal_emb.data_ptr()
        return goal if same else np.asarray(robot.ground_truth().pose())

    def to_nodes(e, nodes):
        return np.minimum(steps_between(pose_of(e), node_poses[np.asarray(nodes)], spm), cap)

    def from_nodes(e, nodes):
        return np.minimum(steps_between(node_poses[np.asarray(nodes)], pose_of(e), spm), cap)

    def to_goal(e):
        return float(min(steps_between(pose_of(e), goal, spm)[0], cap))

    nav._t_to_nodes, nav._t_from_nodes, nav._t_to_goal = to_nodes, from_nodes, to_goal


def false_links(g, truth: dict, pos: dict, far: float = 3.0) -> list[tuple[int, int]]:
    """The edges whose ends are truly more than `far` m apart, unless one episode drove
    between them on a path at most 1.3 times as long (straight enough to steer along)."""
    out = []
    for u, v in g.edges():
        gap = float(np.hypot(*(pos[u][:2] - pos[v][:2])))
        if gap <= far:
            continue
        a, b = g.nodes[u], g.nodes[v]
        if a["dataset_episode"] == b["dataset_episode"]:
            i, j = sorted((a["frame"], b["frame"]))
            seg = truth[a["dataset_episode"]][i : j + 1, :2]
            if np.hypot(*np.diff(seg, axis=0).T).sum() <= 1.3 * gap:
                continue
        out.append((u, v))
    return out


def steps_per_metre(g, pos: dict) -> float:
    """The episodes' own steps per metre: frames apart over true metres apart, median over
    the graph's along edges within one episode (those more than 0.3 m long)."""
    along = [
        (
            abs(g.nodes[u]["frame"] - g.nodes[v]["frame"]),
            float(np.hypot(*(pos[u][:2] - pos[v][:2]))),
        )
        for u, v, k in g.edges(data="kind")
        if k == "along" and g.nodes[u]["dataset_episode"] == g.nodes[v]["dataset_episode"]
    ]
    return float(np.median([f / m for f, m in along if m > 0.3]))


def at_matches(nav, node: int) -> int | None:
    """Agreeing ORB features between the robot's view this step and o_t's node's frame
    (None without geometry or the nodes' stored features): asked beside the trips, not
    by them."""
    if nav.geo is None or not nav._views or not getattr(nav.node_features, "stored", False):
        return None
    rel = nav._rel(nav._views[-1][1], int(node))  # the step's own match, where it made one
    return rel.inliers if rel is not None else 0


def coverage(node_poses: np.ndarray, pose: np.ndarray) -> dict:
    """How far `pose` is from the nearest of `node_poses` (x, y, heading rows), and from
    the nearest facing within 45 deg of its heading (None where none does)."""
    gap = np.hypot(*(node_poses[:, :2] - pose[:2]).T)
    facing = gap[np.abs(wrap(node_poses[:, 2] - pose[2])) <= np.pi / 4]
    return {
        "nearest": round(float(gap.min()), 2),
        "facing": round(float(facing.min()), 2) if facing.size else None,
    }


def truth_links(g, pos: dict, free, reach: float = 2.5, turn_at: float = 1.0) -> dict:
    """Edges by the sim's truth, for a graph that links every place it should: between
    nodes within `reach` m that face within 45 deg of each other and of the way from one to
    the other (any way within `turn_at` m: one place), with free space all the way (a
    robot drives there with the far view ahead), and `turn` edges between nodes within
    `turn_at` m facing more than 45 deg apart (it turns on the spot there). Weighted in
    steps at the episodes' own steps per metre (and the turn edges, as `graph.turn_steps`,
    10 steps a half turn more). Returns the counts."""
    nodes = np.array(list(g.nodes()))
    xy = np.array([pos[n][:2] for n in nodes])
    th = np.array([pos[n][2] for n in nodes])
    spm = steps_per_metre(g, pos)
    added = {"drive": 0, "turn": 0, "steps_per_m": round(spm, 2)}
    for i, u in enumerate(nodes):
        gap = np.hypot(*(xy - xy[i]).T)
        face = np.abs(wrap(th - th[i]))
        way = np.abs(wrap(np.arctan2(*(xy - xy[i]).T[::-1]) - th[i]))
        for j in np.nonzero((gap <= reach) & (gap > 0))[0]:
            v = nodes[j]
            if g.has_edge(u, v):
                continue
            if face[j] <= np.pi / 4 and (way[j] <= np.pi / 4 or gap[j] <= turn_at):
                t = np.linspace(0, 1, max(2, int(gap[j] / 0.1)))
                seg = xy[i] + t[:, None] * (xy[j] - xy[i])
                if np.all(free.is_free(seg[:, 0], seg[:, 1], main_only=False)):
                    g.add_edge(u, v, weight=spm * gap[j], kind="truth")
                    added["drive"] += 1
            elif gap[j] <= turn_at and face[j] > np.pi / 4:
                turn = float(wrap(th[j] - th[i]))
                g.add_edge(
                    u, v, weight=spm * gap[j] + 10 * abs(turn) / np.pi, kind="turn", turn=turn
                )
                added["turn"] += 1
    return added


def goal_figures(nav, photo: np.ndarray, goal: np.ndarray, node_poses: np.ndarray) -> dict:
    """For `--goals-only`: how a goal photo stands against the graph, with no trip.
    `at_goal`: the nodes truly at the goal (within 2 m, facing within 45 deg of the photo);
    `t_rank`: how many nodes T puts nearer the photo than the best of them (T from the
    nodes, as the goal joins); `nn_rank`: the same by the embeddings' cosine; `agree`: the
    most agreeing ORB features between the photo and their frames (absent without
    geometry); `joined_m`: how far the goal's best join lies (None: not localized)."""
    from agent.navigate import GoalNotLocalized

    right, gap, _ = truly_at(node_poses, goal)
    try:
        best = round(float(gap[nav.set_goal(photo)["joined"][0][0]]), 2)
    except GoalNotLocalized:
        best = None
    out = {"at_goal": int(right.size), "joined_m": best}
    if right.size:
        e, every = nav.goal_emb, np.arange(nav.n)
        d, sim = nav._t_from_nodes(e, every), nav._cosine(e, every)
        out["t_rank"], out["nn_rank"] = ranks(d, sim, right)
        if nav.geo is not None and nav.goal_feat is not None:
            rels = [nav.geo.relative(nav.goal_feat, nav._node_features(int(n))) for n in right]
            out["agree"] = max((r.inliers for r in rels if r is not None), default=0)
    return out


def goals_summary(rows: list, explored: dict | None, agree: int = 40) -> list[str]:
    """`--goals-only`'s summary: for the photos in the exploration's light and the others,
    the share whose best node at the goal is T's best match, among T's best 5, among the
    embeddings' 5 nearest, sharing `agree`+ agreeing features, and whose goal's best join
    lies within 5 m of it. `rows` are (alike, goal_figures)."""
    lines = [
        "| goal photos | T's best at the goal | among T's best 5 | among the 5 nearest by "
        f"cosine | {agree}+ agreeing features | best join within 5 m |",
        "|---|---|---|---|---|---|",
    ]
    groups = (("in the exploration's light", True), ("in other light", False))
    if explored is None:
        groups = (("all", None),)
    for name, alike in groups:
        sel = [f for a, f in rows if alike is None or a == alike]
        at = [f for f in sel if f["at_goal"]]
        if not sel:
            continue

        def share(ok, of):
            return f"{100 * sum(ok) / len(of):.0f}%" if of else "-"

        lines.append(
            f"| {name} ({len(sel)}; {len(at)} with a node at the goal) "
            f"| {share([f['t_rank'] == 0 for f in at], at)} "
            f"| {share([f['t_rank'] < 5 for f in at], at)} "
            f"| {share([f['nn_rank'] < 5 for f in at], at)} "
            f"| {share([(f.get('agree') or 0) >= agree for f in at], at)} "
            f"| {share([f['joined_m'] is not None and f['joined_m'] <= 5 for f in sel], sel)} |"
        )
    return lines


LIGHT_HOURS = 1.5  # a trial within this of the exploration's hour, in its season, is "alike"


def alike_light(cond: dict, explored: dict | None) -> bool | None:
    """Whether a trial's light is the exploration's: its season, within LIGHT_HOURS of
    its hour (None where the exploration's is unknown)."""
    if explored is None:
        return None
    near = abs(float(cond["hour"]) - float(explored["hour"])) <= LIGHT_HOURS
    return near and cond["season"] == explored["season"]


def light_split(res: list, explored: dict | None) -> list[str]:
    """The summary's line on light: goals reached by the trials in the exploration's light
    and by the others (T learns the places of one outing, at one hour and season)."""
    if explored is None:
        return []
    alike = [r[0] for r in res if r[4]]
    other = [r[0] for r in res if r[4] is False]
    return [
        "",
        f"In the exploration's light ({explored['season']}, within {LIGHT_HOURS:g} h of "
        f"{float(explored['hour']):.1f} h): {sum(alike)} of {len(alike)} reached; in other "
        f"light: {sum(other)} of {len(other)}.",
    ]


def route_by_truth(g, node_poses: np.ndarray, start, goal, expert: float) -> float:
    """The graph's shortest route from the node recorded nearest the start (position, and
    heading at 2 m a radian) to the one nearest the goal, as the true length of its hops over the expert
    path's length (inf: no route). A route through a look-alike link hops across the map."""
    a, b = (nearest_node(node_poses, p, per_radian=2.0) for p in (start, goal))
    try:
        path = nx.dijkstra_path(g, a, b)
    except nx.NetworkXNoPath:
        return float("inf")
    hops = np.hypot(*np.diff(node_poses[path, :2], axis=0).T)
    return float(hops.sum() / expert)


def first_edge(g: nx.DiGraph, route: list) -> dict | None:
    """The route's first edge's data (None where the route has no first edge)."""
    return g.edges[route[0], route[1]] if len(route) > 1 and g.has_edge(*route[:2]) else None


def first_back(g: nx.DiGraph, route: list) -> bool:
    """Whether the route's first edge goes back along an episode: an along edge whose
    odometry (`rel`, the far node in the near one's frame) puts its far node behind."""
    e = first_edge(g, route) or {}
    return e.get("kind") == "along" and e.get("rel") is not None and float(e["rel"][0]) < 0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--site", type=Path)
    ap.add_argument("--checkpoint", help="default: the shipped model finetuned 800 steps")
    ap.add_argument("--place", default="urban", help="the site's place (default urban)")
    ap.add_argument("--seed", type=int, default=10)
    ap.add_argument("--distances", type=float, nargs="+", default=[10.0, 20.0, 30.0])
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--draw", type=int, default=7, help="seed of the trials' draw")
    ap.add_argument("--set", action="append", default=[], help="section.key=value")
    ap.add_argument("--trace", type=Path, help="write every step with the truth (JSON lines)")
    ap.add_argument("--oracle", action="store_true", help="localize o_t by the sim's truth")
    ap.add_argument("--oracle-graph", action="store_true", help="drop false links by the truth")
    ap.add_argument(
        "--truth-graph",
        action="store_true",
        help="drop false links and add every drivable and turn link by the truth",
    )
    ap.add_argument(
        "--oracle-pose", action="store_true", help="the waypoint's relative pose by the truth"
    )
    ap.add_argument(
        "--oracle-goal", action="store_true", help="join the goal to the graph by the truth"
    )
    ap.add_argument(
        "--oracle-t",
        action="store_true",
        help="T by the truth wherever the navigator asks it, and the graph's weights too",
    )
    ap.add_argument(
        "--oracle-weights",
        action="store_true",
        help="only the graph's weights by the truth (T asked as learned)",
    )
    ap.add_argument(
        "--oracle-asked",
        action="store_true",
        help="only T's answers to the navigator by the truth (the graph's weights as learned)",
    )
    ap.add_argument(
        "--watch-trail",
        type=int,
        nargs="+",
        metavar="K",
        help="run nav.relocalize_trail's check with K steps back (each K given) at every "
        "verified global relocalization away from o_t and write the answers into the "
        "trace, but let the relocalization through (the trials are the run without it)",
    )
    ap.add_argument(
        "--watch-search",
        action="store_true",
        help="write into the trace, at every step, where the nodes truly at the robot stood "
        "for its localization (T's rank, the global search's pool, the agreeing features)",
    )
    ap.add_argument(
        "--goals-only",
        action="store_true",
        help="drive no trip: for each trial's goal photo, where the nodes truly at the goal "
        "stand for T, the embeddings and the features, split by the exploration's light",
    )
    ap.add_argument(
        "--draw-episodes",
        type=int,
        help="draw starts and goals among the places of the site's first N episodes only "
        "(a site grown by more collection keeps the trials it had)",
    )
    args = ap.parse_args()
    if args.draw_episodes is not None and args.draw_episodes < 1:
        ap.error("--draw-episodes must be at least 1")

    from agent.collect import load_truth, open_site
    from agent.evaluate import (
        draw_trial,
        explored_conditions,
        trial_hour,
        trial_nav_config,
        trial_season,
    )
    from agent.geometry import for_site
    from agent.navigate import GoalNotLocalized, Navigator, WaypointController
    from agent.robot import SimRobot
    from agent.run import drive
    from configs.schema import load_config
    from learner.graphs import current_checkpoint, rebuild_graph
    from learner.session import open_store, train_site
    from memory import graph as graph_io

    cfg = overridden(load_config(), args.set)
    if args.watch_trail:  # the navigator keeps that many views back
        cfg = replace(cfg, nav=replace(cfg.nav, relocalize_trail=max(args.watch_trail)))
    site = args.site or Path(tempfile.mkdtemp(prefix="ving-navdiag-")) / "site"
    if not (site / "index.db").exists():
        collect(site, args.place, args.seed, 20.0)
    ckpt = args.checkpoint or str(train_site(site, cfg, 800, start="pretrained").path)
    robot = SimRobot(args.place, args.seed, cfg)
    lines, res, looked, goals = [], [], 0, []
    files = contextlib.ExitStack()
    trace = files.enter_context(args.trace.open("w")) if args.trace else None
    contacts = [0]  # steps in contact so far (for the trace; drive() backs off unseen)
    observe = robot.observe

    def counted():
        obs = observe()
        contacts[0] += int(obs.collision)
        return obs

    robot.observe = counted
    try:
        h = open_site(site, robot, cfg)
        built = rebuild_graph(site, cfg, ckpt)
        g, emb, _ = graph_io.load(built["path"])
        truth = {}
        for _, a in g.nodes(data=True):
            de = a["dataset_episode"]
            truth.setdefault(de, load_truth(h.site, de))
        blind = [n for n, a in g.nodes(data=True) if truth[a["dataset_episode"]] is None]
        if blind:  # practice's wanders saved none before 2026-12-18: out of the graph
            # (on the one such site diagnosed, their 124 of 916 nodes were bridges: without
            # them its two largest parts fell from 499 and 291 nodes to 351 and 181)
            g.remove_nodes_from(blind)
            emb = emb[sorted(g.nodes)]  # the rows of the nodes kept, in the new labels' order
            g = nx.convert_node_labels_to_integers(g, ordering="sorted")
            truth = {de: t for de, t in truth.items() if t is not None}
            print(f"{len(blind)} nodes without the sim's truth left out", file=sys.stderr)
        pos = {n: truth[a["dataset_episode"]][a["frame"]] for n, a in g.nodes(data=True)}
        node_poses = np.array([pos[n] for n in range(g.number_of_nodes())])
        oracles = {
            "--oracle": args.oracle,
            "--oracle-graph": args.oracle_graph,
            "--truth-graph": args.truth_graph,
            "--oracle-goal": args.oracle_goal,
            "--oracle-pose": args.oracle_pose,
            "--oracle-t": args.oracle_t,
            "--oracle-weights": args.oracle_weights,
            "--oracle-asked": args.oracle_asked,
        }
        if args.oracle_pose:
            import agent.navigate

            agent.navigate.blend = lambda pose, geo: pose
        free = robot.ground_truth().free_space
        if args.oracle_graph or args.truth_graph:
            drop = false_links(g, truth, pos)
            g.remove_edges_from(drop)
            print(f"--oracle-graph: {len(drop)} false links dropped", file=sys.stderr)
        # the episodes' steps per metre, before --truth-graph adds its links (none along)
        weights = args.oracle_t or args.oracle_weights
        asked = args.oracle_t or args.oracle_asked
        spm = steps_per_metre(g, pos) if weights or asked else None
        if args.truth_graph:
            print(f"--truth-graph: added {truth_links(g, pos, free)}", file=sys.stderr)
        if weights:
            for u, v in g.edges():
                g[u][v]["weight"] = float(steps_between(pos[u], pos[v], spm)[0])
        model = current_checkpoint(open_store(site, cfg), cfg, ckpt).model
        observed = np.concatenate(
            [p for de, p in truth.items() if args.draw_episodes is None or de < args.draw_episodes]
        )
        rng = np.random.default_rng([args.seed, args.draw])
        ec = cfg.eval
        season = trial_season(site, ec)  # `--set eval.season=explored`: the exploration's
        hour = trial_hour(site, ec)  # `--set eval.hour_window=1.5`: near the exploration's
        explored = explored_conditions(site)  # the exploration's hour and season
        explored = explored if explored and "hour" in explored else None
        geo, node_features = for_site(cfg, h.store, g, built["path"])  # the graph's features
        lines += [
            f"## Navigation diagnosis ({args.place} {args.seed}, graph of {built['nodes']} nodes, "
            f"checkpoint {Path(ckpt).name}; settings {json.dumps(args.set)}"
            + "".join(f"; {k}" for k, on in oracles.items() if on)
            + (f"; trials among episodes 0-{args.draw_episodes - 1}" if args.draw_episodes else "")
            + ")",
            "",
            *(
                [
                    "| d m | trial | light | nodes at the goal | T rank | cosine rank "
                    "| agreeing features | best join m |",
                    "|---|---|---|---|---|---|---|---|",
                ]
                if args.goals_only
                else [
                    "| d m | trial | outcome | goal joined, true m | localization error median m "
                    "| closest m | final m | path completed | way seen | route by truth "
                    "| looked around | light |",
                    "|---|---|---|---|---|---|---|---|---|---|---|---|",
                ]
            ),
        ]
        for d in args.distances:
            for k in range(args.trials):
                (start, goal, expert), cond = draw_trial(
                    free, observed, d, rng, cfg, ec, season, hour
                )
                robot.start_episode(seed=int(rng.integers(1 << 30)), pose=start, conditions=cond)
                nc = trial_nav_config(cfg, ec, expert)
                ctl = WaypointController(
                    nc, cfg.sim.robot.max_linear, cfg.sim.robot.max_angular, robot.rate_hz
                )
                nav = Navigator(model, g, emb, nc, ctl, geo, node_features)
                if args.oracle:
                    nav.localize = oracle(nav, robot, node_poses)
                if args.oracle_pose:
                    nav.head_p = oracle_pose(nav, robot, node_poses, goal)
                if asked:
                    oracle_t(nav, robot, node_poses, goal, spm, float(model.bin_values[-1]))
                searching = {}  # --watch-search: the step's figures
                if args.watch_search:
                    nav.localize = searched(nav, nav.localize, robot, node_poses, searching)
                trailed = []  # --watch-trail: (node, the check's figures) this step
                if args.watch_trail:
                    nav._trailed = watched(nav, nav._trailed, args.watch_trail, trailed)
                stalls = [0]  # nav.stall_s's replans so far this trial (for the trace)
                nav.stalled = counting(nav.stalled, stalls)
                seen = seen_this_way(free, start, goal, observed)
                route = route_by_truth(g, node_poses, start, goal, expert)
                light = f"{cond['hour']:.1f} h {cond['season']}"
                like = alike_light(cond, explored)
                if args.goals_only:
                    f = goal_figures(nav, robot.env.world.render_from(goal), goal, node_poses)
                    goals.append((like, f))
                    lines.append(
                        f"| {d:g} | {k} | {light} | {f['at_goal']} | {f.get('t_rank', '')} "
                        f"| {f.get('nn_rank', '')} | {f.get('agree', '')} "
                        f"| {'' if f['joined_m'] is None else f['joined_m']} |"
                    )
                    print(lines[-1], flush=True)
                    continue
                try:
                    joined = nav.set_goal(robot.env.world.render_from(goal))["joined"]
                except GoalNotLocalized:  # as in `ving eval`: failed, the robot never moved
                    res.append((False, 0.0, seen, route, like))
                    lines.append(
                        f"| {d:g} | {k} | goal not localized | | | | | 0.00 | {seen:.2f} "
                        f"| {route:.1f}x | | {light} |"
                    )
                    print(lines[-1], flush=True)
                    continue
                if args.oracle_goal:  # the nodes truly at the goal, facing its way
                    near, gap, turn = truly_at(node_poses, goal)
                    if not len(near):
                        near = [int(np.argmin(gap + turn))]
                    joined = [(int(n), float(5 * gap[n])) for n in near]
                    if asked:
                        joined = [
                            (n, float(steps_between(node_poses[n], goal, spm)[0]))
                            for n, _ in joined
                        ]
                    nav._joined = dict(joined)
                    nav._plan()
                gj = [float(np.hypot(*(pos[n][:2] - goal[:2]))) for n, _ in joined]
                loc, rem = [], []

                def on_step(
                    obs,
                    info,
                    loc=loc,
                    rem=rem,
                    goal=goal,
                    d=d,
                    k=k,
                    stalls=stalls,
                    tr=trailed,
                    nav=nav,
                    sr=searching,
                ):
                    p = robot.ground_truth().pose()
                    loc.append(np.hypot(*(pos[info.localized][:2] - p[:2])))
                    rem.append(free.shortest_path_distance(p[:2], goal[:2]))
                    if trace is not None:
                        w = info.waypoint
                        trace.write(
                            json.dumps(
                                {
                                    "d": d,
                                    "trial": k,
                                    "pose": [round(float(x), 2) for x in p],
                                    "contacts": contacts[0],
                                    "localized": info.localized,
                                    "at": [round(float(x), 2) for x in pos[info.localized]],
                                    "scope": info.scope,
                                    "unmatched": nav.lost,
                                    **coverage(node_poses, p),
                                    "at_matches": at_matches(nav, info.localized),
                                    "waypoint": int(w)
                                    if isinstance(w, (int, np.integer))
                                    else str(w),
                                    "wp_at": (
                                        [round(float(x), 2) for x in pos[w]]
                                        if isinstance(w, (int, np.integer))
                                        else [round(float(x), 2) for x in goal]
                                    ),
                                    "pose_rel": [round(float(x), 2) for x in info.pose],
                                    "inliers": info.inliers,
                                    "cmd": [round(info.linear, 2), round(info.angular, 2)],
                                    "to_goal": round(info.to_goal, 2),
                                    "plan_cost": round(info.plan_cost, 2),
                                    "remaining": round(rem[-1], 2),
                                    "goal_matches": info.goal_matches,
                                    "stalls": stalls[0],
                                    "route": [
                                        int(x) if isinstance(x, (int, np.integer)) else str(x)
                                        for x in info.route[:3]
                                    ],
                                    "trailed": [
                                        [n, fits, [round(float(x), 2) for x in pos[n]]]
                                        for n, fits in tr
                                    ],
                                    **({"search": sr.get("search")} if sr else {}),
                                    "first_edge": (first_edge(g, info.route) or {}).get("kind"),
                                    "first_back": first_back(g, info.route),
                                }
                            )
                            + "\n"
                        )
                    tr.clear()

                r = drive(robot, nav, nc, on_step=on_step, keep_trace=False)
                fin = robot.ground_truth().pose()
                final = float(np.hypot(*(fin[:2] - goal[:2])))
                compl = 1 - free.shortest_path_distance(fin[:2], goal[:2]) / expert
                ok = r.outcome == "reached" and final < ec.radius
                res.append((ok, compl, seen, route, like))
                looked += r.looked is not None
                lines.append(
                    f"| {d:g} | {k} | {r.outcome} | {', '.join(f'{x:.1f}' for x in gj)} "
                    f"| {np.median(loc):.1f} | {min(rem):.1f} | {final:.1f} | {compl:.2f} "
                    f"| {seen:.2f} | {route:.1f}x |"
                    + (
                        f" {r.looked['first_matches']} -> {r.looked['best_matches']} matches"
                        + (f", turned {r.looked['turned']} rad |" if "turned" in r.looked else " |")
                        if r.looked
                        else " |"
                    )
                    + f" {light} |"
                )
                print(lines[-1], flush=True)
    finally:
        robot.close()
        files.close()
    if args.goals_only:
        publish("nav_diagnosis_goals", [*lines, "", *goals_summary(goals, explored)])
        return
    lines += [
        "",
        f"Reached within {ec.radius:g} m: {sum(x[0] for x in res)} of {len(res)}; "
        f"mean path completed {np.mean([x[1] for x in res]):.2f}; "
        f"mean way seen {np.mean([x[2] for x in res]):.2f}; "
        f"routes by truth within 1.5x: {sum(x[3] <= 1.5 for x in res)}; "
        f"looked around first (`nav.look_around`): {looked}.",
        *light_split(res, explored),
    ]
    publish("nav_diagnosis", lines)


if __name__ == "__main__":
    main()
