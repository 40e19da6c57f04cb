"""Every frame the robot sees, as a LeRobot v3 dataset that survives being killed.

LeRobot writes parquet footers and episode metadata only at `finalize()`, rewrites
`meta/info.json`, `stats.json` and `tasks.parquet` in place, and appends videos by
concatenation: a process killed mid-write can leave a dataset LeRobot cannot open. So the
store never writes into the dataset that readers see. Each saved episode makes a new
version of the dataset directory:

1. under the site's write lock, hard-link the current version into `.dataset/vNNNNNN`
   (data, videos and episode metadata are immutable once written; the small mutable `meta`
   files are copied, never linked);
2. `LeRobotDataset.resume` on that copy, `add_frame` each frame, `save_episode`, `finalize`
   (LeRobot starts new data, video and metadata files on resume, so old files stay intact);
3. index row `committing`, swap the `dataset` link to the new version (an atomic rename),
   index row `saved`.

A kill at any point leaves `dataset` pointing at a complete, finalized dataset that
`LeRobotDataset` opens as is; the next writer deletes the unfinished version and settles
`committing` rows by whether the link reached their version. Frames are buffered in memory
until the episode is saved, so the lock is held for seconds, and several robots can feed one
site.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import re
import shutil
import signal
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from memory.index import EPISODE_KINDS, Index, now
from memory.site import Site, SiteError

IMAGE_KEY = "observation.images.front"
STATE_KEY = "observation.state"
ACTION_KEY = "action"
_VERSION = re.compile(r"^v(\d{6})$")
VIDEO_BACKEND = "pyav"  # torchcodec needs system FFmpeg libraries; PyAV ships its own


@dataclass
class MemoryConfig:
    vcodec: str  # codec for the camera video (LeRobot's RGBEncoderConfig.vcodec)
    crf: int  # video quality (lower is better and bigger)
    keep_versions: int  # dataset versions kept for readers that opened an older one


def features(width: int, height: int) -> dict:
    return {
        IMAGE_KEY: {
            "dtype": "video",
            "shape": (height, width, 3),
            "names": ["height", "width", "channels"],
        },
        STATE_KEY: {"dtype": "float32", "shape": (3,), "names": ["x", "y", "theta"]},
        ACTION_KEY: {"dtype": "float32", "shape": (2,), "names": ["linear", "angular"]},
    }


def quiet_lerobot() -> None:
    """Silence what LeRobot's writers print per episode: a `datasets` progress bar per
    parquet write and SVT-AV1's banner per video, noise beside a control loop's progress."""
    import datasets

    datasets.disable_progress_bars()
    os.environ.setdefault("SVT_LOG", "1")


def _fault(point: str) -> None:
    """Crash-test hook: VING_CRASH_AT=<point>[:<n>] kills this process at the n-th pass
    through <point> (default first), as SIGKILL would at an unlucky moment."""
    spec = os.environ.get("VING_CRASH_AT")
    if not spec:
        return
    name, _, count = spec.partition(":")
    if name != point:
        return
    passes = _fault.passes.get(point, 0) + 1  # type: ignore[attr-defined]
    _fault.passes[point] = passes  # type: ignore[attr-defined]
    if passes >= int(count or 1):
        os.kill(os.getpid(), signal.SIGKILL)


_fault.passes = {}  # type: ignore[attr-defined]


class Episode:
    """An episode being recorded: frames are kept until `save()` or `discard()`."""

    def __init__(self, store: EpisodeStore, kind: str, meta: dict):
        self.store, self.kind, self.meta = store, kind, meta
        self.images: list[np.ndarray] = []
        self.states: list[np.ndarray] = []
        self.actions: list[np.ndarray] = []
        self.started_at = now()
        self.closed = False

    def __len__(self) -> int:
        return len(self.images)

    def add(self, image: np.ndarray, state, action) -> None:
        if self.closed:
            raise RuntimeError("episode already saved or discarded")
        h, w = self.store.image_size[1], self.store.image_size[0]
        if image.shape != (h, w, 3) or image.dtype != np.uint8:
            raise ValueError(f"image must be {h}x{w}x3 uint8, got {image.shape} {image.dtype}")
        self.images.append(image.copy())
        self.states.append(np.asarray(state, np.float32).reshape(3))
        self.actions.append(np.asarray(action, np.float32).reshape(2))

    def save(self, **row) -> int:
        """Commit the episode to the dataset and the index; returns its index id."""
        if self.closed:
            raise RuntimeError("episode already saved or discarded")
        if not self.images:
            raise ValueError("an episode needs at least one frame")
        self.closed = True
        return self.store._commit(self, row)

    def discard(self) -> None:
        self.closed = True
        self.images.clear()


class EpisodeStore:
    """A site's dataset of episodes, in LeRobot format, written crash-safely."""

    def __init__(
        self,
        site: Site,
        index: Index,
        config: MemoryConfig,
        image_size: tuple[int, int],
        fps: float,
        robot_type: str = "ving_jackal",
    ):
        self.site, self.index, self.config = site, index, config
        self.image_size = tuple(image_size)  # (width, height)
        self.fps = fps
        self.robot_type = robot_type
        self.repo_id = f"ving/{re.sub(r'[^A-Za-z0-9_.-]', '_', site.name) or 'site'}"
        self.site.versions.mkdir(parents=True, exist_ok=True)
        info = self.dataset_info()
        if info is not None:
            shape = tuple(info["features"][IMAGE_KEY]["shape"])
            if shape != (self.image_size[1], self.image_size[0], 3):
                raise SiteError(
                    f"site {site.root} records {shape[1]}x{shape[0]} images; this robot's camera gives {self.image_size[0]}x{self.image_size[1]}"
                )
            if abs(float(info["fps"]) - fps) > 1e-6:
                raise SiteError(
                    f"site {site.root} records at {info['fps']} frames/s; this robot runs at {fps}"
                )

    @classmethod
    def open(cls, site: Site, index: Index, config: MemoryConfig) -> EpisodeStore:
        """A site's store with the camera size and rate its site row records (for readers)."""
        row = index.site()
        if row is None or not row.get("image_width"):
            raise SiteError(f"site {site.root} has no episodes yet (collect or import some)")
        return cls(
            site,
            index,
            config,
            (int(row["image_width"]), int(row["image_height"])),
            float(row["fps"]),
        )

    # episodes ---------------------------------------------------------------------------
    def begin(self, kind: str, **meta) -> Episode:
        if kind not in EPISODE_KINDS:
            raise ValueError(f"unknown episode kind '{kind}' (one of {', '.join(EPISODE_KINDS)})")
        return Episode(self, kind, meta)

    # versions ---------------------------------------------------------------------------
    def current_version(self) -> int | None:
        link = self.site.dataset
        if not link.is_symlink():
            return None
        m = _VERSION.match(Path(os.readlink(link)).name)
        return int(m.group(1)) if m else None

    def current_root(self) -> Path | None:
        v = self.current_version()
        return None if v is None else self.site.versions / f"v{v:06d}"

    def dataset_info(self) -> dict | None:
        root = self.current_root()
        if root is None:
            return None
        return json.loads((root / "meta" / "info.json").read_text())

    def num_episodes(self) -> int:
        info = self.dataset_info()
        return 0 if info is None else int(info["total_episodes"])

    @contextlib.contextmanager
    def _lock(self):
        with open(self.site.versions / "lock", "a+") as f:
            fcntl.flock(f, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(f, fcntl.LOCK_UN)

    def recover(self) -> dict:
        """Settle what a killed writer left: returns counts of what was fixed."""
        with self._lock():
            return self._recover_locked()

    def _recover_locked(self) -> dict:
        cur = self.current_version()
        fixed = {"confirmed": 0, "dropped": 0, "removed_versions": 0}
        for row in self.index.episodes(status="committing"):
            if (
                cur is not None
                and row["dataset_version"] is not None
                and row["dataset_version"] <= cur
            ):
                self.index.update_episode(row["id"], status="saved")
                fixed["confirmed"] += 1
            else:
                self.index.delete_episode(row["id"])
                fixed["dropped"] += 1
        for d in self.site.versions.iterdir():
            m = _VERSION.match(d.name)
            if m and (cur is None or int(m.group(1)) > cur):
                shutil.rmtree(d, ignore_errors=True)
                fixed["removed_versions"] += 1
        tmp_link = self.site.root / ".dataset.link-tmp"
        if tmp_link.is_symlink():
            tmp_link.unlink()
        return fixed

    def _clone(self, src: Path, dst: Path) -> None:
        def copy(s, d):
            rel = Path(s).relative_to(src).parts
            if rel[0] == "meta" and (len(rel) < 2 or rel[1] != "episodes"):
                shutil.copy2(s, d)  # rewritten in place by LeRobot: a real copy
            else:
                os.link(s, d)  # immutable once written: share it

        shutil.copytree(src, dst, copy_function=copy)

    def _swap(self, version: int) -> None:
        tmp_link = self.site.root / ".dataset.link-tmp"
        if tmp_link.is_symlink() or tmp_link.exists():
            tmp_link.unlink()
        os.symlink(Path(".dataset") / f"v{version:06d}", tmp_link)
        os.replace(tmp_link, self.site.dataset)
        fd = os.open(self.site.root, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)

    def _prune(self, cur: int) -> None:
        for d in self.site.versions.iterdir():
            m = _VERSION.match(d.name)
            if m and int(m.group(1)) <= cur - self.config.keep_versions:
                shutil.rmtree(d, ignore_errors=True)

    def _encoder(self):
        from lerobot.configs import RGBEncoderConfig

        return RGBEncoderConfig(vcodec=self.config.vcodec, crf=self.config.crf)

    def _commit(self, ep: Episode, row: dict) -> int:
        import datasets
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        datasets.disable_progress_bars()  # one bar per parquet write is noise in a control loop
        os.environ.setdefault(
            "SVT_LOG", "1"
        )  # SVT-AV1 prints its banner at every episode otherwise

        with self._lock():
            self._recover_locked()
            cur = self.current_version()
            new = 0 if cur is None else cur + 1
            root = self.site.versions / f"v{new:06d}"
            if cur is None:
                ds = LeRobotDataset.create(
                    self.repo_id,
                    fps=int(round(self.fps)),
                    features=features(*self.image_size),
                    root=root,
                    robot_type=self.robot_type,
                    use_videos=True,
                    rgb_encoder=self._encoder(),
                    video_backend=VIDEO_BACKEND,
                )
            else:
                self._clone(self.site.versions / f"v{cur:06d}", root)
                ds = LeRobotDataset.resume(
                    self.repo_id,
                    root=root,
                    rgb_encoder=self._encoder(),
                    video_backend=VIDEO_BACKEND,
                )
            for k, (img, st, ac) in enumerate(zip(ep.images, ep.states, ep.actions, strict=True)):
                ds.add_frame({IMAGE_KEY: img, STATE_KEY: st, ACTION_KEY: ac, "task": ep.kind})
                if k == len(ep.images) // 2:
                    _fault("mid_add")
            _fault("before_save")
            quiet_lerobot()  # LeRobot's metadata loader re-enables the bars on its way out
            ds.save_episode()
            _fault("before_finalize")
            ds.finalize()
            dataset_episode = int(ds.meta.total_episodes) - 1
            record = {
                "kind": ep.kind,
                "started_at": ep.started_at,
                "ended_at": now(),
                "steps": len(ep.images),
                "duration_s": len(ep.images) / self.fps,
                **ep.meta,
                **row,
                "status": "committing",
                "dataset_episode": dataset_episode,
                "dataset_version": new,
            }
            episode_id = self.index.add_episode(record)
            _fault("before_swap")
            self._swap(new)
            _fault("after_swap")
            self.index.update_episode(episode_id, status="saved")
            self._prune(new)
            ep.images.clear()
            return episode_id

    # reading ----------------------------------------------------------------------------
    def dataset(self, episodes: list[int] | None = None):
        """The current dataset, read-only, through LeRobot's own class."""
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        quiet_lerobot()
        root = self.current_root()
        if root is None:
            raise SiteError(f"site {self.site.root} has no episodes yet")
        return LeRobotDataset(
            self.repo_id, root=root, episodes=episodes, video_backend=VIDEO_BACKEND
        )
