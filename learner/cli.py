"""The learner's commands (`ving train`, `ving models`), reached from agent/cli.py."""

from __future__ import annotations

from tabulate import tabulate

from memory.index import Index
from memory.site import Site
from models import checkpoint as ckpt_io

METRIC_COLUMNS = [
    ("bin_acc", "bin acc"),
    ("bin_acc_pm2", "±2 bins"),
    ("ordering_acc", "ordering"),
    ("negative_recall", "neg recall"),
    ("pose_err_m", "pose m"),
    ("pose_err_rad", "pose rad"),
]


def metrics_row(m: dict) -> list:
    return [f"{m[k]:.3f}" if isinstance(m.get(k), int | float) else "" for k, _ in METRIC_COLUMNS]


def cmd_train(args, config) -> int:
    from pathlib import Path

    from learner.data import load_episodes
    from learner.session import open_store, train_site
    from memory.site import SiteError

    def log(step, m):
        print(
            f"  step {step}: "
            + "  ".join(f"{label} {m[k]:.3f}" for k, label in METRIC_COLUMNS if k in m),
            flush=True,
        )

    extra = None  # --with: other sites' episodes, mixed into training only
    for other in args.also:
        if Path(other).resolve() == Path(args.site).resolve():
            raise SiteError(f"--with {other} is the site being trained on")
        part = load_episodes(open_store(other, config), (config.model.width, config.model.height))
        extra = part if extra is None else extra.merge(part)
    ckpt = train_site(
        args.site,
        config,
        args.steps,
        start=args.start,
        progress=not args.quiet,
        log=log,
        extra=extra,
    )
    card = ckpt.card
    print(
        tabulate(
            [[ckpt.id, config.model.describe(), card["steps"], *metrics_row(card["metrics"])]],
            headers=["checkpoint", "model", "steps"] + [c for _, c in METRIC_COLUMNS],
        )
    )
    print(
        f"metrics on {card['data']['metrics_on']}; {card['timing']['steps_per_s']} steps/s, {100 * card['timing']['data_share']:.1f}% of each step waiting for data"
    )
    print(f"published {ckpt.path}")
    if args.export:
        print(f"exported to {ckpt_io.copy_to(ckpt, args.export)}")
    return 0


def cmd_models(args, config) -> int:
    site = Site.open(args.site)
    rows = {r["id"]: r for r in Index(site.index_path).db["models"].rows}
    cards = ckpt_io.listing(site.checkpoints)
    if not cards:
        print(f"no checkpoints in {args.site} (train one with `ving train --site {args.site}`)")
        return 0
    table = []
    for c in cards:
        r = rows.get(c["id"], {})
        cfg = c["config"]
        table.append(
            [
                c["id"],
                f"{cfg['encoder']}/{cfg['fusion']} {cfg['width']}x{cfg['height']}",
                c.get("parent") or "",
                c.get("steps"),
                *metrics_row(c.get("metrics", {})),
                "yes" if r.get("promoted") else "",
                r.get("decision", ""),
            ]
        )
    print(
        tabulate(
            table,
            headers=["checkpoint", "model", "parent", "steps"]
            + [c for _, c in METRIC_COLUMNS]
            + ["promoted", "decision"],
        )
    )
    return 0
