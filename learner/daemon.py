"""The background learner: finetune T and P on new experience, promote sound checkpoints,
rebuild the graph. `ving learner --site DIR` runs it alone; `ving practice` starts and
supervises one.

Two APScheduler jobs on one worker thread, every `learner.check_s` seconds, one instance of
each at a time and missed runs coalesced:
- finetune: when `min_new_frames` frames arrived since the last training, train
  `finetune_steps` steps from the promoted checkpoint (mode finetune: the paper's
  ViNG-Finetune, the source site's data mixed in at `source_share`; mode target: from
  scratch on this place only; mode source: never), then decide on promotion: finite
  weights, and on held-out episodes of this site no metric of `promote_on` worse than the
  promoted model's by more than `promote_margin`. Decision and figures go into the index.
- rebuild: when the promoted checkpoint is newer than the graph, or `rebuild_new_frames` new
  observations arrived, rebuild the graph with it (failed edges penalised or removed).
Checkpoints and graphs are published by write-then-rename, so a learner killed mid-job leaves
nothing half-written that a reader would load; the next learner starts from the index.

One learner per site (an flock on site/.learner.lock). With `--parent PID` it exits when that
process is gone (a killed `ving practice` does not leave it behind).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import logging
import os
import signal
import sys
import threading
import time
from dataclasses import replace
from datetime import datetime

import numpy as np
import torch

from configs.schema import VingConfig
from learner.data import load_episodes
from learner.session import open_store, train_site
from memory import graph as graph_io
from memory.index import Index, now
from memory.site import Site, SiteError
from models import checkpoint as ckpt_io


def decide(current: dict | None, candidate: dict, finite: bool, keys, margin: float) -> dict:
    """Promote `candidate` (offline metrics) over `current`? Returns {"promote", "why"}."""
    if not finite:
        return {"promote": False, "why": "weights are not finite"}
    if current is None:
        return {"promote": True, "why": "no promoted model yet"}
    worse = [
        f"{k} {candidate[k]:.3f} < {current[k]:.3f} - {margin:g}"
        for k in keys
        if k in current and k in candidate and candidate[k] < current[k] - margin
    ]
    if worse:
        return {"promote": False, "why": "worse: " + "; ".join(worse)}
    return {
        "promote": True,
        "why": "no worse than the promoted model by more than the margin: "
        + ", ".join(f"{k} {candidate[k]:.3f} vs {current[k]:.3f}" for k in keys if k in current),
    }


def promoted(index: Index) -> dict | None:
    return index.promoted_model()


def adopt(root, config: VingConfig, start: str) -> ckpt_io.Checkpoint:
    """Publish the starting model (a checkpoint directory or 'pretrained') as this site's
    first promoted checkpoint, so practice and learner share one starting point."""
    store = open_store(root, config)
    path = ckpt_io.pretrained_dir() / "urban" if start == "pretrained" else start
    src = ckpt_io.load(path, expect=config.model, camera=ckpt_io.camera_of(config))
    card = {k: v for k, v in src.card.items() if k not in ("id", "created_at", "sha256")}
    ckpt = ckpt_io.publish(src.model, store.site.checkpoints, {**card, "parent": src.id})
    store.index.db["models"].insert(
        {
            "id": ckpt.id,
            "created_at": now(),
            "parent": src.id,
            "path": str(ckpt.path),
            "config": json.dumps(card.get("config", {})),
            "metrics": json.dumps(card.get("metrics", {})),
            "promoted": 1,
            "decision": f"start: {start}",
        },
        replace=True,
    )
    return ckpt


def _frames(index: Index, keep=None) -> int:
    """Frames of the site's saved episodes (those `keep(row)` accepts, where given)."""
    return int(sum(r["steps"] or 0 for r in index.episodes() if keep is None or keep(r)))


class Stopping(Exception):
    """A job reached its publishing step after the learner began to stop."""


class Learner:
    def __init__(self, root, config: VingConfig, say=print):
        self.root, self.config, self.say = root, config, say
        self.lc = config.learner
        self.site = Site.open(root)
        # publishing (a checkpoint or a graph, with its index row) and the last clean-up at
        # stop exclude each other, and nothing is published after it: what is on disk when
        # the process leaves has been through retention (learner/retention.py)
        self._gate = threading.Lock()
        self._closed = False

    @contextlib.contextmanager
    def publishing(self):
        with self._gate:
            if self._closed:
                raise Stopping("the learner is stopping; not published")
            yield

    def close(self) -> None:
        """No more publishing or state changes; old graphs and checkpoints deleted one last
        time; the learner's state "stopped"."""
        with self._gate:
            self._closed = True
            with contextlib.suppress(Exception):
                index = Index(self.site.index_path)
                self.housekeep(index)
                index.set_learner(pid=os.getpid(), state="stopped")

    # state ------------------------------------------------------------------------------
    def _state(self, index: Index, state: str, **info) -> None:
        with self._gate:
            if self._closed:  # a job left running at stop does not overwrite "stopped"
                return
            old = (index.learner() or {}).get("info", {})
            index.set_learner(pid=os.getpid(), state=state, info={**old, **info})

    # finetune ---------------------------------------------------------------------------
    def finetune(self) -> dict:
        store = open_store(self.root, self.config)
        index = store.index
        lc = self.lc
        if lc.mode == "source":
            return {"job": "finetune", "done": False, "why": "mode source: no finetuning"}
        info = (index.learner() or {}).get("info", {})
        total = _frames(index)
        new = total - int(info.get("trained_frames", 0))
        if new < lc.min_new_frames:
            return {"job": "finetune", "done": False, "why": f"{new} new frames"}
        cur = promoted(index)
        start = (
            None if lc.mode == "target" and cur is None else (cur["path"] if cur else "pretrained")
        )
        if lc.mode == "target" and cur is not None and cur["decision"].startswith("start"):
            start = None  # target only: never from the source model
        self._state(index, "training", since=now(), frames=total)
        self.say(f"learner: finetuning {lc.finetune_steps} steps on {total} frames ({new} new)")
        extra = self._source()
        cfg = replace(self.config, train=replace(self.config.train, threads=lc.threads))
        ckpt = train_site(
            self.root,
            cfg,
            lc.finetune_steps,
            start=start,
            progress=False,
            extra=extra,
            decision="candidate",
            gate=self.publishing,
        )
        verdict, figures = self._judge(store, ckpt, cur)
        index.db["models"].update(
            ckpt.id,
            {
                "promoted": int(verdict["promote"]),
                "decision": ("promoted: " if verdict["promote"] else "rejected: ") + verdict["why"],
                "metrics": json.dumps(figures["candidate"]),
            },
        )
        self._state(
            index,
            "idle",
            trained_frames=total,
            last={"checkpoint": ckpt.id, **verdict, "at": now()},
        )
        self.say(
            f"learner: {ckpt.id} {'promoted' if verdict['promote'] else 'rejected'} ({verdict['why']})"
        )
        self.housekeep(index)
        return {"job": "finetune", "done": True, "checkpoint": ckpt.id, **verdict, **figures}

    def _source(self):
        lc = self.lc
        if lc.mode != "finetune" or not lc.source_site or lc.source_share <= 0:
            return None
        src = open_store(lc.source_site, self.config)
        data = load_episodes(src, (self.config.model.width, self.config.model.height))
        here = _frames(Index(self.site.index_path))
        want = here * lc.source_share / (1.0 - lc.source_share)
        rng = np.random.default_rng(int(time.time()))
        rows, n = [], 0
        for r in rng.permutation(len(data)):  # whole source episodes up to the share
            if n >= want:
                break
            rows.append(int(r))
            n += len(data.episodes[r])
        return data.subset(sorted(rows))

    def _judge(self, store, ckpt, cur) -> tuple[dict, dict]:
        from learner.metrics import offline_metrics

        tc = self.config.train
        data = load_episodes(store, (self.config.model.width, self.config.model.height))
        held_ids = set(ckpt.card["data"]["held_out_episodes"]) or set(
            ckpt.card["data"]["train_episodes"]
        )
        held = data.subset([k for k, i in enumerate(data.ids) if i in held_ids])
        rest = data.subset([k for k, i in enumerate(data.ids) if i not in held_ids])

        def metrics(model):
            rng = np.random.default_rng(tc.seed + 7)  # the same pairs for both models
            return offline_metrics(
                model,
                held,
                rng,
                tc.eval_pairs,
                others=rest if len(rest) else held,
                pose_range=tc.pose_range,
            )

        finite = all(bool(torch.isfinite(p).all()) for p in ckpt.model.parameters())
        cand = metrics(ckpt.model) if finite else {}
        current = None
        if cur is not None:
            current = metrics(
                ckpt_io.load(
                    cur["path"], expect=self.config.model, camera=ckpt_io.camera_of(self.config)
                ).model
            )
        verdict = decide(current, cand, finite, self.lc.promote_on, self.lc.promote_margin)
        return verdict, {"candidate": cand, "current": current}

    # rebuild ----------------------------------------------------------------------------
    def rebuild(self) -> dict:
        from learner.graphs import in_graph, rebuild_graph

        index = Index(self.site.index_path)
        cur = promoted(index)
        if cur is None:
            return {"job": "rebuild", "done": False, "why": "no promoted checkpoint"}
        latest = graph_io.latest(self.site.graphs)
        meta = json.loads((latest / "meta.json").read_text()) if latest else {}
        # new frames of the episodes a build takes (`graph.trips`): a failed trip's frames
        # never reach the graph, and counting them rebuilt the same graph at every check
        total = _frames(index, in_graph(self.config.graph.trips))
        stale = meta.get("checkpoint") != cur["id"]
        grown = total - int(meta.get("observations", 0)) >= self.lc.rebuild_new_frames
        if latest is not None and not stale and not grown:
            return {"job": "rebuild", "done": False, "why": "graph is current"}
        self._state(index, "rebuilding", since=now())
        out = rebuild_graph(self.root, self.config, cur["path"], gate=self.publishing)
        self._state(index, "idle", graph=out["id"])
        self.housekeep(index)
        self.say(
            f"learner: graph {out['id']} ({out['nodes']} nodes, {out['edges']} edges; {out['repair']})"
        )
        return {"job": "rebuild", "done": True, "graph": out["id"], "nodes": out["nodes"]}

    def housekeep(self, index: Index) -> dict:
        """Old graph builds and checkpoints deleted (learner/retention.py)."""
        from learner.retention import prune

        gone = prune(self.site, index, self.lc.keep_graphs, self.lc.keep_checkpoints)
        if gone["graphs"] or gone["checkpoints"]:
            self.say(
                f"learner: deleted {len(gone['graphs'])} old graph builds and "
                f"{len(gone['checkpoints'])} old checkpoints"
            )
        return gone

    # running ----------------------------------------------------------------------------
    def once(self) -> list[dict]:
        return [self.finetune(), self.rebuild()]

    def serve(self, parent: int | None = None, max_s: float | None = None) -> None:
        """The scheduler, until SIGTERM/SIGINT, the parent process going, or `max_s`."""
        from apscheduler.executors.pool import ThreadPoolExecutor
        from apscheduler.schedulers.background import BackgroundScheduler

        logging.getLogger("apscheduler").setLevel(logging.ERROR)  # skipped checks are normal
        stop = threading.Event()
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda *_: stop.set())
        sched = BackgroundScheduler(
            executors={"default": ThreadPoolExecutor(1)},  # one heavy job at a time
            job_defaults={"coalesce": True, "max_instances": 1, "misfire_grace_time": None},
        )
        first = datetime.now().astimezone()
        for job in (self.finetune, self.rebuild):
            sched.add_job(
                self._guard(job),
                "interval",
                seconds=self.lc.check_s,
                id=job.__name__,
                next_run_time=first,
            )
        index = Index(self.site.index_path)
        self.housekeep(index)  # what a killed learner left beyond retention
        self._state(index, "idle")  # before the first job can start
        sched.start()
        t0 = time.monotonic()
        try:
            while not stop.wait(1.0):
                if parent is not None and not _alive(parent):
                    self.say("learner: the practice process is gone; stopping")
                    break
                if max_s is not None and time.monotonic() - t0 > max_s:
                    break
        finally:
            sched.shutdown(wait=False)
            self.close()  # a job still running publishes nothing more

    def _guard(self, job):
        def run():
            try:
                job()
            except Stopping:
                return
            except Exception as e:  # a failed job is reported and retried at the next check
                self.say(f"learner: {job.__name__} failed: {type(e).__name__}: {e}")
                with contextlib.suppress(Exception):
                    self._state(Index(self.site.index_path), "idle", error=f"{job.__name__}: {e}")

        run.__name__ = job.__name__
        return run


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, someone else's
        return True
    return True


def lock(site: Site):
    """Hold the site's learner lock for the life of the process; SiteError if taken."""
    f = open(site.root / ".learner.lock", "a+")  # noqa: SIM115 (held until the process ends)
    try:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        f.close()
        raise SiteError(f"a learner is already running for site {site.root}") from None
    f.seek(0)
    f.truncate()
    f.write(str(os.getpid()))
    f.flush()
    return f


def prioritise(lc) -> str:
    """Put this process behind the control loop: SCHED_IDLE with `learner.scheduling: idle`
    (Linux), else `learner.nice`. Returns what it did.

    Niceness alone left the control step waiting: at nice 10 the learner still gets a
    weighted share of a busy core, in slices that the robot's threads (OpenCV's matcher
    splits each match across both cores) may have to wait out. `benchmarks/practice_latency.py`
    measured the step's p95 1.26x what it was alone while the learner trained at nice 10,
    1.01x under SCHED_IDLE (the learner then had 0.82 of a core against 0.98)."""
    if lc.scheduling == "idle" and hasattr(os, "SCHED_IDLE"):
        try:
            os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
            return "idle"
        except OSError:
            pass  # not allowed here: niceness as below
    if lc.nice:
        with contextlib.suppress(OSError):
            os.nice(lc.nice)
            return f"nice {lc.nice}"
    return "normal"


def run(root, config: VingConfig, parent: int | None = None, once: bool = False, max_s=None):
    site = Site.open(root)
    held = lock(site)
    try:
        lc = config.learner
        torch.set_num_threads(max(1, lc.threads))
        prioritise(lc)
        learner = Learner(root, config, say=lambda m: print(m, flush=True))
        if once:
            return learner.once()
        learner.serve(parent=parent, max_s=max_s)
        # a job may still be running in the worker thread: leave now rather than finish it
        # (what it publishes is written whole or not at all, as under SIGKILL)
        sys.stdout.flush()
        held.close()
        os._exit(0)
    finally:
        held.close()
