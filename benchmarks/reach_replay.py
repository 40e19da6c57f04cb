"""What a "reached" rule by the goal's features would have done, replayed on traced trips.

    python benchmarks/reach_replay.py --run TABLE TRACE [--run TABLE TRACE ...]
        [--matches 35 40 45] [--plan 6 10] [--steps 3] [--radius 3] [--name NAME]

A rule that only ends trips changes nothing before it first fires, so replaying it on the
steps `nav_diagnosis.py --trace` wrote gives its outcome exactly (the sim and the navigator
are deterministic). TABLE is that run's printed table (its stdout), for each trial's
outcome; TRACE its steps. The rule (`nav.reach_close`, `nav.reach_close_matches`): the
goal image's agreeing features at least `--matches` where the plan's cost is under
`--plan` steps, on `--steps` steps in a row. Per rule and run: the trips it would end
within `--radius` m of the goal (the truth's shortest path, `remaining`) that had failed
(+), and those it would end further off that had reached their goal (-). Rules the
navigator already has fired on the traced runs and ended those trips there; a new rule
changes a trip only where it fires first. Writes benchmarks/results/<NAME>.md (default
reach_replay).
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import publish  # noqa: E402
from trace_summary import read  # noqa: E402

ROW = re.compile(r"^\| (\d+(?:\.\d+)?) \| (\d+) \| (\w+) \|")


def outcomes(table: Path, radius: float) -> dict:
    """(d, trial) -> whether the trip reached its goal within `radius` m, from the rows of
    a `nav_diagnosis.py` table (outcome in the third column, the final metres in the
    seventh)."""
    out = {}
    for line in table.read_text().splitlines():
        m = ROW.match(line)
        if m:
            cells = [c.strip() for c in line.split("|")[1:-1]]
            out[(float(m.group(1)), int(m.group(2)))] = (
                cells[2] == "reached" and float(cells[6]) <= radius
            )
    return out


def trips(trace: Path) -> dict:
    """(d, trial) -> its steps, in order (the rows as `trace_summary.read` reads them)."""
    out: dict = {}
    for r in read(trace):
        out.setdefault((float(r["d"]), int(r["trial"])), []).append(r)
    return out


def replay(ok: dict, steps: dict, matches: int, plan: float, k: int, radius: float):
    """(gained, lost): trips the rule ends within `radius` that had failed, and trips it
    ends further off that had reached their goal."""
    gained = lost = 0
    for key, reached in ok.items():
        run = 0
        for r in steps.get(key, []):
            run = run + 1 if r["goal_matches"] >= matches and r["plan_cost"] < plan else 0
            if run >= k:
                near = r["remaining"] <= radius
                gained += near and not reached
                lost += (not near) and reached
                break
    return gained, lost


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", nargs=2, action="append", type=Path, metavar=("TABLE", "TRACE"))
    ap.add_argument("--matches", type=int, nargs="+", default=[35, 40, 45])
    ap.add_argument("--plan", type=float, nargs="+", default=[6.0, 10.0])
    ap.add_argument("--steps", type=int, default=3, help="nav.reach_steps")
    ap.add_argument("--radius", type=float, default=3.0, help="eval.radius, m")
    ap.add_argument("--name", default="reach_replay")
    args = ap.parse_args(argv)
    if not args.run:
        print("reach_replay: give at least one --run TABLE TRACE", file=sys.stderr)
        return 2
    runs = []
    for table, trace in args.run:
        for p in (table, trace):
            if not p.is_file():
                print(f"reach_replay: {p}: no such file", file=sys.stderr)
                return 2
        try:
            ok, steps = outcomes(table, args.radius), trips(trace)
        except SystemExit as e:  # a line of the trace that is not JSON
            print(f"reach_replay: {e}", file=sys.stderr)
            return 2
        except (ValueError, KeyError, IndexError) as e:
            print(
                f"reach_replay: {table} / {trace}: not a nav_diagnosis run ({e})", file=sys.stderr
            )
            return 2
        if not ok:
            print(f"reach_replay: {table}: no trial rows", file=sys.stderr)
            return 2
        runs.append((table, ok, steps))
    stems = [t.stem for t, _, _ in runs]  # a run by its table's name, or its folder's
    unique = len(set(stems)) == len(stems)
    names = [t.stem if unique else t.parent.name for t, _, _ in runs]
    lines = [
        f'Replayed "reached" rules: the goal\'s features on {args.steps} steps in a row where '
        f"the plan's cost is under the bound; + trips ended within {args.radius:g} m that had "
        "failed, - trips ended further off that had reached their goal",
        "",
        "| features | plan under | " + " | ".join(names) + " | all |",
        "|---|---|" + "---|" * (len(names) + 1),
    ]
    try:
        for m in args.matches:
            for p in args.plan:
                cells, g_all, l_all = [], 0, 0
                for _, ok, steps in runs:
                    g, lo = replay(ok, steps, m, p, args.steps, args.radius)
                    cells.append(f"+{g} / -{lo}")
                    g_all, l_all = g_all + g, l_all + lo
                lines.append(f"| {m} | {p:g} | " + " | ".join(cells) + f" | +{g_all} / -{l_all} |")
    except KeyError as e:  # a trace from before nav_diagnosis.py wrote that figure
        print(f"reach_replay: a step has no {e}", file=sys.stderr)
        return 2
    trials = sum(len(ok) for _, ok, _ in runs)
    lines += ["", f"{len(runs)} runs, {trials} trials."]
    publish(args.name, lines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
