"""Control-step latency and graph build time against graph size, on one thread.

    python benchmarks/plan_speed.py [--site DIR] [--sizes 500 1000 2000 5000]

N is the number of observations a graph is built from (frames of a site's episodes, taken
in order). Two systems:
- ViNG as built here: late fusion, each observation embedded once, pruned graph, candidate
  edges only; a control step embeds o_t once, localizes against the graph's nodes, plans
  (one Dijkstra per goal, then o_t's edges) and asks P for the waypoint;
- the naive one: early fusion, a dense graph over all observations (N^2 network passes to
  build), and a step that scores o_t against every node with a network pass each, then a
  Dijkstra on the dense graph. It is timed at small N and extrapolated with its fitted
  exponent (N^2 passes at N = 5000 would take days).
Targets: step p95 <= 20 ms and build <= 30 s at N = 5000 (ViNG). Writes
benchmarks/results/plan_speed.md.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import collect, publish, setup  # noqa: E402

setup()

import networkx as nx  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402


def frames_of(site, config, n):
    from learner.data import load_episodes
    from learner.session import open_store

    data = load_episodes(open_store(site, config), (config.model.width, config.model.height))
    images, frames, odometry = [], [], []
    for eid, ep in zip(data.ids, data.episodes, strict=True):
        for t in range(len(ep)):
            if len(images) == n:
                return np.stack(images), frames, np.array(odometry)
            images.append(np.asarray(ep.images[t]))
            frames.append({"episode": eid, "dataset_episode": eid, "frame": t})
            odometry.append(np.asarray(ep.states[t], float).reshape(3))
    return np.stack(images), frames, np.array(odometry)


def vin_g(model, images, frames, odometry, config, steps):
    from agent.geometry import NodeFeatures
    from agent.navigate import Navigator, WaypointController
    from learner.graphs import FrameFeatures
    from memory import graph as G

    def camera(img):  # a camera-sized frame
        return np.repeat(np.repeat(img, 2, 0), 2, 1)[:120, :160]

    # as the learner builds: shortcuts T doubts verified by their frames' features, each
    # frame's computed when first needed (the configured geometry: the compass by default),
    # turn edges and the edges' odometry from the episodes' wheel odometry
    ff = FrameFeatures(config, (160, 120), lambda i: camera(images[i]))
    geo, feat = ff.geo, ff.features

    t0 = time.perf_counter()
    emb = G.embed_frames(model, images)
    g = G.build_graph(
        G.Scorer(model, emb), emb, frames, config.graph, ff.matches, odometry=odometry
    )
    build = time.perf_counter() - t0
    nodes = sorted(g.nodes)
    relabel = {n: k for k, n in enumerate(nodes)}
    g = nx.relabel_nodes(g, relabel)
    goal = int(np.random.default_rng(0).integers(len(nodes)))

    lat, set_goal, per_node = {}, {}, 0.0
    for how in ("prior", "filter", "compass"):
        c = replace(config.nav, localization="filter" if how == "filter" else "prior")
        step_geo, feats = None, None
        if how == "compass":  # the waypoint's bearing from the visual compass
            # every node's features, as the learner saves them with a build (one node's
            # timed apart); stored, they make every global localization a verified one,
            # which these frames, jumping about the town, need every few steps
            t0 = time.perf_counter()
            for n in nodes[:200]:
                geo.features(camera(images[n]))
            per_node = (time.perf_counter() - t0) / len(nodes[:200])
            step_geo, feats = geo, NodeFeatures(geo, None, [feat(n) for n in nodes])
        nav = Navigator(
            model, g, emb[nodes], c, WaypointController(c, 1.0, 1.5, 5.0), step_geo, feats
        )
        t0 = time.perf_counter()
        nav.set_goal(node=goal)
        set_goal[how] = time.perf_counter() - t0
        lat[how] = []
        for k in range(steps):
            cam = camera(images[(k * 7) % len(images)])
            t0 = time.perf_counter()
            nav.step(cam, np.zeros(3))
            lat[how].append(time.perf_counter() - t0)
    return build, g.number_of_nodes(), g.number_of_edges(), set_goal["prior"], lat, per_node


def naive(early, images, steps):
    """Dense early-fusion graph: every pair one network pass; a step scores o_t against all."""
    n = len(images)
    t0 = time.perf_counter()
    with torch.no_grad():
        a, b = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
        a, b = a.ravel(), b.ravel()
        w = []
        for k in range(0, len(a), 256):
            w.append(
                early.expected_distance(
                    early(images[a[k : k + 256]], images[b[k : k + 256]])[0]
                ).numpy()
            )
    g = nx.DiGraph()
    g.add_weighted_edges_from(zip(a.tolist(), b.tolist(), np.concatenate(w).tolist(), strict=True))
    build = time.perf_counter() - t0
    lat = []
    with torch.no_grad():
        for k in range(steps):
            t0 = time.perf_counter()
            o = np.repeat(images[k % n][None], n, 0)
            d = early.expected_distance(early(o, images)[0]).numpy()
            start = int(np.argmin(d))
            nx.single_source_dijkstra_path_length(g, start, weight="weight")
            lat.append(time.perf_counter() - t0)
    return build, lat


def fit_exponent(ns, ts):
    return float(np.polyfit(np.log(ns), np.log(ts), 1)[0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--site", help="site with at least max(sizes) frames (default: collect urban teleop)"
    )
    ap.add_argument("--sizes", type=int, nargs="+", default=[500, 1000, 2000, 5000])
    ap.add_argument("--naive-sizes", type=int, nargs="+", default=[50, 100, 200])
    ap.add_argument("--steps", type=int, default=200)
    args = ap.parse_args()
    torch.set_num_threads(1)

    from configs.schema import load_config
    from models import checkpoint as ckpt_io
    from models.networks import ViNGNet

    config = load_config()
    model = ckpt_io.load(ckpt_io.pretrained_dir() / "urban", expect=config.model).model
    tmp = tempfile.TemporaryDirectory()
    site = args.site
    if site is None:
        site = Path(tmp.name) / "site"
        collect(site, "urban", 5, max(args.sizes) / 5 / 60 * 1.05)
    images, frames, odometry = frames_of(site, config, max(args.sizes))
    rows = []
    for n in args.sizes:
        build, nodes, edges, set_goal, lat, per_node = vin_g(
            model, images[:n], frames[:n], odometry[:n], config, args.steps
        )
        rows.append(
            {
                "n": n,
                "build": build,
                "nodes": nodes,
                "edges": edges,
                "set_goal": set_goal,
                "p50": np.percentile(lat["prior"], 50),
                "p95": np.percentile(lat["prior"], 95),
                "filter_p95": np.percentile(lat["filter"], 95),
                "compass_p95": np.percentile(lat["compass"], 95),
                "per_node": per_node,
            }
        )
        print(
            f"  ViNG N={n}: build {build:.1f} s, step p95 {1e3 * rows[-1]['p95']:.1f} ms",
            file=sys.stderr,
        )
    early = ViNGNet(type(config.model)(**{**config.model.__dict__, "fusion": "early"})).eval()
    naive_rows = []
    for n in args.naive_sizes:
        build, lat = naive(early, images[:n], max(5, args.steps // 20))
        naive_rows.append({"n": n, "build": build, "p95": np.percentile(lat, 95)})
        print(
            f"  naive N={n}: build {build:.1f} s, step p95 {1e3 * naive_rows[-1]['p95']:.1f} ms",
            file=sys.stderr,
        )
    kb = fit_exponent([r["n"] for r in rows], [r["build"] for r in rows])
    ks = fit_exponent([r["n"] for r in rows], [r["p95"] for r in rows])
    nb = fit_exponent([r["n"] for r in naive_rows], [r["build"] for r in naive_rows])
    ns = fit_exponent([r["n"] for r in naive_rows], [r["p95"] for r in naive_rows])
    last_n = naive_rows[-1]["n"]

    def extrapolate(r, k, n):
        return r * (n / last_n) ** k

    lines = [
        "## Planning speed (one thread)",
        "",
        "| N observations | graph nodes | edges | build s | set goal ms | step p50 ms | step p95 ms | filter step p95 ms | compass step p95 ms | node features ms | naive build s | naive step p95 ms | build ratio | step ratio |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        nb_s = extrapolate(naive_rows[-1]["build"], nb, r["n"])
        ns_s = extrapolate(naive_rows[-1]["p95"], ns, r["n"])
        lines.append(
            f"| {r['n']} | {r['nodes']} | {r['edges']} | **{r['build']:.1f}** | {1e3 * r['set_goal']:.0f} | {1e3 * r['p50']:.1f} | **{1e3 * r['p95']:.1f}** | {1e3 * r['filter_p95']:.1f} | {1e3 * r['compass_p95']:.1f} | {1e3 * r['per_node']:.1f} | {nb_s:.0f}* | {1e3 * ns_s:.0f}* | {nb_s / r['build']:.0f}x | {ns_s / r['p95']:.0f}x |"
        )
    lines += [
        "",
        f"Fitted growth exponents: ViNG build N^{kb:.2f}, step p95 N^{ks:.2f}; naive build N^{nb:.2f}, step N^{ns:.2f}.",
        f"*naive measured at N = {', '.join(str(r['n']) for r in naive_rows)} (build {', '.join(f'{r["build"]:.1f}' for r in naive_rows)} s, step p95 {', '.join(f'{1e3 * r["p95"]:.0f}' for r in naive_rows)} ms) and extrapolated.",
        "Targets at N = 5000: step p95 <= 20 ms, build <= 30 s. Build: embedding, pruning, the shortcuts T doubts verified by their frames' features (`graph.verify_matches`) and turn edges and edge odometry from the episodes' wheel odometry, as the learner builds. Filter: the same step with `nav.localization: filter` (a belief over the nodes); compass: with the visual compass's bearing, spatial verification and, along one episode's edges, the waypoint placed by that episode's odometry from the route's first node (the defaults), every node's features computed beforehand, as the learner does with a build (node features: the cost of one node's, paid by the build); these frames jump about the town, so a global localization, each one verified, comes every few steps.",
    ]
    publish("plan_speed", lines)
    tmp.cleanup()


if __name__ == "__main__":
    main()
