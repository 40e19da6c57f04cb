"""What the learner keeps of what it has published: the newest graph builds and checkpoints.

The learner publishes a graph every `learner.rebuild_new_frames` of new experience and a
candidate checkpoint every finetune, promoted or not: on the dev site, 5 MB a graph and
6 MB a checkpoint, a few hundred MB an hour of practice. After each job it deletes:
- graph builds beyond the newest `learner.keep_graphs`;
- checkpoints beyond the newest `learner.keep_checkpoints`, except the promoted one and
  every checkpoint a kept graph was built with (an actor loads a graph with its own
  checkpoint: the nodes' embeddings are that model's); and their embedding caches;
- temporary directories that a killed publisher left (`.tmp-*`, older than an hour).
It runs once more when the learner starts (what a killed one left) and when it stops, after
which a job still running publishes nothing (learner/daemon.py: `Learner.close`).

An actor reads the newest graph at an episode boundary, loading it whole, so a build
`keep_graphs` generations old is not being read. The index keeps its rows (history): a
row whose files are gone says so when loaded. 0 keeps everything.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

from memory.index import Index
from memory.site import Site
from models import checkpoint as ckpt_io

STALE_TMP_S = 3600.0  # a publish takes seconds; an hour-old temporary is a killed one's


def _remove(path: Path) -> bool:
    shutil.rmtree(path, ignore_errors=True)
    return not path.exists()


def _stale_temporaries(root: Path) -> list[Path]:
    if not root.is_dir():
        return []
    cutoff = time.time() - STALE_TMP_S
    return [
        d
        for d in root.iterdir()
        if d.is_dir() and d.name.startswith(".tmp-") and d.stat().st_mtime < cutoff
    ]


def prune(site: Site, index: Index, keep_graphs: int, keep_checkpoints: int) -> dict:
    """Delete what the learner no longer needs (module docstring); returns what went."""
    out = {"graphs": [], "checkpoints": [], "temporaries": 0}
    graphs = []
    if site.graphs.is_dir():  # build ids start with their time: by name is oldest first
        graphs = sorted(
            d
            for d in site.graphs.iterdir()
            if d.is_dir() and not d.name.startswith(".") and (d / "meta.json").is_file()
        )
    kept = graphs[-keep_graphs:] if keep_graphs > 0 else graphs
    for d in graphs:
        if d not in kept and _remove(d):
            out["graphs"].append(d.name)
    if keep_checkpoints > 0:
        cards = ckpt_io.listing(site.checkpoints)  # oldest first
        needed = {c["id"] for c in cards[-keep_checkpoints:]}
        row = index.promoted_model()
        if row is not None:
            needed.add(row["id"])
        for d in kept:
            try:
                needed.add(json.loads((d / "meta.json").read_text())["checkpoint"])
            except (OSError, ValueError, KeyError):
                continue
        for c in cards:
            if c["id"] not in needed and _remove(Path(c["path"])):
                out["checkpoints"].append(c["id"])
                shutil.rmtree(site.cache / "embeddings" / c["id"], ignore_errors=True)
    for root in (site.graphs, site.checkpoints):
        for d in _stale_temporaries(root):
            out["temporaries"] += int(_remove(d))
    return out
