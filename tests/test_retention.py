"""The learner's retention of published graph builds and checkpoints (learner/retention.py)."""

import os
import time
from dataclasses import replace

import networkx as nx
import numpy as np
import pytest
import torch

from configs.schema import load_config
from learner.daemon import Learner, Stopping
from learner.retention import prune
from memory import graph as graph_io
from memory.index import Index, now
from memory.site import Site
from models import checkpoint as ckpt_io
from models.config import ModelConfig
from models.networks import ViNGNet

TINY = ModelConfig("compact", "late", 48, 36, 16, 16, 20, [8, 8, 8, 16])


def test_prune_keeps_the_newest_the_promoted_and_what_kept_graphs_need(tmp_path):
    site = Site.create(tmp_path / "site")
    index = Index(site.index_path)
    ckpts = []
    for k in range(5):  # five checkpoints, a second apart (ids and order are by the second)
        torch.manual_seed(k)
        ckpts.append(ckpt_io.publish(ViNGNet(TINY), site.checkpoints, {"config": {}}))
        (site.cache / "embeddings" / ckpts[-1].id).mkdir(parents=True)
        if k < 4:
            time.sleep(1.05)
    # the oldest is the promoted one; the second oldest built a graph that is still kept
    index.db["models"].insert({"id": ckpts[0].id, "created_at": now(), "promoted": 1})
    g = nx.DiGraph()
    g.add_edge(0, 1, weight=1.0)
    builds = []
    for k in range(4):
        built_with = ckpts[1] if k == 3 else ckpts[4]
        builds.append(
            graph_io.save(
                g, np.zeros((2, 4), np.float32), site.graphs, {"checkpoint": built_with.id}
            )
        )
        if k < 3:
            time.sleep(1.05)
    stale = site.graphs / ".tmp-killed"
    stale.mkdir()
    os.utime(stale, (time.time() - 7200, time.time() - 7200))
    fresh = site.checkpoints / ".tmp-publishing"  # a publish in progress is left alone
    fresh.mkdir()

    gone = prune(site, index, keep_graphs=2, keep_checkpoints=2)
    left = sorted(d.name for d in site.graphs.iterdir())
    assert left == sorted(gid for gid, _ in builds[2:])
    assert sorted(gone["graphs"]) == sorted(gid for gid, _ in builds[:2])
    have = {c["id"] for c in ckpt_io.listing(site.checkpoints)}
    # newest two (3, 4), the promoted (0), the one a kept graph was built with (1)
    assert have == {ckpts[i].id for i in (0, 1, 3, 4)} and gone["checkpoints"] == [ckpts[2].id]
    assert not (site.cache / "embeddings" / ckpts[2].id).exists()
    assert (site.cache / "embeddings" / ckpts[1].id).exists()
    assert gone["temporaries"] == 1 and not stale.exists() and fresh.exists()
    assert graph_io.load(builds[3][1])[2]["checkpoint"] == ckpts[1].id  # still loads
    # 0 keeps everything
    assert prune(site, index, 0, 0) == {"graphs": [], "checkpoints": [], "temporaries": 0}
    assert index.db["models"].count == 1  # history rows stay


def test_a_stopping_learner_cleans_up_last_and_publishes_nothing_after(tmp_path):
    # a job that publishes while the learner stops must not leave builds beyond retention
    # (CI once found 3 graph builds with keep_graphs 2: the process left between a job's
    # publish and its clean-up)
    site = Site.create(tmp_path / "site")
    Index(site.index_path)  # a site is one with an index
    cfg = load_config()
    cfg = replace(cfg, learner=replace(cfg.learner, keep_graphs=2, keep_checkpoints=0))
    learner = Learner(site.root, cfg, say=lambda m: None)
    g = nx.DiGraph()
    g.add_edge(0, 1, weight=1.0)
    for k in range(3):
        with learner.publishing():
            graph_io.save(g, np.zeros((2, 4), np.float32), site.graphs, {"checkpoint": "c"})
        if k < 2:
            time.sleep(1.05)  # build ids order by the second
    assert len(list(site.graphs.iterdir())) == 3
    learner.close()
    assert len(list(site.graphs.iterdir())) == 2
    assert Index(site.index_path).learner()["state"] == "stopped"
    with pytest.raises(Stopping), learner.publishing():
        graph_io.save(g, np.zeros((2, 4), np.float32), site.graphs, {"checkpoint": "c"})
    assert len(list(site.graphs.iterdir())) == 2


def test_failed_trips_do_not_call_for_a_rebuild(tmp_path, monkeypatch):
    """`learner.rebuild_new_frames` counts the frames a build would take: with
    `graph.trips: reached`, a failed trip's frames do not make the graph stale (the build
    itself is stood in for: what is tested is whether the learner calls it)."""
    site = Site.create(tmp_path / "site")
    index = Index(site.index_path)
    index.db["models"].insert({"id": "c1", "created_at": now(), "promoted": 1, "path": "x"})
    g = nx.DiGraph()
    g.add_edge(0, 1, weight=1.0)
    meta = {"checkpoint": "c1", "observations": 600}
    graph_io.save(g, np.zeros((2, 4), np.float32), site.graphs, meta)
    for eid, kind, outcome, steps in (
        (1, "explore", "completed", 600),
        (2, "practice", "stuck", 400),
    ):
        index.db["episodes"].insert(
            {"id": eid, "kind": kind, "outcome": outcome, "steps": steps, "status": "saved"}
        )
    built = []
    monkeypatch.setattr(
        "learner.graphs.rebuild_graph",
        lambda *a, **k: built.append(1) or {"id": "g", "nodes": 2, "edges": 1, "repair": {}},
    )

    def rebuild(trips: str) -> bool:
        cfg = load_config(
            overrides={"learner": {"rebuild_new_frames": 300}, "graph": {"trips": trips}}
        )
        return Learner(site.root, cfg, say=lambda m: None).rebuild()["done"]

    assert not rebuild("reached") and not built
    assert rebuild("all") and len(built) == 1  # as before: the failed trip counted
    index.db["episodes"].update(2, {"outcome": "reached"})  # a trip the graph takes
    assert rebuild("reached") and len(built) == 2
