"""What training and inference of T and P cost on this machine (2 cores by default).

    python benchmarks/learner_speed.py [--steps 8] [--threads 2]

For each encoder (paper MobileNetV2, compact CNN) and fusion (early, late), at the input size
of its profile: training samples per second with the frame cache (frames decoded once, read
from memory maps) and with decoding on the fly (every sampled frame decoded from the LeRobot
dataset's video at each step), the share of each step spent waiting for data (target: under
10% with the cache), and inference cost per image and per pair. Prints a markdown table and
writes benchmarks/results/learner_speed.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import publish, setup  # noqa: E402

setup()

import numpy as np  # noqa: E402
import torch  # noqa: E402

VARIANTS = [("compact", "late"), ("compact", "early"), ("paper", "late"), ("paper", "early")]


def make_site(root: Path, minutes: float):
    from agent.cli import main

    cfg = root / "bench.yaml"
    cfg.write_text("collect: {episode_minutes: 1.0}\n")
    assert (
        main(
            [
                "collect",
                "--site",
                str(root / "site"),
                "--place",
                "urban",
                "--minutes",
                str(minutes),
                "--driver",
                "random",
                "--config",
                str(cfg),
                "--quiet",
            ]
        )
        == 0
    )
    return root / "site"


class OnTheFly:
    """An EpisodeSet look-alike that decodes each requested frame from the dataset's video
    (LeRobot's own reader) instead of the frame cache."""

    def __init__(self, store, cached, size):
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        self.ds = LeRobotDataset(store.repo_id, root=store.current_root(), video_backend="pyav")
        self.cached, self.size = cached, size
        self.start = [
            int(self.ds.meta.episodes[e]["dataset_from_index"]) for e in range(self.ds.num_episodes)
        ]

    @property
    def lengths(self):
        return self.cached.lengths

    def __len__(self):
        return len(self.cached)

    def images(self, episode, frame):
        import cv2

        out = []
        for e, t in zip(episode, frame, strict=True):
            img = self.ds[self.start[e] + int(t)]["observation.images.front"]
            img = (img.permute(1, 2, 0).numpy() * 255).astype(np.uint8)
            out.append(cv2.resize(img, self.size, interpolation=cv2.INTER_AREA))
        return np.stack(out)

    def states(self, episode, frame):
        return self.cached.states(episode, frame)


def time_training(model, data, tc, steps):
    from learner.train import Trainer

    trainer = Trainer(model, data, tc)
    trainer.step()  # warm-up
    trainer.data_time = trainer.step_time = 0.0
    for _ in range(steps):
        out = trainer.step()
    trainer.close()
    per_step = trainer.step_time / steps
    return per_step, trainer.data_share, out["pairs"]


@torch.no_grad()
def time_inference(model, images, repeats=30):
    model.eval()
    one = images[:1]
    t = time.perf_counter()
    for _ in range(repeats):
        if model.config.fusion == "late":
            model.embed(one)
        else:
            model(one, one)
    per_image = (time.perf_counter() - t) / repeats
    if model.config.fusion == "late":  # a pair = the head on two stored embeddings
        e = model.embed(images[:64])
        ii = torch.randint(0, 64, (4096,))
        jj = torch.randint(0, 64, (4096,))
        t = time.perf_counter()
        for _ in range(5):
            model.pair_head_indexed(e, ii, jj)
        per_pair = (time.perf_counter() - t) / (5 * 4096)
    else:  # a pair = one encoder pass on the stacked images, batched by 64
        batch = images[:64]
        t = time.perf_counter()
        for _ in range(3):
            model(batch, batch)
        per_pair = (time.perf_counter() - t) / (3 * 64)
    return per_image, per_pair


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=8, help="timed training steps per variant")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument(
        "--minutes", type=float, default=4.0, help="robot minutes of urban data to train on"
    )
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    from configs.schema import load_config
    from learner.data import load_episodes
    from learner.session import open_store
    from models.networks import ViNGNet

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        root = make_site(Path(tmp), args.minutes)
        for encoder, fusion in VARIANTS:
            profile = "cpu" if encoder == "compact" else "paper"
            config = load_config(profile=profile)
            mc = dataclasses.replace(config.model, encoder=encoder, fusion=fusion)
            size = (mc.width, mc.height)
            store = open_store(root, config)
            cached = load_episodes(store, size)
            tc = dataclasses.replace(config.train, seed=0)
            torch.manual_seed(0)
            model = ViNGNet(mc)
            steps = args.steps if encoder == "compact" else max(2, args.steps // 4)
            per_step, share, pairs = time_training(model, cached, tc, steps)
            fly_step, fly_share, _ = time_training(
                model, OnTheFly(store, cached, size), tc, max(2, steps // 2)
            )
            images = cached.images(np.zeros(64, int), np.arange(64) % cached.lengths[0])
            per_image, per_pair = time_inference(model, images)
            frames = tc.batch if fusion == "late" else 2 * tc.batch
            rows.append(
                {
                    "model": f"{encoder}/{fusion} {mc.width}x{mc.height}",
                    "params": sum(p.numel() for p in model.parameters()) / 1e6,
                    "samples/s": tc.batch / per_step,
                    "pairs/s": pairs / per_step,
                    "frames/s": frames / per_step,
                    "wait": share,
                    "fly samples/s": tc.batch / fly_step,
                    "fly wait": fly_share,
                    "ms/image": 1e3 * per_image,
                    "us/pair": 1e6 * per_pair,
                }
            )
            print(f"  {rows[-1]['model']}: {rows[-1]['samples/s']:.0f} samples/s", file=sys.stderr)
    lines = [
        f"## Learner speed ({args.threads} threads, batch 128, {args.steps} timed steps for compact / {max(2, args.steps // 4)} for paper)",
        "",
        "A sample is a frame of a late-fusion batch (whose 128 x 128 ordered pairs are all labelled) or a pair of an early-fusion batch.",
        "",
        "| model | params (M) | samples/s (frame cache) | labelled pairs/s | data wait | samples/s (decoding on the fly) | data wait | inference ms/image | inference µs/pair |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['model']} | {r['params']:.2f} | **{r['samples/s']:.0f}** | {r['pairs/s']:.0f} | {100 * r['wait']:.1f}% | {r['fly samples/s']:.0f} | {100 * r['fly wait']:.0f}% | {r['ms/image']:.1f} | {r['us/pair']:.1f} |"
        )
    lines += [
        "",
        "Late fusion: a pair costs the head on two stored embeddings; early fusion: one encoder pass on the stacked pair.",
    ]
    publish("learner_speed", lines)


if __name__ == "__main__":
    main()
