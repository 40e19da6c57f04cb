"""Training T and P (paper Alg. 1, IV-E): Adam 1e-4, batch 128, cross-entropy for T plus L2
for P, on positives from one episode and negatives across episodes.

Late fusion trains on frame batches: encode 128 frames drawn from a few episodes once and
score every ordered pair among them (the cross-episode ones are the negatives). Early fusion
trains on 128 sampled pairs, one encoder pass each, as the paper does.

`t_learning: td` is the temporal-difference variant (paper IV-A): for a positive pair
(o_i, o_j) with i < j the target is half the observed step count and half T's own
(stop-gradient) distribution for (o_{i+1}, o_j) shifted one bin up, so distance estimates
propagate through what T learnt from other episodes (shortcuts) rather than only the
behaviour's own step counts, while the observed half keeps early training from chasing an
untrained network's noise; identical frames are 0 and negatives d_max, as supervised.
"""

from __future__ import annotations

import math
import queue
import threading
import time

import numpy as np
import torch
import torch.nn.functional as F

from learner.config import TrainConfig
from learner.data import EpisodeSet
from learner.pairs import (
    label_all_pairs,
    pair_weights,
    relative_pose,
    sample_frames,
    sample_pairs,
    spot_turn_labels,
    spot_turns,
    weigh_hard,
    weigh_share,
)
from sim import camera

TD_MIX = 0.5  # share of the bootstrapped distribution in a TD target
LOOKALIKE_NEAR = 10  # a look-alike frame comes with one of its next 10 frames (positives)


def jitter(
    images: np.ndarray, rng: np.random.Generator, strength: float, shift: float = 0.0
) -> np.ndarray:
    """Per-frame random brightness, contrast and colour balance, and a horizontal shift of up
    to `shift` of the width. Frames of one episode share their lighting and frames of two
    episodes rarely do, so without this T can learn that "other light" means "far" instead of
    looking at the place; and the frames a few steps apart on one trajectory are nearly the
    same view, while two trajectories pass one place a little turned or offset."""
    if shift > 0:
        images, _ = view_shift(images, rng, shift)
    if strength <= 0:
        return images
    n = len(images)
    gain = rng.uniform(1 - 0.35 * strength, 1 + 0.35 * strength, (n, 1, 1, 1)) * rng.uniform(
        1 - 0.12 * strength, 1 + 0.12 * strength, (n, 1, 1, 3)
    )
    bias = rng.uniform(-25 * strength, 25 * strength, (n, 1, 1, 1))
    return np.clip(images.astype(np.float32) * gain + bias, 0, 255).astype(np.uint8)


def view_shift(
    images: np.ndarray, rng: np.random.Generator, share: float
) -> tuple[np.ndarray, np.ndarray]:
    """Each frame moved sideways by its own random number of columns (up to `share` of the
    width), the edge column repeated into the gap. Returns the frames and the shifts in
    pixels (positive: the picture moved right, as when the camera turns left)."""
    n, w = len(images), images.shape[2]
    px = np.round(rng.uniform(-share, share, n) * w).astype(int)
    cols = np.clip(np.arange(w)[None] - px[:, None], 0, w - 1)
    return np.take_along_axis(images, cols[:, None, :, None], axis=2), px


def shift_yaw(px: np.ndarray, width: int, hfov_deg: float, projection: str = "pinhole"):
    """The turn (radians, positive to the left) that moves the camera's picture `px`
    columns right near its centre (pinhole: atan(px / f), f = (width / 2) / tan(hfov / 2);
    the equidistant fisheye: px / f)."""
    return camera.column_angle(px, width, hfov_deg, projection)


def _shift_up(p: torch.Tensor) -> torch.Tensor:
    """Distribution of 1 + d for d ~ p, the last bin absorbing (d_max means 'd_max or more')."""
    out = torch.zeros_like(p)
    out[:, 1:] = p[:, :-1]
    out[:, -1] += p[:, -1]
    return out


def _pose_loss(pred: torch.Tensor, true: torch.Tensor) -> torch.Tensor:
    dxy = (pred[:, :2] - true[:, :2]).pow(2).sum(1)
    dth = torch.remainder(pred[:, 2] - true[:, 2] + math.pi, 2 * math.pi) - math.pi
    return (dxy + dth.pow(2)).mean()


class Trainer:
    """Holds the optimiser and draws batches; `step()` is one gradient update."""

    def __init__(
        self,
        model,
        data: EpisodeSet,
        config: TrainConfig,
        prefetch: int = 2,
        anchors: np.ndarray | None = None,
        lookalikes: np.ndarray | None = None,
        relabel=None,
    ):
        if len(data) < 2 and config.negative_ratio > 0:
            raise ValueError("negative mining needs at least 2 training episodes")
        if relabel is not None and model.config.fusion != "late":
            raise ValueError("relabel needs late fusion (it relabels a frame batch's pairs)")
        self.model, self.data, self.cfg = model, data, config
        # rows (episode a, frame a, episode b, frame b, ...) of `data` showing one place
        # (learner.anchors); late fusion draws `anchor_batches` of its batches around one
        none = np.zeros((0, 5), np.int64)
        self.anchors = none if anchors is None else np.asarray(anchors)
        # frames of two episodes that look alike but are not one place: `lookalike_pairs` of
        # them join each batch, their pairs weighted as `lookalike_share` of the negatives
        self.lookalikes = none if lookalikes is None else np.asarray(lookalikes)
        # relabel(episode, frame, labels, positive, negative, mined) -> the same four: a
        # benchmark's hook on each frame batch's labels (`benchmarks/truth_labels.py` labels
        # pairs of two episodes by the sim's truth); the method's own training passes none
        self.relabel = relabel
        self.d_max = model.config.d_max
        self.rng = np.random.default_rng(config.seed)  # draws made while computing the loss
        self.batch_rng = np.random.default_rng(config.seed + 1)  # draws of the batch thread
        self.opt = torch.optim.Adam(model.parameters(), lr=config.lr)
        self.lengths = data.lengths
        # `spot_m`: each episode's odometry heading, metres driven and radians turned
        self.spots = (
            [(e.states[:, 2].astype(np.float64), *spot_turns(e.states)) for e in data.episodes]
            if config.spot_m > 0
            else None
        )
        self.steps = 0
        self.data_time = 0.0
        self.step_time = 0.0
        # batches are gathered (and jittered) in a thread while the previous step computes,
        # as a DataLoader worker would; numpy releases the GIL for the heavy copies
        self._queue: queue.Queue = queue.Queue(maxsize=max(1, prefetch))
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _draw(self):
        return self._late_batch() if self.model.config.fusion == "late" else self._early_batch()

    def _produce(self) -> None:
        while not self._stop.is_set():
            batch = self._draw()
            while not self._stop.is_set():
                try:
                    self._queue.put(batch, timeout=0.1)
                    break
                except queue.Full:
                    continue

    def _next_batch(self):
        if self._thread is None:
            self._thread = threading.Thread(target=self._produce, daemon=True)
            self._thread.start()
        return self._queue.get()

    def close(self) -> None:
        """Stop the batch thread (a Trainer is also stopped when garbage collected)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None

    def __del__(self):
        stop = getattr(self, "_stop", None)  # absent when __init__ refused its arguments
        if stop is not None:
            stop.set()

    def _look(self, images: np.ndarray, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A batch's frames with this run's augmentation, and their odometry states. A frame
        shifted sideways is the view of the camera turned a little, so its state's heading
        turns with it: P then learns that a waypoint whose picture lies to one side is
        turned to that side, which is what it must read off a view from another pass."""
        states = np.array(states, np.float64)
        if self.cfg.view_shift > 0:
            images, px = view_shift(images, self.batch_rng, self.cfg.view_shift)
            states[:, 2] += shift_yaw(
                px, images.shape[2], self.cfg.camera_hfov, self.cfg.camera_projection
            )
        return jitter(images, self.batch_rng, self.cfg.augment), states

    def step(self) -> dict:
        self.model.train()
        t0 = time.perf_counter()
        batch = self._next_batch()
        t1 = time.perf_counter()
        loss, parts = (
            self._late_loss(batch)
            if self.model.config.fusion == "late"
            else self._early_loss(batch)
        )
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()
        t2 = time.perf_counter()
        self.data_time += t1 - t0
        self.step_time += t2 - t0
        self.steps += 1
        return {"loss": loss.item(), **parts}

    # late fusion: a frame batch, every pair labelled -------------------------------------
    def _late_batch(self):
        c = self.cfg
        anchor, around = None, None
        if len(self.anchors) and self.batch_rng.random() < c.anchor_batches:
            anchor = self.anchors[int(self.batch_rng.integers(len(self.anchors)))][:4]
            around = {int(anchor[0]): int(anchor[1]), int(anchor[2]): int(anchor[3])}
        k = min(c.lookalike_pairs, len(self.lookalikes)) if c.lookalike_share > 0 else 0
        ep, fr, succ = sample_frames(
            self.lengths,
            c.batch - 4 * k,
            c.episodes_per_batch,
            c.span,
            self.batch_rng,
            successors=c.t_learning == "td",
            around=around,
        )
        hard = np.zeros((0, 2), np.int64)
        if k:
            # the look-alikes' frames at the end, each pair's two side by side, then each
            # frame's neighbour up to LOOKALIKE_NEAR frames ahead in its own episode: told only
            # that a frame is far from its look-alike, T learnt to call it far from anything,
            # its own episode's next frames too, and the graph fell apart there
            rows = self.lookalikes[self.batch_rng.choice(len(self.lookalikes), k, replace=False)]
            n = len(ep)
            e2, f2 = rows[:, [0, 2]].ravel(), rows[:, [1, 3]].ravel()
            ahead = self.batch_rng.integers(1, LOOKALIKE_NEAR + 1, len(f2))
            f3 = np.minimum(f2 + ahead, self.lengths[e2] - 1)
            ep = np.concatenate([ep, e2, e2])
            fr = np.concatenate([fr, f2, f3])
            succ = np.concatenate([succ, np.full(4 * k, -1)])
            hard = n + np.arange(2 * k).reshape(k, 2)
        images, states = self._look(self.data.images(ep, fr), self.data.states(ep, fr))
        return ep, fr, succ, images, states, anchor, hard

    def _late_loss(self, batch):
        ep, fr, succ, images, states, anchor, hard = batch
        c, d_max = self.cfg, self.d_max
        labels, pos, neg, mined = label_all_pairs(ep, fr, d_max, anchor)
        turns = np.zeros_like(pos)  # pairs only `spot_m` makes positives (turns back in time)
        spot = turns
        if self.spots is not None:
            heading, driven, turned = (
                np.array([self.spots[e][k][f] for e, f in zip(ep, fr, strict=True)])
                for k in range(3)
            )
            labels, at_spot, spot = spot_turn_labels(
                labels, pos, ep, fr, heading, driven, turned, d_max, c.spot_m
            )
            turns, pos = at_spot & ~pos, at_spot
        if self.relabel is not None:
            labels, pos, neg, mined = self.relabel(ep, fr, labels, pos, neg, mined)
        # one episode's pairs forward in time: its odometry gives P's label
        same = pos & ~mined & ~turns
        w = pair_weights(labels, pos, neg, c.negative_ratio, c.balance_bins, d_max)
        w = weigh_hard(w, neg, hard, c.lookalike_share)
        if self.spots is not None:
            # a batch holds few pairs of one turn: `spot_share` of the positives' weight
            w = weigh_share(w, pos, spot, c.spot_share)
        ii, jj = np.nonzero(w > 0)
        if len(ii) > c.max_pairs:  # keep the pairs' weights as they are, draw by weight
            k = self.rng.choice(
                len(ii), size=c.max_pairs, replace=False, p=w[ii, jj] / w[ii, jj].sum()
            )
            ii, jj = ii[k], jj[k]
            wk = np.full(len(k), 1.0 / len(k))
        else:
            wk = w[ii, jj]
        emb = self.model.embed(images)
        logits, pose = self.model.pair_head_indexed(emb, torch.as_tensor(ii), torch.as_tensor(jj))
        target = torch.as_tensor(labels[ii, jj])
        weights = torch.as_tensor(wk, dtype=torch.float32)
        if c.t_learning == "td":
            soft = F.one_hot(target, d_max + 1).float()
            s = succ[ii]
            boot = same[ii, jj] & (labels[ii, jj] > 0) & (s >= 0)
            if boot.any():
                with torch.no_grad():
                    nxt, _ = self.model.pair_head_indexed(
                        emb, torch.as_tensor(s[boot]), torch.as_tensor(jj[boot])
                    )
                rows = torch.as_tensor(boot)
                soft[rows] = (
                    TD_MIX * _shift_up(torch.softmax(nxt, dim=-1)) + (1 - TD_MIX) * soft[rows]
                )
            t_loss = (
                -(soft * F.log_softmax(logits, dim=-1)).sum(1) * weights
            ).sum() / weights.sum()
        else:
            t_loss = (
                F.cross_entropy(logits, target, reduction="none") * weights
            ).sum() / weights.sum()
        # P on positives up to pose_range apart
        near = same[ii, jj] & (fr[jj] - fr[ii] <= c.pose_range)
        p_loss = torch.zeros(())
        if near.any():
            true = relative_pose(states[ii[near]], states[jj[near]])
            p_loss = _pose_loss(
                pose[torch.as_tensor(near)], torch.as_tensor(true, dtype=torch.float32)
            )
        return t_loss + c.pose_weight * p_loss, {
            "t_loss": t_loss.item(),
            "p_loss": p_loss.item(),
            "pairs": len(ii),
        }

    # early fusion: sampled pairs, one encoder pass each ----------------------------------
    def _early_batch(self):
        c = self.cfg
        ei, ti, ej, tj, label, negative = sample_pairs(
            self.lengths, c.batch, self.batch_rng, c.negative_ratio, self.d_max, c.balance_bins
        )
        a, sa = self._look(self.data.images(ei, ti), self.data.states(ei, ti))
        b, sb = self._look(self.data.images(ej, tj), self.data.states(ej, tj))
        batch = {
            "a": a,
            "b": b,
            "label": label,
            "negative": negative,
            "pose": relative_pose(sa, sb),
            "offset": tj - ti,
        }
        if c.t_learning == "td":
            nxt = np.minimum(ti + 1, self.lengths[ei] - 1)
            batch["a_next"], _ = self._look(self.data.images(ei, nxt), self.data.states(ei, nxt))
        return batch

    def _early_loss(self, b):
        c, d_max = self.cfg, self.d_max
        logits, pose = self.model(b["a"], b["b"])
        target = torch.as_tensor(b["label"])
        if c.t_learning == "td":
            soft = F.one_hot(target, d_max + 1).float()
            boot = ~b["negative"] & (b["label"] > 0)
            if boot.any():
                idx = np.nonzero(boot)[0]
                with torch.no_grad():
                    nxt, _ = self.model(b["a_next"][idx], b["b"][idx])
                rows = torch.as_tensor(idx)
                soft[rows] = (
                    TD_MIX * _shift_up(torch.softmax(nxt, dim=-1)) + (1 - TD_MIX) * soft[rows]
                )
            t_loss = -(soft * F.log_softmax(logits, dim=-1)).sum(1).mean()
        else:
            t_loss = F.cross_entropy(logits, target)
        near = ~b["negative"] & (b["offset"] <= c.pose_range)
        p_loss = torch.zeros(())
        if near.any():
            p_loss = _pose_loss(
                pose[torch.as_tensor(near)], torch.as_tensor(b["pose"][near], dtype=torch.float32)
            )
        return t_loss + c.pose_weight * p_loss, {
            "t_loss": t_loss.item(),
            "p_loss": p_loss.item(),
            "pairs": len(target),
        }

    @property
    def data_share(self) -> float:
        return self.data_time / self.step_time if self.step_time else 0.0
