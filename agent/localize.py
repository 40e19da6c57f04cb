"""Localization as a discrete Bayes filter over the topological graph (`nav.localization:
filter`, beyond the paper).

The paper localizes o_t by its most-traversable neighbours, one frame at a time. Where a
place has look-alikes (the same facade on two streets), one frame cannot tell them apart,
and a single wrong match sends the plan to the other street. A belief over the graph's
nodes carries what earlier frames said: each control step the robot moves at most a
little along the graph (the motion update spreads belief over edges), and T's probability
that o_t is near a node weighs each node (the observation update). A look-alike then has
to match frame after frame, along a path of the graph, to win.

This is Markov localization on a topological map (Simmons & Koenig 1995; Kosecka & Li
2004), written here over numpy edge arrays because no maintained library runs it on a
networkx graph with a learned likelihood; networkx only supplies the edges.
"""

from __future__ import annotations

import networkx as nx
import numpy as np


class GraphFilter:
    """Belief over the nodes 0..n-1 of `graph` (any edge direction counts as a way to move).

    `move` caps the share of a node's belief that leaves it per update; an edge of weight w
    (T's steps) takes a share proportional to 1/w, so the robot, which covers about one step
    per control step, drifts to the next node (about `sparsify_threshold` steps away) over a
    few updates. `floor` is the likelihood of a node T says nothing about, and `uniform` the
    belief mixed back everywhere after each update, so a robot that was carried off (or
    started anywhere) is found again."""

    def __init__(
        self, graph: nx.DiGraph, n: int, move: float = 0.5, floor: float = 0.02, uniform=1e-4
    ):
        self.n, self.floor, self.uniform = n, floor, uniform
        pairs = {}
        for u, v, w in graph.edges(data="weight"):
            if u == v or not (0 <= u < n and 0 <= v < n):
                continue
            w = max(float(w), 1.0)
            for a, b in ((u, v), (v, u)):  # either way: the robot backs off after a bump
                pairs[(a, b)] = min(pairs.get((a, b), np.inf), w)
        if pairs:
            src, dst = np.array(list(pairs.keys()), int).T
            k = 1.0 / np.fromiter(pairs.values(), float, len(pairs))
        else:
            src = dst = np.zeros(0, int)
            k = np.zeros(0)
        out = np.bincount(src, weights=k, minlength=n)
        leave = np.minimum(move, out)  # share of each node's belief that moves on
        self.src, self.dst = src, dst
        self.share = np.where(out[src] > 0, k * leave[src] / np.maximum(out[src], 1e-12), 0.0)
        self.stay = 1.0 - leave
        self.belief: np.ndarray | None = None

    def reset(self) -> None:
        self.belief = None

    def predict(self) -> np.ndarray:
        """The motion update; before the first observation the belief is uniform."""
        if self.belief is None:
            return np.full(self.n, 1.0 / self.n)
        b = self.belief
        moved = np.bincount(self.dst, weights=b[self.src] * self.share, minlength=self.n)
        return b * self.stay + moved

    def support(self, prior: np.ndarray, limit: int, ratio: float = 1e-3) -> np.ndarray:
        """The nodes worth scoring: the `limit` most believed, down to `ratio` of the best.
        A uniform prior (no belief yet) has no support: only the global candidates count."""
        if self.belief is None:
            return np.zeros(0, int)
        top = np.argsort(prior)[::-1][:limit]
        return top[prior[top] >= ratio * prior[top[0]]]

    def update(self, prior: np.ndarray, nodes: np.ndarray, near: np.ndarray) -> np.ndarray:
        """The observation update: `near[i]` (0..1) is how near T puts o_t to `nodes[i]`;
        every other node keeps the floor likelihood. Returns the new belief."""
        like = np.full(self.n, self.floor)
        like[nodes] = self.floor + near
        b = prior * like
        if b.sum() <= 0:  # no belief where T looks (no floor): the frame alone decides
            b = like
        b = b / b.sum()
        self.belief = (1.0 - self.uniform) * b + self.uniform / self.n
        return self.belief
