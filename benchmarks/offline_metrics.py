"""How well T and P predict, for each encoder and fusion, and without negatives.

    python benchmarks/offline_metrics.py [--site DIR --test-site DIR] [--minutes 8]

Trains each variant on the source site's episodes for the same wall-clock budget on this
machine (2 threads), then reports the offline metrics (learner/metrics.py) on a test site
from an urban seed the training never saw. Variants: paper/early (the paper), paper/late,
compact/early, compact/late (the CPU profile), compact/late with only positives (the
paper's negative-mining ablation) and compact/late with TD-learned T. Without --site it
first collects urban data (seeds 0 and 1, teleop and random walk) and a test site (seed 100).
Prints a markdown table and writes benchmarks/results/offline_metrics.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import collect, publish, setup  # noqa: E402

setup()

import numpy as np  # noqa: E402
import torch  # noqa: E402

VARIANTS = [
    ("paper/early (paper)", "paper", "early", {}),
    ("paper/late", "paper", "late", {}),
    ("compact/early", "compact", "early", {}),
    ("compact/late (CPU profile)", "compact", "late", {}),
    ("compact/late, only positives", "compact", "late", {"negative_ratio": 0.0}),
    ("compact/late, TD", "compact", "late", {"t_learning": "td"}),
]


def collect_urban(site: Path, seeds, minutes: float):
    for s in seeds:
        collect(site, "urban", s, minutes * 0.7, "teleop")
        collect(site, "urban", s, minutes * 0.3, "random")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--site", help="source site to train on (default: collect urban data)")
    ap.add_argument("--test-site", help="site from an unseen urban seed to evaluate on")
    ap.add_argument(
        "--minutes", type=float, default=8.0, help="training wall-clock budget per variant"
    )
    ap.add_argument(
        "--data-minutes",
        type=float,
        default=20.0,
        help="robot minutes per urban seed when collecting",
    )
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--pairs", type=int, default=1500)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    from configs.schema import load_config
    from learner.data import load_episodes, split
    from learner.metrics import offline_metrics
    from learner.session import open_store
    from learner.train import Trainer
    from models.networks import ViNGNet

    tmp = tempfile.TemporaryDirectory()
    site, test_site = args.site, args.test_site
    if site is None:
        site = Path(tmp.name) / "urban-source"
        collect_urban(site, (0, 1), args.data_minutes)
    if test_site is None:
        test_site = Path(tmp.name) / "urban-test"
        collect_urban(test_site, (100,), 6.0)
    rows = []
    for name, encoder, fusion, overrides in VARIANTS:
        config = load_config(profile="cpu" if encoder == "compact" else "paper")
        mc = dataclasses.replace(config.model, encoder=encoder, fusion=fusion)
        tc = dataclasses.replace(config.train, **overrides)
        size = (mc.width, mc.height)
        train, _ = split(load_episodes(open_store(site, config), size), tc.val_fraction, tc.seed)
        test = load_episodes(open_store(test_site, config), size)
        torch.manual_seed(0)
        model = ViNGNet(mc)
        trainer = Trainer(model, train, tc)
        end = time.monotonic() + 60 * args.minutes
        while time.monotonic() < end:
            trainer.step()
        trainer.close()
        m = offline_metrics(model, test, np.random.default_rng(0), args.pairs)
        rows.append(
            {"variant": name, "steps": trainer.steps, "samples": trainer.steps * tc.batch, **m}
        )
        print(
            f"  {name}: {trainer.steps} steps, ordering {m['ordering_acc']:.3f}, negative recall {m['negative_recall']:.3f}",
            file=sys.stderr,
        )
    lines = [
        f"## Offline metrics on an unseen urban seed ({args.minutes:g} min of training each, {args.threads} threads)",
        "",
        "| variant | steps | bin acc | ±2 bins | ordering | negative recall | pose error m | pose error rad |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['variant']} | {r['steps']} | {r['bin_acc']:.3f} | {r['bin_acc_pm2']:.3f} | {r['ordering_acc']:.3f} | {r['negative_recall']:.3f} | {r['pose_err_m']:.2f} | {r['pose_err_rad']:.2f} |"
        )
    lines += [
        "",
        "Chance: bin accuracy 1/51, ±2 bins ~0.1, ordering 0.5. Negative recall: cross-episode pairs put at >= 0.8 d_max.",
    ]
    publish("offline_metrics", lines)
    tmp.cleanup()


if __name__ == "__main__":
    main()
