"""How many of a graph's shortcuts are real, against the sim's ground truth.

    python benchmarks/graph_quality.py [--site DIR] [--checkpoint DIR|pretrained]
                                       [--place urban --seed 10 --minutes 20]

A shortcut is an edge that no episode drove: two observations that T puts close although
they come from two episodes (or far apart in one). One false shortcut sends the robot
across the map, so this counts, for each `graph.sequence_check` setting, the edges whose
ends truly lie more than 4 m and 10 m apart, separately for edges along episodes (including
the merges, where an episode's observation is replaced by another episode's node) and for
shortcuts. It also reports P's error on waypoints 1-4 m ahead, for pairs from one episode
and from two: the robot's own view is never from a recorded episode, so the second is what
the controller gets. Without --site it collects `--minutes` of teleop in `--place` first.
Ground truth is used here only, to judge the graph. Writes benchmarks/results/graph_quality.md.
"""

from __future__ import annotations

import argparse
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
    for kind in ("along", "shortcut"):
        e = [(u, v) for u, v, k in g.edges(data="kind") if k == kind]
        cross = [g.nodes[u]["episode"] != g.nodes[v]["episode"] for u, v in e]
        d = np.array([np.hypot(*(pose[u, :2] - pose[v, :2])) for u, v in e]).reshape(-1)
        c = np.array(cross, bool).reshape(-1)
        out[kind] = (len(e), int(c.sum()), int((d > 4).sum()), int((d > 10).sum()))
    return out


def pose_error(model, emb, pose, episode, rng, cross: bool, n=20000):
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
    return (
        len(a),
        float(np.median(np.hypot(*(p[:, :2] - true[:, :2]).T))),
        float(np.median(bearing)),
    )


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
    args = ap.parse_args()

    from configs.schema import load_config
    from learner.data import load_episodes
    from learner.graphs import current_checkpoint, embeddings_for
    from learner.session import open_store
    from memory import graph as G

    config = load_config()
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
    lines = [
        f"## Graph quality ({args.place}, {len(data)} episodes, {len(frames)} observations, "
        f"checkpoint {ckpt.id})",
        "",
        "| sequence_check | nodes | edges | components | along (cross-episode) | along > 10 m "
        "| shortcuts (cross-episode) | shortcuts > 4 m | shortcuts > 10 m |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for s in args.sequence:
        gc = replace(config.graph, sequence_check=s)
        g = G.build_graph(score, emb, frames, gc)
        st, a = G.stats(g), audit(g, pose)
        al, sc = a["along"], a["shortcut"]
        lines.append(
            f"| {s} | {st['nodes']} | {st['edges']} | {st['components']} | {al[0]} ({al[1]}) "
            f"| {share(al[3], al[0])} | {sc[0]} ({sc[1]}) | {share(sc[2], sc[0])} "
            f"| {share(sc[3], sc[0])} |"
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
    publish("graph_quality", lines)


if __name__ == "__main__":
    main()
