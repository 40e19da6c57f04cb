"""One training run on a site: load its episodes, train T and P, evaluate on held-out
episodes, publish a checkpoint and record it in the index's `models` table."""

from __future__ import annotations

import contextlib
import json
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from configs.schema import VingConfig
from learner.data import DataError, EpisodeSet, load_episodes, split
from learner.metrics import offline_metrics
from learner.train import Trainer
from memory.episodes import EpisodeStore
from memory.index import Index, now
from memory.site import Site
from models import checkpoint as ckpt_io
from models.networks import ViNGNet


def open_store(root, config: VingConfig) -> EpisodeStore:
    site = Site.open(root)
    return EpisodeStore.open(site, Index(site.index_path), config.memory)


def initial_model(config: VingConfig, start: str | None) -> tuple[ViNGNet, str | None]:
    """A fresh model, or the weights of `start` (a checkpoint directory or 'pretrained')."""
    if start is None:
        torch.manual_seed(config.train.seed)
        return ViNGNet(config.model), None
    path = ckpt_io.pretrained_dir() / "urban" if start == "pretrained" else Path(start)
    # any camera's model may start a finetune: that is how a model meets a new robot's camera
    c = ckpt_io.load(path, expect=config.model)
    return c.model, c.id


def train_site(
    root,
    config: VingConfig,
    steps: int,
    start: str | None = None,
    progress: bool = True,
    log=None,
    extra: EpisodeSet | None = None,
    decision: str = "trained",
    gate=contextlib.nullcontext,
    relabel=None,
) -> ckpt_io.Checkpoint:
    """Train from `start` on the site's episodes (whole episodes held out for metrics), with
    `extra` episodes (another site's: the source place) mixed into training only. `gate()`
    is entered around publishing (the learner's: it refuses once the learner stops).
    `relabel(train)`, given the training episodes, returns the Trainer's per-batch relabel
    hook (a benchmark's; its `note` attribute goes into the card as "relabel")."""
    tc = config.train
    if tc.threads:
        torch.set_num_threads(tc.threads)
    store = open_store(root, config)
    size = (config.model.width, config.model.height)
    bar = tqdm(desc="decode episodes", unit="ep", disable=not progress, leave=False)
    data = load_episodes(
        store, size, progress=lambda k, n: (setattr(bar, "total", n), bar.update(1))
    )
    bar.close()
    train, held_out = split(data, tc.val_fraction, tc.seed)
    site_train = train
    if extra is not None and len(extra):
        train = train.merge(extra)
    if tc.negative_ratio > 0 and len(train) < 2:
        raise DataError("negative mining needs at least 2 training episodes")
    model, parent = initial_model(config, start)
    anchors, alike, mined = None, None, None
    mining = tc.anchor_matches or tc.lookalike_matches
    if mining and config.model.fusion == "late" and len(site_train) > 1:
        from learner.anchors import site_anchors

        # rows of site_train are rows of train: another site's episodes come after them
        anchors, alike, mined = site_anchors(store, config, model, site_train)
    trainer = Trainer(
        model,
        train,
        tc,
        anchors=anchors,
        lookalikes=alike,
        relabel=None if relabel is None else relabel(train),
    )

    def evaluate() -> dict:  # on held-out episodes (or training ones when too few to hold out)
        data = held_out if len(held_out) else train
        rng = np.random.default_rng(tc.seed + 1)
        return offline_metrics(
            model, data, rng, tc.eval_pairs, others=train, pose_range=tc.pose_range
        )

    t0 = time.perf_counter()
    bar = tqdm(
        total=steps,
        desc=f"train {config.model.describe()}",
        unit="step",
        disable=not progress,
        leave=False,
    )
    history = []
    for k in range(steps):
        out = trainer.step()
        bar.update(1)
        if k % 10 == 0:
            bar.set_postfix(
                loss=f"{out['loss']:.3f}", T=f"{out['t_loss']:.3f}", P=f"{out['p_loss']:.3f}"
            )
            history.append({"step": k, **out})
        if tc.eval_every and (k + 1) % tc.eval_every == 0 and k + 1 < steps:
            m = evaluate()
            history.append({"step": k + 1, **{f"eval_{n}": round(v, 4) for n, v in m.items()}})
            if log:
                log(k + 1, m)
    bar.close()
    trainer.close()
    wall = time.perf_counter() - t0
    metrics = evaluate()
    card = {
        "parent": parent,
        "steps": steps,
        "train": asdict(tc),
        "data": {
            "site": str(Path(root).resolve()),
            "train_episodes": site_train.ids,
            "extra_episodes": len(train) - len(site_train),
            "extra_frames": train.frames - site_train.frames,
            "held_out_episodes": held_out.ids,
            "train_frames": train.frames,
            "held_out_frames": held_out.frames,
            "metrics_on": "held-out episodes"
            if len(held_out)
            else "training episodes (too few to hold out)",
        },
        "metrics": metrics,
        "anchors": mined,
        "relabel": None if relabel is None else getattr(relabel, "note", "custom"),
        "timing": {
            "wall_s": round(wall, 1),
            "steps_per_s": round(steps / wall, 3) if wall else None,
            "data_share": round(trainer.data_share, 4),
        },
        "history": [h for h in history if "eval_bin_acc" in h] + history[-10:],
    }
    with gate():
        ckpt = ckpt_io.publish(model, store.site.checkpoints, card)
        store.index.db["models"].insert(
            {
                "id": ckpt.id,
                "created_at": now(),
                "parent": parent,
                "path": str(ckpt.path),
                "config": json.dumps(asdict(config.model)),
                "metrics": json.dumps(metrics),
                "promoted": 0,
                "decision": decision,
            },
            replace=True,
        )
    return ckpt
