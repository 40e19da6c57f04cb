"""T between a view and the same place turned or moved a little: what a goal photo looks
like to T when the robot stands at the goal facing another way.

    python benchmarks/t_turns.py --site DIR --checkpoint CKPT [--place urban] [--seed 10]
        [--views 40] [--light same|explored|other] [--name t_turns]

For `--views` poses drawn among the site's recorded frames (the sim's truth), a photo is
rendered there and views from 0, 0.5, 1 and 2 m away (a random direction) turned by 0-90
deg (either way); each cell is T's expected distance from the view to the photo (median,
steps) and the share under `nav.reach_threshold` (T's "reached"). `--light`: both in one
random light (same), both in the light of the site's first exploration (explored), or the
view in another random light than the photo (other). Turning on the spot costs the robot
about a step per 12 deg at the exploration's turning rate (0.7 of `max_angular`, at
`control_hz`). Writes benchmarks/results/<NAME>.md.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import publish, setup  # noqa: E402

TURNS = (0, 10, 20, 30, 45, 60, 90)  # deg
OFFSETS = (0.0, 0.5, 1.0, 2.0)  # m
SEASONS = ("spring", "summer", "autumn", "winter")


def main(argv=None) -> int:
    setup()
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--site", type=Path, required=True)
    ap.add_argument("--checkpoint", type=Path, required=True)
    ap.add_argument("--place", default="urban")
    ap.add_argument("--seed", type=int, default=10, help="the site's place seed")
    ap.add_argument("--views", type=int, default=40)
    ap.add_argument("--light", choices=("same", "explored", "other"), default="same")
    ap.add_argument("--draw", type=int, default=3, help="seed of the poses' and lights' draw")
    ap.add_argument("--name", default="t_turns")
    args = ap.parse_args(argv)

    import numpy as np
    import torch

    from agent.evaluate import explored_conditions, observed_poses
    from agent.robot import SimRobot
    from configs.schema import load_config
    from memory.site import Site, SiteError
    from models import checkpoint as ck
    from models.config import CheckpointError

    try:
        Site.open(args.site)
    except SiteError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    cfg = load_config()
    try:
        model = ck.load(args.checkpoint).model
    except CheckpointError as e:
        print(f"error: checkpoint {args.checkpoint}: {e}", file=sys.stderr)
        return 2
    poses = observed_poses(args.site)
    explored = explored_conditions(args.site)
    if args.light == "explored" and not (explored and "hour" in explored):
        print(f"error: {args.site} records no exploration's light", file=sys.stderr)
        return 2
    head = model.traversability_head
    bins = np.arange(model.config.bins, dtype=np.float64)
    robot = SimRobot(args.place, args.seed, cfg)
    free = robot.ground_truth().free_space
    rng = np.random.default_rng(args.draw)
    lo, hi = cfg.sim.conditions.hours

    def light():
        if args.light == "explored":
            return {"hour": float(explored["hour"]), "season": str(explored["season"])}
        return {"hour": float(rng.uniform(lo, hi)), "season": str(rng.choice(SEASONS))}

    def embed(img):
        return model.embed(model.fit(img[None]))

    def t(view, photo) -> float:
        p = torch.softmax(head.rest(head.from_i(view) + head.from_j(photo)), -1).numpy()[0]
        return float(p @ bins)

    cells = {(a, o): [] for a in TURNS for o in OFFSETS}
    done = 0
    with torch.no_grad():
        while done < args.views:
            p = poses[rng.integers(len(poses))]
            if not free.is_free(p[0], p[1]):
                continue
            robot.start_episode(seed=int(rng.integers(1 << 30)), conditions=light())
            photo = embed(robot.env.world.render_from((float(p[0]), float(p[1]), float(p[2]))))
            if args.light == "other":
                robot.start_episode(seed=int(rng.integers(1 << 30)), conditions=light())
            done += 1
            for o in OFFSETS:
                way = rng.uniform(-math.pi, math.pi)
                x, y = p[0] + o * math.cos(way), p[1] + o * math.sin(way)
                if not free.is_free(x, y):
                    continue
                for a in TURNS:
                    th = float(p[2]) + math.radians(a) * float(rng.choice([-1.0, 1.0]))
                    view = embed(robot.env.world.render_from((float(x), float(y), th)))
                    cells[(a, o)].append(t(view, photo))
    robot.close()
    reach = cfg.nav.reach_threshold
    lines = [
        f"## T from a view to a photo of the same place, turned and moved ({args.place} "
        f"{args.seed}, checkpoint {args.checkpoint.name}, {args.views} photos, light: "
        f"{args.light})",
        "",
        "Median expected steps (share under reach_threshold "
        f"{reach:g}); a turn on the spot costs about a step per 12 deg.",
        "",
        "| turned deg | " + " | ".join(f"{o:g} m away" for o in OFFSETS) + " |",
        "|---|" + "---|" * len(OFFSETS),
    ]
    for a in TURNS:
        row = [
            f"{np.median(cells[(a, o)]):.1f} ({np.mean(np.array(cells[(a, o)]) < reach):.0%})"
            for o in OFFSETS
        ]
        lines.append(f"| {a} | " + " | ".join(row) + " |")
    publish(args.name, lines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
