"""The topological graph (paper IV-B): nodes are past observations, directed edges are
weighted by T's expected number of steps.

Pruning, the paper's key idea 2, in two parts with the paper's meaning:
- `sparsify_threshold`: an observation the controller can already reach from a kept node in
  fewer steps than this is redundant and not kept (along each episode, then across
  episodes against the nodes kept from earlier ones);
- `edge_cutoff`: an edge T says takes more steps than this is not traversable and not kept.

Building must not cost N^2 network passes. With late fusion each observation is embedded
once, and only candidate pairs are scored with the small pair head: temporal neighbours along
an episode plus nearest neighbours in embedding space, so a build grows close to linearly
with the number of observations. `dense=True` is the paper's "no pruning" ablation: every
observation node, every pair an edge.

The graph is a networkx DiGraph; `save()` writes node-link JSON plus the node embeddings
under `site/graph/<id>/`, published by write-then-rename like checkpoints.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import uuid
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path

import networkx as nx
import numpy as np

from learner.pairs import relative_pose  # P's labels: the same odometry geometry

TRIPS = ("all", "reached", "none")  # graph.trips


@dataclass
class GraphConfig:
    sparsify_threshold: float  # steps: an observation this close to a kept node is redundant
    edge_cutoff: float  # steps: edges T puts above this are not traversable
    cross_edge_cutoff: float  # steps: a shortcut (not along an episode) must be shorter, both ways
    sequence_check: int  # and its ends' n neighbours along their episodes must match (0: off)
    temporal_window: int  # kept neighbours along an episode scored as edge candidates
    neighbours: int  # nearest neighbours in embedding space scored as edge candidates
    dense: bool  # the "no pruning" ablation: all observations, all pairs
    dense_stride: int  # dense graphs keep every n-th frame (a dense graph is quadratic)
    # a shortcut T doubts is kept where the frames share this many agreeing features (0: off)
    verify_matches: int = 0
    # with matches: merging an observation into another episode's node, and a shortcut T
    # accepts, need this many agreeing features too (0: T and the sequence check decide)
    merge_matches: int = 0
    shortcut_matches: int = 0
    # beyond the paper: with odometry, a robot turning in place links two nodes of one
    # episode this near (m, by its odometry) facing more than 60 deg apart (0: off) ...
    turn_radius: float = 0.0
    turn_steps: float = 10.0  # ... at this many steps for half a turn (plus the distance)
    turn_path: float = 30.0  # ... where the episode drove at most this far between them (m)
    # beyond the paper: an along edge against its episode's drive weighs T's distance the
    # way the episode drove plus this many steps (the turn round); 0: T's own guess
    back_steps: float = 0.0
    # beyond the paper: an along edge between two strongly connected parts, kept one way
    # only (T cut its untrained guess back in time), gets its way back at its own weight
    # plus this many steps (the turns round): no part is a dead end; 0: off
    back_fill: float = 0.0
    # beyond the paper: the way an episode drove from one kept observation to its next,
    # where T cuts it but the episode took fewer than `edge_cutoff` frames, is kept at
    # `edge_cutoff` steps (false: T decides, the paper's rule)
    keep_driven: bool = False
    # beyond the paper: of the robot's own trips (memory.index.TRIP_KINDS), the
    # ones the graph is built from: all | reached (their goal) | none; exploration always
    trips: str = "all"
    # episodes that go on where the one before stopped (`ving record`'s,
    # `collect.continuous`) are one episode to the graph: along edges, their odometry and
    # turns run across the cut (learner.graphs.chained; false: each episode on its own)
    chain_episodes: bool = True

    def __post_init__(self):
        if self.trips not in TRIPS:
            raise ValueError(f"trips: '{self.trips}' is not one of {', '.join(TRIPS)}")


class GraphError(Exception):
    """A graph that cannot be built, loaded or used."""


class Scorer:
    """T's expected distance for node pairs from node embeddings (late fusion)."""

    def __init__(self, model, embeddings: np.ndarray, chunk: int = 8192):
        import torch

        if model.config.fusion != "late":
            raise GraphError(
                "building a graph needs a late-fusion model (one embedding per observation)"
            )
        self.model, self.torch = model, torch
        self.chunk = chunk
        # each observation's two projections once per build (late fusion's first layer is
        # a sum of one per side): the head's `indexed()` projects all of them on every call,
        # and the sparsification calls with 64 pairs at a time, over 1000 times at N = 5000
        # (21 of the build's 36 s went there; `benchmarks/plan_speed.py`)
        head = model.traversability_head
        with torch.no_grad():
            e = torch.as_tensor(embeddings)
            self.from_i, self.from_j = head.from_i(e), head.from_j(e)

    def __call__(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        torch = self.torch
        head, out = self.model.traversability_head, []
        with torch.no_grad():
            for k in range(0, len(a), self.chunk):
                ii = torch.as_tensor(a[k : k + self.chunk])
                jj = torch.as_tensor(b[k : k + self.chunk])
                logits = head.rest(self.from_i[ii] + self.from_j[jj])
                out.append(self.model.expected_distance(logits).numpy())
        return np.concatenate(out) if out else np.zeros(0)


def embed_frames(model, images, chunk: int = 256) -> np.ndarray:
    import torch

    model.eval()
    with torch.no_grad():
        return np.concatenate(
            [model.embed(images[k : k + chunk]).numpy() for k in range(0, len(images), chunk)]
        ).astype(np.float32)


def nearest(
    emb: np.ndarray,
    k: int,
    query: np.ndarray | None = None,
    chunk: int = 2048,
    exclude=None,
) -> np.ndarray:
    """Indices of the k nearest rows of `emb` (cosine) for each query row (default: emb
    itself, excluding the row). `exclude(rows)`, if given, is a boolean mask (len(rows) x
    len(emb)) of pairs not to return for the query rows `rows`; a slot with nothing left
    to fill is -1. numpy only: a matrix product per chunk is enough at these sizes and keeps
    the build free of an index library."""
    x = emb / (np.linalg.norm(emb, axis=1, keepdims=True) + 1e-8)
    q = x if query is None else query / (np.linalg.norm(query, axis=1, keepdims=True) + 1e-8)
    k = min(k, len(x) - (1 if query is None else 0))
    if k <= 0:
        return np.zeros((len(q), 0), int)
    out = np.empty((len(q), k), int)
    for s in range(0, len(q), chunk):
        sim = q[s : s + chunk] @ x.T
        if query is None:
            sim[np.arange(len(sim)), np.arange(s, s + len(sim))] = -np.inf
        if exclude is not None:
            sim[exclude(np.arange(s, s + len(sim)))] = -np.inf
        idx = np.argpartition(-sim, k - 1, axis=1)[:, :k]
        best = np.take_along_axis(sim, idx, 1)
        order = np.argsort(-best, axis=1)
        idx = np.take_along_axis(idx, order, 1)
        idx[~np.isfinite(np.take_along_axis(best, order, 1))] = -1
        out[s : s + chunk] = idx
    return out


def sparsify_episode(score_fn, rows: np.ndarray, threshold: float, window: int = 64) -> list[int]:
    """Keep the first frame; then each frame the last kept one cannot reach in fewer than
    `threshold` steps (per T). `rows` are the episode's frames in order (global indices)."""
    if len(rows) == 0:
        return []
    kept = [int(rows[0])]
    t = 1
    while t < len(rows):
        ahead = rows[t : t + window]
        d = score_fn(np.full(len(ahead), kept[-1]), ahead)
        far = np.nonzero(d >= threshold)[0]
        if len(far) == 0:
            t += len(ahead)
            continue
        kept.append(int(ahead[far[0]]))
        t += int(far[0]) + 1
    return kept


def chain_of(frame: dict) -> int:
    """The episode a frame's graph is built along: its chain's (`chain`, episodes that go
    on from one another, learner.graphs.chained) or its own."""
    return frame.get("chain", frame["episode"])


def build_graph(
    score,
    embeddings: np.ndarray,
    frames: list[dict],
    config: GraphConfig,
    matches=None,
    odometry: np.ndarray | None = None,
) -> nx.DiGraph:
    """The pruned (or dense) graph over observations.

    `score(a, b)` gives T's expected steps from observations a to b (index arrays), e.g. a
    `Scorer`; `embeddings` has one row per observation (for nearest neighbours);
    `frames[i]` describes observation i (its "episode", dataset episode, frame index) and an
    episode's frames come in order, one episode after another.

    Edges come from two sources. Along each episode, its kept observations in order, where
    an observation merged into another episode's node is replaced by that node: the
    episode itself drove these, so T only weighs them (and cuts them above `edge_cutoff`).
    Shortcuts, between observations that T finds near in embedding space but no episode
    connects, must pass `_shortcut_holds`, or, with `matches(a, b)` (the number of agreeing
    feature matches between observations' frames) and `verify_matches`, be verified by
    their frames (`_verified`). With `odometry` (one (x, y, theta) row per observation, in
    its episode's frame) and `turn_radius`, turns in place (`_turn_edges`).
    """
    by_episode: dict[int, list[int]] = {}
    for i, f in enumerate(frames):
        by_episode.setdefault(chain_of(f), []).append(i)
    g = nx.DiGraph()
    if config.dense:
        kept = np.array(
            sorted(i for rows in by_episode.values() for i in rows[:: config.dense_stride])
        )
        for i in kept:
            g.add_node(int(i), **frames[i])
        if len(kept) < 2:
            return g
        a, b = np.meshgrid(kept, kept, indexing="ij")
        mask = a != b
        a, b = a[mask], b[mask]
        w = score(a, b)
        g.add_weighted_edges_from(zip(a.tolist(), b.tolist(), np.round(w, 3).tolist(), strict=True))
        return g
    chains = {
        e: sparsify_episode(score, np.array(rows), config.sparsify_threshold)
        for e, rows in by_episode.items()
    }
    around = _around(chains, config.sequence_check)
    count = _match_counter(matches)  # one matching per pair, whichever check asks
    verifies = _verifier(count, config.verify_matches)
    merges = _verifier(count, config.merge_matches)
    cover = _merge_across(score, embeddings, chains, around, config, merges)
    driven = _driven_pairs(chains, cover, frames, config) if config.keep_driven else []
    chains = {e: _dedup([cover.get(k, k) for k in rows]) for e, rows in chains.items()}
    kept = np.array(sorted({k for rows in chains.values() for k in rows}))
    for i in kept:
        g.add_node(int(i), **frames[i])
    if len(kept) < 2:
        return g
    along, forward = set(), set()
    for rows in chains.values():
        for n, k in enumerate(rows):
            for m in rows[n + 1 : n + 1 + config.temporal_window]:
                if m != k:  # an episode may pass one merged node twice
                    along.update({(k, m), (m, k)})
                    forward.add((k, m))
    along = np.array(sorted(along), dtype=int).reshape(-1, 2)
    w = score(along[:, 0], along[:, 1])
    ok = w < config.edge_cutoff
    if config.back_steps > 0:
        back = _backwards(along, forward)
        w = _back_weights(along, w, back)
        ok = w < config.edge_cutoff  # T's word on the way the episode drove
        w = w + config.back_steps * back
    g.add_weighted_edges_from(
        zip(along[ok, 0].tolist(), along[ok, 1].tolist(), np.round(w[ok], 3).tolist(), strict=True),
        kind="along",
    )
    for k, m in driven:  # the episode drove it: no more than "just traversable"
        if not g.has_edge(k, m):
            g.add_edge(k, m, weight=float(config.edge_cutoff), kind="along")
    if odometry is not None:
        odometry = np.asarray(odometry, float)
        _odometry_poses(g, frames, odometry)
    a, b = _shortcut_candidates(embeddings, kept, frames, around, config)
    new = np.array([not g.has_edge(int(x), int(y)) for x, y in zip(a, b, strict=True)], bool)
    a, b = a[new], b[new]
    if len(a):
        w = score(a, b)
        ok = (w < config.edge_cutoff) & _shortcut_holds(score, a, b, w, around, config)
        holds = _verifier(count, config.shortcut_matches)
        if holds is not None and ok.any():  # T's shortcuts verified too
            ok[ok] = [holds(int(x), int(y)) for x, y in zip(a[ok], b[ok], strict=True)]
        g.add_weighted_edges_from(
            zip(a[ok].tolist(), b[ok].tolist(), np.round(w[ok], 3).tolist(), strict=True),
            kind="shortcut",
        )
        if verifies is not None:
            a, b, w = a[~ok], b[~ok], w[~ok]
            near = w < config.edge_cutoff
            v = np.array(
                [t and verifies(int(x), int(y)) for x, y, t in zip(a, b, near, strict=True)], bool
            )
            g.add_weighted_edges_from(
                zip(a[v].tolist(), b[v].tolist(), np.round(w[v], 3).tolist(), strict=True),
                kind="verified",
            )
    if odometry is not None and config.turn_radius > 0:
        a, b, w, turn = _turn_edges(kept, frames, odometry, config)
        rels = np.round(relative_pose(odometry[a], odometry[b]), 3).tolist()
        for x, y, wt, t, rel in zip(
            a.tolist(), b.tolist(), w.tolist(), turn.tolist(), rels, strict=True
        ):
            if not g.has_edge(x, y):  # `turn`: rad, + left, by odometry
                g.add_edge(x, y, weight=round(wt, 3), kind="turn", turn=round(t, 3), rel=rel)
    if config.back_fill > 0:
        _fill_back(g, odometry, config.back_fill)
    return g


def _fill_back(g: nx.DiGraph, odometry, steps: float) -> None:
    """`graph.back_fill`: an along edge between two strongly connected parts of the
    graph, kept one way only, gets its way back at its weight plus `steps` (the turns
    round), so that no part is a dead end the plan can enter and not leave, or leave and
    not enter (on the urban dev graph the 14 small parts were episodes' first and last
    stretches, where T cut its untrained guess back in time). Only those edges: every one
    of the 1368 kept one way, given its way back, cost the park half its goals (the routes
    went back along streets driven one way; benchmarks/NAVIGATION.md)."""
    part = {n: i for i, c in enumerate(nx.strongly_connected_components(g)) for n in c}
    one_way = [
        (u, v, k)
        for u, v, k in g.edges(data=True)
        if k.get("kind") == "along" and part[u] != part[v] and not g.has_edge(v, u)
    ]
    for u, v, k in one_way:
        extra = {}
        if odometry is not None and k.get("rel") is not None:  # one episode's odometry
            extra["rel"] = np.round(relative_pose(odometry[[v]], odometry[[u]])[0], 3).tolist()
        g.add_edge(v, u, weight=round(float(k["weight"]) + steps, 3), kind="along", **extra)


def _driven_pairs(chains: dict, cover: dict, frames, config) -> list[tuple[int, int]]:
    """`graph.keep_driven`: (node, next node) for each step of an episode's kept
    observations that it drove in fewer than `edge_cutoff` frames, the nodes they
    stand for after merging (T's steps are frames: the paper's label for a pair within
    one episode). In the park T cut such steps where the view changes fast: on one
    practice site of 916 nodes the largest two parts (499 and 291 nodes, no way from the
    first to the second) were split where T kept nearly every frame of a stretch and cut
    the step from frame 247 to 250, which the robot drove straight, 0.3 m by the sim's
    truth; the 117 steps kept made one part of 803."""
    out = []
    for rows in chains.values():
        for i, j in itertools.pairwise(rows):
            k, m = cover.get(i, i), cover.get(j, j)
            if k != m and frames[j]["frame"] - frames[i]["frame"] < config.edge_cutoff:
                out.append((int(k), int(m)))
    return out


def _odometry_poses(g: nx.DiGraph, frames, odometry: np.ndarray) -> None:
    """Beyond the paper: an edge between two observations of one episode also carries
    `rel`, the far end's pose in the near end's frame by that episode's wheel odometry
    (exact enough over the few metres of an edge), so that a robot localized at one end
    can be steered to the other as the episode drove it (teach and repeat) rather than by
    P alone. Edges across episodes (shortcuts, merges) have none: each episode's odometry
    starts at its own zero (episodes of one drive, `chain_of`, are one episode here)."""
    # (turn edges get theirs as they are added)
    one = [
        (u, v)
        for u, v, k in g.edges(data="kind")
        if k == "along" and chain_of(frames[u]) == chain_of(frames[v])
    ]
    if not one:
        return
    u, v = np.array(one).T
    rels = np.round(relative_pose(odometry[u], odometry[v]), 3).tolist()
    for (x, y), rel in zip(one, rels, strict=True):
        g[x][y]["rel"] = rel


def _turn_edges(kept, frames, odometry, config):
    """Turns in place, from the episodes' own wheel odometry (beyond the paper). T and the
    features only link views that look alike, so a street an episode drove one way and
    later the other way has no edge between its two directions, though a robot on wheels
    turns round on the spot. Within one episode, nodes within `turn_radius` m of each other
    by odometry, facing more than 60 deg apart, where the episode drove at most `turn_path`
    m between them (odometry drifts with distance), are joined both ways, weighted
    `turn_steps` per half turn plus the distance at the episode's own steps per metre. On
    the urban dev site (20 min of teleop, by the sim's truth): node pairs 5-40 m apart
    with no path went from 20% to 11%, the route's steps per metre from 13.9 to 9.4
    (median), and no edge joined places more than 10 m apart (with 80 m of driving
    allowed, 1.6% did). Across episodes odometry says nothing (each starts at its own
    zero), unless they are one drive (`chain_of`: their odometry then in one frame).
    Returns the edges' ends, weights and signed turns (rad, + left)."""
    kept = np.asarray(kept)
    ep = np.array([chain_of(frames[k]) for k in kept])
    out_a, out_b, out_w, out_t = [], [], [], []
    for e in np.unique(ep):
        rows = kept[ep == e]
        first, last = rows.min(), rows.max()
        od = odometry[first : last + 1]
        step = np.hypot(*np.diff(od[:, :2], axis=0).T)
        travelled = np.r_[0.0, np.cumsum(step)]
        per_m = (last - first) / max(travelled[-1], 1e-6)  # frames (T's steps) per metre
        p, s = odometry[rows], travelled[rows - first]  # rows in order: s ascends
        lo = np.searchsorted(s, s - config.turn_path, side="left")
        hi = np.searchsorted(s, s + config.turn_path, side="right")
        for i in range(len(rows)):  # only the nodes driven within turn_path of node i
            j = np.arange(lo[i], hi[i])
            d = np.hypot(*(p[j, :2] - p[i, :2]).T)
            signed = (p[j, 2] - p[i, 2] + np.pi) % (2 * np.pi) - np.pi  # i to j, + left
            ok = (d < config.turn_radius) & (np.abs(signed) > math.radians(60))
            out_a.append(np.full(int(ok.sum()), rows[i]))
            out_b.append(rows[j[ok]])
            out_w.append(config.turn_steps * np.abs(signed[ok]) / math.pi + per_m * d[ok])
            out_t.append(signed[ok])
    if not out_a:
        return np.zeros(0, int), np.zeros(0, int), np.zeros(0), np.zeros(0)
    return tuple(np.concatenate(x) for x in (out_a, out_b, out_w, out_t))


def _match_counter(matches):
    """`matches(a, b)` computed once per pair, either way round (None without matches)."""
    if matches is None:
        return None
    seen: dict = {}

    def count(a: int, b: int) -> int:
        key = (min(a, b), max(a, b))
        if key not in seen:
            seen[key] = matches(*key)
        return seen[key]

    return count


def _verifier(count, need: int):
    """(a, b) -> whether the two observations' frames share `need` agreeing feature
    matches (`count`, from `_match_counter`), or None without matches or need: the
    geometric verification of loop closures in visual SLAM.

    It keeps shortcuts T doubts (under `edge_cutoff`): on urban seed 10 (a site-finetuned
    T, candidate pairs of two episodes), T's both-way cutoff passes 52% of the pairs truly
    within 2 m and 30 deg, and 15% of those more than 5 m apart; 40 agreeing matches pass
    84% of the first and 0.2% of the second (`benchmarks/graph_quality.py`). The matches
    say the two views are of one place, not which way is ahead: such an edge goes only the
    way T calls traversable, with T's weight.

    With `merge_matches` and `shortcut_matches`, merges and T's shortcuts must verify too.
    On a 1033-node build of that site T and the sequence check had merged 4 observations
    into nodes more than 10 m away (each such merge puts along edges across the map) and
    kept 18 of 44 shortcuts more than 10 m long; none of those had 20 agreeing matches, and
    29 of the 30 merges truly within 2 m had 40. Both stay off: with merges verified, the
    look-alikes stay nodes that T joins by shortcuts instead (34 of 76 longer than 10 m);
    with shortcuts verified too, 47% of node pairs 5-40 m apart had no path (12% without):
    T's true shortcuts, across headings the frames' features do not share, carry most of
    the routes between episodes."""
    if count is None or need <= 0:
        return None
    return lambda a, b: count(a, b) >= need


def _dedup(rows: list[int]) -> list[int]:
    """Consecutive repeats (two observations merged into one node) collapse to one."""
    return [k for n, k in enumerate(rows) if n == 0 or k != rows[n - 1]]


def _merge_across(
    score, embeddings, chains: dict, around: dict, config, check=None
) -> dict[int, int]:
    """Across episodes, in order: an observation that a node kept from an earlier episode
    reaches in fewer than `sparsify_threshold` steps is redundant (the controller can already
    get there from that node); it is merged into that node, which takes its place along its
    episode. The match must also hold over the kept nodes around both (the sequence check of
    `_shortcut_holds`), or one look-alike would tie two places together. Candidates are the
    observation's nearest kept neighbours in embedding space, so this costs a few pair
    scores per observation. With `check(a, b)` (`_verifier`), the nearest by T of those
    whose frames verify. Returns {merged observation: the node it is merged into}."""
    cover: dict[int, int] = {}
    alive: list[int] = []
    for rows in chains.values():
        rows = np.array(rows, int)
        if alive and len(rows):
            pool = np.array(alive)
            nn_idx = nearest(
                embeddings[pool], min(config.neighbours, len(pool)), query=embeddings[rows]
            )
            a = pool[nn_idx.ravel()]
            b = np.repeat(rows, nn_idx.shape[1])
            w = score(a, b)
            ok = _shortcut_holds(
                score, a, b, w, around, config, cutoff=config.sparsify_threshold, both=False
            )
            reach = np.where(ok, w, np.inf).reshape(len(rows), -1)
            to = a.reshape(len(rows), -1)
            for i, r in enumerate(rows):
                for j in np.argsort(reach[i], kind="stable"):
                    if not np.isfinite(reach[i, j]):
                        break
                    if check is None or check(int(to[i, j]), int(r)):
                        cover[int(r)] = int(to[i, j])
                        break
            rows = np.array([r for r in rows if int(r) not in cover], int)
        alive += rows.tolist()
    return cover


def _backwards(along: np.ndarray, forward: set) -> np.ndarray:
    """Which along edges (k, m) no episode drove from k to m, though one drove m to k."""
    return np.array(
        [(int(x), int(y)) not in forward and (int(y), int(x)) in forward for x, y in along], bool
    )


def _back_weights(along: np.ndarray, w: np.ndarray, back: np.ndarray) -> np.ndarray:
    """T was never trained on pairs back in time (paper Alg. 1 labels i <= j only): an
    along edge against its episode's drive (`back`) takes T's distance the way the
    episode drove."""
    index = {(int(x), int(y)): i for i, (x, y) in enumerate(along)}
    out = w.copy()
    out[back] = [w[index[(int(y), int(x))]] for x, y in along[back]]
    return out


def _around(chains: dict, n: int) -> dict[int, np.ndarray]:
    """For each kept observation: the n kept observations before and after it along its own
    episode (itself where the episode ends), and its rank in the episode (row 0)."""
    out = {}
    for rows in chains.values():
        rows = list(rows)
        for r, k in enumerate(rows):
            steps = [rows[min(max(r + d, 0), len(rows) - 1)] for d in range(-n, n + 1) if d]
            out[int(k)] = np.array([r, *steps], int)
    return out


def _shortcut_holds(score, a, b, w, around, config, cutoff=None, both=True) -> np.ndarray:
    """A shortcut is where T is least sure (other light, other heading, a look-alike place),
    and one false shortcut sends the robot across the map. Keep it only if T calls it short
    (`cutoff`, default `cross_edge_cutoff`; with `both`, back as well) and, with
    `sequence_check` = n, if the n kept observations before and after a along its episode
    match (T short one way or the other) the ones before and after b along its own: two
    trajectories through one place agree over a stretch, a look-alike rarely does (the idea
    of sequence matching in visual place recognition). Neighbours along the sparsified
    episode are a fixed T-distance apart, whatever the speed, and a robot that stood still
    facing a wall does not count as a stretch."""
    cutoff = config.cross_edge_cutoff if cutoff is None else cutoff
    ok = w < cutoff
    if both and ok.any():
        ok[ok] &= score(b[ok], a[ok]) < cutoff
    if config.sequence_check <= 0 or not ok.any():
        return ok
    idx = np.nonzero(ok)[0]
    na = np.stack([around[int(k)][1:] for k in a[idx]])
    nb = np.stack([around[int(k)][1:] for k in b[idx]])
    x, y = na.ravel(), nb.ravel()
    d = np.minimum(score(x, y), score(y, x)).reshape(na.shape)
    ok[idx[(d >= config.cross_edge_cutoff).any(axis=1)]] = False
    return ok


def _shortcut_candidates(embeddings, kept, frames, around, config):
    """For each node, its nearest neighbours in embedding space among the nodes that are not
    its neighbours along its own episode (those are mostly the nearest, so a plain search
    would find few shortcuts). Both directions of each pair."""
    kept = np.asarray(kept)
    ep = np.array([chain_of(frames[k]) for k in kept])
    rank = np.array([around[int(k)][0] for k in kept])
    w = max(config.temporal_window, config.sequence_check)

    def along(rows):
        return (ep[rows, None] == ep[None]) & (np.abs(rank[rows, None] - rank[None]) <= w)

    nn_idx = nearest(embeddings[kept], config.neighbours, exclude=along)
    n = np.repeat(np.arange(len(kept)), nn_idx.shape[1])
    m = nn_idx.ravel()
    n, m = n[m >= 0], m[m >= 0]
    pairs = {(int(a), int(b)) for a, b in zip(kept[n], kept[m], strict=True)}
    pairs |= {(b, a) for a, b in pairs}
    arr = np.array(sorted(pairs), dtype=int).reshape(-1, 2)
    return arr[:, 0], arr[:, 1]


# repair from experience ------------------------------------------------------------------
def apply_failures(
    g: nx.DiGraph, failures: list[dict], penalty: float, remove_after: int, frames: int = 3
) -> dict:
    """Edges that failed in practice: each failure adds `penalty` steps to the edge's weight;
    `remove_after` failures take it out. `failures` are {"u": (dataset_episode, frame),
    "v": (...), "failures": n} by observation, so that they follow an edge into a rebuilt
    graph: they apply to every edge whose ends lie within `frames` frames of the failed one's
    in the same episodes. Returns {"penalised": k, "removed": m}."""
    if not failures:
        return {"penalised": 0, "removed": 0}
    by_episode: dict[int, list] = {}
    for n, d in g.nodes(data=True):
        by_episode.setdefault(int(d["dataset_episode"]), []).append((int(d["frame"]), n))

    def near(obs):
        ep, fr = int(obs[0]), int(obs[1])
        return [n for f, n in by_episode.get(ep, []) if abs(f - fr) <= frames]

    count: dict[tuple, int] = {}
    for f in failures:
        for u in near(f["u"]):
            for v in near(f["v"]):
                if g.has_edge(u, v):
                    count[(u, v)] = count.get((u, v), 0) + int(f["failures"])
    removed = 0
    for (u, v), n in count.items():
        if n >= remove_after:
            g.remove_edge(u, v)
            removed += 1
        else:
            g[u][v]["weight"] = float(g[u][v]["weight"]) + penalty * n
            g[u][v]["failures"] = n
    return {"penalised": len(count) - removed, "removed": removed}


# saving and loading -------------------------------------------------------------------
def save(
    g: nx.DiGraph,
    embeddings: np.ndarray,
    root: str | Path,
    meta: dict,
    arrays: dict[str, dict[str, np.ndarray]] | None = None,
) -> tuple[str, Path]:
    """Publish `g` with its nodes' embeddings under root/<id>/ (temp dir, then rename), and
    each of `arrays` as <name>.npz beside them (rows in the saved nodes' order)."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    tmp = root / f".tmp-{uuid.uuid4().hex}"
    tmp.mkdir()
    nodes = sorted(g.nodes)
    relabel = {n: k for k, n in enumerate(nodes)}  # node ids become rows of embeddings.npy
    h = nx.relabel_nodes(g, relabel)
    for n, k in relabel.items():
        h.nodes[k]["observation"] = int(n)
    np.save(tmp / "embeddings.npy", embeddings[nodes].astype(np.float32))
    for name, parts in (arrays or {}).items():
        np.savez(tmp / f"{name}.npz", **parts)
    with open(tmp / "graph.json", "w") as f:
        json.dump(nx.node_link_data(h, edges="edges"), f)
    created = datetime.now(UTC)
    gid = f"{created:%Y%m%d-%H%M%S}-{uuid.uuid4().hex[:6]}"
    meta = {**meta, "id": gid, "created_at": created.isoformat(timespec="seconds"), **stats(h)}
    with open(tmp / "meta.json", "w") as f:
        json.dump(
            meta,
            f,
            indent=2,
            default=lambda o: asdict(o) if hasattr(o, "__dataclass_fields__") else str(o),
        )
        f.flush()
        os.fsync(f.fileno())
    final = root / gid
    os.rename(tmp, final)
    return gid, final


def load(path: str | Path) -> tuple[nx.DiGraph, np.ndarray, dict]:
    path = Path(path)
    try:
        meta = json.loads((path / "meta.json").read_text())
        g = nx.node_link_graph(
            json.loads((path / "graph.json").read_text()), directed=True, edges="edges"
        )
        emb = np.load(path / "embeddings.npy")
    except (OSError, ValueError, KeyError) as e:
        raise GraphError(f"graph {path} cannot be read: {e}") from None
    if len(emb) != g.number_of_nodes():
        raise GraphError(
            f"graph {path} is damaged: {g.number_of_nodes()} nodes but {len(emb)} embeddings"
        )
    return g, emb, {**meta, "path": str(path)}


def latest(root: str | Path) -> Path | None:
    root = Path(root)
    if not root.is_dir():
        return None
    builds = sorted(
        d
        for d in root.iterdir()
        if d.is_dir() and not d.name.startswith(".") and (d / "meta.json").is_file()
    )
    return builds[-1] if builds else None


def stats(g: nx.DiGraph) -> dict:
    n = g.number_of_nodes()
    degrees = [d for _, d in g.out_degree()] if n else [0]
    return {
        "nodes": n,
        "edges": g.number_of_edges(),
        "components": nx.number_weakly_connected_components(g) if n else 0,
        "largest_component": max((len(c) for c in nx.weakly_connected_components(g)), default=0),
        "mean_out_degree": float(np.mean(degrees)),
        "max_out_degree": int(np.max(degrees)),
    }
