"""Pair sampling with negative mining (paper Alg. 1), as plain functions over arrays.

Positives D+: (o_i, o_j) from one episode, i <= j, labelled d = min(j - i, d_max).
Negatives D-: o_i and o_j from two different episodes, labelled d_max.
Relative pose labels (P) come from odometry, for positives only.

Two ways to draw a training batch:
- `sample_pairs` draws pairs (early fusion: one encoder pass per pair);
- `sample_frames` draws frames from a few episodes, and `label_all_pairs` labels every
  ordered pair among them (late fusion: one encoder pass per frame serves B^2 pairs; pairs
  across episodes are the negatives).

Beyond the paper (`learner.anchors`), `cross_neighbours` and `split_candidates` find frames
of two episodes that show one place (the embedding's nearest neighbours, verified by the
frames' agreeing ORB matches) and frames that only look alike; a batch drawn around a place
labels the pairs of the two episodes through it as positives (`label_all_pairs`), and
look-alike pairs weigh more among the negatives (`weigh_hard`).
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


def compose_pose(state: np.ndarray, rel: np.ndarray) -> np.ndarray:
    """The inverse of `relative_pose`: poses `rel` (N x 3, or one) given in the frame of
    odometry state `state` (one), in `state`'s own frame."""
    r = np.atleast_2d(np.asarray(rel, float))
    c, s = np.cos(state[2]), np.sin(state[2])
    return np.stack(
        [
            state[0] + c * r[:, 0] - s * r[:, 1],
            state[1] + s * r[:, 0] + c * r[:, 1],
            wrap(state[2] + r[:, 2]),
        ],
        axis=1,
    )


def label_all_pairs(episode: np.ndarray, frame: np.ndarray, d_max: int, anchor=None):
    """Labels of every ordered pair (i, j) of a frame batch.

    Returns (labels, positive, negative, mined), each B x B. Same episode and j >= i:
    positive, labelled min(j - i, d_max). Different episodes: negative, labelled d_max. Same
    episode with j < i is neither (the data says nothing about driving backwards in time).

    `anchor` (episode a, frame s, episode b, frame t) says that frame s of a and frame t of b
    show one place (`learner.anchors`). Then a pair of the two episodes through it is a
    positive too (`mined`, also in `positive`): from frame s - x of a to frame t + y of b is
    the x steps a drove to the place plus the y steps b drove on from it (and the same with
    a and b swapped), labelled min(x + y, d_max). The two episodes' other pairs are neither:
    they pass one place, so "two episodes" no longer means "far".
    """
    same = episode[:, None] == episode[None, :]
    offset = frame[None, :] - frame[:, None]
    positive = same & (offset >= 0)
    negative = ~same
    labels = np.where(positive, np.minimum(offset, d_max), d_max).astype(np.int64)
    mined = np.zeros_like(positive)
    if anchor is not None:
        ea, fa, eb, fb = (int(v) for v in anchor)
        if ea != eb:
            for e1, f1, e2, f2 in ((ea, fa, eb, fb), (eb, fb, ea, fa)):
                before = (episode == e1) & (frame <= f1)  # drove to the place
                after = (episode == e2) & (frame >= f2)  # drove on from it
                pair = before[:, None] & after[None, :]
                steps = (f1 - frame)[:, None] + (frame - f2)[None, :]
                labels = np.where(pair, np.minimum(steps, d_max), labels)
                mined |= pair
            both = np.isin(episode, (ea, eb))
            negative &= ~(both[:, None] & both[None, :])
            positive = positive | mined
    return labels, positive, negative, mined


def spot_turns(episode_states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per frame of one episode's odometry (N x 3): the metres driven and the radians
    turned (both summed, unsigned) since its first frame, for `spot_turn_labels`."""
    st = np.asarray(episode_states, np.float64)
    step = np.hypot(*np.diff(st[:, :2], axis=0).T)
    turn = np.abs(wrap(np.diff(st[:, 2])))
    return np.r_[0.0, np.cumsum(step)], np.r_[0.0, np.cumsum(turn)]


def spot_turn_labels(
    labels, positive, episode, frame, heading, driven, turned, d_max: int, spot_m: float
):
    """Beyond the paper: pairs of one episode where the robot only turned on the spot.

    Where the odometry drove at most `spot_m` between frames i and j, the way from o_i to
    o_j is a turn, and the turn the short way round costs the steps the episode took to
    turn as far, at the rate it turned: (j - i) x |wrap(heading_j - heading_i)| / turned.
    The temporal label says otherwise after a full turn on the spot: there o_i and o_j
    that face 30 deg apart are either 2-3 steps apart or 27, by which way the turn went,
    and T learnt the mean (measured: 15 steps for a view turned 30 deg at the same spot,
    in the same light). Such pairs, later or earlier in time (a turn goes back as well),
    are positives labelled with the smaller count. `heading`, `driven` and `turned` are
    per batch frame: its odometry heading and `spot_turns`' sums at it.

    Returns (labels, positive, spot): `spot` marks the pairs at one spot; the other pairs
    are unchanged."""
    same = episode[:, None] == episode[None, :]
    gap = np.abs(frame[None, :] - frame[:, None])
    moved = np.abs(driven[None, :] - driven[:, None])
    turn = np.abs(turned[None, :] - turned[:, None])
    spot = same & (gap > 0) & (moved <= spot_m) & (turn > 1e-6)
    short = np.abs(wrap(heading[None, :] - heading[:, None]))
    # whole steps, rounded up (a float32 odometry's error of 1e-3 step left out)
    steps = np.ceil(gap * short / np.maximum(turn, 1e-6) - 1e-3).astype(np.int64)
    steps = np.minimum(np.where(positive, np.minimum(labels, steps), steps), d_max)
    return np.where(spot, steps, labels), positive | spot, spot


def weigh_share(w: np.ndarray, within: np.ndarray, part: np.ndarray, share: float) -> np.ndarray:
    """Weights with the pairs `part` of `within` (B x B masks) carrying `share` of the
    weight `within` carries, the rest of `within` the remainder (as `weigh_hard` does for
    look-alikes among the negatives); unchanged where either side is empty."""
    part = part & within
    rest = within & ~part
    total = w[within].sum()
    if share <= 0 or not part.any() or not rest.any() or total <= 0:
        return w
    w = w.copy()
    w[rest] *= (1 - share) * total / w[rest].sum()
    w[part] *= share * total / w[part].sum()
    return w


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


def weigh_hard(w: np.ndarray, negative: np.ndarray, hard: np.ndarray, share: float) -> np.ndarray:
    """Weights with the look-alike pairs `hard` (batch rows (a, b), both orders counted)
    carrying `share` of the negatives' weight, the other negatives the rest."""
    hm = np.zeros_like(negative)
    if len(hard):
        hm[hard[:, 0], hard[:, 1]] = hm[hard[:, 1], hard[:, 0]] = True
    hm &= negative
    rest = negative & ~hm
    total = w[negative].sum()
    if share <= 0 or not hm.any() or not rest.any() or total <= 0:
        return w
    w = w.copy()
    w[rest] = (1 - share) * total / rest.sum()
    w[hm] = share * total / hm.sum()
    return w


def sample_frames(
    lengths: np.ndarray,
    batch: int,
    episodes: int,
    span: int,
    rng: np.random.Generator,
    successors: bool = False,
    around: dict[int, int] | None = None,
):
    """A frame batch for late fusion: `episodes` episodes (at least 2 when there are, so
    that the batch holds negatives), from each a window of `span` frames, frames drawn in
    it. With `successors`, each drawn frame t comes with t + 1 (for TD targets); returns
    (episode, frame, successor) where successor[k] is the batch row of frame t + 1 or -1.
    `around` {episode: frame} puts those episodes in the batch, each window centred on its
    frame (an anchor's two episodes), the rest drawn as usual."""
    lengths = np.asarray(lengths)
    around = dict(around or {})
    k = min(max(episodes, len(around)), len(lengths))
    p = lengths.astype(np.float64).copy()
    p[list(around)] = 0.0
    rest = k - len(around)
    others = (
        rng.choice(len(lengths), size=rest, replace=False, p=p / p.sum())
        if rest > 0 and p.sum() > 0
        else np.array([], int)
    )
    eps = np.concatenate([np.array(list(around), int), others]).astype(int)
    k = len(eps)
    per = np.full(k, batch // k)
    per[: batch - per.sum()] += 1
    ep_out, fr_out = [], []
    for e, m in zip(eps, per, strict=True):
        n = int(lengths[e])
        if int(e) in around:
            start = int(np.clip(around[int(e)] - span // 2, 0, max(0, n - span)))
        else:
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


LOOKALIKE_FEATURES = 100  # ORB features each frame of a look-alike needs (of 400 at most)


def cross_neighbours(emb: np.ndarray, episode: np.ndarray, k: int, chunk: int = 1024):
    """Each row's k nearest rows of other episodes by cosine similarity of `emb`, as
    unordered pairs (a, b), a < b, each once. Chunked, so memory stays at chunk x N."""
    e = np.asarray(emb, np.float32)
    e = e / np.maximum(np.linalg.norm(e, axis=1, keepdims=True), 1e-12)
    episode = np.asarray(episode)
    k = min(k, len(e) - 1)
    out = []
    for lo in range(0, len(e), chunk):
        sim = e[lo : lo + chunk] @ e.T
        sim[episode[lo : lo + chunk, None] == episode[None, :]] = -np.inf
        nn = np.argpartition(-sim, k - 1, axis=1)[:, :k] if k > 0 else np.zeros((len(sim), 0))
        rows = np.repeat(np.arange(lo, lo + len(sim)), nn.shape[1])
        cols = nn.ravel()
        ok = np.isfinite(sim[rows - lo, cols])
        out.append(np.stack([rows[ok], cols[ok]], axis=1))
    pairs = np.concatenate(out) if out else np.zeros((0, 2), int)
    pairs = np.sort(pairs, axis=1)
    return np.unique(pairs, axis=0).astype(np.int64)


def split_candidates(
    episode, frame, pairs, count, need: int, below: int, features=None, per_frame: int = 0
):
    """Candidate pairs (rows a, b of `episode`/`frame`) with `count` agreeing ORB matches,
    as anchors (count >= need: a loop closure verified as in visual SLAM) and look-alikes
    (count < below: hard negatives): two arrays of rows (episode a, frame a, episode b,
    frame b, matches). On the dev site (by the sim's truth), of 8000 candidates by the
    shipped model, 19% lay within 2 m; the 1138 with 60 matches lay a median 0.8 m apart
    and none more than 5 m; the 4592 with fewer than 15 lay more than 5 m apart 95% of the
    time.

    Few matches say "another place" only where both frames have features to match: with
    `features` (per row), a look-alike needs LOOKALIKE_FEATURES in each frame (a blank wall
    matches nothing, anywhere). And with `per_frame`, a frame joins at most that many
    look-alikes (fewest matches first): some views are the nearest neighbours of many (a
    blank wall, one stretch of street), and trained far from all of them T called them far
    from their own next frames too."""
    pairs, count = np.asarray(pairs).reshape(-1, 2), np.asarray(count)

    def rows(keep):
        a, b = pairs[keep, 0], pairs[keep, 1]
        out = np.stack([episode[a], frame[a], episode[b], frame[b], count[keep]], axis=1)
        return out.astype(np.int64).reshape(-1, 5)

    alike = lookalike_mask(pairs, count, below, features, per_frame, len(episode))
    return rows(count >= need), rows(alike)


def lookalike_mask(pairs, count, below: int, features=None, per_frame: int = 0, n=None):
    """Which candidate pairs `split_candidates` takes as look-alikes (its rules), of `n`
    searched rows."""
    pairs, count = np.asarray(pairs).reshape(-1, 2), np.asarray(count)
    alike = count < below
    if features is not None:
        f = np.asarray(features)
        alike &= (f[pairs[:, 0]] >= LOOKALIKE_FEATURES) & (f[pairs[:, 1]] >= LOOKALIKE_FEATURES)
    if per_frame:
        used = np.zeros(n if n is not None else int(pairs.max(initial=-1)) + 1, int)
        for k in np.flatnonzero(alike)[np.argsort(count[alike], kind="stable")]:
            a, b = pairs[k]
            if used[a] < per_frame and used[b] < per_frame:
                used[a] += 1
                used[b] += 1
            else:
                alike[k] = False
    return alike
