"""The paper's evaluation table, reproduced in the embedded world (`ving eval`).

For each place seed: the robot explores with the scripted teleoperator (the prior data in
that place), the source model is finetuned on it (with negatives for ViNG, without for the
"only positives" ablation), graphs are built (pruned, and dense for "no pruning"), and a
goal-conditioned behaviour-cloning policy is trained for "direct actions". Then, for each
distance d, start and goal positions among the places the robot observed whose true
shortest-path distance is d (within the tolerance) are drawn, the goal given as the image seen at the goal under the trial's own
time of day and season, and each variant drives.

Success: the run ends within `radius` metres of the goal *and* declared reached (T says so
for a few steps; the same detector serves every variant). The paper's metric: the fraction
of the expert (shortest) path completed, 1 - remaining / initial shortest-path distance.
Ground truth is used here, in evaluation, and nowhere in the method.
"""

from __future__ import annotations

import csv
import json
import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from agent.collect import collect, load_truth, open_site
from agent.config import EvalConfig
from agent.navigate import Navigator, WaypointController
from agent.robot import SimRobot
from agent.run import drive
from configs.schema import VingConfig

VARIANTS = ("ViNG", "No pruning", "Only positives", "Direct actions", "Random walk")
PAPER = {
    "ViNG": [1.0, 1.0, 0.95, 0.88, 0.81],
    "No pruning": [1.0, 0.88, 0.81, 0.79, 0.52],
    "Only positives": [1.0, 0.91, 0.75, 0.76, 0.43],
    "Direct actions": [0.98, 0.89, 0.74, 0.73, 0.4],
}


@dataclass
class Setup:
    site: Path
    graphs: dict  # variant -> (graph, embeddings, meta)
    models: dict  # variant -> model
    policy: object
    goals: np.ndarray  # true poses of observed frames (goal candidates)
    geometry: dict = field(default_factory=dict)  # variant -> for_site(): one frame cache each
    detector: object = None  # the ViNG model: says "reached" for navigators without a graph


def _log(msg):
    print(msg, flush=True)


def prepare(
    out: Path, place: str, seed: int, config: VingConfig, ec: EvalConfig, variants
) -> Setup:
    from learner.data import load_episodes
    from learner.graphs import rebuild_graph
    from learner.session import open_store, train_site
    from memory import graph as graph_io
    from models.policy import GoalPolicy, train_policy

    site = out / f"{place}-{seed}"
    robot = SimRobot(place, seed, config)
    try:
        handle = open_site(site, robot, config)
        if handle.store.num_episodes() == 0:
            _log(f"[{place} {seed}] exploring for {ec.explore_minutes} min (teleop)")
            collect(handle, robot, "teleop", ec.explore_minutes, config, progress=False)
    finally:
        robot.close()
    # which checkpoint serves which variant, kept beside the site so a rerun reuses them
    record = site / "eval-models.json"
    done = json.loads(record.read_text()) if record.exists() else {}
    ckpts = {}
    # the ViNG model serves its graph variants, and detects the goal for those without one
    uses = {"ViNG": {"ViNG", "No pruning", "Direct actions", "Random walk"}}
    for name, neg in (("ViNG", config.train.negative_ratio), ("Only positives", 0.0)):
        if not uses.get(name, {name}) & set(variants):
            continue
        if name in done:
            ckpts[name] = done[name]
            continue
        _log(
            f"[{place} {seed}] finetuning the source model for '{name}' ({ec.finetune_steps} steps)"
        )
        c = replace(config, train=replace(config.train, negative_ratio=neg))
        ck = train_site(site, c, ec.finetune_steps, start="pretrained", progress=False)
        ckpts[name] = str(ck.path)
        record.write_text(json.dumps({**done, **ckpts}, indent=2))
    graphs, models = {}, {}
    for variant, (ck_name, dense) in {
        "ViNG": ("ViNG", False),
        "No pruning": ("ViNG", True),
        "Only positives": ("Only positives", False),
    }.items():
        if variant not in variants:
            continue
        built = rebuild_graph(site, config, ckpts[ck_name], dense=dense)
        g, emb, meta = graph_io.load(built["path"])
        from models import checkpoint as ckpt_io

        models[variant] = ckpt_io.load(
            ckpts[ck_name], expect=config.model, camera=ckpt_io.camera_of(config)
        ).model
        graphs[variant] = (g, emb, meta)
        _log(
            f"[{place} {seed}] graph '{variant}': {built['nodes']} nodes, {built['edges']} edges, {built['components']} components"
        )
    policy = None
    if "Direct actions" in variants:
        store = open_store(site, config)
        data = load_episodes(store, (config.model.width, config.model.height))
        torch.manual_seed(seed)
        policy = GoalPolicy(config.model)
        loss = train_policy(
            policy,
            data,
            ec.policy_steps,
            config.train.lr,
            64,
            config.model.d_max,
            np.random.default_rng(seed),
        )
        _log(
            f"[{place} {seed}] direct-actions policy trained ({ec.policy_steps} steps, loss {loss:.3f})"
        )
    detector = models.get("ViNG")
    if detector is None and "ViNG" in ckpts:
        from models import checkpoint as ckpt_io

        detector = ckpt_io.load(
            ckpts["ViNG"], expect=config.model, camera=ckpt_io.camera_of(config)
        ).model
    return Setup(site, graphs, models, policy, observed_poses(site), detector=detector)


def sample_task(
    free,
    observed: np.ndarray,
    d: float,
    tol: float,
    rng: np.random.Generator,
    arrival_deg: float = 180.0,
    way_seen: float = 0.0,
):
    """A goal and a start among the places the robot has observed (true poses of its
    exploration frames, as the paper's goals and starts lie where it has data), whose
    shortest path apart is d (+- tol). The start pose is perturbed a little (0.3 m, 0.2 rad)
    so that no trial starts exactly on a remembered frame.

    With `arrival_deg` under 180, the goal's view faces within that angle of the direction
    the shortest path arrives from: a goal photo taken looking back the way the robot comes
    is only seen at the end of a path that turns round there, which d does not count."""
    for _ in range(100):
        goal = observed[rng.integers(len(observed))]
        if not free.is_free(goal[0], goal[1]):
            continue
        field = free.distances_from(goal[:2])
        cand = observed[rng.choice(len(observed), size=min(len(observed), 2000), replace=False)]
        i, j = free.grid.cell(cand[:, 0], cand[:, 1])
        ok = np.nonzero(
            (np.abs(field[i, j] - d) <= tol * d) & free.is_free(cand[:, 0], cand[:, 1])
        )[0]
        for k in ok[:20]:
            s = cand[k]
            if arrival_deg < 180 and _arrival_off(free, s, goal) > np.radians(arrival_deg):
                continue
            start = (
                float(s[0] + rng.normal(0, 0.3)),
                float(s[1] + rng.normal(0, 0.3)),
                float(s[2] + rng.normal(0, 0.2)),
            )
            if not free.is_free(start[0], start[1]):
                start = (float(s[0]), float(s[1]), start[2])
            if way_seen > 0 and seen_this_way(free, start, goal, observed) < way_seen:
                continue
            return start, goal, float(field[i[k], j[k]])
    return None


def seen_this_way(free, start, goal, observed: np.ndarray, near: float = 1.5) -> float:
    """The share of the expert path (the free-space shortest path, start to goal, every
    0.5 m) that some exploration frame saw from within `near` m facing within 45 deg of the
    way the path goes there: how much of the way the robot's memory has views of, the
    right way round."""
    path = free.shortest_path(np.asarray(start[:2]), np.asarray(goal[:2]))
    if len(path) < 2:
        return 0.0
    step = np.hypot(*np.diff(path, axis=0).T)
    s = np.r_[0.0, np.cumsum(step)]
    at = np.arange(0.0, s[-1], 0.5)
    xy = np.stack([np.interp(at, s, path[:, 0]), np.interp(at, s, path[:, 1])], 1)
    ahead = np.stack([np.interp(at + 0.5, s, path[:, 0]), np.interp(at + 0.5, s, path[:, 1])], 1)
    way = np.arctan2(*(ahead - xy)[:, ::-1].T)
    gap = np.hypot(*(xy[:, None, :] - observed[None, :, :2]).transpose(2, 0, 1))
    facing = (
        np.abs(np.remainder(observed[None, :, 2] - way[:, None] + np.pi, 2 * np.pi) - np.pi)
        <= np.pi / 4
    )
    return float(np.mean(((gap <= near) & facing).any(axis=1)))


def draw_trial(
    free, goals, d: float, rng, config: VingConfig, ec: EvalConfig, season=None, hour=None
):
    """One trial's task (`sample_task`) and its time of day and season, or None. `season`
    given (`eval.season: explored`), the trial takes it; `hour` given with
    `eval.hour_window` > 0, the trial's hour lies within the window of it (the drawn hour's
    place in the day mapped onto the window, clipped to `sim.conditions.hours`). Either
    way the random stream, and so every trial's task, stays that of drawn light."""
    task = sample_task(free, goals, d, ec.tolerance, rng, ec.arrival_deg, ec.way_seen)
    if task is None:
        return None
    lo, hi = config.sim.conditions.hours
    h = float(rng.uniform(lo, hi))
    if hour is not None and ec.hour_window > 0:
        u = (h - lo) / (hi - lo) if hi > lo else 0.5
        h = float(np.clip(float(hour) + (2 * u - 1) * ec.hour_window, lo, hi))
    cond = {"hour": round(h, 2), "season": str(rng.choice(config.sim.conditions.seasons))}
    return task, {**cond, "season": season or cond["season"]}


def explored_conditions(root) -> dict | None:
    """The conditions (hour, season) of the site's first exploration episode that records
    a season (None: none does). A collection is one outing: its episodes follow each
    other's clock (sim.conditions.later)."""
    from memory.index import Index, conditions_of
    from memory.site import Site

    for r in Index(Site.open(root).index_path).episodes(kind="explore"):
        if (c := conditions_of(r)).get("season"):
            return c
    return None


def trial_season(root, ec: EvalConfig) -> str | None:
    """`eval.season: explored`: the season of the site's first exploration (None: drawn)."""
    if ec.season != "explored":
        return None
    c = explored_conditions(root)
    return str(c["season"]) if c else None


def trial_hour(root, ec: EvalConfig) -> float | None:
    """`eval.hour_window` > 0: the hour of the site's first exploration (None: drawn)."""
    if ec.hour_window <= 0:
        return None
    c = explored_conditions(root)
    return float(c["hour"]) if c and "hour" in c else None


def trial_nav_config(config: VingConfig, ec: EvalConfig, expert: float):
    """`nav` for one trial: the time it is given grows with the expert path's length."""
    timeout = ec.timeout_base_s + ec.timeout_per_m_s * expert
    return replace(config.nav, timeout_s=timeout, stuck_s=max(config.nav.stuck_s, 0.25 * timeout))


def observed_poses(root) -> np.ndarray:
    """True poses of every saved frame of a sim site (the goal and start candidates)."""
    from memory.index import Index
    from memory.site import Site

    site = Site.open(root)
    return np.concatenate(
        [
            t
            for r in Index(site.index_path).episodes()
            if (t := load_truth(site, r["dataset_episode"])) is not None
        ]
    )


def _arrival_off(free, start, goal, back: float = 3.0) -> float:
    """Angle between the goal's heading and the direction the shortest path from `start`
    arrives in (from the path point `back` metres before the goal)."""
    path = free.shortest_path(start[:2], goal[:2])
    if len(path) < 2:
        return math.pi
    run = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path[::-1], axis=0).T))])
    before = path[::-1][min(int(np.searchsorted(run, back)), len(path) - 1)]
    if np.hypot(*(goal[:2] - before)) < 1e-6:
        return 0.0
    arrive = math.atan2(goal[1] - before[1], goal[0] - before[0])
    return abs(math.remainder(float(goal[2]) - arrive, 2 * math.pi))


class _PolicyNav:
    """Direct actions: the policy's command each step; T (the ViNG model) only detects the goal."""

    def __init__(self, policy, detector, goal_image, config, rate_hz):
        self.policy, self.det, self.goal = policy, detector, goal_image
        self.goal_fit = policy.fit(goal_image[None])
        self.det_goal = detector.embed(detector.fit(goal_image[None]))

    def penalize(self, info, penalty):
        """A bump: there is no graph to plan round it (drive() asks every navigator)."""
        return None

    @torch.no_grad()
    def step(self, image, odometry):
        from agent.navigate import StepInfo

        t0 = time.perf_counter()
        a = self.policy(self.policy.fit(image[None]), self.goal_fit)[0].numpy()
        e = self.det.embed(self.det.fit(image[None]))
        to_goal = float(
            self.det.expected_distance(self.det.traversability_head(e, self.det_goal))[0]
        )
        return StepInfo(
            float(np.clip(a[0], -1, 1)),
            float(np.clip(a[1], -1.5, 1.5)),
            -1,
            "none",
            -1,
            [],
            np.zeros(3),
            to_goal,
            to_goal,
            timings={"step_ms": 1e3 * (time.perf_counter() - t0)},
        )


class _RandomNav(_PolicyNav):
    """Random walk, ignoring the goal; T only detects it."""

    def __init__(self, driver, detector, goal_image):
        self.driver, self.det = driver, detector
        self.det_goal = detector.embed(detector.fit(goal_image[None]))
        self.collision = False

    @torch.no_grad()
    def step(self, image, odometry):
        from agent.navigate import StepInfo
        from sim.world import Observation

        v, w = self.driver.act(Observation(image, odometry, self.collision, 0.0))
        e = self.det.embed(self.det.fit(image[None]))
        to_goal = float(
            self.det.expected_distance(self.det.traversability_head(e, self.det_goal))[0]
        )
        return StepInfo(
            v, w, -1, "none", -1, [], np.zeros(3), to_goal, to_goal, timings={"step_ms": 0.0}
        )


def run_trial(
    variant: str,
    robot: SimRobot,
    setup: Setup,
    task,
    cond: dict,
    config: VingConfig,
    ec: EvalConfig,
    trial_seed: int,
) -> dict:
    start, goal, expert = task
    robot.start_episode(seed=trial_seed, pose=start, conditions=cond)
    goal_image = robot.env.world.render_from(goal)
    nav_cfg = trial_nav_config(config, ec, expert)
    detector = setup.detector
    if variant in setup.graphs:
        g, emb, meta = setup.graphs[variant]
        ctl = WaypointController(
            config.nav, config.sim.robot.max_linear, config.sim.robot.max_angular, robot.rate_hz
        )
        if variant not in setup.geometry:  # opened once per variant, not per trial
            from agent.geometry import for_site
            from learner.session import open_store

            setup.geometry[variant] = (
                for_site(config, open_store(setup.site, config), g, meta.get("path"))
                if config.nav.geometry
                else (None, None)
            )
        geo, node_features = setup.geometry[variant]
        nav = Navigator(setup.models[variant], g, emb, config.nav, ctl, geo, node_features)
        try:
            nav.set_goal(goal_image)
        except Exception:  # the goal matches no node: a failed trial, the robot never moves
            return {
                "declared": False,
                "outcome": "goal not localized",
                "final": np.asarray(start),
                "steps": 0,
                "collisions": 0,
                "step_ms": [],
            }
    elif variant == "Direct actions":
        nav = _PolicyNav(setup.policy, detector, goal_image, config, robot.rate_hz)
    else:
        from sim.drivers import RandomWalkDriver

        nav = _RandomNav(
            RandomWalkDriver(config.sim.robot, np.random.default_rng(trial_seed)),
            detector,
            goal_image,
        )
    r = drive(robot, nav, nav_cfg, keep_trace=False)
    return {
        "declared": r.outcome == "reached",
        "outcome": r.outcome,
        "final": robot.ground_truth().pose(),
        "steps": r.steps,
        "collisions": r.collisions,
        "step_ms": r.step_ms,
    }


def evaluate(
    place: str,
    distances,
    trials: int,
    seeds,
    config: VingConfig,
    ec: EvalConfig,
    out: Path,
    variants=VARIANTS,
) -> list[dict]:
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for seed in seeds:
        setup = prepare(out / "sites", place, seed, config, ec, variants)
        robot = SimRobot(place, seed, config)
        free = robot.ground_truth().free_space
        rng = np.random.default_rng([seed, 7])
        season, hour = trial_season(setup.site, ec), trial_hour(setup.site, ec)
        try:
            for d in distances:
                for k in range(trials):
                    drawn = draw_trial(free, setup.goals, d, rng, config, ec, season, hour)
                    if drawn is None:
                        _log(f"[{place} {seed}] no start {d} m from an observed place; skipped")
                        continue
                    task, cond = drawn
                    # one seed per trial, whatever the variants: every variant starts the
                    # trial alike, and the trials drawn do not depend on which are run
                    trial_seed = int(rng.integers(1 << 30))
                    for variant in variants:
                        res = run_trial(variant, robot, setup, task, cond, config, ec, trial_seed)
                        row = {
                            "place": place,
                            "seed": seed,
                            "distance": d,
                            "trial": k,
                            "variant": variant,
                            **score(res, task, free, ec),
                        }
                        rows.append(row)
                        _log(
                            f"[{place} {seed}] d={d} trial {k} {variant:15s} success={row['success']} completion={row['completion']:.2f} ({res.get('outcome', '')}, {row['final_to_goal_m']:.1f} m off)"
                        )
        finally:
            robot.close()
    return rows


def score(res: dict, task, free, ec: EvalConfig) -> dict:
    """A trial's figures against the sim's truth: success (declared reached within `radius`
    of the goal) and the paper's metric (share of the expert path completed)."""
    start, goal, expert = task
    remaining = free.shortest_path_distance(res["final"][:2], goal[:2])
    within = float(np.hypot(*(res["final"][:2] - goal[:2])))
    return {
        "expert_m": round(expert, 2),
        "declared": res["declared"],
        "final_to_goal_m": round(within, 2),
        "success": bool(res["declared"] and within <= ec.radius),
        "completion": round(float(np.clip(1 - remaining / max(expert, 1e-6), 0, 1)), 3),
        "steps": res["steps"],
        "collisions": res["collisions"],
        "step_ms_p95": round(float(np.percentile(res["step_ms"], 95)), 2)
        if res["step_ms"]
        else None,
    }


def write_results(
    rows: list[dict],
    distances,
    out: Path,
    stem: str,
    variants=VARIANTS,
    ec: EvalConfig | None = None,
) -> str:
    out.mkdir(parents=True, exist_ok=True)
    with open(out / f"{stem}.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    lines = [
        f"Success rate (and fraction of the expert path completed) at true shortest-path distance d; {len({(r['seed']) for r in rows})} seed(s), {max(r['trial'] for r in rows) + 1} trial(s) per distance per seed.",
        "",
    ]
    lines.append("| variant | " + " | ".join(f"d={d} m" for d in distances) + " |")
    lines.append("|---|" + "---|" * len(distances))
    table = {}
    for v in variants:
        cells = []
        for d in distances:
            sel = [r for r in rows if r["variant"] == v and r["distance"] == d]
            s = np.mean([r["success"] for r in sel]) if sel else float("nan")
            c = np.mean([r["completion"] for r in sel]) if sel else float("nan")
            table[(v, d)] = (s, c)
            cells.append(f"{s:.2f} ({c:.2f})")
        lines.append(f"| {v} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "The paper's (real robot, Table: ablations): "
        + "; ".join(f"{v} " + " / ".join(f"{x:.2f}" for x in vals) for v, vals in PAPER.items()),
    ]
    if ec is not None:
        lines += ["", f"Settings: {json.dumps(asdict(ec))}"]
    md = "\n".join(lines)
    (out / f"{stem}.md").write_text(md + "\n")
    _plot(table, distances, variants, out / f"{stem}.png")
    return md


def _plot(table, distances, variants, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for v in variants:
        ax[0].plot(distances, [table[(v, d)][0] for d in distances], marker="o", label=v)
        ax[1].plot(distances, [table[(v, d)][1] for d in distances], marker="o", label=v)
    ax[0].plot(distances, PAPER["ViNG"][: len(distances)], "k--", alpha=0.5, label="ViNG (paper)")
    for a, t in zip(ax, ("success rate", "fraction of expert path completed"), strict=True):
        a.set_xlabel("goal distance (m)")
        a.set_ylabel(t)
        a.set_ylim(-0.02, 1.02)
        a.grid(alpha=0.3)
    ax[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
