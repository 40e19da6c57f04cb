"""The site: one directory per place the robot works in, shared by actor and learner.

site/
  dataset/            LeRobot dataset v3 (a link to the newest committed version)
  .dataset/           committed versions of the dataset and the write lock
  index.db            SQLite (WAL): sites, episodes, goals, missions, models, graph builds
  checkpoints/<id>/   published T+P weights, never edited (the learner deletes old ones)
  graph/<id>/         published graphs (the learner keeps the newest few)
  recordings/<ep>.rrd Rerun recording of each episode
  cache/              frames decoded once for training, embeddings, ORB features (safe to delete)
"""

from __future__ import annotations

import os
import uuid
from dataclasses import dataclass
from pathlib import Path


class SiteError(Exception):
    """A problem with a site that the user can fix (missing, not writable, ...)."""


@dataclass(frozen=True)
class Site:
    root: Path

    @property
    def dataset(self) -> Path:
        return self.root / "dataset"

    @property
    def versions(self) -> Path:
        return self.root / ".dataset"

    @property
    def index_path(self) -> Path:
        return self.root / "index.db"

    @property
    def checkpoints(self) -> Path:
        return self.root / "checkpoints"

    @property
    def graphs(self) -> Path:
        return self.root / "graph"

    @property
    def recordings(self) -> Path:
        return self.root / "recordings"

    @property
    def cache(self) -> Path:
        return self.root / "cache"

    @property
    def name(self) -> str:
        return self.root.resolve().name

    def exists(self) -> bool:
        return self.index_path.is_file()

    @classmethod
    def create(cls, root: str | Path) -> Site:
        """Open a site for writing, making its directories if needed."""
        site = cls(Path(root))
        try:
            for d in (
                site.root,
                site.versions,
                site.checkpoints,
                site.graphs,
                site.recordings,
                site.cache,
            ):
                d.mkdir(parents=True, exist_ok=True)
            probe = site.root / f".write-test-{uuid.uuid4().hex}"
            probe.write_bytes(b"")
            probe.unlink()
        except OSError as e:
            raise SiteError(f"cannot write site directory {root}: {e.strerror or e}") from None
        return site

    @classmethod
    def open(cls, root: str | Path) -> Site:
        """An existing site, or SiteError saying there is none."""
        site = cls(Path(root))
        if not site.root.is_dir():
            raise SiteError(f"no site at {root} (create one with `ving collect --site {root} ...`)")
        if not site.exists():
            raise SiteError(f"{root} is not a ving site (no index.db)")
        return site

    def writable(self) -> bool:
        return os.access(self.root, os.W_OK)
