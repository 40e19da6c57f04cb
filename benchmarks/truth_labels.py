"""Finetune T and P with pairs of two episodes labelled by the sim's truth (a diagnosis).

T learns positives within one episode and negatives across two (paper, Alg. 1), so a place
two episodes pass, in one light or two, is taught as far. This asks what the trips would
gain if T were told the truth instead: in every frame batch, each pair of frames of two
episodes that the truth puts nearer than d_max steps (`agent.navigate.steps_between`: the
turn to face, the drive at the site's steps per metre, the turn to the heading) is

- `--mode positive`: a positive, labelled with those steps (P keeps its odometry pairs);
- `--mode clean`: neither, so that only the false negatives leave the loss.

Everything else is `ving train`'s (`learner.session.train_site`, the same split, steps and
metrics). The method never reads the truth: the checkpoint's card says "relabel" and its
index row "truth-labelled (benchmark)", and no learner promotes it; it is for
`benchmarks/nav_diagnosis.py --checkpoint`. Measured in `benchmarks/NAVIGATION.md`
("T told the truth across episodes").

    python benchmarks/truth_labels.py --site /tmp/dev --mode positive --steps 800
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import setup  # noqa: E402


def site_steps_per_metre(poses: list[np.ndarray], apart: int = 5) -> float:
    """Frames per metre where the robot drives: over every pair of frames `apart` frames
    apart in one episode that lie more than 0.3 m apart, the median of frames over metres
    (as `nav_diagnosis.steps_per_metre` counts the graph's along edges; pauses and turns
    on the spot left out)."""
    rates = []
    for p in poses:
        if len(p) > apart:
            metres = np.hypot(*(p[apart:, :2] - p[:-apart, :2]).T)
            rates.append(apart / metres[metres > 0.3])
    rates = np.concatenate(rates) if rates else np.zeros(0)
    if not len(rates):
        raise ValueError("no episode drove: no steps per metre")
    return float(np.median(rates))


def truth_relabel(truth: list[np.ndarray], spm: float, d_max: int, mode: str):
    """The Trainer's relabel hook: pairs (i, j) of two episodes whose true poses are fewer
    than d_max steps apart become positives labelled with those steps (`positive`) or leave
    the loss (`clean`). `truth[e]` holds episode row e's true poses, one row per frame."""
    from agent.navigate import steps_between

    if mode not in ("positive", "clean"):
        raise ValueError(f"mode {mode!r}: positive or clean")

    def relabel(episode, frame, labels, positive, negative, mined):
        poses = np.stack([truth[int(e)][int(f)] for e, f in zip(episode, frame, strict=True)])
        b = len(poses)
        steps = steps_between(np.repeat(poses, b, 0), np.tile(poses, (b, 1)), spm).reshape(b, b)
        near = (episode[:, None] != episode[None, :]) & (steps < d_max)
        negative = negative & ~near
        if mode == "positive":
            told = np.clip(np.rint(steps), 0, d_max - 1).astype(labels.dtype)
            labels = np.where(near, told, labels)
            positive = positive | near
            mined = mined | near  # not one episode's odometry: no P label
        return labels, positive, negative, mined

    return relabel


def main() -> int:
    setup()
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--site", type=Path, required=True)
    ap.add_argument("--mode", choices=["positive", "clean"], default="positive")
    ap.add_argument("--from", dest="start", default="pretrained", help="pretrained or a checkpoint")
    ap.add_argument("--steps", type=int, default=800)
    ap.add_argument("--config", help="a YAML file merged over configs/ving.yaml")
    args = ap.parse_args()

    from agent.collect import load_truth
    from configs.schema import load_config
    from learner.session import open_store, train_site
    from memory.site import SiteError

    try:
        config = load_config(args.config)
        store = open_store(args.site, config)
        rows = {int(r["id"]): r for r in store.index.episodes()}
        truth = {i: load_truth(store.site, int(r["dataset_episode"])) for i, r in rows.items()}
        blind = [i for i, t in truth.items() if t is None]
        if blind:
            raise SiteError(
                f"episodes {blind[:5]} of {args.site} have no sim truth (site/truth/): "
                "not a sim site, or a drive the sim did not record"
            )
        spm = site_steps_per_metre(list(truth.values()))
    except (SiteError, ValueError, OSError) as e:
        print(f"truth_labels: error: {e}", file=sys.stderr)
        return 2
    d_max = config.model.d_max

    def relabel(train):
        for i, ep in zip(train.ids, train.episodes, strict=True):
            if len(truth[i]) != len(ep):
                raise SiteError(f"episode {i}: {len(truth[i])} true poses for {len(ep)} frames")
        return truth_relabel([truth[i] for i in train.ids], spm, d_max, args.mode)

    relabel.note = f"sim truth across episodes: {args.mode}, {spm:.2f} steps per metre"
    print(f"{args.site}: {len(rows)} episodes, {spm:.2f} steps per metre; mode {args.mode}")
    try:
        ckpt = train_site(
            args.site,
            config,
            args.steps,
            start=args.start,
            progress=False,
            decision="truth-labelled (benchmark)",
            relabel=relabel,
        )
    except SiteError as e:
        print(f"truth_labels: error: {e}", file=sys.stderr)
        return 2
    m = ckpt.card["metrics"]
    print(
        f"published {ckpt.path}: ordering {m.get('ordering_acc', float('nan')):.3f}, "
        f"negative recall {m.get('negative_recall', float('nan')):.3f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
