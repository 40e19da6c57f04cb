"""Inspection: how different is what the robot sees at a goal from what it remembered there.

The score compares structure, not colour: both images become grey, small, and locally
normalised (each pixel against its neighbourhood's mean and spread), which takes out most of
a change of daylight or season; then the best zero-mean normalised cross-correlation over
small shifts (the robot never stops exactly where the photo was taken) gives a similarity in
[-1, 1]. The discrepancy is 1 - that similarity. Measured on sim renders (urban and park,
24 views): 0.22 median for the same view under other light from a pose off by ~0.25 m, 0.27
with a 0.8 m box added 2.5 m ahead; higher in 3 of 4 pairs. Where the robot stops matters
as much as what changed, so a patrol compares each run with the runs before it. Per-cell scores say
where the difference is.
"""

from __future__ import annotations

import cv2
import numpy as np

SIZE = (40, 30)  # width, height the comparison works at (coarse: forgiving of where it stops)
SHIFT_X, SHIFT_Y = 4, 1  # px at SIZE: the search window for the best alignment


def _normalise(rgb: np.ndarray) -> np.ndarray:
    g = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY).astype(np.float32)
    g = cv2.resize(g, SIZE, interpolation=cv2.INTER_AREA)
    mu = cv2.GaussianBlur(g, (0, 0), 4.0)
    sd = np.sqrt(np.maximum(cv2.GaussianBlur((g - mu) ** 2, (0, 0), 4.0), 1e-6))
    return (g - mu) / (sd + 4.0)


def _zncc(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a - a.mean(), b - b.mean()
    d = float(np.sqrt((a * a).sum() * (b * b).sum()))
    return float((a * b).sum() / d) if d > 0 else 0.0


def discrepancy(seen: np.ndarray, remembered: np.ndarray, grid: int = 4) -> dict:
    """{"score": 1 - best similarity, "shift": (dx, dy) px, "cells": grid x grid scores}."""
    a, b = _normalise(seen), _normalise(remembered)
    h, w = a.shape
    best, shift = -2.0, (0, 0)
    for dy in range(-SHIFT_Y, SHIFT_Y + 1):
        for dx in range(-SHIFT_X, SHIFT_X + 1):
            pa = a[max(0, dy) : h + min(0, dy), max(0, dx) : w + min(0, dx)]
            pb = b[max(0, -dy) : h + min(0, -dy), max(0, -dx) : w + min(0, -dx)]
            s = _zncc(pa, pb)
            if s > best:
                best, shift = s, (dx, dy)
    dx, dy = shift
    pa = a[max(0, dy) : h + min(0, dy), max(0, dx) : w + min(0, dx)]
    pb = b[max(0, -dy) : h + min(0, -dy), max(0, -dx) : w + min(0, -dx)]
    ch, cw = pa.shape[0] // grid, pa.shape[1] // grid
    cells = np.array(
        [
            [
                1.0
                - _zncc(
                    pa[i * ch : (i + 1) * ch, j * cw : (j + 1) * cw],
                    pb[i * ch : (i + 1) * ch, j * cw : (j + 1) * cw],
                )
                for j in range(grid)
            ]
            for i in range(grid)
        ]
    )
    return {"score": round(1.0 - best, 4), "shift": shift, "cells": cells.round(3)}
