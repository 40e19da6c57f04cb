"""Training data: the frames of a site's saved episodes, split into train and held-out by
episode, read from the frame cache (each video decoded once) and gathered per batch."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from memory.frames import EpisodeFrames, FrameCache
from memory.site import SiteError


class DataError(SiteError):
    """Not enough (or unreadable) experience in a site to train on."""


@dataclass
class EpisodeSet:
    """Episodes as memory-mapped frame arrays, addressed by (episode row, frame)."""

    episodes: list[EpisodeFrames]
    ids: list[int]  # the site's index ids of these episodes
    names: list[str]  # "site:episode" labels, for summaries

    @property
    def lengths(self) -> np.ndarray:
        return np.array([len(e) for e in self.episodes])

    def __len__(self) -> int:
        return len(self.episodes)

    @property
    def frames(self) -> int:
        return int(self.lengths.sum()) if self.episodes else 0

    def images(self, episode: np.ndarray, frame: np.ndarray) -> np.ndarray:
        return np.stack([self.episodes[e].images[t] for e, t in zip(episode, frame, strict=True)])

    def states(self, episode: np.ndarray, frame: np.ndarray) -> np.ndarray:
        return np.stack([self.episodes[e].states[t] for e, t in zip(episode, frame, strict=True)])

    def subset(self, rows) -> EpisodeSet:
        return EpisodeSet(
            [self.episodes[r] for r in rows],
            [self.ids[r] for r in rows],
            [self.names[r] for r in rows],
        )

    def merge(self, other: EpisodeSet) -> EpisodeSet:
        return EpisodeSet(
            self.episodes + other.episodes, self.ids + other.ids, self.names + other.names
        )


def load_episodes(store, size: tuple[int, int], kinds=None, progress=None, keep=None) -> EpisodeSet:
    """Every saved episode of a site at the model's input size (decoding what is not cached);
    only those of `kinds`, and those whose index row `keep(row)` accepts, where given."""
    rows = [
        r
        for r in store.index.episodes()
        if (kinds is None or r["kind"] in kinds) and (keep is None or keep(r))
    ]
    cache = FrameCache(store, size)
    eps, ids, names = [], [], []
    for r in rows:
        try:
            eps.append(cache.get(int(r["dataset_episode"])))
        except (KeyError, OSError, RuntimeError, ValueError) as e:
            raise DataError(f"episode {r['id']} of {store.site.root} cannot be read: {e}") from None
        ids.append(int(r["id"]))
        names.append(f"{store.site.name}:{r['id']}")
        if progress:
            progress(len(eps), len(rows))
    return EpisodeSet(eps, ids, names)


def split(data: EpisodeSet, val_fraction: float, seed: int) -> tuple[EpisodeSet, EpisodeSet]:
    """Hold out whole episodes. Negative mining needs two episodes to train on; with fewer
    than three episodes, or `val_fraction` 0, nothing is held out (metrics are then on
    training episodes)."""
    n = len(data)
    if n == 0:
        raise DataError("no saved episodes to train on")
    if n < 2:
        raise DataError("only 1 episode: negative mining needs at least 2 (collect more)")
    n_val = 0 if n < 3 or val_fraction <= 0 else max(1, int(round(val_fraction * n)))
    order = np.random.default_rng(seed).permutation(n)
    val, train = sorted(order[:n_val]), sorted(order[n_val:])
    return data.subset(train), data.subset(val)


def require_site_data(store) -> None:
    if store.num_episodes() == 0:
        raise SiteError(f"site {store.site.root} has no episodes yet (collect or import some)")
