"""Bring existing trajectories into a site's memory (the paper trains on prior data).

Formats:
  gnm      GNM/ViNT folders: <traj>/<i>.jpg and <traj>/traj_data.pkl with "position"
           (T x 2, metres) and "yaw" (T, radians)
  kitti    a folder of images with a KITTI-odometry poses.txt (one 3x4 [R|t] per line,
           camera frame: x right, y down, z forward); images in the folder, image_2/ or image_0/
  lerobot  an existing LeRobot dataset directory with a camera and an (x, y, theta) state

Trajectories are resampled to the site's frame rate, images of any size (grayscale too)
resized to the site's camera size, actions recovered from odometry, and long trajectories
cut into episodes of at most `max_steps`. Each episode is saved as kind `import`; a broken
file stops the import with the episodes before it kept.
"""

from __future__ import annotations

import math
import pickle
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from memory.episodes import EpisodeStore
from memory.site import SiteError

FORMATS = ("gnm", "kitti", "lerobot")
DEFAULT_FPS = {"gnm": 4.0, "kitti": 10.0}  # GNM's datasets are mostly 4 Hz; KITTI is 10 Hz
_IMAGE_EXT = (".jpg", ".jpeg", ".png", ".bmp")


class ImportDataError(SiteError):
    """Data that cannot be imported, with where and why."""


@dataclass
class Trajectory:
    name: str
    frames: list  # image paths, or arrays (H x W x C uint8)
    states: np.ndarray  # T x 3: x, y, yaw (m, rad), any fixed frame
    fps: float


def _numbered(files: list[Path]) -> list[Path]:
    def key(p: Path):
        m = re.findall(r"\d+", p.stem)
        return (int(m[-1]) if m else -1, p.name)

    return sorted(files, key=key)


def read_gnm(root: Path, fps: float) -> Iterator[Trajectory]:
    dirs = (
        sorted(d for d in root.iterdir() if (d / "traj_data.pkl").is_file())
        if root.is_dir()
        else []
    )
    if (root / "traj_data.pkl").is_file():
        dirs = [root]
    if not dirs:
        raise ImportDataError(f"{root}: no GNM trajectories (folders with traj_data.pkl)")
    for d in dirs:
        try:
            with open(d / "traj_data.pkl", "rb") as f:
                data = pickle.load(f)
            pos = np.asarray(data["position"], np.float64)[:, :2]
            yaw = np.asarray(data["yaw"], np.float64).reshape(-1)
        except (OSError, pickle.UnpicklingError, KeyError, EOFError, ValueError, TypeError) as e:
            raise ImportDataError(
                f"{d / 'traj_data.pkl'}: not a GNM trajectory file ({type(e).__name__}: {e})"
            ) from None
        images = _numbered([p for p in d.iterdir() if p.suffix.lower() in _IMAGE_EXT])
        n = min(len(images), len(pos), len(yaw))
        if n < 2:
            raise ImportDataError(f"{d}: fewer than 2 frames with positions")
        yield Trajectory(d.name, images[:n], np.column_stack([pos[:n], yaw[:n]]), fps)


def read_kitti(root: Path, fps: float) -> Iterator[Trajectory]:
    poses_path = root / "poses.txt"
    if not poses_path.is_file():
        raise ImportDataError(f"{root}: no poses.txt")
    try:
        rows = np.loadtxt(poses_path, dtype=np.float64, ndmin=2)
    except ValueError as e:
        raise ImportDataError(f"{poses_path}: not KITTI poses ({e})") from None
    if rows.shape[1] != 12:
        raise ImportDataError(
            f"{poses_path}: expected 12 numbers per line (a 3x4 matrix), got {rows.shape[1]}"
        )
    image_dir = next((root / s for s in ("image_2", "image_0") if (root / s).is_dir()), root)
    images = _numbered([p for p in image_dir.iterdir() if p.suffix.lower() in _IMAGE_EXT])
    n = min(len(images), len(rows))
    if n < 2:
        raise ImportDataError(f"{root}: fewer than 2 images with poses")
    m = rows[:n].reshape(n, 3, 4)
    # camera frame (x right, y down, z forward) to a ground robot's (x forward, y left)
    x, y = m[:, 2, 3], -m[:, 0, 3]
    yaw = np.arctan2(-m[:, 0, 2], m[:, 2, 2])
    yield Trajectory(root.name, images[:n], np.column_stack([x, y, yaw]), fps)


def read_lerobot(
    root: Path,
    fps: float | None,
    image_key: str | None = None,
    state_key: str = "observation.state",
) -> Iterator[Trajectory]:
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata

    from memory.frames import decode_episode

    if not (root / "meta" / "info.json").is_file():
        raise ImportDataError(f"{root}: not a LeRobot dataset (no meta/info.json)")
    try:
        meta = LeRobotDatasetMetadata("import/source", root=root)
    except Exception as e:  # LeRobot raises many types for a broken dataset
        raise ImportDataError(
            f"{root}: unreadable LeRobot dataset ({type(e).__name__}: {e})"
        ) from None
    keys = meta.video_keys
    key = image_key or (keys[0] if keys else None)
    if key is None or key not in keys:
        raise ImportDataError(f"{root}: no video camera to import (video keys: {keys})")
    feat = meta.features.get(state_key)
    if feat is None or feat["shape"][0] < 3:
        raise ImportDataError(f"{root}: no odometry state '{state_key}' with x, y, theta")
    for ep in range(meta.total_episodes):
        images, states, _ = decode_episode(
            "import/source", root, ep, key, state_key, None, meta=meta
        )
        yield Trajectory(
            f"episode {ep}", list(images), states[:, :3].astype(np.float64), fps or float(meta.fps)
        )


def _load_image(frame, size: tuple[int, int]) -> np.ndarray:
    if isinstance(frame, Path):
        img = cv2.imread(str(frame), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise ImportDataError(f"{frame}: missing or not a readable image")
        if img.ndim == 3 and img.shape[2] == 4:
            img = cv2.cvtColor(img, cv2.COLOR_BGRA2RGB)
        elif img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    else:
        img = np.asarray(frame)
    if img.dtype != np.uint8:
        img = cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    if img.ndim == 2 or img.shape[2] == 1:
        img = cv2.cvtColor(img.reshape(img.shape[0], img.shape[1]), cv2.COLOR_GRAY2RGB)
    if (img.shape[1], img.shape[0]) != size:
        img = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(img)


def resample(n: int, fps_from: float, fps_to: float) -> np.ndarray:
    """Indices of the source frames nearest to each tick of the target rate. A slower
    source repeats frames: T counts steps at the site's rate, so time must stay true."""
    duration = (n - 1) / fps_from
    ticks = np.arange(0.0, duration + 1e-9, 1.0 / fps_to)
    return np.minimum(np.round(ticks * fps_from).astype(int), n - 1)


def states_at_ticks(states: np.ndarray, fps_from: float, fps_to: float) -> np.ndarray:
    """Poses at each tick of the target rate, interpolated (yaw unwrapped first)."""
    n = len(states)
    src = np.arange(n) / fps_from
    ticks = np.arange(0.0, (n - 1) / fps_from + 1e-9, 1.0 / fps_to)
    yaw = np.unwrap(states[:, 2])
    out = np.column_stack(
        [
            np.interp(ticks, src, states[:, 0]),
            np.interp(ticks, src, states[:, 1]),
            np.interp(ticks, src, yaw),
        ]
    )
    out[:, 2] = (out[:, 2] + math.pi) % (2 * math.pi) - math.pi
    return out


def actions_from_odometry(states: np.ndarray, fps: float) -> np.ndarray:
    """(linear, angular) velocities that take each state to the next, in the robot frame."""
    d = np.diff(states[:, :2], axis=0)
    c, s = np.cos(states[:-1, 2]), np.sin(states[:-1, 2])
    forward = c * d[:, 0] + s * d[:, 1]
    turn = (np.diff(states[:, 2]) + math.pi) % (2 * math.pi) - math.pi
    acts = np.column_stack([forward * fps, turn * fps])
    return np.vstack([acts, acts[-1:]]) if len(acts) else np.zeros((len(states), 2))


def import_trajectories(
    store: EpisodeStore, trajectories, source: str, max_steps: int, progress=None
) -> list[int]:
    ids = []
    for traj in trajectories:
        keep = resample(len(traj.frames), traj.fps, store.fps)
        states = states_at_ticks(traj.states, traj.fps, store.fps)
        actions = actions_from_odometry(states, store.fps)
        for a in range(0, len(keep), max_steps):
            b = min(len(keep), a + max_steps)
            if b - a < 2:
                continue
            ep = store.begin("import", driver=f"import:{source}", info={"source": traj.name})
            for k in range(a, b):
                ep.add(_load_image(traj.frames[keep[k]], store.image_size), states[k], actions[k])
            path = float(np.sum(np.linalg.norm(np.diff(states[a:b, :2], axis=0), axis=1)))
            ids.append(ep.save(path_length=round(path, 2), collisions=0, outcome="imported"))
            if progress:
                progress(len(ids))
    return ids


def read(fmt: str, path: str | Path, fps: float | None) -> Iterator[Trajectory]:
    root = Path(path)
    if not root.exists():
        raise ImportDataError(f"{root}: no such file or directory")
    if fmt == "gnm":
        return read_gnm(root, fps or DEFAULT_FPS["gnm"])
    if fmt == "kitti":
        return read_kitti(root, fps or DEFAULT_FPS["kitti"])
    if fmt == "lerobot":
        return read_lerobot(root, fps)
    raise ImportDataError(f"unknown format '{fmt}' (one of {', '.join(FORMATS)})")
