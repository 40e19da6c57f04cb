"""Pictures of what the robot remembers, drawn over the sim's true map (for people only:
the true positions come from site/truth/, which the method never reads)."""

from __future__ import annotations

import cv2
import numpy as np

from agent.collect import load_truth


def node_positions(site, g) -> dict[int, np.ndarray]:
    """True (x, y) of each graph node whose episode has a recorded truth."""
    truths: dict[int, np.ndarray | None] = {}
    pos = {}
    for n, d in g.nodes(data=True):
        de = d.get("dataset_episode")
        if de not in truths:
            truths[de] = load_truth(site, de)
        t = truths[de]
        if t is not None and d["frame"] < len(t):
            pos[n] = t[d["frame"], :2]
    return pos


def draw_graph(world, g, pos: dict, paths=(), px_per_m: float = 10.0) -> np.ndarray:
    """The place's map with the graph's nodes and edges at their true positions (RGB)."""
    from sim.show import top_down

    img = top_down(world, px_per_m=px_per_m, paths=paths)[..., ::-1].copy()  # to BGR for cv2
    half = world.layout.half

    def px(xy):
        return int(round((xy[0] + half) * px_per_m)), int(round((half - xy[1]) * px_per_m))

    wmax = max((d["weight"] for _, _, d in g.edges(data=True)), default=1.0)
    for a, b, d in g.edges(data=True):
        if a in pos and b in pos:
            t = d["weight"] / max(wmax, 1e-6)
            colour = (int(255 * (1 - t)), 80, int(255 * t))  # blue short, red long
            cv2.line(img, px(pos[a]), px(pos[b]), colour, 1, cv2.LINE_AA)
    for n in g.nodes:
        if n in pos:
            cv2.circle(img, px(pos[n]), 2, (0, 90, 0), -1, cv2.LINE_AA)
    return img[..., ::-1].copy()


def edge_audit(world, g, pos: dict, rate_hz: float, max_linear: float, slack: float = 2.0) -> dict:
    """How many edges are false shortcuts by the sim's truth: longer than the robot could
    drive in the edge's steps (plus `slack` metres), or through something that blocks."""
    free = world.free
    long_, blocked, n = 0, 0, 0
    for a, b, d in g.edges(data=True):
        if a not in pos or b not in pos:
            continue
        n += 1
        p, q = np.asarray(pos[a][:2]), np.asarray(pos[b][:2])
        if np.hypot(*(q - p)) > max_linear * d["weight"] / rate_hz + slack:
            long_ += 1
        s = p[None] + np.linspace(0, 1, 24)[:, None] * (q - p)[None]
        i, j = free.grid.cell(s[:, 0], s[:, 1])
        if free.obstacles[i, j].any():
            blocked += 1
    return {
        "edges_checked": n,
        "too_long": long_ / max(n, 1),
        "through_obstacles": blocked / max(n, 1),
    }
