"""Missions: patrols and deliveries to named goals, on a schedule.

A mission file (YAML):

    kind: patrol                   # an ordered list of goals, repeated
    goals: [gate, fountain, shed]  # names from `ving goals list`
    every: 30m                     # an interval (s, m, h) ...
    between: [8, 18]               # ... inside daily hours (08:00 up to 18:00), optional
    # cron: "*/30 8-17 * * *"      # ... or a cron expression instead of every/between
    start: 2026-12-15T08:00        # optional first and last times
    end: 2026-12-15T18:00
    runs: 20                       # optional: stop after this many runs

    kind: delivery                 # destinations, visited once
    destinations: [door-a, door-b]
    order: shortest                # or given (the default)
    at: 2026-12-15T10:00           # optional; default now

    sim:                           # sim only
      dock: [2.0, -3.0, 1.57]      # every run starts here (true x, y, yaw; default: where
                                   # the last run ended)
      changes:                     # change the place between runs
        - before_run: 2            # from the second run on, these boxes (x, y, half size) stand
          obstacles: [[3.0, 4.0, 0.4]]
        - before_run: 3
          obstacles: []            # ... and are gone again

Schedules are APScheduler triggers (interval, cron, date; an interval inside daily hours is
an AndTrigger of the two). The policy, the same for both clocks:
- one run at a time (max_instances 1): a fire time that comes while a run is still going is
  skipped, and recorded as such;
- runs missed while ving was not running are coalesced into one run if the newest is within
  `mission.misfire_grace_s`, else recorded as missed.
With `--realtime` (and on a real robot) an APScheduler BackgroundScheduler runs the job,
with its SQLAlchemy job store in `site/schedule.db`, so a restart resumes the schedule: the
job keeps its next run time. In the sim, by default, a virtual clock steps through the same
trigger's fire times and advances with robot time, so that a day of patrols runs in minutes;
the clock is saved with each run and a restart resumes from it. APScheduler has no
simulated clock of its own, hence this loop; the fire times are APScheduler's.

Each run writes a report (`site/reports/<mission>/<run>.md`, thumbnails beside it): one row
per goal, reached or not, time, path length, and the inspection's discrepancy between the
arrival view and the goal's image, with the change against that goal's previous runs.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import logging
import re
import threading
import time
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from pathlib import Path
from zoneinfo import ZoneInfo

import numpy as np
import yaml

from agent.config import MissionConfig
from agent.robot import RobotFault


class MissionError(Exception):
    """A mission file that cannot be used: names the file, line and key."""


KINDS = ("patrol", "delivery")
KEYS = {
    "patrol": {"kind", "name", "goals", "every", "between", "cron", "start", "end", "runs", "sim"},
    "delivery": {"kind", "name", "destinations", "order", "at", "sim"},
}


@dataclass
class Change:
    before_run: int
    obstacles: list


@dataclass
class Mission:
    name: str
    kind: str
    goals: list[str]
    every_s: float | None = None
    between: tuple[int, int] | None = None
    cron: str | None = None
    start: datetime | None = None
    end: datetime | None = None
    runs: int | None = None
    order: str = "given"
    at: datetime | None = None
    changes: list[Change] = field(default_factory=list)
    dock: tuple | None = None  # sim: every run starts from this true pose (x, y, yaw)
    source: str = ""  # the file's text, for the index

    @property
    def digest(self) -> str:
        return hashlib.sha256(self.source.encode()).hexdigest()[:16]

    def trigger(self, tz):
        """The APScheduler trigger of this mission's schedule."""
        from apscheduler.triggers.cron import CronTrigger
        from apscheduler.triggers.date import DateTrigger
        from apscheduler.triggers.interval import IntervalTrigger

        if self.kind == "delivery":
            return DateTrigger(run_date=self.at or datetime.now(tz), timezone=tz)
        window = {"start_date": self.start, "end_date": self.end, "timezone": tz}
        if self.cron:  # the five crontab fields, as CronTrigger.from_crontab reads them
            minute, hour, day, month, dow = self.cron.split()
            return CronTrigger(
                minute=minute, hour=hour, day=day, month=month, day_of_week=dow, **window
            )
        if self.between is None:
            start = self.start or datetime.now(tz).replace(
                hour=0, minute=0, second=0, microsecond=0
            )
            return IntervalTrigger(seconds=self.every_s, **{**window, "start_date": start})
        # an interval inside daily hours as one cron trigger (APScheduler 3's AndTrigger of an
        # interval and a cron never settles: the interval ignores `now` once it has fired)
        lo, hi = self.between
        hours = f"{lo}-{hi - 1}"
        s = int(self.every_s)
        if s < 60:
            return CronTrigger(second=f"*/{s}", hour=hours, **window)
        if s < 3600:
            return CronTrigger(minute=f"*/{s // 60}", hour=hours, **window)
        return CronTrigger(minute=0, hour=f"{hours}/{s // 3600}", **window)


def _even(seconds: float) -> bool:
    """An interval that a daily window can hold as a cron step: it divides a minute, an hour
    or a day into whole parts."""
    s = int(seconds)
    if s != seconds:
        return False
    if s < 60:
        return 60 % s == 0
    if s < 3600:
        return s % 60 == 0 and 60 % (s // 60) == 0
    return s % 3600 == 0 and 24 % (s // 3600) == 0


_DURATION = re.compile(r"^\s*(\d+(?:\.\d+)?)\s*(s|sec|m|min|h|hr|d)?\s*$")


def parse_duration(text) -> float:
    """'30m', '2h', '45s', '1.5h' or a number of seconds -> seconds."""
    m = _DURATION.match(str(text))
    if not m:
        raise ValueError(f"'{text}' is not a duration like 30s, 30m or 2h")
    unit = {"s": 1, "sec": 1, "m": 60, "min": 60, "h": 3600, "hr": 3600, "d": 86400}[
        m.group(2) or "s"
    ]
    value = float(m.group(1)) * unit
    if value <= 0:
        raise ValueError(f"'{text}' must be longer than zero")
    return value


def _time(value, tz) -> datetime:
    if isinstance(value, datetime):
        t = value
    else:
        t = datetime.fromisoformat(str(value).replace(" ", "T"))
    return t if t.tzinfo else t.replace(tzinfo=tz)


def load(path: str | Path, timezone: str = "UTC") -> Mission:
    """Read and check a mission file; errors name the file, the line and the key."""
    path = Path(path)
    if not path.is_file():
        raise MissionError(f"mission file {path}: no such file")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise MissionError(f"mission file {path}: cannot be read ({e})") from None
    return parse(text, path, timezone)


def parse(text: str, path: str | Path = "<text>", timezone: str = "UTC") -> Mission:
    path = Path(path)
    try:
        root = yaml.compose(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark else ""
        raise MissionError(
            f"mission {path}{where}: not valid YAML ({getattr(e, 'problem', e)})"
        ) from None
    if not isinstance(root, yaml.MappingNode):
        raise MissionError(f"mission {path}: expected a mapping of keys (kind, goals, ...)")
    data = yaml.safe_load(text)
    lines = {k.value: k.start_mark.line + 1 for k, _ in root.value}

    def fail(key, msg):
        raise MissionError(f"mission {path} line {lines.get(key, 1)}: '{key}' {msg}")

    kind = data.get("kind")
    if kind not in KINDS:
        fail("kind", f"must be one of {', '.join(KINDS)} (got {kind!r})")
    for key in data:
        if key not in KEYS[kind]:
            fail(key, f"is not a {kind} key (one of {', '.join(sorted(KEYS[kind]))})")
    tz = ZoneInfo(timezone)
    names_key = "goals" if kind == "patrol" else "destinations"
    names = data.get(names_key)
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        fail(names_key, "must be a non-empty list of goal names")
    m = Mission(name=str(data.get("name") or path.stem), kind=kind, goals=names, source=text)
    try:
        for key in ("start", "end", "at"):
            if key in data:
                setattr(m, key, _time(data[key], tz))
    except ValueError:
        fail(key, "is not a date and time like 2026-12-15T08:00")
    if kind == "patrol":
        if ("every" in data) == ("cron" in data):
            fail("every" if "every" in data else "kind", "a patrol needs one of 'every' or 'cron'")
        if "every" in data:
            try:
                m.every_s = parse_duration(data["every"])
            except ValueError as e:
                fail("every", str(e))
        if "cron" in data:
            from apscheduler.triggers.cron import CronTrigger

            if "between" in data:
                fail("between", "goes with 'every'; put the hours into the cron expression")
            try:
                CronTrigger.from_crontab(str(data["cron"]))
            except ValueError as e:
                fail("cron", f"is not a cron expression ({e})")
            m.cron = str(data["cron"])
        if "between" in data:
            b = data["between"]
            if not (
                isinstance(b, list)
                and len(b) == 2
                and all(isinstance(h, int) for h in b)
                and 0 <= b[0] < b[1] <= 24
            ):
                fail("between", "takes two whole hours [from, to], e.g. [8, 18]")
            m.between = (b[0], b[1])
            if m.every_s is not None and not _even(m.every_s):
                fail(
                    "every",
                    "inside 'between' must divide a minute, an hour or a day (e.g. 15m, 30m, 2h)",
                )
        if "runs" in data:
            if not isinstance(data["runs"], int) or data["runs"] < 1:
                fail("runs", "must be a positive whole number")
            m.runs = data["runs"]
        if m.start and m.end and m.end <= m.start:
            fail("end", "must come after start")
    else:
        m.order = data.get("order", "given")
        if m.order not in ("given", "shortest"):
            fail("order", "must be 'given' or 'shortest'")
    if "sim" in data:
        sim = data["sim"]
        if not isinstance(sim, dict) or set(sim) - {"changes", "dock"}:
            fail("sim", "takes only 'changes' and 'dock'")
        if "dock" in sim:
            d = sim["dock"]
            if not (
                isinstance(d, list) and len(d) == 3 and all(isinstance(v, int | float) for v in d)
            ):
                fail("sim", "dock is a pose [x, y, yaw]")
            m.dock = tuple(float(v) for v in d)
        for c in sim.get("changes") or []:
            ok = (
                isinstance(c, dict)
                and set(c) == {"before_run", "obstacles"}
                and isinstance(c["before_run"], int)
                and isinstance(c["obstacles"], list)
                and all(
                    isinstance(o, list)
                    and len(o) == 3
                    and all(isinstance(v, int | float) for v in o)
                    for o in c["obstacles"]
                )
            )
            if not ok:
                fail("sim", "changes are {before_run: N, obstacles: [[x, y, half_size], ...]}")
            m.changes.append(
                Change(c["before_run"], [tuple(map(float, o)) for o in c["obstacles"]])
            )
        m.changes.sort(key=lambda c: c.before_run)
    return m


def fire_times_between(trigger, after: datetime, until: datetime) -> list[datetime]:
    """The trigger's fire times in (after, until]."""
    out, t = [], after
    while True:
        t = trigger.get_next_fire_time(t, t)
        if t is None or t > until:
            return out
        out.append(t)


# ordering deliveries ---------------------------------------------------------------------
def shortest_order(dist: np.ndarray) -> list[int]:
    """Visit order of destinations 1..n from the start 0 minimising the summed distance
    dist[i, j] (graph steps, directed). Exact over permutations up to 8 destinations (a
    mission is a handful of doors; an approximation would buy nothing), nearest-next above."""
    n = len(dist) - 1
    if n <= 8:
        best = min(
            itertools.permutations(range(1, n + 1)),
            key=lambda p: sum(dist[a, b] for a, b in zip((0, *p), p, strict=False)),
        )
        return list(best)
    order, at, left = [], 0, set(range(1, n + 1))
    while left:
        at = min(left, key=lambda j: dist[at, j])
        order.append(at)
        left.remove(at)
    return order


# running ---------------------------------------------------------------------------------
class MissionRunner:
    """Runs one mission on a site with one robot: a run visits every goal in order."""

    def __init__(self, root, mission: Mission, robot, config, progress=print):
        from agent import goals as goals_io
        from agent.trips import Trips
        from memory.index import Index
        from memory.site import Site

        self.root, self.m, self.robot, self.config = root, mission, robot, config
        self.mc: MissionConfig = config.mission
        self.tz = ZoneInfo(self.mc.timezone)
        self.say = progress
        self.site = Site.open(root)
        self.index = Index(self.site.index_path)
        self.goal_rows, self.goal_images = [], []
        for name in mission.goals:
            try:
                row, img = goals_io.load(self.index, name)
            except goals_io.GoalError as e:
                raise MissionError(f"mission {mission.name}: {e}") from None
            self.goal_rows.append(row)
            self.goal_images.append(img)
        self.trips = Trips(root, robot, config)
        self.row = self.index.upsert_mission(
            mission.name, kind=mission.kind, spec=mission.source, status="scheduled"
        )
        self.sim = hasattr(robot, "start_episode") and hasattr(robot, "ground_truth")
        self._pose = None
        self._obstacles: list = []
        for r in self.index.mission_runs(self.row["id"]):  # a run a kill cut short
            if r["status"] == "running":
                self.index.update_mission_run(r["id"], status="interrupted")

    # state kept in the index -------------------------------------------------------------
    def state(self) -> dict:
        row = self.index.mission(self.m.name)
        st = json.loads(row["clock"]) if row and row.get("clock") else {}
        if st.get("digest") != self.m.digest:  # a changed mission file starts afresh
            return {"digest": self.m.digest, "runs": 0}
        return st

    def save_state(self, st: dict) -> None:
        self.index.upsert_mission(self.m.name, clock=st)

    def record_missed(self, when: datetime, status: str, why: str) -> None:
        self.index.add_mission_run(
            mission_id=self.row["id"],
            scheduled_for=when.isoformat(),
            status=status,
            goals=len(self.m.goals),
            reached=0,
            info={"why": why},
        )

    # one run -------------------------------------------------------------------------------
    def _order(self) -> list[int]:
        k = list(range(len(self.m.goals)))
        if self.m.kind != "delivery" or self.m.order == "given" or len(k) < 2:
            return k
        nav = self.trips.nav
        anchors, dists = [], []
        here = self.robot.observe().image
        for img in [here, *self.goal_images]:
            nav.set_goal(img)
            anchors.append(min(nav._joined, key=nav._joined.get))
            dists.append(nav.dist)
        n = len(anchors)
        d = np.array(
            [[0.0 if i == j else dists[j].get(anchors[i], 1e9) for j in range(n)] for i in range(n)]
        )
        return [j - 1 for j in shortest_order(d)]

    def run_once(self, scheduled_for: datetime, clock: datetime | None = None) -> dict:
        """Visit the goals; returns {"run": id, "robot_s": seconds of robot time, ...}."""
        from agent.inspection import discrepancy

        st = self.state()
        number = st.get("runs", 0) + 1
        clock = clock or datetime.now(self.tz)
        run_id = self.index.add_mission_run(
            mission_id=self.row["id"],
            scheduled_for=scheduled_for.isoformat(),
            started_at=clock.isoformat(),
            status="running",
            goals=len(self.m.goals),
        )
        if self.sim:  # the place as the latest change up to this run left it
            done = [c for c in self.m.changes if c.before_run <= number]
            if done and done[-1].obstacles != self._obstacles:
                self._obstacles = done[-1].obstacles
                self.robot.set_obstacles(self._obstacles)
                self.say(f"  sim: the place now has {len(self._obstacles)} added obstacle(s)")
        rows, robot_s = [], 0.0
        if self.sim and self.m.dock is not None:
            self._pose = self.m.dock
        order = self._order() if self.m.kind == "delivery" else range(len(self.m.goals))
        season = None
        for k in order:
            name, img = self.m.goals[k], self.goal_images[k]
            if self.sim:
                now = clock + timedelta(seconds=robot_s)
                hour = now.hour + now.minute / 60
                season = season or _season(clock)
                self.robot.start_episode(
                    seed=int(run_id * 100 + k),
                    pose=self._pose,
                    conditions={"hour": round(min(max(hour, 6.0), 20.0), 2), "season": season},
                )
            else:  # a real robot: a new episode where it stands
                self.robot.start_episode()
            trip = self.trips.try_go(
                img,
                kind=self.m.kind,
                label=name,
                goal_id=self.goal_rows[k]["id"],
                mission_id=self.row["id"],
            )
            if self.sim:
                self._pose = tuple(self.robot.ground_truth().pose())
            r = trip.result
            seconds = (r.steps / self.robot.rate_hz) if r else 0.0
            robot_s += seconds
            score = discrepancy(trip.arrival, img)["score"] if trip.arrival is not None else None
            rows.append(
                {
                    "goal": name,
                    "episode": trip.episode_id,
                    "outcome": r.outcome if r else "not localized",
                    "reached": bool(r and r.outcome == "reached"),
                    "time_s": round(seconds, 1),
                    "path_m": round(r.path_length, 1) if r else 0.0,
                    "discrepancy": score,
                    "error": trip.error,
                    "arrival": trip.arrival,
                    "goal_image": img,
                }
            )
            self.say(
                f"  {name}: {rows[-1]['outcome']} in {seconds:.0f} s, discrepancy {score:.2f}"
                if score is not None
                else f"  {name}: {rows[-1]['outcome']}"
            )
            if r is not None and r.fault:  # the robot cannot go on: end the run here
                fault = r.fault
                break
        else:
            fault = ""
        self._history(rows)
        report = self.write_report(run_id, number, scheduled_for, rows)
        reached = sum(r["reached"] for r in rows)
        self.index.update_mission_run(
            run_id,
            ended_at=(clock + timedelta(seconds=robot_s)).isoformat(),
            status="aborted" if fault else "done",
            reached=reached,
            report=str(report),
            info={
                "rows": [
                    {k: v for k, v in r.items() if k not in ("arrival", "goal_image")} for r in rows
                ]
            },
        )
        st["runs"] = number
        self.save_state(st)
        if fault:
            raise RobotFault(f"mission '{self.m.name}' run {number} stopped: {fault}")
        return {
            "run": run_id,
            "number": number,
            "robot_s": robot_s,
            "reached": reached,
            "report": report,
            "rows": rows,
        }

    def _history(self, rows) -> None:
        """Each goal's discrepancy against its previous runs: a change is a score above the
        median of the ones before by `change_threshold` (where it stops varies by itself)."""
        past: dict[str, list[float]] = {}
        for run in self.index.mission_runs(self.row["id"]):
            for r in json.loads(run["info"] or "{}").get("rows", []):
                if r.get("discrepancy") is not None:
                    past.setdefault(r["goal"], []).append(r["discrepancy"])
        for r in rows:
            before = past.get(r["goal"], [])
            if r["discrepancy"] is None or not before:
                r["change"], r["changed"] = None, False
            else:
                r["change"] = round(r["discrepancy"] - float(np.median(before)), 3)
                r["changed"] = r["change"] > self.mc.change_threshold

    def write_report(self, run_id: int, number: int, scheduled_for: datetime, rows) -> Path:
        import cv2

        d = self.site.root / "reports" / self.m.name
        thumbs = d / f"run-{run_id}"
        thumbs.mkdir(parents=True, exist_ok=True)
        w = self.mc.thumb_width

        def thumb(img, name):
            if img is None:
                return ""
            h = int(round(img.shape[0] * w / img.shape[1]))
            cv2.imwrite(
                str(thumbs / name), cv2.cvtColor(cv2.resize(img, (w, h)), cv2.COLOR_RGB2BGR)
            )
            return f"![{name}]({thumbs.name}/{name})"

        lines = [
            f"# {self.m.kind} '{self.m.name}', run {number} (scheduled {scheduled_for.isoformat()})",
            "",
            f"{sum(r['reached'] for r in rows)} of {len(rows)} goals reached.",
            "",
            "| goal | outcome | time s | path m | discrepancy | change | episode | goal image | arrival |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for k, r in enumerate(rows):
            ch = (
                ""
                if r["change"] is None
                else f"{r['change']:+.2f}" + (" **changed**" if r["changed"] else "")
            )
            disc = "" if r["discrepancy"] is None else f"{r['discrepancy']:.2f}"
            lines.append(
                f"| {r['goal']} | {r['outcome']} | {r['time_s']} | {r['path_m']} | {disc} | {ch} | {r['episode'] or ''} | "
                f"{thumb(r['goal_image'], f'goal-{k}.png')} | {thumb(r['arrival'], f'arrival-{k}.png')} |"
            )
        lines += [
            "",
            "discrepancy: 1 - similarity of the arrival view to the goal image (agent/inspection.py); change: against this goal's earlier runs.",
        ]
        out = d / f"run-{run_id}.md"
        tmp = d / f".run-{run_id}.md.tmp"
        tmp.write_text("\n".join(lines) + "\n")
        tmp.replace(out)
        return out

    # the two clocks ----------------------------------------------------------------------
    def run_virtual(self, hours: float | None = None, max_runs: int | None = None) -> list[dict]:
        """Step through the schedule on a virtual clock (sim): jump to each fire time, run,
        advance by the robot time the run took; fire times passed meanwhile are skipped."""
        trig = self.m.trigger(self.tz)
        st = self.state()
        if "clock" in st:
            clock = datetime.fromisoformat(st["clock"])
        else:
            clock = self.m.start or self.m.at or datetime.now(self.tz)
        prev = datetime.fromisoformat(st["prev"]) if "prev" in st else None
        until = clock + timedelta(hours=hours) if hours else None
        done = []
        while True:
            if self.m.runs and st.get("runs", 0) >= self.m.runs:
                break
            if max_runs and len(done) >= max_runs:
                break
            nxt = trig.get_next_fire_time(prev, prev or clock)
            if nxt is None or (until is not None and nxt > until):
                break
            clock = max(clock, nxt)
            self.say(f"{self.m.kind} '{self.m.name}' run at {clock.isoformat(timespec='minutes')}")
            out = self.run_once(nxt, clock)
            done.append(out)
            clock = clock + timedelta(seconds=out["robot_s"])
            skipped = fire_times_between(trig, nxt, clock)
            for t in skipped:
                self.record_missed(t, "skipped", "the previous run was still going")
            prev = skipped[-1] if skipped else nxt
            st = self.state()
            st.update(clock=clock.isoformat(), prev=prev.isoformat())
            self.save_state(st)
        return done

    def run_realtime(self, max_runs: int | None = None, seconds: float | None = None) -> list[dict]:
        """APScheduler in real time with a persistent job store in the site.

        The robot (its camera's GL context, the index's SQLite connection) belongs to this
        thread, so the scheduled job only hands its fire time over a queue and waits until this
        thread has done the run: the job stays running meanwhile, which is what makes
        `max_instances` skip a fire time that comes during a run."""
        import queue

        from apscheduler.events import EVENT_JOB_MAX_INSTANCES, EVENT_JOB_MISSED
        from apscheduler.executors.pool import ThreadPoolExecutor
        from apscheduler.jobstores.sqlalchemy import SQLAlchemyJobStore
        from apscheduler.schedulers.background import BackgroundScheduler

        logging.getLogger("apscheduler").setLevel(logging.ERROR)  # missed runs go to the index
        done: list[dict] = []
        requests: queue.Queue = queue.Queue()
        key = f"{self.site.root.resolve()}::{self.m.name}"
        _ACTIVE[key] = requests
        missed: queue.Queue = queue.Queue()
        sched = BackgroundScheduler(
            jobstores={
                "default": SQLAlchemyJobStore(url=f"sqlite:///{self.site.root / 'schedule.db'}")
            },
            executors={"default": ThreadPoolExecutor(1)},
            job_defaults={
                "coalesce": True,
                "max_instances": 1,
                "misfire_grace_time": int(self.mc.misfire_grace_s),
            },
            timezone=self.tz,
        )
        job_id = f"mission:{self.m.name}"

        def listen(ev):  # scheduler thread: pass on, the index is written here
            if ev.job_id == job_id:
                times = (
                    [ev.scheduled_run_time]
                    if ev.code == EVENT_JOB_MISSED
                    else ev.scheduled_run_times
                )
                for t in times:
                    missed.put((t, ev.code == EVENT_JOB_MISSED))

        sched.add_listener(listen, EVENT_JOB_MISSED | EVENT_JOB_MAX_INSTANCES)
        sched.start(paused=True)
        deadline = None if seconds is None else time.monotonic() + seconds
        try:
            job = sched.get_job(job_id)
            if job is None or job.kwargs.get("digest") != self.m.digest:
                sched.add_job(
                    scheduled,
                    trigger=self.m.trigger(self.tz),
                    args=[key],
                    kwargs={"digest": self.m.digest},
                    id=job_id,
                    name=self.m.name,
                    replace_existing=True,
                )
            sched.resume()
            while not (max_runs and len(done) >= max_runs):
                if deadline is not None and time.monotonic() > deadline:
                    break
                while not missed.empty():
                    t, late = missed.get()
                    self.record_missed(
                        t,
                        "missed" if late else "skipped",
                        f"more than {self.mc.misfire_grace_s:g} s late"
                        if late
                        else "the previous run was still going",
                    )
                try:
                    when, finished = requests.get(timeout=0.2)
                except queue.Empty:
                    if sched.get_job(job_id) is None:  # a one-off delivery has run
                        break
                    continue
                try:
                    self.say(
                        f"{self.m.kind} '{self.m.name}' run at {when.isoformat(timespec='seconds')}"
                    )
                    done.append(self.run_once(when))
                finally:
                    finished.set()
        finally:
            sched.shutdown(wait=False)
            _ACTIVE.pop(key, None)
        return done

    def next_runs(self, n: int = 3) -> list[datetime]:
        return _next(self.m, self.state(), self.tz, n)


def _next(m: Mission, st: dict, tz, n: int) -> list[datetime]:
    """The next `n` fire times after a mission's saved state (its clock and last fire)."""
    if m.runs and st.get("runs", 0) >= m.runs:
        return []
    trig = m.trigger(tz)
    t = datetime.fromisoformat(st["prev"]) if "prev" in st else None
    now = datetime.fromisoformat(st["clock"]) if "clock" in st else (m.start or datetime.now(tz))
    out = []
    for _ in range(n):
        t = trig.get_next_fire_time(t, t or now)
        if t is None:
            break
        out.append(t)
    return out


def realtime_next(site_root, name: str) -> datetime | None:
    """The next run APScheduler's job store holds for a mission run with --realtime."""
    path = Path(site_root) / "schedule.db"
    if not path.is_file():
        return None
    from apscheduler.jobstores.sqlalchemy import SQLAlchemyJobStore

    store = SQLAlchemyJobStore(url=f"sqlite:///{path}")
    try:
        job = store.lookup_job(f"mission:{name}")
    except Exception:  # no jobs table yet
        return None
    finally:
        store.shutdown()
    return job.next_run_time if job else None


def next_from_state(row: dict, st: dict, timezone: str, n: int = 3) -> list[datetime]:
    m = parse(row["spec"], row["name"], timezone)
    m.name = row["name"]
    if st.get("digest") != m.digest:
        st = {}
    return _next(m, st, ZoneInfo(timezone), n)


def _season(t: datetime) -> str:
    return ("winter", "spring", "summer", "autumn")[(t.month % 12) // 3]


# the job APScheduler persists: a module-level function and a key (picklable)
_ACTIVE: dict[str, object] = {}


def scheduled(key: str, digest: str = "") -> None:
    """Runs in APScheduler's worker thread: ask the thread that owns the robot for a run and
    wait until it is done."""
    requests = _ACTIVE.get(key)
    if requests is None:  # fired in a process that is not running this mission
        return
    finished = threading.Event()
    requests.put((datetime.now(UTC), finished))
    while not finished.wait(1.0):
        if _ACTIVE.get(key) is not requests:  # the runner stopped
            return


def status(index, name: str | None = None) -> list[dict]:
    """Each mission's next runs (from its saved clock) and past results."""
    out = []
    for row in index.missions():
        if name and row["name"] != name:
            continue
        runs = index.mission_runs(row["id"])
        out.append({"mission": row, "runs": runs})
    if name and not out:
        raise MissionError(
            f"unknown mission '{name}' (known: {', '.join(r['name'] for r in index.missions()) or 'none yet'})"
        )
    return out
