"""Control-step latency while the background learner trains (the actor and the learner share
the 2 cores).

    python benchmarks/practice_latency.py [--minutes 20] [--trips 6]

A site of `--minutes` of teleop in urban seed 10 (the shipped model's held-out town) gets a
graph built with the shipped source model; then the same navigation trips are driven
three times on one control thread: alone, then while a `ving learner` process finetunes T
and P (one torch thread, as `ving practice` runs it), at nice 10 and under SCHED_IDLE (the
shipped `learner.scheduling`). Reports control-step p50/p95/max and the CPU time the
learner had meanwhile. Target (the navigation issue's): step p95 <= 20 ms at N = 5000
observations. Writes benchmarks/results/practice_latency.md. The trips are saved to the
site as navigate episodes: `--site` is for a site made by this script, not a dev site.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import ROOT, collect, publish, setup  # noqa: E402

setup()

import numpy as np  # noqa: E402
import torch  # noqa: E402


def drive_trips(site, config, trips: int, seed: int) -> list[float]:
    from agent.robot import SimRobot
    from agent.trips import Trips

    robot = SimRobot("urban", 10, config)
    try:
        t = Trips(site, robot, config)
        rng = np.random.default_rng(seed)
        ms = []
        for _ in range(trips):
            robot.start_episode(seed=int(rng.integers(2**31)))
            goal = int(rng.integers(t.g.number_of_nodes()))
            trip = t.go(node=goal, kind="navigate", label=f"node {goal}", record=False)
            # (the trips are saved to the site as navigate episodes; the graph is not rebuilt)
            ms += trip.result.step_ms
        return ms
    finally:
        robot.close()


def cpu_s(pid: int) -> float:
    """CPU seconds a process has had (user + system, Linux /proc; its threads included)."""
    f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def with_learner(site, config, tmp: Path, trips: int, learner: str) -> tuple[list, float]:
    """The trips again while a `ving learner` process finetunes T and P at once and keeps at
    it (`learner`: its settings, YAML): the steps' ms, and the CPU cores the learner had."""
    from memory.index import Index

    lcfg = tmp / "learner.yaml"
    lcfg.write_text(
        f"learner: {{check_s: 1.0, min_new_frames: 0, finetune_steps: 100000, {learner}}}\n"
    )
    env = {**os.environ, "MUJOCO_GL": "egl"}
    log = open(tmp / "learner.log", "a")  # noqa: SIM115
    proc = subprocess.Popen(
        [sys.executable, "-m", "agent.cli", "learner", "--site", site, "--config", str(lcfg)],
        cwd=ROOT,
        env=env,
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    try:
        t0 = time.time()
        while (Index(Path(site) / "index.db").learner() or {}).get("state") != "training":
            if time.time() - t0 > 300 or proc.poll() is not None:
                raise SystemExit("the learner did not start training")
            time.sleep(0.5)
        time.sleep(5.0)  # past its data loading, into the gradient steps
        cpu0, t0 = cpu_s(proc.pid), time.perf_counter()
        ms = drive_trips(site, config, trips, seed=1)
        return ms, (cpu_s(proc.pid) - cpu0) / (time.perf_counter() - t0)
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--site", help="reuse a site made by an earlier run (default: a fresh one)")
    ap.add_argument("--minutes", type=float, default=20.0)
    ap.add_argument("--trips", type=int, default=6)
    ap.add_argument("--nav", help="more nav settings, YAML, e.g. 'odometry_edges: false'")
    args = ap.parse_args()
    torch.set_num_threads(1)
    from configs.schema import load_config
    from learner.daemon import adopt
    from learner.graphs import graph_path, rebuild_graph
    from memory import graph as graph_io

    tmp = Path(tempfile.mkdtemp(prefix="ving-latency-"))
    site = args.site or str(tmp / "site")
    override = tmp / "nav.yaml"
    override.write_text(f"nav: {{timeout_s: 40.0{', ' + args.nav if args.nav else ''}}}\n")
    config = load_config(override)
    if not args.site:
        collect(site, "urban", 10, args.minutes)
        adopt(site, config, "pretrained")
        g = rebuild_graph(site, config)
        print(f"graph: {g['nodes']} nodes from {g['observations']} observations")
    rows = [("alone", drive_trips(site, config, args.trips, seed=1), None)]
    for name, learner in [
        ("while the learner trains, nice 10", "scheduling: normal, nice: 10"),
        ("while the learner trains, SCHED_IDLE (shipped)", "scheduling: idle"),
    ]:
        rows.append((name, *with_learner(site, config, tmp, args.trips, learner)))
    _, _, meta = graph_io.load(graph_path(site))
    p95 = [np.percentile(ms, 95) for _, ms, _ in rows]

    def row(name, ms, share, p):
        a = np.array(ms)
        cores = "" if share is None else f"{share:.2f}"
        return (
            f"| {name} | {len(a)} | {np.percentile(a, 50):.1f} | **{p:.1f}** | {a.max():.1f} "
            f"| {p / p95[0]:.2f} | {cores} |"
        )

    lines = [
        f"Control-step latency (ms), one control thread; graph of {meta['nodes']} nodes from {meta['observations']} observations (urban seed 10, shipped source model); the learner: 1 torch thread, training T and P throughout its rows; learner cores: the CPU time it had meanwhile, per second (of {os.cpu_count()} cores).",
        "",
        "| actor | steps | p50 | p95 | max | p95 / alone | learner cores |",
        "|---|---|---|---|---|---|---|",
        *[row(*r, p) for r, p in zip(rows, p95, strict=True)],
        "",
        "Target: p95 <= 20 ms.",
    ]
    publish("practice_latency", lines)


if __name__ == "__main__":
    main()
