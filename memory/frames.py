"""Frames for training without decoding video for every sample.

Each episode's video is decoded once (with LeRobot's own decoder), resized to the size the
model wants, and kept as a `.npy` file under `site/cache/frames/`; later reads memory-map
it. Episodes never change once saved, so the cache never goes stale; deleting it is safe.
"""

from __future__ import annotations

import os
import uuid
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from memory.episodes import (
    ACTION_KEY,
    IMAGE_KEY,
    STATE_KEY,
    VIDEO_BACKEND,
    EpisodeStore,
    quiet_lerobot,
)


@dataclass
class EpisodeFrames:
    images: np.ndarray  # T x H x W x 3 uint8 (memory-mapped)
    states: np.ndarray  # T x 3 odometry (x, y, theta)
    actions: np.ndarray  # T x 2 (linear, angular)

    def __len__(self) -> int:
        return len(self.images)


class FrameCache:
    """Decoded, resized frames of a site's episodes, by dataset episode index."""

    def __init__(self, store: EpisodeStore, size: tuple[int, int] | None = None):
        self.store = store
        self.size = tuple(size) if size is not None else tuple(store.image_size)  # (width, height)
        self.dir = store.site.cache / "frames"
        self.dir.mkdir(parents=True, exist_ok=True)
        self.decoded = 0  # episodes decoded by this instance (the rest came from the cache)

    def _paths(self, episode: int) -> tuple[Path, Path]:
        w, h = self.size
        stem = self.dir / f"ep{episode:06d}_{w}x{h}"
        return stem.with_suffix(".npy"), stem.with_suffix(".npz")

    def get(self, episode: int) -> EpisodeFrames:
        img_path, vec_path = self._paths(episode)
        if not (img_path.exists() and vec_path.exists()):
            self._decode(episode)
        vec = np.load(vec_path)
        return EpisodeFrames(np.load(img_path, mmap_mode="r"), vec["states"], vec["actions"])

    def node_image(self, graph, node: int) -> np.ndarray | None:
        """The recorded frame behind graph node `node` (its `dataset_episode` and `frame`),
        at this cache's size; None for a node the graph does not have."""
        d = graph.nodes.get(node)
        if d is None:
            return None
        return np.array(self.get(int(d["dataset_episode"])).images[int(d["frame"])])

    def cached(self, episode: int) -> bool:
        return all(p.exists() for p in self._paths(episode))

    def _decode(self, episode: int) -> None:
        images, states, actions = decode_resized(self.store, episode, self.size)
        img_path, vec_path = self._paths(episode)
        tag = uuid.uuid4().hex
        tmp_img, tmp_vec = img_path.with_name(f".{tag}.npy"), vec_path.with_name(f".{tag}.npz")
        np.save(tmp_img, np.ascontiguousarray(images, np.uint8))
        np.savez(tmp_vec, states=states, actions=actions)
        os.replace(tmp_vec, vec_path)
        os.replace(tmp_img, img_path)
        self.decoded += 1


def decode_resized(store: EpisodeStore, episode: int, size: tuple[int, int], tries: int = 5):
    """One episode's (images at `size` (w, h), states, actions), decoded in memory.

    A writer keeps `memory.keep_versions` dataset versions and removes older ones, so a
    reader slower than that many commits (the learner decoding beside a practice session
    that saves an episode every few seconds) can find the version it started on gone;
    LeRobot then looks for the dataset on the Hugging Face hub. Episodes never change once
    saved, so the read starts again on the current version; a failure on a version that is
    still there is the episode's own, and is raised."""
    for attempt in range(tries):
        root = store.current_root()
        if root is None:
            raise KeyError(f"episode {episode} is not in the dataset (it is empty)")
        try:
            images, states, actions = decode_episode(
                store.repo_id, root, episode, IMAGE_KEY, STATE_KEY, ACTION_KEY
            )
            break
        except Exception:
            if root.exists() or attempt == tries - 1:
                raise
    if images.shape[1:3] != (size[1], size[0]):
        images = np.stack([cv2.resize(im, size, interpolation=cv2.INTER_AREA) for im in images])
    return images, states, actions


def decode_episode(
    repo_id: str,
    root: Path,
    episode: int,
    image_key: str,
    state_key: str,
    action_key: str | None,
    meta=None,
):
    """All frames of one episode of a LeRobot dataset, decoded with LeRobot's own decoder:
    (images T x H x W x 3 uint8, states T x k float32, actions T x m float32 or None)."""
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
    from lerobot.datasets.video_utils import decode_video_frames

    quiet_lerobot()
    meta = meta or LeRobotDatasetMetadata(repo_id, root=root)
    if episode >= meta.total_episodes:
        raise KeyError(f"episode {episode} is not in the dataset ({meta.total_episodes} episodes)")
    ep = meta.episodes[episode]
    cols = ["episode_index", "frame_index", state_key] + ([action_key] if action_key else [])
    data = pd.read_parquet(root / meta.get_data_file_path(episode), columns=cols)
    data = data[data["episode_index"] == episode].sort_values("frame_index")
    start = float(ep[f"videos/{image_key}/from_timestamp"])
    stamps = [start + i / meta.fps for i in data["frame_index"]]
    frames = decode_video_frames(
        root / meta.get_video_file_path(episode, image_key),
        stamps,
        tolerance_s=0.5 / meta.fps,
        backend=VIDEO_BACKEND,
        return_uint8=True,
    )
    images = frames.permute(0, 2, 3, 1).numpy()
    states = np.stack(data[state_key].to_numpy()).astype(np.float32)
    actions = np.stack(data[action_key].to_numpy()).astype(np.float32) if action_key else None
    return images, states, actions
