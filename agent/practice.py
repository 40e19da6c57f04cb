"""Self-practice in a new place (paper V-B): the actor.

`ving practice --site DIR --place park --minutes 60`:
1. if the site holds less than `practice.explore_minutes` of robot time, a teleop
   exploration first (the paper's 20 minutes);
2. the starting model (`--from`, the shipped source model by default) becomes the site's
   first promoted checkpoint and a graph is built with it;
3. a background learner process (`ving learner`) is started and supervised;
4. then, until `--minutes` of robot time: propose a self-goal (agent/selfgoals.py), drive to
   it with ViNG, save the episode (kind `practice`, with why the goal was chosen), repair
   the graph where a trip failed, and at each episode boundary pick up the newest graph (and
   the promoted checkpoint it was built with) — never mid-episode.
A line per trip shows progress; the end prints a summary and writes a table and a PNG of
success against practice time into `site/reports/practice/`.

Killed and started again on the same site, it goes on: saved episodes are in the crash-safe
store, goal statistics are rebuilt from the index, checkpoints and graphs are only ever
published whole, and a learner left behind exits when it sees its parent gone.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from agent.collect import save_truth
from agent.navigate import bumped_edge
from agent.run import look_around, looked_text
from agent.selfgoals import GoalProposer, GoalStats, obs_key
from configs.schema import VingConfig
from memory.site import SiteError
from sim.conditions import later


@dataclass
class TripRecord:
    minute: float  # practice robot-minutes at the end of the trip
    reached: bool  # declared by T
    true_success: bool | None  # sim: declared and within eval.radius of the goal
    model: str
    graph: str
    episode: int | None


@dataclass
class PracticeResult:
    trips: list[TripRecord] = field(default_factory=list)
    swaps: int = 0
    learner_restarts: int = 0
    report: Path | None = None


class LearnerProcess:
    """`ving learner` as a child process, its output in site/learner.log."""

    def __init__(self, root, config_path: str | None, profile: str):
        self.root, self.config_path, self.profile = str(root), config_path, profile
        self.proc: subprocess.Popen | None = None
        self.log = Path(root) / "learner.log"

    def start(self) -> None:
        cmd = [sys.executable, "-m", "agent.cli", "learner", "--site", self.root]
        cmd += ["--parent", str(os.getpid()), "--profile", self.profile]
        if self.config_path:
            cmd += ["--config", self.config_path]
        # one OpenMP thread each: two processes spinning for the same 2 cores turn a 7 ms
        # control step into 400 ms (measured: benchmarks/practice_latency.py)
        env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
        with open(self.log, "a") as log:
            self.proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env)

    def poll(self) -> int | None:
        return None if self.proc is None else self.proc.poll()

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()


class Practice:
    def __init__(
        self,
        root,
        robot,
        config: VingConfig,
        start: str = "pretrained",
        config_path: str | None = None,
        profile: str = "cpu",
        say=print,
        learner: bool = True,
    ):
        from agent.collect import open_site

        self.root, self.robot, self.config = root, robot, config
        self.start, self.config_path, self.profile = start, config_path, profile
        self.say = say
        self.handle = open_site(root, robot, config)
        self.index = self.handle.index
        self.sim = hasattr(robot, "ground_truth")
        self.use_learner = learner
        self.learner: LearnerProcess | None = None
        self.rng = np.random.default_rng(len(self.index.episodes(status=None)))
        self.proposer = GoalProposer(config.practice, self.rng)
        self.stats = GoalStats()
        self.trips = None

    # set-up -----------------------------------------------------------------------------
    def prepare(self) -> None:
        from agent.collect import collect
        from learner.daemon import Learner, adopt, promoted
        from learner.graphs import rebuild_graph

        have = sum(r["duration_s"] or 0 for r in self.index.episodes()) / 60
        need = self.config.practice.explore_minutes - have
        if need > 0.05:
            if not self.sim:
                raise SiteError(
                    f"the site holds {have:.1f} min; record {need:.1f} more with `ving record` first"
                )
            self.say(f"practice: exploring {need:.1f} min with the teleoperator first")
            collect(self.handle, self.robot, "teleop", need, self.config, progress=False)
        if promoted(self.index) is None:
            if self.config.learner.mode == "target":
                self.say("practice: target only: training a first model from scratch here")
                Learner(self.root, self.config, say=self.say).finetune()
            else:
                ck = adopt(self.root, self.config, self.start)
                self.say(f"practice: starting from {self.start} as checkpoint {ck.id}")
        self._adapt()
        from memory import graph as graph_io

        latest = graph_io.latest(self.handle.site.graphs)
        cur = promoted(self.index)
        meta = json.loads((latest / "meta.json").read_text()) if latest else {}
        if latest is None or meta.get("checkpoint") != cur["id"]:
            out = rebuild_graph(self.root, self.config, cur["path"])
            self.say(f"practice: graph {out['id']}: {out['nodes']} nodes, {out['edges']} edges")
        self._load()
        self._restore_stats()

    def _adapt(self) -> None:
        """`practice.adapt_first`: the learner's first finetune on this site, here and now, on
        both cores (nothing else runs yet), so that practice starts with a model that has
        seen the place; the graph is then built with it if it was promoted. The paper
        finetunes after every episode; its exploration is the first. Only when the learner
        has never trained on this site (a restart does not wait again)."""
        from learner.daemon import Learner

        lc = self.config.learner
        done = (self.index.learner() or {}).get("info", {}).get("trained_frames", 0)
        if not (self.config.practice.adapt_first and self.use_learner and lc.mode == "finetune"):
            return
        if done:
            return
        self.say(
            f"practice: adapting to this place first ({lc.finetune_steps} finetune steps on its "
            "exploration)"
        )
        cfg = replace(self.config, learner=replace(lc, threads=self.config.train.threads))
        learner = Learner(self.root, cfg, say=self.say)
        try:
            learner.finetune()
        finally:
            learner.close()

    def _load(self) -> None:
        from agent.trips import Trips

        self.trips = Trips(self.root, self.robot, self.config)

    def _restore_stats(self) -> None:
        """Goal statistics from earlier practice on this site (a restart goes on)."""
        for r in self.index.episodes(kind="practice"):
            info = json.loads(r["info"] or "{}")
            goal = info.get("why", {}).get("observation")
            if goal is not None:
                self.stats.record(
                    tuple(goal),
                    r["outcome"] == "reached",
                    [tuple(v) for v in info.get("visited", [])],
                )
        for _ in range(len(self.stats.recent)):
            self.proposer.update_band(self.stats)

    # the loop ---------------------------------------------------------------------------
    def run(self, minutes: float) -> PracticeResult:
        import torch

        torch.set_num_threads(1)  # the other core is the learner's
        out = PracticeResult()
        if self.use_learner:
            self.learner = LearnerProcess(self.root, self.config_path, self.profile)
            self.learner.start()
        budget = minutes * 60.0
        spent = 0.0
        base = sum(r["duration_s"] or 0 for r in self.index.episodes(kind="practice")) / 60
        pose, outing = None, None
        if self.sim:
            outing = self._outing()
            self.robot.start_episode(seed=int(self.rng.integers(2**31)), conditions=outing)
            outing = dict(self.robot.conditions)
            pose = tuple(self.robot.ground_truth().pose())
        else:
            self.robot.start_episode()
        events: list[str] = []
        wall0 = time.monotonic()
        try:
            while spent < budget:
                if self.sim and self.config.practice.max_speed > 0:  # let the learner keep up
                    ahead = spent / self.config.practice.max_speed - (time.monotonic() - wall0)
                    if ahead > 0:
                        time.sleep(ahead)
                events += self._supervise(out)
                if self.config.practice.swap_check and self._swap():
                    out.swaps += 1
                    events.append(
                        f"model swap: graph {self.trips.meta['id']}, checkpoint {self.trips.ckpt.id}"
                    )
                    self.say(f"practice: {events[-1]}")
                if self.sim:
                    obs = self.robot.start_episode(
                        seed=int(self.rng.integers(2**31)),
                        pose=pose,
                        conditions=later(outing, spent, self.config.sim.conditions.hours),
                    )
                else:
                    obs = self.robot.start_episode()
                rec, looked_s = self._trip(obs, events)
                spent += looked_s  # turning on the spot to look around, before it
                events = []
                if rec is None:  # nothing reachable: drive about a little and try again
                    spent += self._wander()
                    if self.sim:
                        pose = tuple(self.robot.ground_truth().pose())
                    continue
                trip, record = rec
                spent += trip.result.steps / self.robot.rate_hz
                record.minute = round(base + spent / 60.0, 2)
                out.trips.append(record)
                if trip.result.outcome in ("collisions", "stuck"):
                    spent += self._recover()
                if self.sim:
                    pose = tuple(self.robot.ground_truth().pose())
                self._progress(out, minutes, spent)
        finally:
            self.robot.stop()
            if self.learner is not None:
                self.learner.stop()
        out.report = self.report(out)
        return out

    def _outing(self) -> dict | None:
        """Sim: practice goes on from the site's newest episode, in its season and with the
        clock run on past it, as a robot that explored a place and then practises there
        does (None: no episode says; new conditions are drawn). The paper's robot practised
        after its exploration, not in another season; an autumn exploration practised in
        a snowy winter made every goal image a stranger."""
        from memory.index import conditions_of

        for r in sorted(self.index.episodes(), key=lambda r: r["id"], reverse=True):
            c = conditions_of(r)
            if "hour" in c and "season" in c:
                return later(c, r["duration_s"] or 0.0, self.config.sim.conditions.hours)
        return None

    def _supervise(self, out: PracticeResult) -> list[str]:
        if self.learner is None:
            return []
        rc = self.learner.poll()
        if rc is None:
            return []
        msg = f"learner stopped (exit {rc}); going on with checkpoint {self.trips.ckpt.id}"
        if out.learner_restarts < self.config.practice.learner_restarts:
            out.learner_restarts += 1
            self.learner.start()
            msg += "; learner restarted"
        self.say(f"practice: {msg}")
        return [msg]

    def _swap(self) -> bool:
        from memory import graph as graph_io

        latest = graph_io.latest(self.handle.site.graphs)
        if latest is None or latest.resolve() == self.trips.graph_dir.resolve():
            return False
        try:
            self._load()
        except Exception as e:  # a graph that cannot be used is skipped, the old one kept
            self.say(f"practice: not swapping to {latest.name}: {e}")
            return False
        return True

    def _trip(self, obs, events):
        """One self-goal trip from where the robot is: (its trip and record, or None where
        no goal was reachable or it could not be localized; the robot seconds spent looking
        around before it)."""
        t = self.trips
        # the start as the navigator's first step will localize it: with `nav.verify`, the
        # one of T's best matches the view's features verify (T's best alone was more than
        # 10 m off in 9 of 10 of a demo's trips with the source model), so that the goal's
        # graph distance (`curriculum`, `min_steps`, reachability) is measured from there
        nodes, d, at = t.nav.localize_start(obs.image)
        # look around first (`nav.look_around`) where the view matches weakly, so that the
        # goal is chosen from where the robot truly is; the trip then sets out from there
        looked = look_around(self.robot, t.nav, self.config.nav, self.robot.act, t.nav.verified)
        looked_s = looked["seconds"] if looked is not None else 0.0
        if looked is not None:
            self.robot.stop()
            obs = self.robot.observe()
            nodes, d, at = t.nav.localize_start(obs.image)
        order = [at] + [int(nodes[k]) for k in np.argsort(d) if int(nodes[k]) != at]
        choice, here, rank = None, None, 0
        for k, node in enumerate(order[:5]):  # the best matches that lead somewhere
            choice = self.proposer.propose(t.g, node, self.stats)
            if choice is not None:
                here, rank = node, k
                break
        if choice is None:
            return None, looked_s
        goal_truth = self._goal_truth(choice.node)
        trip = t.try_go(
            None,
            node=choice.node,
            kind="practice",
            label=f"node {choice.node}",
            info={"why": choice.why, "from_node": here, "from_rank": rank, "looked": looked},
            events=(*events, *([looked_text(looked)] if looked else [])),
            look=False,
        )
        if trip.result is None:
            return None, looked_s
        r = trip.result
        reached = r.outcome == "reached"
        visited = sorted({obs_key(t.g, s.localized) for s in r.trace if s.localized in t.g})
        self.stats.record(tuple(choice.why["observation"]), reached, visited)
        self.proposer.update_band(self.stats)
        true_ok = None
        if goal_truth is not None:
            end = np.array(self.robot.ground_truth().pose()[:2])
            true_ok = bool(reached and np.hypot(*(end - goal_truth)) <= self.config.eval.radius)
        # where the navigator put the start (from_node: where the goal was chosen from)
        extra = {
            "visited": [list(v) for v in visited],
            "start_node": r.trace[0].localized if r.trace else None,
        }
        if true_ok is not None:
            extra["true_success"] = true_ok
        if not reached:
            extra["failed_edge"] = self._repair(r)
        row = self.index.episode(trip.episode_id)
        info = json.loads(row["info"] or "{}")
        self.index.update_episode(trip.episode_id, info={**info, **extra})
        record = TripRecord(0.0, reached, true_ok, t.ckpt.id, t.meta["id"], trip.episode_id)
        return (trip, record), looked_s

    def _goal_truth(self, node):
        if not self.sim or self.trips.node_truth is None:
            return None
        p = self.trips.node_truth.get(node)
        return None if p is None else np.asarray(p, float)

    def _repair(self, r) -> list | None:
        """The edge the robot was on when the trip failed gets a failure; in this graph at
        once (penalised, or removed after `fail_remove`), in rebuilt ones through the index."""
        g, lc = self.trips.g, self.config.learner
        for s in reversed(r.trace):
            edge = bumped_edge(g, s)
            if edge is not None:
                u, v = edge
                n = self.index.add_edge_failure(obs_key(g, u), obs_key(g, v))
                if n >= lc.fail_remove:
                    g.remove_edge(u, v)
                else:
                    g[u][v]["weight"] = float(g[u][v]["weight"]) + lc.fail_penalty
                return [list(obs_key(g, u)), list(obs_key(g, v)), n]
        return None

    def _recover(self) -> float:
        """After a trip that ended against something: back off and turn away, as a person
        would pick the robot up and set it down, so that the next trip does not start in
        contact. Returns the robot seconds it took."""
        rate = self.robot.rate_hz
        turn = float(self.rng.choice([-1.0, 1.0])) * self.config.sim.robot.max_angular * 0.8
        steps = [(-0.4, 0.0)] * int(1.5 * rate) + [(0.0, turn)] * int(
            self.rng.uniform(1.0, 2.5) * rate
        )
        for v, w in steps:
            self.robot.act(v, w)
        self.robot.stop()
        return len(steps) / rate

    def _wander(self) -> float:
        from sim.drivers import RandomWalkDriver

        steps = int(10 * self.robot.rate_hz)
        driver = RandomWalkDriver(self.config.sim.robot, self.rng)
        from agent.review import Recorder

        ep = self.handle.store.begin(
            "explore",
            driver="random",
            place=getattr(self.robot, "place", None),
            seed=getattr(self.robot, "seed", None),
            conditions=getattr(self.robot, "conditions", None),
        )
        rec = Recorder(self.handle.site.recordings, "explore (random: no reachable self-goal)")
        sim = hasattr(self.robot, "ground_truth")
        truth = []  # sim only, as every other episode's: maps, review and diagnosis use it
        obs = self.robot.observe()
        for _ in range(steps):
            v, w = driver.act(obs)
            ep.add(obs.image, obs.odometry, (v, w))
            pose = self.robot.ground_truth().pose() if sim else None
            if sim:
                truth.append(pose)
            rec.step(obs, command=(v, w), truth_pose=pose)
            self.robot.act(v, w)
            obs = self.robot.observe()
        eid = ep.save(outcome="completed", info={"why": "no reachable self-goal"})
        if truth:
            save_truth(self.handle, eid, np.array(truth))
        rec.finish("completed")
        self.index.update_episode(eid, recording=str(rec.close(eid)))
        return steps / self.robot.rate_hz

    def _progress(self, out: PracticeResult, minutes: float, spent: float) -> None:
        recent = out.trips[-self.config.practice.rolling :]
        roll = sum(t.reached for t in recent) / len(recent)
        true = [t.true_success for t in recent if t.true_success is not None]
        state = self.index.learner() or {}
        lstate = state.get("state", "not started")
        last = state.get("info", {}).get("last", {})
        if last:
            lstate += f", last {'promoted' if last.get('promote') else 'rejected'} {last.get('checkpoint', '')[-8:]}"
        t = out.trips[-1]
        self.say(
            f"[{spent / 60:5.1f}/{minutes:g} min] trip {len(out.trips)}: {'reached' if t.reached else 'failed '}"
            f" | rolling success {roll:.2f}"
            + (f" (true {sum(true) / len(true):.2f})" if true else "")
            + f" | model {t.model[-8:]} graph {t.graph[-6:]} | learner {lstate}"
        )

    # the summary ------------------------------------------------------------------------
    def report(self, out: PracticeResult) -> Path | None:
        if not out.trips:
            return None
        from tabulate import tabulate

        d = self.handle.site.root / "reports" / "practice"
        d.mkdir(parents=True, exist_ok=True)
        stamp = time.strftime("%Y%m%d-%H%M%S")
        rows = summary_rows(out.trips)
        table = tabulate(
            rows,
            headers=["practice min", "trips", "success", "true success", "models"],
            tablefmt="github",
        )
        self.say(table)
        md = d / f"{stamp}.md"
        md.write_text(
            f"# practice on {self.handle.site.name}\n\n{len(out.trips)} trips, {out.swaps} model swaps, "
            f"{out.learner_restarts} learner restarts.\n\n{table}\n\n![success](./{stamp}.png)\n"
        )
        plot_success(out.trips, d / f"{stamp}.png")
        self.say(f"practice: report {md}")
        return md


def summary_rows(trips: list[TripRecord], bins: int = 6) -> list[list]:
    """Success by practice time, in `bins` equal spans of robot minutes."""
    lo, hi = trips[0].minute, trips[-1].minute
    width = max((hi - lo) / bins, 1e-9)
    out = []
    for k in range(bins):
        a, b = lo + k * width, lo + (k + 1) * width
        sel = [t for t in trips if a <= t.minute < b or (k == bins - 1 and t.minute == b)]
        if not sel:
            continue
        true = [t.true_success for t in sel if t.true_success is not None]
        out.append(
            [
                f"{a:.1f}-{b:.1f}",
                len(sel),
                f"{sum(t.reached for t in sel) / len(sel):.2f}",
                f"{sum(true) / len(true):.2f}" if true else "",
                len({t.model for t in sel}),
            ]
        )
    return out


def trailing(v: np.ndarray, window: int) -> np.ndarray:
    """The mean of each value and the `window` - 1 before it (fewer at the start), as the
    progress line's rolling success; a centred window read the last trips as zeros."""
    c = np.concatenate([[0.0], np.cumsum(v, dtype=float)])
    k = np.arange(1, len(v) + 1)
    lo = np.maximum(k - window, 0)
    return (c[k] - c[lo]) / (k - lo)


def plot_success(trips: list[TripRecord], path: Path, window: int = 8) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = np.array([t.minute for t in trips])
    ok = np.array([t.reached for t in trips], float)
    fig, ax = plt.subplots(figsize=(7, 3.5), dpi=100)
    ax.plot(x, trailing(ok, window), label=f"declared reached (last {window} trips)")
    true = [t.true_success for t in trips]
    if all(v is not None for v in true):
        ax.plot(x, trailing(np.array(true, float), window), label="true success (sim)")
    for m in sorted({t.model for t in trips})[1:]:
        first = next(t.minute for t in trips if t.model == m)
        ax.axvline(first, color="grey", lw=0.7, ls=":")
    ax.set_xlabel("practice (minutes of robot time)")
    ax.set_ylabel("success")
    ax.set_ylim(-0.05, 1.05)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
