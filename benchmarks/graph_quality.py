"""How many of a graph's shortcuts are real, against the sim's ground truth.

    python benchmarks/graph_quality.py [--site DIR] [--checkpoint DIR|pretrained]
                                       [--place urban --seed 10 --minutes 20] [--name NAME]

A shortcut is an edge that no episode drove: two observations that T puts close although
they come from two episodes (or far apart in one). One false shortcut sends the robot
across the map, so this counts, for each `graph.sequence_check` setting, the edges whose
ends truly lie more than 4 m and 10 m apart, separately for edges along episodes (including
the merges, where an episode's observation is replaced by another episode's node) and for
shortcuts. It also reports P's error on waypoints 1-4 m ahead, for pairs from one episode
and from two: the robot's own view is never from a recorded episode, so the second is what
the controller gets. Without --site it collects `--minutes` of teleop in `--place` first.
It also counts the pairs `train.anchor_matches` and `train.lookalike_matches` would mine
for T's training, against the truth.
Ground truth is used here only, to judge the graph. Writes benchmarks/results/graph_quality.md
(or `--name`.md).
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import collect, publish, setup  # noqa: E402

setup()

import numpy as np  # noqa: E402
import torch  # noqa: E402


def true_poses(store, data):
    from agent.collect import load_truth

    rows = {r["id"]: r for r in store.index.episodes()}
    out = []
    for eid, ep in zip(data.ids, data.episodes, strict=True):
        t = load_truth(store.site, int(rows[eid]["dataset_episode"]))
        if t is None:
            raise SystemExit(f"episode {eid} has no ground truth (a sim site is needed)")
        out.append(t[: len(ep)])
    return np.concatenate(out)


def audit(g, pose):
    """Edges whose ends truly lie > 4 m and > 10 m apart, by kind."""
    out = {}
    for kind in ("along", "shortcut", "verified"):
        e = [(u, v) for u, v, k in g.edges(data="kind") if k == kind]
        cross = [g.nodes[u]["episode"] != g.nodes[v]["episode"] for u, v in e]
        d = np.array([np.hypot(*(pose[u, :2] - pose[v, :2])) for u, v in e]).reshape(-1)
        c = np.array(cross, bool).reshape(-1)
        out[kind] = (len(e), int(c.sum()), int((d > 4).sum()), int((d > 10).sum()))
    return out


def pose_error(model, emb, pose, episode, rng, cross: bool, n=20000, pairs=False):
    from scipy.spatial import cKDTree

    from learner.pairs import relative_pose

    a = rng.integers(0, len(pose), n)
    if cross:
        tree = cKDTree(pose[:, :2])
        near = tree.query_ball_point(pose[a, :2], 4.0)
        b = np.array(
            [
                rng.choice(o) if len(o := [j for j in lst if episode[j] != episode[i]]) else i
                for i, lst in zip(a, near, strict=True)
            ]
        )
    else:
        b = np.clip(a + rng.integers(3, 20, n), 0, len(pose) - 1)
    keep = (episode[a] != episode[b]) if cross else (episode[a] == episode[b])
    a, b = a[keep], b[keep]
    true = relative_pose(pose[a], pose[b])
    ahead = (np.hypot(true[:, 0], true[:, 1]) > 1) & (true[:, 0] > 0.5) & (np.abs(true[:, 2]) < 0.8)
    a, b, true = a[ahead], b[ahead], true[ahead]
    e = torch.as_tensor(emb)
    with torch.no_grad():
        p = model.pose_head(e[a], e[b]).numpy()
    bearing = np.arctan2(p[:, 1], p[:, 0]) - np.arctan2(true[:, 1], true[:, 0])
    bearing = np.degrees(np.abs((bearing + np.pi) % (2 * np.pi) - np.pi))
    out = (
        len(a),
        float(np.median(np.hypot(*(p[:, :2] - true[:, :2]).T))),
        float(np.median(bearing)),
    )
    return (*out, (a, b, true, p)) if pairs else out


def geometry_error(model, emb, pose, episode, store, config, rng, n=500):
    """P against two-view geometry (agent/geometry.py) on pairs from two episodes, the
    waypoint 1-4 m ahead: bearing errors overall and where the true bearing exceeds 20 deg
    (a robot beside the remembered path), and the geometry's time per step; then the turn
    between the two views as the visual compass and P read it."""
    import time

    from agent.geometry import Compass, TwoView
    from learner.data import load_episodes

    n_, _, _, (a, b, true, p) = pose_error(
        model, emb, pose, episode, rng, True, n=8 * n, pairs=True
    )
    a, b, true, p = a[:n], b[:n], true[:n], p[:n]
    w, h = store.image_size
    full = load_episodes(store, (w, h))
    flat = [(k, t) for k, ep in enumerate(full.episodes) for t in range(len(ep))]
    img = lambda i: full.episodes[flat[i][0]].images[flat[i][1]]  # noqa: E731
    nc = config.nav
    geo = TwoView(
        w, h, config.train.camera_hfov, nc.geometry_features, 30, config.train.camera_projection
    )
    compass = Compass(
        w, h, config.train.camera_hfov, nc.geometry_features, 10, config.train.camera_projection
    )
    bg, bc = np.full(len(a), np.nan), np.full(len(a), np.nan)
    ms, ms_c = [], []
    for k, (i, j) in enumerate(zip(a, b, strict=True)):
        fj = geo.features(img(j))  # a node's features are computed once; the robot's each step
        t0 = time.perf_counter()
        rel = geo.relative(geo.features(img(i)), fj)
        ms.append(1e3 * (time.perf_counter() - t0))
        if rel is not None:
            bg[k] = rel.bearing
        t0 = time.perf_counter()
        rel = compass.relative(compass.features(img(i)), fj)
        ms_c.append(1e3 * (time.perf_counter() - t0))
        if rel is not None:
            bc[k] = rel.bearing
    bt, bp = np.arctan2(true[:, 1], true[:, 0]), np.arctan2(p[:, 1], p[:, 0])

    def err(x, ref=bt):
        return np.degrees(np.abs((x - ref + np.pi) % (2 * np.pi) - np.pi))

    used = ~np.isnan(bg)
    blended = np.where(used, bg, bp)
    rows = []
    for name, sel in (
        ("all", np.ones(len(a), bool)),
        ("true bearing > 20°", np.abs(bt) > np.radians(20)),
    ):
        rows.append(
            f"| {name} | {sel.sum()} | {used[sel].mean():.0%} | {np.median(err(bp)[sel]):.0f}° "
            f"| {np.median(err(bg)[sel & used]):.0f}° | {np.median(err(blended)[sel]):.0f}° "
            f"| {np.median(np.degrees(np.abs(bt[sel]))):.0f}° |"
        )
    turn, solved = true[:, 2], ~np.isnan(bc)
    compass_rows = []
    for name, sel in (
        ("all", np.ones(len(a), bool)),
        ("true bearing > 20°", np.abs(bt) > np.radians(20)),
    ):
        on = sel & solved
        compass_rows.append(
            f"| {name} | {sel.sum()} | {solved[sel].mean():.0%} | {np.median(err(bc, turn)[on]):.0f}° "
            f"| {np.median(err(p[:, 2], turn)[sel]):.0f}° | {np.median(np.degrees(np.abs(turn[sel]))):.0f}° "
            f"| {np.median(err(bc)[on]):.0f}° |"
        )
    times = (np.median(ms), np.percentile(ms, 95), np.median(ms_c), np.percentile(ms_c, 95))
    return rows, compass_rows, [float(t) for t in times]


def localization_error(model, g, emb, pose, config, place, seed, rng, store, n=200):
    """Global localization of views the robot never recorded: the sim renders the view at a
    recorded pose moved up to 1 m sideways and turned up to 0.3 rad, at another time of day
    and season, and the Navigator localizes it without a temporal prior (as at the start of
    a trip, or after `relocalize_after` bad steps). The error is the true distance from that
    pose to the recorded pose of the node it is localized to: T's most traversable, and the
    one verified by matched features (`nav.verify`, the visual compass's agreeing matches).
    Returns a table row for each."""
    import math

    import networkx as nx

    from agent.geometry import Compass, NodeFeatures
    from agent.navigate import Navigator, WaypointController
    from agent.robot import SimRobot
    from learner.data import load_episodes

    w, hh = store.image_size
    full = load_episodes(store, (w, hh))
    flat = [(k, t) for k, ep in enumerate(full.episodes) for t in range(len(ep))]
    nodes = sorted(g.nodes)
    h = nx.relabel_nodes(g, {v: k for k, v in enumerate(nodes)})
    geo = Compass(
        w,
        hh,
        config.train.camera_hfov,
        config.nav.geometry_features,
        10,
        config.train.camera_projection,
    )

    def node_image(k):
        ep, t = flat[nodes[k]]
        return np.asarray(full.episodes[ep].images[t])

    ctl = WaypointController(config.nav, 1, 1.5, 5)
    nav = Navigator(model, h, emb[nodes], config.nav, ctl, geo, NodeFeatures(geo, node_image))
    robot = SimRobot(place, seed, config)
    free = robot.ground_truth().free_space
    errs, verified = [], []
    try:
        while len(errs) < n:
            x, y, th = pose[rng.integers(len(pose))]
            side = rng.uniform(-1, 1)
            q = (x - math.sin(th) * side, y + math.cos(th) * side, th + rng.uniform(-0.3, 0.3))
            if not free.is_free(q[0], q[1]):
                continue
            cond = {
                "hour": float(rng.uniform(*config.sim.conditions.hours)),
                "season": str(rng.choice(config.sim.conditions.seasons)),
            }
            obs = robot.start_episode(seed=int(rng.integers(1 << 30)), pose=q, conditions=cond)
            e = nav.embed(obs.image)
            for out, here in ((errs, None), (verified, geo.features(obs.image))):
                best = nodes[nav.localize_once(e, here)[2]]
                out.append(float(np.hypot(pose[best][0] - q[0], pose[best][1] - q[1])))
    finally:
        robot.close()
    rows = []
    for name, x in (("T's best", errs), (f"verified ({config.nav.verify} best)", verified)):
        x = np.array(x)
        rows.append(
            f"| {name} | {len(x)} | {np.median(x):.1f} m | {np.mean(x < 2):.0%} | "
            f"{np.mean(x < 5):.0%} | {np.mean(x > 10):.0%} |"
        )
    return rows


def shortcut_verification(score, emb, frames, pose, g, config, feats) -> list[str]:
    """Candidate shortcuts as a build finds them (nearest neighbours in embedding space among
    the kept nodes, pairs of two episodes), by how far apart they truly are: the share that
    T's both-way cutoff passes and the share with `graph.verify_matches` agreeing ORB
    matches between their frames (learner.graphs.FrameFeatures, as the learner counts)."""
    from memory import graph as G

    kept = np.array(sorted(g.nodes))
    nn = G.nearest(emb[kept], config.graph.neighbours)
    a, b = np.repeat(kept, nn.shape[1]), kept[np.clip(nn.ravel(), 0, None)]
    keep = (nn.ravel() >= 0) & (a != b)
    keep &= np.array(
        [frames[x]["episode"] != frames[y]["episode"] for x, y in zip(a, b, strict=True)]
    )
    a, b = a[keep], b[keep]
    dist = np.hypot(*(pose[a, :2] - pose[b, :2]).T)
    turn = np.abs(np.remainder(pose[a, 2] - pose[b, 2] + np.pi, 2 * np.pi) - np.pi)
    cut = config.graph.cross_edge_cutoff
    t_ok = (score(a, b) < cut) & (score(b, a) < cut)
    m = np.array([feats.matches(int(x), int(y)) for x, y in zip(a, b, strict=True)])
    v_ok = m >= config.graph.verify_matches
    rows = []
    for name, sel in (
        ("within 2 m and 30°", (dist < 2) & (turn < math.radians(30))),
        ("2-5 m", (dist >= 2) & (dist < 5)),
        ("more than 5 m", dist >= 5),
        ("more than 10 m", dist >= 10),
    ):
        n = int(sel.sum())
        rows.append(
            f"| {name} | {n} | {share(int(t_ok[sel].sum()), n)} | {share(int(v_ok[sel].sum()), n)} |"
        )
    return rows


def mined_pairs(store, config, model, data, pose) -> list[str]:
    """The pairs `train.anchor_matches` and `train.lookalike_matches` mine
    (learner.anchors): the model's nearest neighbours across episodes, by their frames'
    agreeing ORB matches, against the truth."""
    from learner.anchors import LOOKALIKES_PER_FRAME, candidates
    from learner.pairs import LOOKALIKE_FEATURES, lookalike_mask

    episode, frame, pairs, count, features = candidates(store, config, model, data)
    # the look-alikes as mined: enough features in both frames, a few per frame
    mined = lookalike_mask(pairs, count, 15, features, LOOKALIKES_PER_FRAME, len(episode))
    start = np.concatenate([[0], np.cumsum(data.lengths)[:-1]])
    at = pose[start[episode] + frame]
    a, b = pairs[:, 0], pairs[:, 1]
    d = np.hypot(*(at[a, :2] - at[b, :2]).T)
    rows = []
    for name, keep in (
        ("all candidates", np.ones(len(d), bool)),
        ("fewer than 15", count < 15),
        (
            f"look-alikes at 15 (both frames {LOOKALIKE_FEATURES} features or more, "
            f"{LOOKALIKES_PER_FRAME} a frame at most)",
            mined,
        ),
        ("15-39", (count >= 15) & (count < 40)),
        ("40-59", (count >= 40) & (count < 60)),
        ("60 or more (anchors at 60)", count >= 60),
    ):
        n = int(keep.sum())
        if n:
            dk = d[keep]
            rows.append(
                f"| {name} | {n} | {np.median(dk):.1f} m | {(dk < 2).mean():.0%} "
                f"| {(dk > 5).mean():.0%} | {(dk > 10).mean():.0%} |"
            )
    return rows


def share(k: int, n: int) -> str:
    return f"{k} ({k / n:.0%})" if n else "0"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--site", type=Path)
    ap.add_argument("--checkpoint", default="pretrained")
    ap.add_argument("--place", default="urban")
    ap.add_argument("--seed", type=int, default=10)
    ap.add_argument("--minutes", type=float, default=20.0)
    ap.add_argument("--sequence", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--geometry-pairs", type=int, default=500, help="0: skip P vs geometry")
    ap.add_argument("--localize", type=int, default=200, help="views localized (0: skip)")
    ap.add_argument("--no-mined", action="store_true", help="skip the mined pairs' table")
    ap.add_argument("--name", default="graph_quality", help="benchmarks/results/<name>.md")
    ap.add_argument(
        "--set", action="append", default=[], help="section.key=value (nested keys too)"
    )
    args = ap.parse_args()

    from nav_diagnosis import overridden

    from configs.schema import load_config
    from learner.data import load_episodes
    from learner.graphs import current_checkpoint, embeddings_for
    from learner.session import open_store
    from memory import graph as G

    config = overridden(load_config(), args.set)
    site = args.site or Path(tempfile.mkdtemp(prefix="ving-graphq-")) / "site"
    if not (site / "index.db").exists():
        collect(site, args.place, args.seed, args.minutes)
    store = open_store(site, config)
    ckpt = current_checkpoint(store, config, args.checkpoint)
    data = load_episodes(store, (ckpt.config.width, ckpt.config.height))
    emb = embeddings_for(store, ckpt, data, data.ids)
    pose = true_poses(store, data)
    episode = np.concatenate([np.full(len(ep), k) for k, ep in enumerate(data.episodes)])
    frames = [
        {"episode": eid, "dataset_episode": eid, "frame": t}
        for eid, ep in zip(data.ids, data.episodes, strict=True)
        for t in range(len(ep))
    ]
    score = G.Scorer(ckpt.model, emb)
    feats = None
    if config.nav.geometry:  # the frames' features, as the learner counts matches
        from learner.graphs import FrameFeatures

        rows_by_id = {r["id"]: r for r in store.index.episodes()}
        real = [  # the frame cache wants dataset episode indices
            {**f, "dataset_episode": int(rows_by_id[f["episode"]]["dataset_episode"])}
            for f in frames
        ]
        feats = FrameFeatures.for_site(store, config, real)
    lines = [
        f"## Graph quality ({args.place}, {len(data)} episodes, {len(frames)} observations, "
        f"checkpoint {ckpt.id})",
        "",
        "| sequence_check | nodes | edges | components | along (cross-episode) | along > 10 m "
        "| shortcuts (cross-episode) | shortcuts > 4 m | shortcuts > 10 m "
        "| verified | verified > 4 m | verified > 10 m |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    graphs = {}
    for s in args.sequence:
        gc = replace(config.graph, sequence_check=s)
        matches = feats.matches if feats is not None else None
        g = graphs[s] = G.build_graph(score, emb, frames, gc, matches)
        st, a = G.stats(g), audit(g, pose)
        al, sc, ve = a["along"], a["shortcut"], a["verified"]
        lines.append(
            f"| {s} | {st['nodes']} | {st['edges']} | {st['components']} | {al[0]} ({al[1]}) "
            f"| {share(al[3], al[0])} | {sc[0]} ({sc[1]}) | {share(sc[2], sc[0])} "
            f"| {share(sc[3], sc[0])} | {ve[0]} | {share(ve[2], ve[0])} | {share(ve[3], ve[0])} |"
        )
        print(lines[-1], flush=True)
    rng = np.random.default_rng(0)
    lines += [
        "",
        "| P on waypoints 1-4 m ahead | pairs | xy error median (m) | bearing error median |",
        "|---|---|---|---|",
    ]
    for name, cross in (("one episode", False), ("two episodes", True)):
        n, xy, be = pose_error(ckpt.model, emb, pose, episode, rng, cross)
        lines.append(f"| {name} | {n} | {xy:.2f} | {be:.0f}° |")
    seq = (
        config.graph.sequence_check if config.graph.sequence_check in graphs else args.sequence[-1]
    )
    if feats is not None:
        lines += [
            "",
            f"Candidate shortcuts between two episodes (sequence_check {seq} graph's nodes, "
            f"their {config.graph.neighbours} nearest in embedding space), by true distance: "
            f"T under `graph.cross_edge_cutoff` ({config.graph.cross_edge_cutoff:g}) both ways, "
            f"and at least `graph.verify_matches` ({config.graph.verify_matches}) agreeing ORB "
            "matches between the frames.",
            "",
            "| pairs truly | n | T both ways | frames verify |",
            "|---|---|---|---|",
            *shortcut_verification(score, emb, frames, pose, graphs[seq], config, feats),
        ]
        print("\n".join(lines[-6:]), flush=True)
    if args.localize:
        seq = (
            config.graph.sequence_check
            if config.graph.sequence_check in graphs
            else args.sequence[-1]
        )
        rows = localization_error(
            ckpt.model,
            graphs[seq],
            emb,
            pose,
            config,
            args.place,
            args.seed,
            rng,
            store,
            args.localize,
        )
        lines += [
            "",
            f"Global localization of unrecorded views (sequence_check {seq}): a recorded pose "
            "moved up to 1 m sideways and 0.3 rad, another time of day and season; error = true "
            "distance to the node it is localized to.",
            "",
            "| localized to | views | median error | < 2 m | < 5 m | > 10 m |",
            "|---|---|---|---|---|---|",
            *rows,
        ]
    if not args.no_mined and feats is not None:
        lines += [
            "",
            "Pairs mined for T's training (`train.anchor_matches`, `train.lookalike_matches`, "
            "learner/anchors.py): each searched frame's 4 nearest frames of other episodes in "
            "this model's embedding space, by their frames' agreeing ORB matches; true distance "
            "between the two frames.",
            "",
            "| agreeing matches | pairs | median distance | < 2 m | > 5 m | > 10 m |",
            "|---|---|---|---|---|---|",
            *mined_pairs(store, config, ckpt.model, data, pose),
        ]
        print("\n".join(lines[-7:]), flush=True)
    if args.geometry_pairs:
        rows, compass_rows, (med, p95, med_c, p95_c) = geometry_error(
            ckpt.model, emb, pose, episode, store, config, rng, args.geometry_pairs
        )
        lines += [
            "",
            "Bearing to a waypoint 1-4 m ahead seen in another episode: P, two-view geometry "
            f"(`nav.geometry_method: essential`, at least 30 inliers) where it "
            "solves, both (geometry where it solves, else P), and always straight ahead "
            f"(medians). Geometry per step: {med:.1f} ms median, {p95:.1f} ms p95.",
            "",
            "| pairs | n | geometry solves | P | geometry | both | straight ahead |",
            "|---|---|---|---|---|---|---|",
            *rows,
            "",
            "The turn between the two views, as the visual compass (`nav.geometry_method: "
            "compass`, at least 10 agreeing matches) and P read it, against no turn at all; and "
            f"the compass's angle taken as the bearing. Compass per step: {med_c:.1f} ms median, "
            f"{p95_c:.1f} ms p95 (the robot's view's features and the match; a node's are computed once).",
            "",
            "| pairs | n | compass solves | compass turn error | P turn error | no turn | compass as bearing |",
            "|---|---|---|---|---|---|---|",
            *compass_rows,
        ]
    publish(args.name, lines)


if __name__ == "__main__":
    main()
