"""The paper's generalization table (V-B, Table: generalization), reproduced in the embedded
world: `ving eval --generalization`.

For each new place (and seed):
1. the teleoperator explores it for `eval.explore_minutes` (the paper: a person drove the
   robot first); that site is copied once per variant, so every variant starts from the
   same data;
2. each variant practises there (self-goals, ViNG, the repaired graph), with its learner
   mode: ViNG-Source (the shipped source model, never finetuned; the graph still grows with
   the new observations), ViNG-Target (trained from scratch on the new place only) and
   ViNG-Finetune (the source model finetuned on the new place's experience mixed with the
   source place's data, the paper's ViNG-Finetune);
3. at each mark (minutes of practice, e.g. 0 20 60: the paper's Fig. 8) the current
   promoted model and graph are evaluated on the same trials: start and goal among the
   explored places, at true shortest-path distances `distances`, the goal given as an image
   (as `ving eval`).

The learner runs synchronously here, not as the background process of `ving practice`:
after every `eval.gen_chunk_minutes` of practice (the learner's `min_new_frames`, 2 minutes,
by default) one finetune and one graph rebuild on all experience so far. "After M minutes"
then means the same for every variant and does not depend on how fast the machine trained
meanwhile (the paper: finetune after each episode).

Forgetting (the issue's "no more than 0.05 below"): an explored source-place site (urban,
`source_seed`, a town of the source model's data) is also the source data mixed into
ViNG-Finetune; ViNG's success there is measured with the source model and again with each
place's final ViNG-Finetune model, on the same trials.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import sqlite3
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from agent.evaluate import (
    Setup,
    draw_trial,
    observed_poses,
    run_trial,
    score,
    trial_hour,
    trial_season,
)
from configs.schema import VingConfig

MODES = {"ViNG-Source": "source", "ViNG-Target": "target", "ViNG-Finetune": "finetune"}
PLACES = ("barracks", "industrial", "park", "tall_grass")
PAPER = {  # Table: generalization (real robot, after 60 minutes)
    "barracks": {"ViNG-Source": 0.27, "ViNG-Target": 0.42, "ViNG-Finetune": 0.96},
    "industrial": {"ViNG-Source": 0.13, "ViNG-Target": 0.44, "ViNG-Finetune": 0.84},
    "park": {"ViNG-Source": 0.04, "ViNG-Target": 0.32, "ViNG-Finetune": 0.82},
    "tall_grass": {"ViNG-Source": 0.0, "ViNG-Target": 0.38, "ViNG-Finetune": 0.79},
}


def _log(msg):
    print(msg, flush=True)


def explore(root: Path, place: str, seed: int, config: VingConfig) -> Path:
    """A site of `place` holding `eval.explore_minutes` of teleop (kept: a rerun reuses it)."""
    from agent.collect import collect, open_site
    from agent.robot import SimRobot

    robot = SimRobot(place, seed, config)
    try:
        handle = open_site(root, robot, config)
        have = sum(r["duration_s"] or 0 for r in handle.index.episodes()) / 60
        need = config.eval.explore_minutes - have
        if need > 0.05:
            _log(f"[{place} {seed}] exploring for {need:.1f} min (teleop)")
            collect(handle, robot, "teleop", need, config, progress=False)
        handle.index.db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    finally:
        robot.close()
    return root


def copy_site(src: Path, dst: Path) -> None:
    """A copy of an exploration-only site. The index goes through SQLite's backup API (a
    consistent copy even with a WAL beside it); the rest is files."""
    tmp = dst.with_name(dst.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    shutil.copytree(src, tmp, symlinks=True, ignore=shutil.ignore_patterns("index.db*", "cache"))
    with sqlite3.connect(src / "index.db") as a, sqlite3.connect(tmp / "index.db") as b:
        a.backup(b)
    tmp.rename(dst)


def tasks_for(place, seed, root, distances, trials, config) -> list:
    """The trials every variant and mark gets: (distance, k, task, conditions, seed)."""
    from agent.robot import SimRobot

    robot = SimRobot(place, seed, config)
    free = robot.ground_truth().free_space
    robot.close()
    goals = observed_poses(root)
    season, hour = trial_season(root, config.eval), trial_hour(root, config.eval)
    rng = np.random.default_rng([seed, 11])
    out = []
    for d in distances:
        for k in range(trials):
            drawn = draw_trial(free, goals, d, rng, config, config.eval, season, hour)
            if drawn is None:
                _log(f"[{place} {seed}] no start {d} m from an observed place; skipped")
                continue
            out.append((d, k, *drawn, int(rng.integers(1 << 30))))
    return out


def current_setup(root: Path, config: VingConfig) -> tuple[Setup, str]:
    """The site's newest graph and the checkpoint it was built with."""
    from memory import graph as graph_io
    from memory.site import Site
    from models import checkpoint as ckpt_io

    site = Site.open(root)
    path = graph_io.latest(site.graphs)
    g, emb, meta = graph_io.load(path)
    model = ckpt_io.load(
        meta["checkpoint_path"], expect=config.model, camera=ckpt_io.camera_of(config)
    ).model
    setup = Setup(Path(root), {"ViNG": (g, emb, meta)}, {"ViNG": model}, None, None, detector=model)
    return setup, meta["checkpoint"]


def trial_rows(place, seed, setup, tasks, config, labels: dict) -> list[dict]:
    from agent.robot import SimRobot

    robot = SimRobot(place, seed, config)
    free = robot.ground_truth().free_space
    rows = []
    try:
        for d, k, task, cond, tseed in tasks:
            res = run_trial("ViNG", robot, setup, task, cond, config, config.eval, tseed)
            row = {**labels, "place": place, "seed": seed, "distance": d, "trial": k}
            row.update(score(res, task, free, config.eval))
            rows.append(row)
            _log(
                f"[{place} {seed}] {labels['variant']} after {labels['minutes']:g} min, d={d} trial {k}: success={row['success']} completion={row['completion']:.2f} ({res.get('outcome', '')}, {row['final_to_goal_m']:.1f} m off)"
            )
    finally:
        robot.close()
    return rows


def practise(root: Path, place: str, seed: int, config: VingConfig, minutes: float) -> None:
    """`minutes` more of self-practice, the learner run after every chunk (see the module)."""
    from agent.practice import Practice
    from agent.robot import SimRobot
    from learner.daemon import Learner

    chunk = config.eval.gen_chunk_minutes
    robot = SimRobot(place, seed, config)
    try:
        p = Practice(root, robot, config, learner=False, say=lambda m: None)
        p.prepare()
        left = minutes
        while left > 1e-6:
            step = min(chunk, left)
            p.run(step)
            left -= step
            for r in Learner(root, config, say=lambda m: None).once():
                if r.get("done"):
                    _log(
                        f"[{place} {seed}] {config.learner.mode}: {r['job']} "
                        + (
                            f"{r['checkpoint']} {'promoted' if r['promote'] else 'rejected'}"
                            if r["job"] == "finetune"
                            else f"graph {r['graph']} ({r['nodes']} nodes)"
                        )
                    )
    finally:
        robot.close()


def generalize(
    places,
    seeds,
    marks,
    trials: int,
    distances,
    config: VingConfig,
    out: Path,
    variants=tuple(MODES),
    source_seed: int = 0,
) -> list[dict]:
    sites = out / "sites"
    sites.mkdir(parents=True, exist_ok=True)
    marks = sorted(set(marks))
    # the synchronous learner: every chunk trains and rebuilds (see the module docstring)
    base = replace(
        config,
        learner=replace(
            config.learner,
            min_new_frames=1,
            rebuild_new_frames=1,
            threads=config.train.threads or (os.cpu_count() or 1),
        ),
        practice=replace(config.practice, explore_minutes=0.0, max_speed=0.0),
    )
    source = explore(sites / f"urban-{source_seed}-source", "urban", source_seed, config)
    rows = []
    src_tasks = tasks_for("urban", source_seed, source, distances, trials, config)
    from learner.graphs import rebuild_graph

    rebuild_graph(source, config, "pretrained")
    setup, ck = current_setup(source, config)
    labels = {"variant": "source model", "minutes": 0, "checkpoint": ck}
    rows += trial_rows("urban", source_seed, setup, src_tasks, config, labels)
    for place in places:
        for seed in seeds:
            explored = explore(sites / f"{place}-{seed}-explore", place, seed, config)
            tasks = tasks_for(place, seed, explored, distances, trials, config)
            for variant in variants:
                mode = MODES[variant]
                root = sites / f"{place}-{seed}-{mode}"
                shutil.rmtree(root, ignore_errors=True)  # each run practises from the explored data
                copy_site(explored, root)
                cfg = replace(
                    base,
                    learner=replace(
                        base.learner,
                        mode=mode,
                        source_site=str(source.resolve()) if mode == "finetune" else "",
                    ),
                )
                done = 0.0
                for mark in marks:
                    if mark > done:
                        _log(f"[{place} {seed}] {variant}: practising {mark - done:g} min")
                        practise(root, place, seed, cfg, mark - done)
                        done = mark
                    elif done == 0:
                        practise(root, place, seed, cfg, 0.0)  # the first model and graph
                    setup, ck = current_setup(root, cfg)
                    labels = {"variant": variant, "minutes": mark, "checkpoint": ck}
                    rows += trial_rows(place, seed, setup, tasks, cfg, labels)
                if variant == "ViNG-Finetune":  # forgetting: the adapted model in the source place
                    _, ck_final = current_setup(root, cfg)
                    from memory.index import Index

                    row = Index(root / "index.db").db["models"].get(ck_final)
                    rebuild_graph(source, config, row["path"])
                    setup, _ = current_setup(source, config)
                    rows += trial_rows(
                        "urban",
                        source_seed,
                        setup,
                        src_tasks,
                        config,
                        {"variant": f"after {place}", "minutes": marks[-1], "checkpoint": ck_final},
                    )
    return rows


def write_results(rows: list[dict], marks, out: Path, stem: str = "eval_generalization") -> str:
    out.mkdir(parents=True, exist_ok=True)
    fields = sorted(
        {k for r in rows for k in r}, key=lambda k: list(rows[0]).index(k) if k in rows[0] else 99
    )
    with open(out / f"{stem}.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)
    gen = [r for r in rows if r["place"] != "urban"]
    places = sorted({r["place"] for r in gen})
    variants = [v for v in MODES if any(r["variant"] == v for r in gen)]
    last = max(marks)

    def rate(sel, key="success"):
        return float(np.mean([r[key] for r in sel])) if sel else float("nan")

    n_trials = (
        len({(r["distance"], r["trial"], r["seed"]) for r in gen if r["place"] == places[0]})
        if places
        else 0
    )
    lines = [
        f"Success rate (fraction of the expert path completed) after {last:g} minutes of practice; {n_trials} trial(s) per place, distances {sorted({r['distance'] for r in rows})} m; paper (real robot, 60 min) in brackets.",
        "",
        "| place | " + " | ".join(variants) + " |",
        "|---|" + "---|" * len(variants),
    ]
    for p in places:
        cells = []
        for v in variants:
            sel = [r for r in gen if r["place"] == p and r["variant"] == v and r["minutes"] == last]
            paper = PAPER.get(p, {}).get(v)
            cells.append(
                f"{rate(sel):.2f} ({rate(sel, 'completion'):.2f})"
                + (f" [{paper:.2f}]" if paper is not None else "")
            )
        lines.append(f"| {p} | " + " | ".join(cells) + " |")
    lines += ["", "Success (path completed) against minutes of practice (the paper's Fig. 8):", ""]
    lines += ["| place | variant | " + " | ".join(f"{m:g} min" for m in marks) + " |"]
    lines += ["|---|---|" + "---|" * len(marks)]
    curve = {}
    for p in places:
        for v in variants:
            sel = [
                [r for r in gen if r["place"] == p and r["variant"] == v and r["minutes"] == m]
                for m in marks
            ]
            curve[(p, v)] = [rate(x) for x in sel]
            lines.append(
                f"| {p} | {v} | "
                + " | ".join(f"{rate(x):.2f} ({rate(x, 'completion'):.2f})" for x in sel)
                + " |"
            )
    src = [r for r in rows if r["place"] == "urban"]
    if src:
        lines += ["", "Forgetting: ViNG in the source place (urban) on the same trials:", ""]
        lines += ["| model | success | completion |", "|---|---|---|"]
        for v in dict.fromkeys(r["variant"] for r in src):
            sel = [r for r in src if r["variant"] == v]
            lines.append(f"| {v} | {rate(sel):.2f} | {rate(sel, 'completion'):.2f} |")
    md = "\n".join(lines)
    (out / f"{stem}.md").write_text(md + "\n")
    _plot(curve, marks, out / f"{stem}.png")
    return md


def _plot(curve: dict, marks, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    places = sorted({p for p, _ in curve})
    fig, axes = plt.subplots(
        1, max(1, len(places)), figsize=(4 * max(1, len(places)), 3.5), squeeze=False
    )
    for ax, p in zip(axes[0], places, strict=False):
        for (q, v), vals in curve.items():
            if q == p:
                ax.plot(marks, vals, marker="o", label=v)
        ax.set_title(p)
        ax.set_xlabel("practice (minutes)")
        ax.set_ylabel("success rate")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def settings(config: VingConfig) -> str:
    return json.dumps({"eval": asdict(config.eval), "learner": asdict(config.learner)})
