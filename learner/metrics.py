"""Offline metrics of T and P on held-out episodes: how anyone can judge them without a robot.

- bin accuracy: on positive pairs (balanced over distances), T's most likely bin is the true
  one (exact), or within +-2 bins;
- ordering accuracy: of two frames after o_i in its episode, T says the nearer one is nearer
  (the two at least ORDER_GAP steps apart, both within d_max of o_i);
- negative recall: pairs from two different episodes that T puts near d_max (expected
  distance >= 0.8 d_max): the pairs negative mining teaches T to keep out of the graph;
- pose error: P's error on positives up to `pose_range` steps apart (the waypoints the
  controller asks about), metres (dx, dy) and radians (dtheta).
"""

from __future__ import annotations

import numpy as np
import torch

from learner.data import EpisodeSet
from learner.pairs import relative_pose, sample_pairs, wrap

NEGATIVE_NEAR = 0.8  # a cross-episode pair counts as recognised above this share of d_max
ORDER_GAP = 5  # steps (1 s at 5 Hz) between the two frames whose order T must tell


class PairScorer:
    """T's logits and P's pose for pairs of frames (no grad, eval mode). Late fusion embeds
    each distinct frame once; early fusion runs one encoder pass per pair."""

    def __init__(self, model, a: EpisodeSet, b: EpisodeSet | None = None, chunk: int = 256):
        self.model, self.a, self.b, self.chunk = model, a, b if b is not None else a, chunk

    @torch.no_grad()
    def __call__(self, ei, ti, ej, tj):
        model = self.model
        was_training = model.training
        model.eval()
        try:
            if model.config.fusion == "late":
                ea = self._embed(self.a, ei, ti)
                eb = self._embed(self.b, ej, tj)
                outs = [
                    model.pair_head(ea[k : k + 4096], eb[k : k + 4096])
                    for k in range(0, len(ea), 4096)
                ]
            else:
                outs = []
                for k in range(0, len(ei), self.chunk):
                    s = slice(k, k + self.chunk)
                    outs.append(model(self.a.images(ei[s], ti[s]), self.b.images(ej[s], tj[s])))
            logits = torch.cat([o[0] for o in outs])
            pose = torch.cat([o[1] for o in outs])
            return model.expected_distance(logits).numpy(), pose.numpy(), logits.numpy()
        finally:
            model.train(was_training)

    def _embed(self, data: EpisodeSet, e, t) -> torch.Tensor:
        keys = np.stack([e, t], axis=1)
        uniq, inverse = np.unique(keys, axis=0, return_inverse=True)
        embs = [
            self.model.embed(data.images(uniq[k : k + self.chunk, 0], uniq[k : k + self.chunk, 1]))
            for k in range(0, len(uniq), self.chunk)
        ]
        return torch.cat(embs)[torch.as_tensor(inverse.ravel())]


def offline_metrics(
    model,
    data: EpisodeSet,
    rng: np.random.Generator,
    n: int = 1500,
    others: EpisodeSet | None = None,
    pose_range: int = 25,
) -> dict:
    """The four metrics on `data`. Negatives pair `data` with itself, or with `others` when
    `data` has a single episode."""
    d_max = model.config.d_max
    lengths = data.lengths
    scorer = PairScorer(model, data)
    out: dict[str, float] = {}
    # bin accuracy on positives, balanced over distances
    ei, ti, ej, tj, label, _ = sample_pairs(lengths, n, rng, 0.0, d_max, balance=True)
    dist, pose, logits = scorer(ei, ti, ej, tj)
    pred = logits.argmax(axis=1)
    out["bin_acc"] = float(np.mean(pred == label))
    out["bin_acc_pm2"] = float(np.mean(np.abs(pred - label) <= 2))
    # pose error on positives within pose_range
    near = (tj - ti >= 1) & (tj - ti <= pose_range)
    if near.any():
        true = relative_pose(data.states(ei[near], ti[near]), data.states(ej[near], tj[near]))
        out["pose_err_m"] = float(np.mean(np.linalg.norm(pose[near, :2] - true[:, :2], axis=1)))
        out["pose_err_rad"] = float(np.mean(np.abs(wrap(pose[near, 2] - true[:, 2]))))
    # ordering: anchor i, then j < k after it, both within d_max
    e = rng.choice(len(lengths), size=n, p=lengths / lengths.sum())
    L = lengths[e]
    span = np.minimum(L - 1, d_max)
    ok = span > ORDER_GAP
    e, L, span = e[ok], L[ok], span[ok]
    if len(e):
        a = (rng.random(len(e)) * (span - ORDER_GAP)).astype(int)
        b = a + ORDER_GAP + (rng.random(len(e)) * (span - a - ORDER_GAP + 1)).astype(int)
        b = np.minimum(b, span)
        i = (rng.random(len(e)) * (L - b)).astype(int)
        dj, _, _ = scorer(e, i, e, i + a)
        dk, _, _ = scorer(e, i, e, i + b)
        out["ordering_acc"] = float(np.mean(dj < dk))
    # negative recall: cross-episode pairs
    neg_scorer, other = scorer, data
    if len(data) < 2 and others is not None and len(others):
        other, neg_scorer = others, PairScorer(model, data, others)
    if len(data) >= 2 or other is not data:
        ei = rng.choice(len(data), size=n, p=lengths / lengths.sum())
        ol = other.lengths
        ej = rng.choice(len(other), size=n, p=ol / ol.sum())
        if other is data:
            same = ei == ej
            ej[same] = (
                ej[same] + 1 + rng.integers(0, max(1, len(data) - 1), int(same.sum()))
            ) % len(data)
        ti = (rng.random(n) * lengths[ei]).astype(int)
        tj = (rng.random(n) * ol[ej]).astype(int)
        dn, _, _ = neg_scorer(ei, ti, ej, tj)
        out["negative_recall"] = float(np.mean(dn >= NEGATIVE_NEAR * d_max))
    return out
