"""Places two episodes share, mined for T's training (beyond the paper).

T learns from pairs of one episode (positives) and of two episodes (negatives, d_max). So it
never sees the same place from two passes called near, though that is what it is asked at
every step of a trip: the robot's own view is never a recorded one. In a small place, two
episodes often pass one spot, and "another episode" becomes a sign of "far". Here a site's
training episodes are searched for frames that show one place: each frame's nearest frames
of other episodes in the starting model's embedding space, kept where the two frames share
`train.anchor_matches` agreeing ORB features (the compass's count, `agent.geometry`), as a
SLAM system verifies a loop closure. The trainer draws `train.anchor_batches` of its frame
batches around such an anchor (`learner.pairs.label_all_pairs`). The same search finds
look-alikes: nearest neighbours whose frames share fewer than `train.lookalike_matches`
features, nearly always different places. Each batch then holds `train.lookalike_pairs`
of them, which carry `train.lookalike_share` of the negatives' weight, so that the
negatives T learns from are the views it confuses, not only two random frames of a town
(hard negative mining).

The ORB features come from the site's feature cache (`learner.graphs.EpisodeFeatures`), which
the graph's build shares, so each episode's frames go through ORB once.
"""

from __future__ import annotations

import math
import time

import numpy as np

from configs.schema import VingConfig
from learner.data import EpisodeSet
from learner.pairs import cross_neighbours, split_candidates
from memory.graph import embed_frames

NEIGHBOURS = 4  # candidates per frame, of other episodes
MAX_QUERIES = 3000  # frames searched at most; every `stride`-th frame of each episode
MIN_STRIDE = 3  # frames 0.6 s apart at 5 Hz: neighbours in time show the same place anyway
LOOKALIKES_PER_FRAME = 2  # look-alikes a searched frame joins at most


def candidates(store, config: VingConfig, model, data: EpisodeSet):
    """The searched frames (episode row of `data`, frame), each candidate pair of them
    (rows into those frames, nearest neighbours of two episodes) with its agreeing ORB
    matches, and each searched frame's ORB features: (episode, frame, pairs, count,
    features)."""
    from learner.graphs import EpisodeFeatures, FrameFeatures

    lengths = data.lengths
    stride = max(MIN_STRIDE, math.ceil(lengths.sum() / MAX_QUERIES))
    episode = np.concatenate([np.full(len(range(0, n, stride)), e) for e, n in enumerate(lengths)])
    frame = np.concatenate([np.arange(0, n, stride) for n in lengths])
    emb = np.concatenate(
        [
            embed_frames(model, data.images(episode[k : k + 512], frame[k : k + 512]))
            for k in range(0, len(frame), 512)
        ]
    )
    ff = FrameFeatures(config, tuple(store.image_size), None)
    cache = EpisodeFeatures(store, ff.geo)
    rows = {r["id"]: r for r in store.index.episodes()}
    feats = [cache.get(int(rows[i]["dataset_episode"])) for i in data.ids]
    pairs = cross_neighbours(emb, episode, NEIGHBOURS)

    def matches(a: int, b: int) -> int:
        rel = ff.compass.relative(feats[episode[a]][frame[a]], feats[episode[b]][frame[b]])
        return 0 if rel is None else rel.inliers

    count = np.array([matches(a, b) for a, b in pairs], np.int64)
    features = np.array(
        [
            0 if (f := feats[e][t]) is None else len(f.points)
            for e, t in zip(episode, frame, strict=True)
        ]
    )
    return episode, frame, pairs, count, features


def site_anchors(store, config: VingConfig, model, data: EpisodeSet):
    """Anchors and look-alikes among `data`'s episodes (rows of `data`), and a summary for
    the card."""
    t0 = time.perf_counter()
    need, below = config.train.anchor_matches, config.train.lookalike_matches
    episode, frame, pairs, count, features = candidates(store, config, model, data)
    anchors, alike = split_candidates(
        episode, frame, pairs, count, need or 10**9, below, features, LOOKALIKES_PER_FRAME
    )
    linked = {tuple(sorted((int(a), int(b)))) for a, _, b, _, _ in anchors}
    return (
        anchors,
        alike,
        {
            "matches": need,
            "frames_searched": len(frame),
            "anchors": len(anchors),
            "episode_pairs": len(linked),
            "lookalike_matches": below,
            "lookalikes": len(alike),
            "seconds": round(time.perf_counter() - t0, 1),
        },
    )
