"""Synthetic episodes whose images say where along the episode a frame is: a bright bar
sweeps across, on a background whose colour tells the episodes apart."""

import numpy as np

from learner.data import EpisodeSet
from memory.frames import EpisodeFrames


def synthetic_episodes(n_eps=4, length=120, w=48, h=36, seed=0) -> EpisodeSet:
    rng = np.random.default_rng(seed)
    eps = []
    for _ in range(n_eps):
        colour = rng.integers(30, 220, 3)
        imgs = np.empty((length, h, w, 3), np.uint8)
        for t in range(length):
            img = np.empty((h, w, 3), np.uint8)
            img[:] = colour
            x = int(t * (w - 4) / (length - 1))
            img[:, x : x + 4] = 255
            img[: h // 3, :] = (t * 2) % 256  # a second cue that changes with time
            imgs[t] = img
        states = np.column_stack(
            [0.2 * np.arange(length), np.zeros(length), 0.01 * np.arange(length)]
        ).astype(np.float32)
        eps.append(
            EpisodeFrames(imgs, states, np.tile([1.0, 0.05], (length, 1)).astype(np.float32))
        )
    return EpisodeSet(eps, list(range(n_eps)), [f"syn:{e}" for e in range(n_eps)])
