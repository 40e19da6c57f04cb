"""How fast the embedded world runs, and what storing an episode costs.

    python benchmarks/sim_speed.py [--steps 300] [--repeats 3]

Pinned to one core (MuJoCo physics is single-threaded; llvmpipe gets one thread). For each
place and lens: control steps per second (25 physics substeps + a 160x120 image: one
render for the pinhole, three and a remap for the fisheye, sim/camera.py), and the two
parts alone. Then the cost per frame of saving an episode into a site (LeRobot dataset,
AV1 video, crash-safe commit) and of decoding it once into the frame cache. Prints a
markdown table and writes it to benchmarks/results/sim_speed.md. Target: >= 100 steps/s.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ["LP_NUM_THREADS"] = "1"
sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import publish, setup  # noqa: E402

setup()

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from sim.config import PLACES, load_sim_config  # noqa: E402
from sim.drivers import RandomWalkDriver  # noqa: E402
from sim.world import SimWorld  # noqa: E402


def place_speed(place: str, steps: int, repeats: int, lens: str = "pinhole") -> dict:
    w = SimWorld(place, 0, load_sim_config({"camera": {"projection": lens}}))
    rng = np.random.default_rng(0)
    full, physics, render = [], [], []
    for _ in range(repeats):
        obs = w.reset(rng)
        driver = RandomWalkDriver(w.config.robot, rng)
        t = time.perf_counter()
        for _ in range(steps):
            obs = w.step(*driver.act(obs))
        full.append(steps / (time.perf_counter() - t))
        t = time.perf_counter()
        for _ in range(steps):
            w.render()
        render.append(steps / (time.perf_counter() - t))
        t = time.perf_counter()
        for _ in range(steps):
            mujoco.mj_step(w._model, w._data, w._substeps)
        physics.append(steps / (time.perf_counter() - t))
    geoms = w._model.ngeom
    w.close()
    return {
        "place": place,
        "lens": lens,
        "geoms": geoms,
        "steps/s": statistics.median(full),
        "physics/s": statistics.median(physics),
        "renders/s": statistics.median(render),
    }


def write_cost(frames: int, repeats: int) -> dict:
    import configs
    from memory.episodes import EpisodeStore, MemoryConfig
    from memory.frames import FrameCache
    from memory.index import Index
    from memory.site import Site

    mem = configs.load("memory", MemoryConfig)
    w = SimWorld("park", 0)
    rng = np.random.default_rng(1)
    with tempfile.TemporaryDirectory() as tmp:
        site = Site.create(Path(tmp) / "site")
        store = EpisodeStore(
            site,
            Index(site.index_path),
            mem,
            (w.config.camera.width, w.config.camera.height),
            w.config.robot.control_hz,
        )
        adds, saves, decodes = [], [], []
        for e in range(repeats + 1):  # the first save pays for imports: not counted
            obs = w.reset(rng)
            driver = RandomWalkDriver(w.config.robot, rng)
            ep = store.begin("explore")
            t_add = 0.0
            for _ in range(frames):
                a = driver.act(obs)
                t = time.perf_counter()
                ep.add(obs.image, obs.odometry, a)
                t_add += time.perf_counter() - t
                obs = w.step(*a)
            t = time.perf_counter()
            ep.save()
            t_save = time.perf_counter() - t
            t = time.perf_counter()
            FrameCache(store).get(e)
            t_dec = time.perf_counter() - t
            if e > 0:
                adds.append(t_add / frames)
                saves.append(t_save / frames)
                decodes.append(t_dec / frames)
    w.close()
    return {
        "frames": frames,
        "add ms/frame": 1e3 * statistics.median(adds),
        "save ms/frame": 1e3 * statistics.median(saves),
        "decode ms/frame": 1e3 * statistics.median(decodes),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--frames", type=int, default=600, help="frames per episode for the write cost")
    ap.add_argument(
        "--lens",
        nargs="+",
        default=["pinhole", "fisheye"],
        help="sim.camera.projection: pinhole (one render), fisheye (3 renders and a remap)",
    )
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    rows = []
    for place in PLACES:
        for lens in args.lens:
            rows.append(place_speed(place, args.steps, args.repeats, lens))
            print(f"  {place}, {lens}: {rows[-1]['steps/s']:.0f} steps/s", file=sys.stderr)
    wc = write_cost(args.frames, args.repeats)
    lines = [
        f"## Sim speed (one core, {args.steps} steps x {args.repeats}, median; 160x120 camera, 5 Hz control, 25 substeps)",
        "",
        "| place | camera | geoms | control steps/s (physics + render) | physics only | renders only |",
        "|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {r['place']} | {r['lens']} | {r['geoms']} | **{r['steps/s']:.0f}** | {r['physics/s']:.0f} | {r['renders/s']:.0f} |"
        for r in rows
    ]
    lines += [
        "",
        f"## Episode write cost ({wc['frames']}-frame episodes, median of {args.repeats})",
        "",
        "| add (buffer) | save (LeRobot + AV1 + commit) | decode once into frame cache |",
        "|---|---|---|",
        f"| {wc['add ms/frame']:.3f} ms/frame | {wc['save ms/frame']:.2f} ms/frame | {wc['decode ms/frame']:.2f} ms/frame |",
        "",
        "Target: at least 100 control steps/s per place on one core.",
    ]
    publish("sim_speed", lines)


if __name__ == "__main__":
    main()
