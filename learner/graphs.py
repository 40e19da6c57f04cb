"""The graph-rebuild job: embed a site's observations with a checkpoint, build the pruned
graph, publish it under site/graph/<id>/ and record it in the index's `graph_builds`.

Embeddings are cached per checkpoint and episode (site/cache/embeddings/<checkpoint>/), so
a rebuild with the same model only embeds the episodes that arrived since.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
import uuid
from dataclasses import asdict
from pathlib import Path

import numpy as np

from configs.schema import VingConfig
from learner.data import load_episodes
from learner.pairs import compose_pose
from learner.session import open_store
from memory import graph as graph_io
from memory.index import TRIP_KINDS, now
from models import checkpoint as ckpt_io


def current_checkpoint(store, config: VingConfig, spec: str | None = None) -> ckpt_io.Checkpoint:
    """`spec` (a directory, or 'pretrained'), else the site's newest promoted checkpoint,
    else its newest one, else the shipped pretrained model."""
    if spec == "pretrained" or spec is None:
        row = store.index.promoted_model()
        cards = ckpt_io.listing(store.site.checkpoints)
        if spec is None and row:
            return ckpt_io.load(row["path"], expect=config.model, camera=ckpt_io.camera_of(config))
        if spec is None and cards:
            return ckpt_io.load(
                cards[-1]["path"], expect=config.model, camera=ckpt_io.camera_of(config)
            )
        return ckpt_io.load(
            ckpt_io.pretrained_dir() / "urban",
            expect=config.model,
            camera=ckpt_io.camera_of(config),
        )
    return ckpt_io.load(spec, expect=config.model, camera=ckpt_io.camera_of(config))


def embeddings_for(store, ckpt: ckpt_io.Checkpoint, data, ids) -> np.ndarray:
    """One embedding per frame of `data` (an EpisodeSet), cached per checkpoint and episode."""
    d = store.site.cache / "embeddings" / ckpt.id
    d.mkdir(parents=True, exist_ok=True)
    out = []
    for ep, eid in zip(data.episodes, ids, strict=True):
        path = d / f"{eid}.npy"
        if path.exists():
            e = np.load(path)
            if len(e) == len(ep):
                out.append(e)
                continue
        e = graph_io.embed_frames(ckpt.model, ep.images)
        tmp = d / f".{uuid.uuid4().hex}.npy"
        np.save(tmp, e)
        os.replace(tmp, path)
        out.append(e)
    return np.concatenate(out) if out else np.zeros((0, ckpt.config.latent), np.float32)


def in_graph(trips: str):
    """Which episodes the graph is built from (`graph.trips`, beyond the paper, which
    finetunes on all of them and leaves the graph's open): exploration and imports always;
    of the robot's own trips all, those that reached their goal, or none. Finetuning still
    learns from every episode. On the diagnosis (urban 10, 90 trials), eight failed trips
    of 200 steps added to 20 minutes of teleop cut the goals reached from 30 to 18: a lost
    robot's wandering, bumps and spins became nodes that o_t localizes to and routes that
    go nowhere."""
    if trips == "all":
        return None
    return lambda row: (
        row["kind"] not in TRIP_KINDS or (trips == "reached" and row["outcome"] == "reached")
    )


def chained(ids: list, rows: dict, odometry: list) -> dict:
    """`graph.chain_episodes`: episodes that go on from the one just before them in `ids`
    (their index row's `continues`: one drive cut into episodes, as `ving record` and
    `collect.continuous` write it, `agent.collect.went_on_from`) get that one's chain (the
    first episode's id), and their odometry rows (`odometry`, one array per episode,
    changed in place) are put in the chain's frame by `from_last`, the last one's odometry
    where this one's starts. The graph then links them as one episode (along edges, their
    odometry, turns). Returns {episode id: chain id} for the chained."""
    out, frame = {}, {}
    for k, eid in enumerate(ids):
        info = json.loads(rows[eid].get("info") or "{}")
        prev = ids[k - 1] if k else None
        if prev is None or info.get("continues") != prev or "from_last" not in info:
            continue
        base = compose_pose(frame.get(prev, np.zeros(3)), info["from_last"])[0]
        odometry[k][:] = compose_pose(base, odometry[k])
        out[eid], frame[eid] = out.get(prev, prev), base
        out.setdefault(prev, out[eid])
    return out


def rebuild_graph(
    root,
    config: VingConfig,
    checkpoint: str | None = None,
    dense: bool | None = None,
    gate=contextlib.nullcontext,
) -> dict:
    """Build the site's graph with `checkpoint` (default: the promoted one) and publish it;
    `gate()` is entered around publishing (the learner's: it refuses once it stops)."""
    store = open_store(root, config)
    ckpt = current_checkpoint(store, config, checkpoint)
    gc = (
        config.graph
        if dense is None
        else type(config.graph)(**{**asdict(config.graph), "dense": dense})
    )
    t0 = time.perf_counter()
    data = load_episodes(store, (ckpt.config.width, ckpt.config.height), keep=in_graph(gc.trips))
    if len(data) == 0:
        raise graph_io.GraphError(f"site {root} has no episodes to build a graph from")
    emb = embeddings_for(store, ckpt, data, data.ids)
    t1 = time.perf_counter()
    frames = []
    rows = {r["id"]: r for r in store.index.episodes()}
    odometry = [np.asarray(ep.states, float).reshape(-1, 3) for ep in data.episodes]
    chain = chained(data.ids, rows, odometry) if gc.chain_episodes else {}
    for eid, ep in zip(data.ids, data.episodes, strict=True):
        de = int(rows[eid]["dataset_episode"])
        c = {"chain": chain[eid]} if eid in chain else {}
        frames += [{"episode": eid, "dataset_episode": de, "frame": t, **c} for t in range(len(ep))]
    # with nav.geometry, the frames' features verify shortcuts and are saved for the nodes
    feats = FrameFeatures.for_site(store, config, frames) if config.nav.geometry else None
    verify = feats.matches if feats is not None and gc.verify_matches > 0 else None
    odometry = np.concatenate(odometry)
    g = graph_io.build_graph(
        graph_io.Scorer(ckpt.model, emb), emb, frames, gc, verify, odometry=odometry
    )
    lc = config.learner  # experience repairs the graph: edges that failed in practice
    repair = graph_io.apply_failures(
        g, store.index.edge_failures(), lc.fail_penalty, lc.fail_remove, lc.fail_frames
    )
    t2 = time.perf_counter()
    arrays = {} if feats is None else {"features": feats.pack(sorted(g.nodes))}
    t3 = time.perf_counter()
    meta = {
        "checkpoint": ckpt.id,
        "checkpoint_path": str(ckpt.path),
        "config": asdict(gc),
        "observations": len(frames),
        "repair": repair,
        "timing": {
            "embed_s": round(t1 - t0, 2),
            "build_s": round(t2 - t1, 2),
            "features_s": round(t3 - t2, 2),
        },
    }
    st = graph_io.stats(g)
    with gate():
        gid, path = graph_io.save(g, emb, store.site.graphs, meta, arrays)
        store.index.db["graph_builds"].insert(
            {
                "id": gid,
                "created_at": now(),
                "model_id": ckpt.id,
                "path": str(path),
                "nodes": st["nodes"],
                "edges": st["edges"],
                "components": st["components"],
                "info": json.dumps(meta),
            }
        )
    return {"id": gid, "path": path, **st, **meta}


class FrameFeatures:
    """ORB features of observations (agent.geometry), each computed once
    (`geometry.NodeFeatures` on rows): for verifying shortcuts while building, and saved
    with the graph for its nodes, so that the actor never computes them. `image(row)` is
    the observation's frame at camera size (`image_size`); `for_site` reads a site's
    feature cache instead."""

    def __init__(self, config: VingConfig, image_size, image):
        from agent import geometry

        self.geometry = geometry
        self.geo = geometry.make(config, image_size)
        w, h = image_size
        # agreeing matches are the compass's count, whichever bearing the actor uses
        self.compass = geometry.Compass(
            w,
            h,
            config.train.camera_hfov,
            config.nav.geometry_features,
            1,
            config.train.camera_projection,
        )
        self.features = geometry.NodeFeatures(self.geo, image)  # row -> Features

    @classmethod
    def for_site(cls, store, config: VingConfig, frames: list[dict]) -> FrameFeatures:
        """Rows of `frames` (dataset episode, frame) from the site's feature cache
        (`EpisodeFeatures`): ORB runs once per episode, not once per rebuild."""
        out = cls(config, tuple(store.image_size), None)
        cache, episodes = EpisodeFeatures(store, out.geo), {}

        def row_features(row: int):
            f = frames[row]
            de = int(f["dataset_episode"])
            if de not in episodes:
                episodes[de] = cache.get(de)
            return episodes[de][int(f["frame"])]

        out.features = row_features
        return out

    def matches(self, a: int, b: int) -> int:
        rel = self.compass.relative(self.features(a), self.features(b))
        return 0 if rel is None else rel.inliers

    def pack(self, rows) -> dict[str, np.ndarray]:
        return self.geometry.pack(self.geo, [self.features(int(r)) for r in rows])


class EpisodeFeatures:
    """Every frame's ORB features (agent.geometry) of a site's episodes, computed once per
    episode and kept as site/cache/features/<w>x<h>-<n>/ep<episode>.npz (geometry.pack's
    arrays, one row per frame). Episodes never change once saved, so the cache never goes
    stale, and deleting it is safe.

    Why not the frame cache at camera size: 58 KB a frame on disk, 1 GB an hour of robot
    time, kept only to compute these. A frame's features are about 16 KB; the frames are
    decoded in memory (or read from the frame cache where it already holds them)."""

    def __init__(self, store, geo):
        from agent import geometry

        self.store, self.geo, self.geometry = store, geo, geometry
        w, h = geo.size
        self.dir = store.site.cache / "features" / f"{w}x{h}-{geo.orb.getMaxFeatures()}"
        self.computed = 0  # episodes whose features this instance computed

    def path(self, episode: int) -> Path:
        return self.dir / f"ep{episode:06d}.npz"

    def get(self, episode: int) -> list:
        """The episode's frames' Features (None where a frame has too few corners)."""
        path = self.path(episode)
        if path.exists():
            try:
                with np.load(path) as arrays:
                    feats = self.geometry.unpack(self.geo, arrays)
                if feats is not None:
                    return feats
            except (OSError, ValueError, KeyError):  # damaged: computed again below
                pass
        from memory.frames import FrameCache, decode_resized

        size = tuple(self.geo.size)
        frames = FrameCache(self.store, size)
        if frames.cached(episode):
            images = frames.get(episode).images
        else:
            images = decode_resized(self.store, episode, size)[0]
        feats = [self.geo.features(np.asarray(im)) for im in images]
        self.dir.mkdir(parents=True, exist_ok=True)
        tmp = self.dir / f".{uuid.uuid4().hex}.npz"
        np.savez(tmp, **self.geometry.pack(self.geo, feats))
        os.replace(tmp, path)
        self.computed += 1
        return feats


def graph_path(root, spec: str | None = None) -> Path:
    if spec:
        return Path(spec)
    from memory.site import Site

    p = graph_io.latest(Site.open(root).graphs)
    if p is None:
        raise graph_io.GraphError(
            f"site {root} has no graph yet (build one with `ving graph build --site {root}`)"
        )
    return p
