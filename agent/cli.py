"""The `ving` command line.

    ving collect  --site DIR --place park [--seed N] --driver teleop|random --minutes M
    ving episodes --site DIR [--kind K] [--outcome O]
    ving sim show --place park [--seed 3] [--out FILE.png]
    ving demo     [--site DIR] [--place park]

Bad input (unknown place, missing site, bad config key, unwritable directory) gets one line
on stderr and exit status 2; nothing already saved is touched.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import traceback
from datetime import datetime
from pathlib import Path

import numpy as np

from agent.goals import GoalError
from agent.missions import MissionError
from agent.robot import RobotFault
from configs import ConfigError
from memory.graph import GraphError
from memory.index import conditions_of
from memory.site import SiteError
from models.config import CheckpointError
from sim.config import PLACES


class UsageError(Exception):
    """Bad arguments that argparse cannot see (a place name, a number out of range)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (argparse prints usage too)
        sys.stderr.write(f"ving: error: {message}\n")
        sys.exit(2)


def _place(name: str) -> str:
    if name not in PLACES:
        raise UsageError(f"unknown place '{name}' (one of {', '.join(PLACES)})")
    return name


def _positive(x: float, what: str) -> float:
    if not x > 0:
        raise UsageError(f"{what} must be positive, got {x}")
    return x


def _config(args):
    from configs.schema import load_config

    return load_config(args.config, getattr(args, "profile", "cpu"))


# commands ------------------------------------------------------------------------------
def cmd_collect(args) -> int:
    from agent.collect import collect, open_site
    from agent.robot import SimRobot

    place = _place(args.place)
    _positive(args.minutes, "--minutes")
    if args.driver not in ("teleop", "random"):
        raise UsageError(f"unknown driver '{args.driver}' (teleop or random)")
    config = _config(args)
    robot = SimRobot(place, args.seed, config)
    try:
        handle = open_site(args.site, robot, config)
        ids = collect(handle, robot, args.driver, args.minutes, config, progress=not args.quiet)
    finally:
        robot.close()
    n = handle.store.num_episodes()
    print(f"saved {len(ids)} episode(s); site {args.site} now holds {n}")
    print(
        f"dataset: {handle.site.dataset}  (LeRobot v3; open with LeRobotDataset(repo_id='{handle.store.repo_id}', root='{handle.site.dataset}'))"
    )
    print(f"index:   {handle.site.index_path}")
    return 0


def cmd_record(args) -> int:
    from agent.collect import open_site, record

    _positive(args.minutes, "--minutes")
    config = _config(args)
    robot = _robot(args, config)
    try:
        handle = open_site(args.site, robot, config)
        ids = record(handle, robot, args.teleop, args.minutes, config)
    finally:
        robot.close()
    print(
        f"saved {len(ids)} episode(s) from the {robot.name}; site {args.site} now holds {handle.store.num_episodes()}"
    )
    return 0


def _episode_table(rows) -> str:
    from tabulate import tabulate

    table = []
    for r in rows:
        cond = conditions_of(r)
        table.append(
            [
                r["id"],
                r["kind"],
                r["place"],
                r["seed"],
                r["driver"],
                r["steps"],
                f"{(r['duration_s'] or 0) / 60:.1f}",
                r["path_length"],
                r["collisions"],
                r["outcome"],
                f"{cond.get('hour', '')}h {cond.get('season', '')}" if cond else "",
                r["dataset_episode"],
                (r["started_at"] or "")[:19],
            ]
        )
    return tabulate(
        table,
        headers=[
            "id",
            "kind",
            "place",
            "seed",
            "driver",
            "steps",
            "min",
            "path m",
            "bumps",
            "outcome",
            "conditions",
            "lerobot ep",
            "started",
        ],
    )


def cmd_episodes(args) -> int:
    from memory.index import Index
    from memory.site import Site

    site = Site.open(args.site)
    index = Index(site.index_path)
    mission = None
    if getattr(args, "mission", None):
        row = index.mission(args.mission)
        if row is None:
            raise UsageError(f"unknown mission '{args.mission}'")
        mission = row["id"]
    since, until = getattr(args, "since", None), getattr(args, "until", None)
    for d in (since, until):
        if d is not None:
            try:
                datetime.fromisoformat(d)
            except ValueError:
                raise UsageError(f"'{d}' is not a date like 2026-12-14") from None
    rows = index.episodes(
        kind=args.kind, outcome=args.outcome, mission=mission, since=since, until=until
    )
    if not rows:
        filtered = args.kind or args.outcome or mission or since or until
        print(f"no episodes in {args.site}" + (" matching the filter" if filtered else ""))
        return 0
    print(_episode_table(rows))
    minutes = sum((r["duration_s"] or 0) for r in rows) / 60
    print(
        f"\n{len(rows)} episode(s), {sum(r['steps'] or 0 for r in rows)} frames, {minutes:.1f} minutes of robot time"
    )
    return 0


def cmd_sim_show(args) -> int:
    from sim.places import load_place_config
    from sim.show import picture, save_png
    from sim.world import SimWorld

    place = _place(args.place)
    config = _config(args)
    out = Path(args.out or f"sim-{place}-{args.seed}.png")
    if not out.parent.is_dir():
        raise UsageError(f"cannot write {out}: no directory {out.parent}")
    world = SimWorld(place, args.seed, config.sim, load_place_config(place, config.place))
    try:
        save_png(out, picture(world))
    except OSError as e:
        raise UsageError(str(e)) from None
    finally:
        world.close()
    print(f"wrote {out}")
    return 0


def cmd_train(args) -> int:
    from learner.cli import cmd_train as train

    _positive(args.steps, "--steps")
    return train(args, _config(args))


def cmd_models(args) -> int:
    from learner.cli import cmd_models as models

    return models(args, None)


def cmd_import(args) -> int:
    from agent.collect import open_import_site
    from memory.importers import FORMATS, import_trajectories, read

    if args.format not in FORMATS:
        raise UsageError(f"unknown format '{args.format}' (one of {', '.join(FORMATS)})")
    if args.fps is not None:
        _positive(args.fps, "--fps")
    config = _config(args)
    handle = open_import_site(args.site, config)
    max_steps = max(2, int(round(config.collect.episode_minutes * 60 * handle.store.fps)))
    ids = import_trajectories(
        handle.store,
        read(args.format, args.path, args.fps),
        args.format,
        max_steps,
        progress=None if args.quiet else lambda n: print(f"  saved episode {n}", flush=True),
    )
    print(
        f"imported {len(ids)} episode(s) from {args.path}; site {args.site} now holds {handle.store.num_episodes()}"
    )
    return 0


def cmd_graph_build(args) -> int:
    from learner.graphs import rebuild_graph

    out = rebuild_graph(
        args.site, _config(args), args.checkpoint, dense=True if args.dense else None
    )
    print(_graph_table(out))
    print(
        f"published {out['path']}  (embed {out['timing']['embed_s']} s, build {out['timing']['build_s']} s, from {out['observations']} observations)"
    )
    return 0


def _graph_table(st: dict) -> str:
    from tabulate import tabulate

    cols = [
        "nodes",
        "edges",
        "components",
        "largest_component",
        "mean_out_degree",
        "max_out_degree",
    ]
    return tabulate(
        [[st.get("id", "")] + [st[c] for c in cols]], headers=["graph"] + cols, floatfmt=".1f"
    )


def cmd_graph_stats(args) -> int:
    from learner.graphs import graph_path
    from memory import graph as graph_io

    path = graph_path(args.site, args.graph)
    g, _, meta = graph_io.load(path)
    print(_graph_table({"id": meta.get("id", path.name), **graph_io.stats(g)}))
    print(f"checkpoint {meta.get('checkpoint')}; {meta.get('observations')} observations; {path}")
    if args.png:
        from agent.maps import draw_graph, edge_audit, node_positions
        from memory.index import Index
        from memory.site import Site
        from sim.show import save_png
        from sim.world import SimWorld

        site = Site.open(args.site)
        row = Index(site.index_path).site()
        if not row or row.get("place") is None:
            raise UsageError(
                f"site {args.site} is not a sim place: there is no true map to draw on"
            )
        pos = node_positions(site, g)
        config = _config(args)
        from sim.places import load_place_config

        world = SimWorld(
            row["place"],
            int(row["seed"]),
            config.sim,
            load_place_config(row["place"], config.place),
        )
        save_png(args.png, draw_graph(world, g, pos))
        print(f"wrote {args.png} ({len(pos)} of {g.number_of_nodes()} nodes have true positions)")
        audit = edge_audit(world, g, pos, config.sim.robot.control_hz, config.sim.robot.max_linear)
        print(
            f"by the sim's truth: {100 * audit['too_long']:.1f}% of edges are longer than their steps allow, {100 * audit['through_obstacles']:.1f}% cross something that blocks"
        )
    return 0


def _sim_site(root):
    from memory.index import Index
    from memory.site import Site

    site = Site.open(root)
    row = Index(site.index_path).site()
    if not row or row.get("place") is None:
        raise UsageError(f"site {root} records no sim place to drive in")
    return site, row


def _robot(args, config):
    """The robot a command drives: a LeRobot robot with --robot, else the site's sim place."""
    if getattr(args, "robot", None):
        from agent.lerobot_robots import ROBOTS, make_robot

        if args.robot not in ROBOTS:
            raise UsageError(f"unknown robot '{args.robot}' (one of {', '.join(ROBOTS)})")
        cam = config.sim.camera
        return make_robot(args.robot, config, (cam.width, cam.height))
    from agent.robot import SimRobot

    _, row = _sim_site(args.site)
    return SimRobot(row["place"], int(row["seed"]), config)


def cmd_navigate(args) -> int:
    from agent.navigate import GoalNotLocalized
    from agent.trips import Trips

    config = _config(args)
    goal_node, goal_image = None, None
    if args.goal.isdigit():
        goal_node = int(args.goal)
    else:
        from agent.goals import read_image

        goal_image = read_image(args.goal)
    start = None
    if args.start:
        start = tuple(float(v) for v in args.start.split(","))
        if len(start) != 3:
            raise UsageError("--start takes x,y,yaw")
    if start is not None and args.robot:
        raise UsageError("--start places the sim robot; a real robot starts where it stands")
    from memory.site import Site

    Site.open(args.site)  # a missing site is an error before any robot moves
    robot = _robot(args, config)
    try:
        trips = Trips(args.site, robot, config, args.graph)
        robot.start_episode(seed=args.seed, pose=start)
        try:
            trip = trips.go(goal_image, node=goal_node, label=args.goal)
        except GoalNotLocalized as e:
            raise UsageError(f"goal {args.goal}: {e}") from None
    finally:
        robot.close()
    r = trip.result
    if r.fault:  # the frames driven so far are saved as a failed episode
        raise RobotFault(f"{r.fault} (episode {trip.episode_id} saved as {r.outcome})")
    p95 = float(np.percentile(r.step_ms, 95)) if r.step_ms else 0.0
    print(
        f"episode {trip.episode_id}: {r.outcome} after {r.steps} steps ({r.steps / robot.rate_hz:.0f} s), {r.path_length:.1f} m, {r.collisions} bump(s); T to goal {r.to_goal:.1f} steps; control step p95 {p95:.1f} ms"
    )
    print(f"review: ving review {trip.episode_id} --site {args.site}  ({trip.recording})")
    return 0 if r.outcome == "reached" else 1


def cmd_goals(args) -> int:
    from tabulate import tabulate

    from agent import goals as goals_io
    from memory.index import Index
    from memory.site import Site

    site = Site.open(args.site)
    index = Index(site.index_path)
    if args.goals_command == "list":
        rows = index.goals()
        if not rows:
            print(f"no goals in {args.site} yet (ving goals add --site {args.site} NAME IMAGE)")
            return 0
        print(
            tabulate(
                [
                    [
                        g["id"],
                        g["name"],
                        f"{g['width']}x{g['height']}",
                        g["source"],
                        g["created_at"],
                    ]
                    for g in rows
                ],
                headers=["id", "name", "image", "from", "added"],
            )
        )
        return 0
    if args.goals_command == "remove":
        if not index.remove_goal(args.name):
            raise UsageError(f"unknown goal '{args.name}'")
        print(f"removed goal '{args.name}'")
        return 0
    if (args.image is None) == (args.node is None):
        raise UsageError("give the goal as an IMAGE file or --node ID, one of them")
    if args.image is not None:
        image, source, node = goals_io.read_image(args.image), f"photo {args.image}", None
    else:
        from agent.collect import open_import_site
        from learner.graphs import graph_path
        from memory import graph as graph_io

        gdir = graph_path(args.site)
        g, _, meta = graph_io.load(gdir)
        handle = open_import_site(args.site, _config(args))
        image = goals_io.node_image(handle.store, g, args.node)
        source, node = f"node {args.node} of graph {meta.get('id', gdir.name)}", args.node
    gid = goals_io.add(index, args.name, image, source, node)
    print(f"goal {gid} '{args.name}': {image.shape[1]}x{image.shape[0]} from {source}")
    return 0


def cmd_mission_run(args) -> int:
    from agent import missions

    config = _config(args)
    m = missions.load(args.file, config.mission.timezone)
    from memory.site import Site

    Site.open(args.site)
    robot = _robot(args, config)
    try:
        runner = missions.MissionRunner(args.site, m, robot, config)
        robot.start_episode(seed=args.seed)
        if args.realtime or args.robot:  # a real robot lives in real time
            done = runner.run_realtime(max_runs=args.runs, seconds=args.seconds)
        else:
            done = runner.run_virtual(hours=args.hours, max_runs=args.runs)
    finally:
        robot.close()
    reached = sum(d["reached"] for d in done)
    goals = sum(len(d["rows"]) for d in done)
    print(f"{len(done)} run(s) of '{m.name}': {reached} of {goals} goals reached")
    for d in done:
        print(f"  run {d['number']}: {d['reached']}/{len(d['rows'])} reached; report {d['report']}")
    nxt = runner.next_runs(1)
    if nxt:
        print(f"next run: {nxt[0].isoformat(timespec='minutes')}")
    return 0


def cmd_mission_status(args) -> int:
    from tabulate import tabulate

    from agent import missions
    from memory.index import Index
    from memory.site import Site

    index = Index(Site.open(args.site).index_path)
    config = _config(args)
    entries = missions.status(index, args.name)
    if not entries:
        print(f"no missions in {args.site} yet")
        return 0
    for e in entries:
        row = e["mission"]
        st = json.loads(row["clock"]) if row.get("clock") else {}
        nxt = missions.next_from_state(row, st, config.mission.timezone, 3)
        rt = missions.realtime_next(args.site, row["name"])
        if rt is not None:  # run with --realtime: APScheduler's job store knows
            when = f"next (job store): {rt.isoformat(timespec='seconds')}"
        else:  # the sim's virtual clock, saved with each run
            when = "next (sim clock): " + (
                ", ".join(t.isoformat(timespec="seconds") for t in nxt) or "none"
            )
        print(f"{row['kind']} '{row['name']}': {st.get('runs', 0)} run(s) done; {when}")
        table = [
            [
                r["id"],
                (r["scheduled_for"] or "")[:16],
                r["status"],
                f"{r['reached'] or 0}/{r['goals'] or 0}",
                r["report"] or json.loads(r["info"] or "{}").get("why", ""),
            ]
            for r in e["runs"][-args.last :]
        ]
        if table:
            print(tabulate(table, headers=["run", "scheduled", "status", "reached", "report"]))
    return 0


def cmd_review(args) -> int:
    from agent import review
    from memory.index import Index
    from memory.site import Site
    from sim.show import save_png

    site = Site.open(args.site)
    row = Index(site.index_path).episode(args.episode)
    if row is None:
        raise UsageError(f"no episode {args.episode} in {args.site}")
    path = Path(row["recording"] or site.recordings / f"{args.episode}.rrd")
    if not path.is_file():
        raise UsageError(f"episode {args.episode} has no recording ({path} is missing)")
    if args.png:
        try:
            save_png(args.png, review.picture(path))
        except ValueError as e:
            raise UsageError(str(e)) from None
        print(f"wrote {args.png}")
    if args.save:
        print(f"wrote {review.save_copy(path, args.save)}")
    if not (args.png or args.save):
        try:
            proc = review.open_viewer(path, web=args.web)
        except OSError as e:
            raise UsageError(f"cannot start the Rerun viewer ({e}); try --save or --png") from None
        print(f"opened {path} in the Rerun viewer" + (" (web)" if args.web else ""))
        if args.web:
            proc.wait()
    return 0


def cmd_eval(args) -> int:
    from agent.evaluate import VARIANTS, evaluate, write_results

    if args.generalization:
        return _eval_generalization(args)
    place = _place(args.place)
    variants = tuple(args.variants) if args.variants else VARIANTS
    bad = [v for v in variants if v not in VARIANTS]
    if bad:
        raise UsageError(f"unknown variant {bad[0]!r} (one of {', '.join(VARIANTS)})")
    if args.trials < 1 or any(d <= 0 for d in args.distances):
        raise UsageError("--trials and --distances must be positive")
    config = _config(args)
    out = Path(args.out)
    rows = evaluate(
        place, args.distances, args.trials, args.seeds, config, config.eval, out / "eval", variants
    )
    if not rows:
        raise UsageError(
            "no trial could be set up (no start at those distances from an observed place)"
        )
    print(write_results(rows, args.distances, out, f"eval_{place}", variants, config.eval))
    print(f"wrote {out / f'eval_{place}.md'}, .csv and .png")
    return 0


def _eval_generalization(args) -> int:
    from agent import generalization as gen

    places = [_place(p) for p in (args.places or gen.PLACES)]
    variants = tuple(args.variants) if args.variants else tuple(gen.MODES)
    bad = [v for v in variants if v not in gen.MODES]
    if bad:
        raise UsageError(f"unknown variant {bad[0]!r} (one of {', '.join(gen.MODES)})")
    _positive(args.minutes, "--minutes")
    marks = sorted({m for m in (args.marks or [0, 20, args.minutes]) if m <= args.minutes})
    if any(m < 0 for m in marks) or args.trials < 1 or any(d <= 0 for d in args.distances):
        raise UsageError("--marks, --trials and --distances must be positive")
    config = _config(args)
    out = Path(args.out)
    rows = gen.generalize(
        places,
        args.seeds,
        marks,
        args.trials,
        args.distances,
        config,
        out / "eval",
        variants,
        source_seed=args.source_seed,
    )
    if not any(r["place"] != "urban" for r in rows):
        raise UsageError(
            "no trial could be set up (no start at those distances from an observed place)"
        )
    print(gen.write_results(rows, marks, out))
    print(f"wrote {out / 'eval_generalization.md'}, .csv and .png")
    return 0


def cmd_practice(args) -> int:
    from agent.practice import Practice
    from configs.schema import load_config

    _positive(args.minutes, "--minutes")
    overrides = {}
    if args.explore_minutes is not None:
        overrides["practice"] = {"explore_minutes": args.explore_minutes}
    if getattr(args, "max_speed", None) is not None:
        overrides.setdefault("practice", {})["max_speed"] = args.max_speed
    if getattr(args, "adapt_first", None) is not None:
        overrides.setdefault("practice", {})["adapt_first"] = args.adapt_first
    if args.mode or args.source:
        overrides["learner"] = {
            **({"mode": args.mode} if args.mode else {}),
            **({"source_site": str(Path(args.source).resolve())} if args.source else {}),
        }
    config = load_config(args.config, args.profile, overrides)
    if args.source:
        from memory.site import Site

        Site.open(args.source)
    if args.robot:
        robot = _robot(args, config)
    else:
        from agent.robot import SimRobot

        place, seed = args.place, args.seed
        if place is None:  # an existing sim site knows its place
            try:
                _, row = _sim_site(args.site)
                place, seed = row["place"], int(row["seed"])
            except (SiteError, UsageError):
                raise UsageError("give --place (a sim place) or --robot") from None
        robot = SimRobot(_place(place), seed, config)
    try:
        p = Practice(
            args.site,
            robot,
            config,
            start=args.start,
            config_path=_write_overrides(args, overrides),
            profile=args.profile,
            learner=not args.no_learner,
            say=lambda m: print(m, flush=True),
        )
        p.prepare()
        out = p.run(args.minutes)
    finally:
        robot.close()
    ok = sum(t.reached for t in out.trips)
    print(
        f"practised {len(out.trips)} trips ({ok} reached), {out.swaps} model swap(s), {out.learner_restarts} learner restart(s); report {out.report}"
    )
    return 0


def _write_overrides(args, overrides: dict) -> str | None:
    """The learner process gets the same configuration: the file and the flags' overrides."""
    if not overrides:
        return args.config
    import yaml

    import configs

    data = configs.read_yaml(args.config) if args.config else {}
    merged = configs.merge(data, overrides)
    site = Path(args.site)
    site.mkdir(parents=True, exist_ok=True)
    path = site / "practice-config.yaml"
    path.write_text(yaml.safe_dump(merged))
    return str(path)


def cmd_learner(args) -> int:
    from learner import daemon

    config = _config(args)
    out = daemon.run(args.site, config, parent=args.parent, once=args.once, max_s=args.seconds)
    for r in out:
        print(
            json.dumps(
                {
                    k: v
                    for k, v in r.items()
                    if k in ("job", "done", "why", "checkpoint", "promote", "graph", "nodes")
                }
            )
        )
    return 0


def cmd_demo(args) -> int:
    """The main job on the embedded world: self-practice in a held-out place, starting from
    the shipped source model."""
    args.start, args.robot, args.no_learner, args.source = "pretrained", None, False, None
    args.mode = None
    print(
        f"ving demo: practice in '{args.place}' (held out: the source model learned in urban) for {args.minutes:g} minute(s) of robot time, after {args.explore_minutes:g} minute(s) of exploration"
        + (
            "; adapting to it first"
            if args.adapt_first
            else "; the first trips with the source model, while the learner adapts it"
        )
    )
    return cmd_practice(args)


# parser --------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="ving", description="ViNG: learn to navigate a new place from the robot's own camera."
    )
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    def with_config(sp):
        sp.add_argument("--config", help="YAML file merged over configs/ving.yaml")
        sp.add_argument(
            "--profile",
            default="cpu",
            help="cpu (default: compact late-fusion model) or paper (MobileNet, early fusion)",
        )
        return sp

    c = with_config(sub.add_parser("collect", help="record exploration episodes in a sim place"))
    c.add_argument("--site", required=True, help="site directory (created if missing)")
    c.add_argument("--place", required=True, help=f"sim place: {', '.join(PLACES)}")
    c.add_argument("--seed", type=int, default=0, help="place seed (same seed, same place)")
    c.add_argument(
        "--driver", default="teleop", help="teleop (scripted person) or random (random walk)"
    )
    c.add_argument("--minutes", type=float, default=5.0, help="minutes of robot time")
    c.add_argument("--quiet", action="store_true", help="no progress bar")
    c.set_defaults(func=cmd_collect)

    rc_ = with_config(
        sub.add_parser("record", help="record teleoperated exploration with a real robot")
    )
    rc_.add_argument("--robot", required=True, help="earthrover or lekiwi (through LeRobot)")
    rc_.add_argument("--site", required=True, help="site directory (created if missing)")
    rc_.add_argument(
        "--teleop",
        default="keyboard",
        help="keyboard or gamepad (LeRobot teleoperators), or random (a random walk)",
    )
    rc_.add_argument("--minutes", type=float, default=5.0, help="minutes of robot time")
    rc_.set_defaults(func=cmd_record)

    e = sub.add_parser("episodes", help="list a site's episodes")
    e.add_argument("--site", required=True)
    e.add_argument("--kind", help="explore, practice, patrol, delivery, import")
    e.add_argument("--outcome", help="e.g. completed, reached, timeout")
    e.add_argument("--mission", help="episodes of this mission")
    e.add_argument("--since", help="started on or after this date/time (2026-12-14)")
    e.add_argument("--until", help="started on or before this date (inclusive) or time")
    e.set_defaults(func=cmd_episodes)

    s = sub.add_parser("sim", help="the embedded MuJoCo world")
    ssub = s.add_subparsers(dest="sim_command", required=True, parser_class=_Parser)
    show = with_config(ssub.add_parser("show", help="PNG of first-person views and a top-down map"))
    show.add_argument("--place", required=True)
    show.add_argument("--seed", type=int, default=0)
    show.add_argument("--out", help="PNG path (default sim-<place>-<seed>.png)")
    show.set_defaults(func=cmd_sim_show)

    t = with_config(sub.add_parser("train", help="train T and P on a site's episodes"))
    t.add_argument("--site", required=True)
    t.add_argument(
        "--from", dest="start", help="checkpoint directory to start from, or 'pretrained'"
    )
    t.add_argument("--steps", type=int, default=2000, help="gradient steps (batch 128)")
    t.add_argument("--export", help="also copy the checkpoint to this directory")
    t.add_argument(
        "--with",
        dest="also",
        action="append",
        default=[],
        metavar="SITE",
        help="another site whose episodes are all mixed into training (not the metrics); repeatable",
    )
    t.add_argument("--quiet", action="store_true")
    t.set_defaults(func=cmd_train)

    m = sub.add_parser("models", help="a site's checkpoints with their offline metrics")
    m.add_argument("--site", required=True)
    m.set_defaults(func=cmd_models)

    im = with_config(sub.add_parser("import", help="bring existing trajectories into a site"))
    im.add_argument("--site", required=True)
    im.add_argument("--format", required=True, help="gnm, kitti or lerobot")
    im.add_argument(
        "--fps",
        type=float,
        help="frame rate of the source (default: gnm 4, kitti 10, lerobot its own)",
    )
    im.add_argument("--quiet", action="store_true")
    im.add_argument("path")
    im.set_defaults(func=cmd_import)

    gr = sub.add_parser("graph", help="the topological graph over a site's observations")
    gsub = gr.add_subparsers(dest="graph_command", required=True, parser_class=_Parser)
    gb = with_config(
        gsub.add_parser("build", help="embed the site's observations and build the pruned graph")
    )
    gb.add_argument("--site", required=True)
    gb.add_argument(
        "--checkpoint",
        help="checkpoint directory or 'pretrained' (default: the site's newest promoted)",
    )
    gb.add_argument("--dense", action="store_true", help="the no-pruning ablation")
    gb.set_defaults(func=cmd_graph_build)
    gs = with_config(
        gsub.add_parser("stats", help="nodes, edges, components, degree; --png draws it")
    )
    gs.add_argument("--site", required=True)
    gs.add_argument("--graph", help="graph directory (default: the newest)")
    gs.add_argument("--png", help="draw the graph over the sim place's true map")
    gs.set_defaults(func=cmd_graph_stats)

    nv = with_config(sub.add_parser("navigate", help="drive to a goal photo or remembered node"))
    nv.add_argument("--site", required=True)
    nv.add_argument("--goal", required=True, help="goal image file, or a graph node id")
    nv.add_argument("--graph", help="graph directory (default: the site's newest)")
    nv.add_argument("--start", help="sim only: start pose x,y,yaw (default: a random free pose)")
    nv.add_argument("--seed", type=int, default=0, help="episode seed (start pose, conditions)")
    nv.add_argument("--robot", help="drive a real robot (earthrover, lekiwi) instead of the sim")
    nv.set_defaults(func=cmd_navigate)

    ev = with_config(sub.add_parser("eval", help="the paper's navigation table in a sim place"))
    ev.add_argument("--place", default="urban")
    ev.add_argument("--distances", type=float, nargs="+", default=[10, 20, 30, 40, 50])
    ev.add_argument("--trials", type=int, default=3, help="trials per distance per seed")
    ev.add_argument(
        "--seeds",
        type=int,
        nargs="+",
        default=[10],
        help="place seeds (the source model never saw urban 10+)",
    )
    ev.add_argument(
        "--variants",
        nargs="+",
        help="subset of: ViNG, 'No pruning', 'Only positives', 'Direct actions', 'Random walk'",
    )
    ev.add_argument("--out", default="benchmarks/results", help="where the table, CSV and plot go")
    ev.add_argument(
        "--generalization",
        action="store_true",
        help="the paper's generalization table: Source / Target / Finetune after practice in new places",
    )
    ev.add_argument("--places", nargs="+", help="--generalization: new places (default: all four)")
    ev.add_argument(
        "--minutes", type=float, default=60.0, help="--generalization: minutes of practice"
    )
    ev.add_argument(
        "--marks",
        type=float,
        nargs="+",
        help="--generalization: minutes of practice at which to evaluate (default: 0 20 MINUTES)",
    )
    ev.add_argument(
        "--source-seed",
        type=int,
        default=0,
        help="--generalization: urban town whose data is mixed into finetuning and that checks forgetting",
    )
    ev.set_defaults(func=cmd_eval)

    go = sub.add_parser("goals", help="named goal photos of a site")
    gosub = go.add_subparsers(dest="goals_command", required=True, parser_class=_Parser)
    ga = with_config(gosub.add_parser("add", help="add a goal from a photo or a remembered node"))
    ga.add_argument("--site", required=True)
    ga.add_argument("name")
    ga.add_argument("image", nargs="?", help="photo of the destination (any size)")
    ga.add_argument("--node", type=int, help="a node of the site's newest graph instead")
    ga.set_defaults(func=cmd_goals)
    gl = gosub.add_parser("list", help="the site's goals")
    gl.add_argument("--site", required=True)
    gl.set_defaults(func=cmd_goals)
    gr_ = gosub.add_parser("remove", help="forget a goal")
    gr_.add_argument("--site", required=True)
    gr_.add_argument("name")
    gr_.set_defaults(func=cmd_goals)

    mi = sub.add_parser("mission", help="patrols and deliveries on a schedule")
    misub = mi.add_subparsers(dest="mission_command", required=True, parser_class=_Parser)
    mr = with_config(misub.add_parser("run", help="run a mission file (YAML)"))
    mr.add_argument("file")
    mr.add_argument("--site", required=True)
    mr.add_argument(
        "--realtime",
        action="store_true",
        help="wall-clock time through APScheduler (default in the sim: a virtual clock)",
    )
    mr.add_argument("--hours", type=float, help="virtual clock: stop after this many hours")
    mr.add_argument("--runs", type=int, help="stop after this many runs")
    mr.add_argument("--for", dest="seconds", type=float, help="realtime: stop after this long (s)")
    mr.add_argument("--seed", type=int, default=0, help="sim: the robot's first pose")
    mr.add_argument("--robot", help="a real robot (earthrover, lekiwi) instead of the sim")
    mr.set_defaults(func=cmd_mission_run)
    ms = with_config(misub.add_parser("status", help="next runs and past results"))
    ms.add_argument("--site", required=True)
    ms.add_argument("name", nargs="?")
    ms.add_argument("--last", type=int, default=10, help="runs shown per mission")
    ms.set_defaults(func=cmd_mission_status)

    rv = sub.add_parser("review", help="an episode's Rerun recording")
    rv.add_argument("episode", type=int)
    rv.add_argument("--site", required=True)
    rv.add_argument("--save", help="copy the recording to FILE.rrd")
    rv.add_argument("--web", action="store_true", help="serve the web viewer instead")
    rv.add_argument("--png", help="a still of the review (camera, goal, paths, T to goal)")
    rv.set_defaults(func=cmd_review)

    pr = with_config(sub.add_parser("practice", help="self-practice in a place (the main job)"))
    pr.add_argument("--site", required=True)
    pr.add_argument("--place", help=f"sim place: {', '.join(PLACES)}")
    pr.add_argument("--seed", type=int, default=0, help="place seed")
    pr.add_argument("--robot", help="a real robot (earthrover, lekiwi) instead of the sim")
    pr.add_argument(
        "--from", dest="start", default="pretrained", help="starting checkpoint or 'pretrained'"
    )
    pr.add_argument("--minutes", type=float, default=60.0, help="minutes of robot experience")
    pr.add_argument("--explore-minutes", type=float, help="teleop first (default 20)")
    pr.add_argument("--mode", help="learner: finetune (default), target or source")
    pr.add_argument("--source", help="a site of source-place data mixed into finetuning")
    pr.add_argument("--no-learner", action="store_true", help="practise without training")
    pr.add_argument(
        "--max-speed", type=float, help="sim: robot time per wall time at most (0: no limit)"
    )
    pr.add_argument(
        "--adapt-first",
        action=argparse.BooleanOptionalAction,
        help="one finetune on the exploration before the first self-goal (practice.adapt_first)",
    )
    pr.set_defaults(func=cmd_practice)

    le = with_config(sub.add_parser("learner", help="the background learner of a site"))
    le.add_argument("--site", required=True)
    le.add_argument("--parent", type=int, help="exit when this process is gone")
    le.add_argument("--once", action="store_true", help="one finetune check and one rebuild")
    le.add_argument("--for", dest="seconds", type=float, help="stop after this long (s)")
    le.set_defaults(func=cmd_learner)

    d = with_config(sub.add_parser("demo", help="the main job on the embedded world"))
    d.add_argument("--site", default="demo-site")
    d.add_argument("--place", default="park")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--minutes", type=float, default=30.0, help="practice, robot time")
    d.add_argument("--explore-minutes", type=float, default=10.0)
    d.add_argument(
        "--max-speed",
        type=float,
        default=4.0,
        help="robot time per wall time at most, so that the learner keeps up",
    )
    d.add_argument(
        "--adapt-first",
        action=argparse.BooleanOptionalAction,
        default=False,
        help="adapt before practising, as `ving practice` does (default: no, so that the "
        "demo starts with the source model and shows practice improving it: the paper's Fig. 8)",
    )
    d.set_defaults(func=cmd_demo)
    return p


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("HF_HUB_OFFLINE", "1")  # a site is local; never wait on the Hub
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (
        UsageError,
        ConfigError,
        SiteError,
        CheckpointError,
        GraphError,
        GoalError,
        MissionError,
        RobotFault,
    ) as e:
        sys.stderr.write(f"ving: error: {e}\n")
        return 2
    except BrokenPipeError:  # `ving episodes | head`: the reader left, nothing is wrong
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except KeyboardInterrupt:
        sys.stderr.write("ving: interrupted; every saved episode is kept\n")
        return 130
    except Exception as e:  # a bug: one line, the traceback on request
        if os.environ.get("VING_DEBUG"):
            traceback.print_exc()
        sys.stderr.write(
            f"ving: internal error: {type(e).__name__}: {e} (VING_DEBUG=1 shows the traceback)\n"
        )
        return 1


if __name__ == "__main__":
    sys.exit(main())
