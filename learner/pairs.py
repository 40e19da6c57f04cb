"""Pair sampling with negative mining (paper Alg. 1), as plain functions over arrays.

Positives D+: (o_i, o_j) from one episode, i <= j, labelled d = min(j - i, d_max).
Negatives D-: o_i and o_j from two different episodes, labelled d_max.
Relative pose labels (P) come from odometry, for positives only.

Two ways to draw a training batch:
- `sample_pairs` draws pairs (early fusion: one encoder pass per pair);
- `sample_frames` draws frames from a few episodes, and `label_all_pairs` labels every
  ordered pair among them (late fusion: one encoder pass per frame serves B^2 pairs; pairs
  across episodes are the negatives).
"""

from __future__ import annotations

import numpy as np


def wrap(angle):
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def relative_pose(state_i: np.ndarray, state_j: np.ndarray) -> np.ndarray:
    """Pose (dx, dy, dtheta) of odometry state j in the frame of state i (N x 3 each)."""
    si, sj = np.atleast_2d(state_i), np.atleast_2d(state_j)
    d = sj[:, :2] - si[:, :2]
    c, s = np.cos(si[:, 2]), np.sin(si[:, 2])
    return np.stack(
        [c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], wrap(sj[:, 2] - si[:, 2])], axis=1
    )


def label_all_pairs(episode: np.ndarray, frame: np.ndarray, d_max: int):
    """Labels of every ordered pair (i, j) of a frame batch.

    Returns (labels, positive, negative), each B x B. Same episode and j >= i: positive,
    labelled min(j - i, d_max). Different episodes: negative, labelled d_max. Same episode
    with j < i is neither (the data says nothing about driving backwards in time).
    """
    same = episode[:, None] == episode[None, :]
    offset = frame[None, :] - frame[:, None]
    positive = same & (offset >= 0)
    negative = ~same
    labels = np.where(positive, np.minimum(offset, d_max), d_max).astype(np.int64)
    return labels, positive, negative


def pair_weights(
    labels, positive, negative, negative_ratio: float, balance: bool, d_max: int
) -> np.ndarray:
    """Loss weights: negatives carry `negative_ratio` of the total, positives the rest;
    with `balance`, each distance bin carries the same share of the positives' weight."""
    w = np.zeros(labels.shape, np.float64)
    if positive.any():
        if balance:
            counts = np.bincount(labels[positive], minlength=d_max + 1).astype(np.float64)
            w[positive] = 1.0 / counts[labels[positive]]
        else:
            w[positive] = 1.0
        w[positive] *= (1.0 - negative_ratio if negative.any() and negative_ratio > 0 else 1.0) / w[
            positive
        ].sum()
    if negative.any() and negative_ratio > 0:
        w[negative] = negative_ratio / negative.sum()
    return w


def sample_frames(
    lengths: np.ndarray,
    batch: int,
    episodes: int,
    span: int,
    rng: np.random.Generator,
    successors: bool = False,
):
    """A frame batch for late fusion: `episodes` episodes (at least 2 when there are, so
    that the batch holds negatives), from each a window of `span` frames, frames drawn in
    it. With `successors`, each drawn frame t comes with t + 1 (for TD targets); returns
    (episode, frame, successor) where successor[k] is the batch row of frame t + 1 or -1."""
    lengths = np.asarray(lengths)
    k = min(episodes, len(lengths))
    eps = rng.choice(len(lengths), size=k, replace=False, p=lengths / lengths.sum())
    per = np.full(k, batch // k)
    per[: batch - per.sum()] += 1
    ep_out, fr_out = [], []
    for e, m in zip(eps, per, strict=True):
        n = int(lengths[e])
        start = int(rng.integers(0, max(1, n - span + 1)))
        stop = min(n, start + span)
        if successors:
            half = max(1, m // 2)
            base = np.sort(
                rng.choice(
                    np.arange(start, max(start + 1, stop - 1)),
                    size=half,
                    replace=half > stop - 1 - start,
                )
            )
            frames = np.stack([base, np.minimum(base + 1, n - 1)], axis=1).ravel()[:m]
        else:
            frames = np.sort(rng.choice(np.arange(start, stop), size=m, replace=m > stop - start))
        ep_out.append(np.full(len(frames), e))
        fr_out.append(frames)
    episode, frame = np.concatenate(ep_out), np.concatenate(fr_out)
    succ = np.full(len(frame), -1)
    if successors:
        key = {(int(e), int(f)): r for r, (e, f) in enumerate(zip(episode, frame, strict=True))}
        succ = np.array(
            [key.get((int(e), int(f) + 1), -1) for e, f in zip(episode, frame, strict=True)]
        )
    return episode, frame, succ


def sample_pairs(
    lengths: np.ndarray,
    n: int,
    rng: np.random.Generator,
    negative_ratio: float,
    d_max: int,
    balance: bool,
):
    """n pairs per Alg. 1 (early fusion). Returns (ep_i, t_i, ep_j, t_j, label, negative)."""
    lengths = np.asarray(lengths)
    p = lengths / lengths.sum()
    n_neg = int(rng.binomial(n, negative_ratio)) if len(lengths) > 1 and negative_ratio > 0 else 0
    n_pos = n - n_neg
    ep_i = rng.choice(len(lengths), size=n_pos, p=p)
    L = lengths[ep_i]
    if balance:  # a distance bin first, then a pair at that distance
        label = rng.integers(0, d_max + 1, n_pos)
        span = np.minimum(label, L - 1)
        far = label == d_max
        extra = np.where(far & (d_max < L - 1), rng.integers(0, np.maximum(1, L - d_max)), 0)
        offset = np.where(far, np.minimum(d_max + extra, L - 1), span)
    else:  # uniform over the episode's pairs i <= j
        a, b = rng.integers(0, L), rng.integers(0, L)
        offset = np.abs(a - b)
    t_i = (rng.random(n_pos) * (L - offset)).astype(int)
    t_j = t_i + offset
    label_pos = np.minimum(offset, d_max)
    # negatives: two different episodes
    ni = rng.choice(len(lengths), size=n_neg, p=p)
    nj = (ni + 1 + rng.integers(0, max(1, len(lengths) - 1), n_neg)) % len(lengths)
    ti = (rng.random(n_neg) * lengths[ni]).astype(int)
    tj = (rng.random(n_neg) * lengths[nj]).astype(int)
    return (
        np.concatenate([ep_i, ni]),
        np.concatenate([t_i, ti]),
        np.concatenate([ep_i, nj]),
        np.concatenate([t_j, tj]),
        np.concatenate([label_pos, np.full(n_neg, d_max)]).astype(np.int64),
        np.concatenate([np.zeros(n_pos, bool), np.ones(n_neg, bool)]),
    )
