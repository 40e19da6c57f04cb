"""Ground truth of where the robot can be: an occupancy grid and shortest paths over it.

Only evaluation code and the scripted driver (who stands in for a human that can see) use
this; the method never does. Shortest paths run on scipy's compiled Dijkstra over the grid's
8-connected graph: a Python priority queue over ~90k cells would take seconds per query.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from scipy import sparse
from scipy.sparse import csgraph

from sim.layout import Layout, Thing

_SHIFT = 4  # cv2 sub-pixel bits for footprints


class Grid:
    """A square grid over [-half, half]^2; row i is y, column j is x."""

    def __init__(self, size: float, resolution: float):
        self.size, self.res = float(size), float(resolution)
        self.n = int(math.ceil(size / resolution))
        self.half = size / 2.0

    def cell(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        j = np.floor((np.asarray(x) + self.half) / self.res).astype(int)
        i = np.floor((np.asarray(y) + self.half) / self.res).astype(int)
        return np.clip(i, 0, self.n - 1), np.clip(j, 0, self.n - 1)

    def centre(self, i, j) -> np.ndarray:
        return np.stack(
            [
                (np.asarray(j) + 0.5) * self.res - self.half,
                (np.asarray(i) + 0.5) * self.res - self.half,
            ],
            axis=-1,
        )

    def _px(self, xy) -> np.ndarray:
        return np.round(
            (np.asarray(xy) + self.half) / self.res * (1 << _SHIFT) - 0.5 * (1 << _SHIFT)
        ).astype(np.int32)

    def draw(self, img: np.ndarray, thing: Thing, value=1, grow: float = 0.0) -> None:
        """Rasterize `thing`'s footprint (grown by `grow` metres) into `img`."""
        kind, fp = thing.footprint()
        if kind == "poly":
            if grow > 0:
                c = fp.mean(axis=0)
                d = fp - c
                # grow a rectangle outward along its own axes
                ax = d[0] - d[1]
                ay = d[0] - d[3]
                ux, uy = ax / (np.linalg.norm(ax) + 1e-9), ay / (np.linalg.norm(ay) + 1e-9)
                fp = (
                    fp + np.sign(d @ ux)[:, None] * ux * grow + np.sign(d @ uy)[:, None] * uy * grow
                )
            cv2.fillPoly(img, [self._px(fp)], value, lineType=cv2.LINE_8, shift=_SHIFT)
        else:
            cx, cy, rx, ry, yaw = fp
            centre = tuple(int(v) for v in self._px((cx, cy)))
            axes = tuple(
                max(1, int(round((r + grow) / self.res * (1 << _SHIFT)))) for r in (rx, ry)
            )
            cv2.ellipse(
                img,
                centre,
                axes,
                math.degrees(yaw),
                0,
                360,
                value,
                -1,
                lineType=cv2.LINE_8,
                shift=_SHIFT,
            )


def obstacle_grid(layout: Layout, resolution: float) -> tuple[Grid, np.ndarray]:
    """Cells covered by something that blocks the robot (hidden pit holes included)."""
    grid = Grid(layout.size, resolution)
    occ = np.zeros((grid.n, grid.n), np.uint8)
    for t in layout.things:
        if t.blocks and t.reaches_robot():
            grid.draw(occ, t)
    return grid, occ.astype(bool)


def grass_grid(layout: Layout, grid: Grid) -> np.ndarray:
    g = np.zeros((grid.n, grid.n), np.uint8)
    for t in layout.things:
        if t.kind == "grass":
            grid.draw(g, t)
    return g.astype(bool)


class FreeSpace:
    """Where the robot's centre may be, and shortest paths between free points."""

    def __init__(self, layout: Layout, resolution: float, clearance: float):
        self.grid, self.obstacles = obstacle_grid(layout, resolution)
        self.grass = grass_grid(layout, self.grid)
        # distance (m) from each cell to the nearest obstacle
        self.clearance_map = (
            cv2.distanceTransform((~self.obstacles).astype(np.uint8), cv2.DIST_L2, 5) * resolution
        )
        self.free = self.clearance_map > clearance
        n_comp, labels = cv2.connectedComponents(self.free.astype(np.uint8), connectivity=8)
        sizes = np.bincount(labels.ravel(), minlength=n_comp)
        sizes[0] = 0  # label 0 is the non-free background
        self.labels = labels
        self.main = labels == int(np.argmax(sizes)) if n_comp > 1 else self.free
        self._graphs: dict[bool, sparse.csr_matrix] = {}

    # queries --------------------------------------------------------------------------
    def is_free(self, x, y, main_only=True) -> np.ndarray:
        i, j = self.grid.cell(x, y)
        m = self.main if main_only else self.free
        inside = (np.abs(np.asarray(x)) < self.grid.half) & (np.abs(np.asarray(y)) < self.grid.half)
        return m[i, j] & inside

    def in_grass(self, x, y) -> bool:
        i, j = self.grid.cell(x, y)
        return bool(self.grass[i, j])

    def sample(self, rng: np.random.Generator, n: int = 1) -> np.ndarray:
        """n random points in the main free component (n x 2)."""
        ii, jj = np.nonzero(self.main)
        k = rng.integers(0, len(ii), n)
        jitter = rng.uniform(-0.5, 0.5, (n, 2)) * self.grid.res * 0.9
        return self.grid.centre(ii[k], jj[k]) + jitter

    def free_fraction(self) -> float:
        return float(self.main.mean())

    # shortest paths -------------------------------------------------------------------
    def _graph(self, comfort: bool) -> sparse.csr_matrix:
        """8-connected graph of free cells; `comfort` makes cells near obstacles dearer
        (a person keeps a metre away when they can), plain weights are true metres."""
        if comfort in self._graphs:
            return self._graphs[comfort]
        n = self.grid.n
        idx = np.arange(n * n).reshape(n, n)
        free = self.free.ravel()
        clear = self.clearance_map.ravel()
        rows, cols, w = [], [], []
        # each free cell links to its right, lower, lower-right and lower-left neighbour
        for di, dj in ((0, 1), (1, 0), (1, 1), (1, -1)):
            src = idx[0 : n - di, max(0, -dj) : n - max(0, dj)]
            dst = idx[di:n, max(0, dj) : n + min(0, dj)]
            ok = free[src] & free[dst]
            src, dst = src[ok], dst[ok]
            step = np.full(len(src), math.hypot(di, dj) * self.grid.res)
            if comfort:
                room = np.minimum(clear[src], clear[dst])
                step *= 1.0 + 4.0 * np.clip(1.2 - room, 0.0, None)
            rows.append(src)
            cols.append(dst)
            w.append(step)
        r, c, ww = np.concatenate(rows), np.concatenate(cols), np.concatenate(w)
        self._graphs[comfort] = sparse.csr_matrix((ww, (r, c)), shape=(n * n, n * n))
        return self._graphs[comfort]

    def _snap(self, p) -> int:
        """The free cell nearest to p (a point just inside an inflated obstacle still plans)."""
        i, j = self.grid.cell(p[0], p[1])
        if self.free[i, j]:
            return int(i) * self.grid.n + int(j)
        ii, jj = np.nonzero(self.free)
        k = int(np.argmin((ii - i) ** 2 + (jj - j) ** 2))
        return int(ii[k]) * self.grid.n + int(jj[k])

    def distances_from(self, p) -> np.ndarray:
        """Shortest-path distance (m) from p to every cell (inf where unreachable), n x n."""
        d = csgraph.dijkstra(self._graph(False), directed=False, indices=self._snap(p))
        return d.reshape(self.grid.n, self.grid.n)

    def shortest_path_distance(self, a, b) -> float:
        """Metres along the shortest collision-free path from a to b (inf if none)."""
        d = self.distances_from(a)
        i, j = divmod(self._snap(b), self.grid.n)
        return float(d[i, j])

    def shortest_path(self, a, b, comfort: bool = False) -> np.ndarray:
        """Waypoints (K x 2, metres) of the shortest path from a to b; empty if none.
        With `comfort`, the path keeps away from obstacles where there is room."""
        src, dst = self._snap(a), self._snap(b)
        _, pred = csgraph.dijkstra(
            self._graph(comfort), directed=False, indices=src, return_predecessors=True
        )
        if src != dst and pred[dst] < 0:
            return np.zeros((0, 2))
        path = [dst]
        while path[-1] != src:
            path.append(int(pred[path[-1]]))
        ij = np.array([divmod(k, self.grid.n) for k in reversed(path)])
        return self.grid.centre(ij[:, 0], ij[:, 1])
