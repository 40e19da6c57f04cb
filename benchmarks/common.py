"""What every benchmark script shares: the environment it runs in and where tables go."""

from __future__ import annotations

import os
import sys
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"
ROOT = Path(__file__).resolve().parent.parent


def setup() -> None:
    """Headless MuJoCo, no Hub, and the repository importable when run as a script."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))


def publish(name: str, lines: list[str]) -> str:
    """Print a markdown table and write it to benchmarks/results/<name>.md."""
    table = "\n".join(lines)
    print(table)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"{name}.md").write_text(table + "\n")
    return table


def collect(site, place: str, seed: int, minutes: float, driver: str = "teleop") -> None:
    """Drive the sim robot into `site` with `ving collect` (robot minutes)."""
    from agent.cli import main

    args = ["collect", "--site", str(site), "--place", place, "--seed", str(seed)]
    rc = main(args + ["--driver", driver, "--minutes", f"{minutes:.2f}", "--quiet"])
    if rc != 0:
        raise SystemExit(f"ving collect failed for {place} seed {seed} (exit {rc})")
