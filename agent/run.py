"""One navigation episode: the control loop around a Navigator, recorded into the site.

The loop is the same for the sim and a real robot: observe, step the navigator, command,
kick the watchdog. It ends when the goal is reached (T says so for a few steps), on timeout,
when the plan's cost to the goal has not come down for `stuck_s`, or after too many bumps; the
robot is stopped on every way out, errors included. Beyond the paper, a bump makes the edge
the robot was on dearer, and so does a stall (`stall_s` without progress) for the nodes it
was aiming at; either way the plan goes around them.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from agent.navigate import NavConfig, Navigator, StepInfo, Watchdog
from agent.robot import RobotFault

OUTCOMES = ("reached", "timeout", "stuck", "collisions", "link_lost", "stale_camera")


@dataclass
class NavResult:
    outcome: str
    steps: int
    path_length: float  # m, by odometry
    collisions: int
    to_goal: float  # T(o_t, o_G) at the end
    step_ms: list = field(default_factory=list)  # control-step latencies
    trace: list = field(default_factory=list)  # per-step StepInfo (for review and evaluation)
    episode_id: int | None = None
    fault: str = ""  # why the robot could not go on (outcome link_lost or stale_camera)
    looked: dict | None = None  # `nav.look_around` at the start: stops, matches before/after


TURN_RATE = 1.0  # rad/s, turning in place after a bump
BUMP_AHEAD = 0.3  # m: a bump's point, this far ahead of the odometry's centre (the chassis's front)


class BumpMemory:
    """Beyond the paper (`nav.bump_memory_m`): where the bumper touched something, in the
    odometry frame, for the rest of the trip. A camera-only robot has no obstacle map, and
    after a bump, the back-off and the replan, P and the compass often point it the same
    way again: on the park diagnosis, 12 bumps on one pond's rim (the plan's verified
    shortcuts across it, one after another) ended a trial. A forward command that would
    drive within `reach` m ahead of a remembered point (a corridor of `clearance` m each
    side of the robot's axis) turns away from it first, slower the nearer it is, so the
    robot slides along what it bumped into (a bumper robot's obstacle memory; the graph
    and the plan are unchanged). Odometry drifts little within one trip."""

    def __init__(self, reach: float, clearance: float, turn: float):
        self.reach, self.clearance, self.turn = reach, clearance, turn
        self.points: list[np.ndarray] = []

    def add(self, odometry: np.ndarray, backwards: bool = False) -> None:
        x, y, th = (float(v) for v in odometry[:3])
        ahead = -BUMP_AHEAD if backwards else BUMP_AHEAD
        self.points.append(np.array([x + ahead * math.cos(th), y + ahead * math.sin(th)]))

    def steer(self, odometry: np.ndarray, v: float, w: float) -> tuple[float, float]:
        """The command, turned away from a remembered bump ahead (unchanged otherwise)."""
        if v <= 0 or not self.points or self.reach <= 0:
            return v, w
        x, y, th = (float(c) for c in odometry[:3])
        d = np.stack(self.points) - (x, y)
        c, s = math.cos(th), math.sin(th)
        bx, by = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
        ahead = (bx > 0) & (bx < self.reach) & (np.abs(by) < self.clearance)
        if not ahead.any():
            return v, w
        k = int(np.flatnonzero(ahead)[np.argmin(bx[ahead])])
        # away from the nearest point; one dead ahead: the way the command turns already
        side = (
            -math.copysign(1.0, by[k])
            if abs(by[k]) > 0.05
            else (math.copysign(1.0, w) if w else 1.0)
        )
        near = float(bx[k]) / self.reach  # 0 at the point, 1 at the memory's reach
        return v * near, side * max(abs(w), self.turn)


def look_around(robot, nav, config: NavConfig, act, first: int | None = None) -> dict | None:
    """Beyond the paper (`nav.look_around`): where the view a trip starts from verifies
    weakly (its best match shares fewer than `look_matches` agreeing features), turn on the
    spot through `look_around` stops of a full turn, localizing the view at each, and face
    the one that matched best again; stop early at a view that shares `look_enough`.
    `act(v, w)` is one control period. It takes at most `look_share` of the trip's
    `timeout_s` (a trip shorter than a look does not look). `first`: the agreeing features
    of the view's match where the caller has just localized it (else localized here).
    Returns what it did (None: it did not look).

    A start view can face a way no remembered frame looks. On the urban diagnosis the
    trials that started on 0-12 agreeing features and looked around reached their goals
    (3 more of 15); those that started on 21-46 gained nothing and lost the time. In a
    park practice run the start view's match was within 5 m of the truth in 2 of 9 trips,
    the best of 8 views around in 7 of 9 (the right place shared 57-102 features with
    them, the wrong ones at most 51)."""
    if config.look_around <= 0 or getattr(nav, "geo", None) is None:
        return None
    # `look_for: route`: every trip with its goal set looks, for the way the plan is cheapest
    route = config.look_for == "route" and getattr(nav, "dist", None) is not None
    obs = robot.observe()
    cost = math.inf  # the plan's cost from the view faced at the end (route)
    if route:
        _, first, cost = nav.start_plan(obs.image)
        cost = cost if first >= config.look_matches else math.inf
    elif first is None:
        _, first = nav.start_match(obs.image)
    if first >= config.look_matches and not route:
        return None
    rate = robot.rate_hz
    stop = 2 * math.pi / config.look_around
    n = max(1, round(stop / TURN_RATE * rate))  # control periods per stop
    budget = int(config.look_share * config.timeout_s * rate)  # control periods at most
    if n * (config.look_around - 1) > budget:
        return None
    best, heading, stops, periods = first, float(obs.odometry[2]), 1, 0
    start, chosen = heading, heading  # route: the heading of the cheapest verified plan
    while stops < config.look_around and (route or best < config.look_enough):
        for _ in range(n):
            act(0.0, stop * rate / n)
            periods += 1
        obs = robot.observe()
        stops += 1
        if route:
            _, m, c = nav.start_plan(obs.image)
            if m >= config.look_matches and c < cost:
                cost, chosen = c, float(obs.odometry[2])
        else:
            _, m = nav.start_match(obs.image)
        if m > best:
            best, heading = m, float(obs.odometry[2])
    if route and math.isfinite(cost):  # else no view verified: the best-matched one, as match
        heading = chosen
    if route or best < config.look_enough:  # face the chosen view again (odometry)
        back = int(math.ceil(2 * math.pi / TURN_RATE * rate))
        for _ in range(min(back, budget - periods)):
            err = math.remainder(heading - float(robot.observe().odometry[2]), 2 * math.pi)
            if abs(err) < 0.05:
                break
            act(0.0, float(np.clip(err * rate, -TURN_RATE, TURN_RATE)))
            periods += 1
    out = {} if not route else {"cost": round(cost, 1) if math.isfinite(cost) else None}
    if route:
        out["turned"] = round(abs(math.remainder(heading - start, 2 * math.pi)), 2)
    return {
        "stops": stops,
        "first_matches": int(first),
        "best_matches": int(best),
        "seconds": round(periods / rate, 1),
        **out,
    }


def looked_text(looked: dict) -> str:
    """One line for a recording's events: what `look_around` did."""
    return (
        f"looked around first: {looked['stops']} views in {looked['seconds']} s, "
        f"{looked['first_matches']} -> {looked['best_matches']} matched features"
    )


def drive(
    robot,
    nav: Navigator,
    config: NavConfig,
    episode=None,
    on_step=None,
    keep_trace: bool = True,
    look: bool = True,
) -> NavResult:
    """Drive `robot` with `nav` (its goal already set) until an outcome; record frames into
    `episode` (an open memory.episodes.Episode) if given. `on_step(obs, info)` sees each step
    (a recording, a ground-truth tracker in evaluation). `look`: look around first where
    the start view matches weakly (`look_around`; the caller may have done it already)."""
    rate = robot.rate_hz
    max_steps = int(math.ceil(config.timeout_s * rate))
    stuck_steps = int(math.ceil(config.stuck_s * rate))
    stall_steps = int(math.ceil(config.stall_s * rate))
    stalled = getattr(nav, "stalled", None) if stall_steps > 0 else None
    stalls = 0
    aimed: dict = {}  # waypoint -> steps aimed at since the plan's cost last came down
    backoff = int(math.ceil(config.backoff_s * rate))
    watchdog = Watchdog(robot, config.watchdog_s)
    result = NavResult("timeout", 0, 0.0, 0, math.inf)
    close_for = 0
    matched = deque(maxlen=config.reach_window)  # the goal's matches, latest steps
    best, best_at = math.inf, 0
    obs = robot.observe()

    touching = False
    bumps = 0  # bumps answered by a back-off
    memory = BumpMemory(config.bump_memory_m, config.bump_clearance, TURN_RATE)

    def act(linear, angular):  # one control period: record the frame, command, observe
        nonlocal obs, touching
        if episode is not None:
            episode.add(obs.image, obs.odometry, (linear, angular))
        last = obs.odometry.copy()
        robot.act(linear, angular)
        watchdog.kick()
        obs = robot.observe()
        result.steps += 1
        # a bump is a new contact: pressing on through one bump, or backing off from it,
        # touches for several steps in a row and is still one bump
        result.collisions += int(obs.collision and not touching)
        touching = obs.collision
        result.path_length += float(np.hypot(*(obs.odometry[:2] - last[:2])))

    try:
        if look:
            result.looked = look_around(robot, nav, config, act)
        while result.steps < max_steps:
            info: StepInfo = nav.step(obs.image, obs.odometry)
            result.step_ms.append(info.timings["step_ms"])
            result.to_goal = info.to_goal
            # T near the goal (the paper), or, beyond the paper with geometry, the goal
            # image's features seen again: T misses a goal passed a few metres off, facing
            # another way. Those only where T would join o_t to the goal at all (under
            # goal_cutoff: a view down the same street from 37 m away shared 60 matches of
            # distant features with it) or where the plan puts it near (`reach_plan`: T
            # calls a goal the robot has just passed far); and T's "near" only with some of
            # the goal's features matched (`geometry_min_inliers`): on 150 diagnosis trips
            # T alone said "reached" 5 times, 5-22 m from the goal, and never within 3 m
            # before the features did. With those matches, the plan's cost under
            # `reach_joined` counts as T's near too: o_t is at a node the goal joins, where
            # T, asked directly, put a goal 1-2 m off 17-44 steps away for 40 steps and
            # more. The matches may come on any of the last `reach_window` steps: the view
            # of a goal a metre or two off matches it on some steps and not the next
            # (`reach_close`: o_t at the goal's join, fewer matches than `reach_matches` do:
            # on the diagnosis' traces, 40 on 3 steps in a row, the plan's cost under 6,
            # ended 7 more trips of 567 within 3 m of the goal, and no trip that reached
            # its goal further off)
            matches = config.reach_matches > 0 and getattr(nav, "goal_verifiable", False)
            matched.append(info.goal_matches)
            seen = max(matched) >= config.geometry_min_inliers
            near = (
                (info.to_goal < config.reach_threshold and (not matches or seen))
                or (matches and seen and info.plan_cost < config.reach_joined)
                or (
                    config.reach_matches > 0
                    and info.goal_matches >= config.reach_matches
                    and (info.to_goal < config.goal_cutoff or info.plan_cost < config.reach_plan)
                )
                or (
                    info.plan_cost < config.reach_close
                    and info.goal_matches >= config.reach_close_matches
                )
            )
            close_for = close_for + 1 if near else 0
            info.reached = close_for >= config.reach_steps
            if keep_trace:
                result.trace.append(info)
            if on_step is not None:
                on_step(obs, info)
            if info.reached:
                if episode is not None:  # the last frame, standing at the goal
                    episode.add(obs.image, obs.odometry, (0.0, 0.0))
                result.steps += 1
                result.outcome = "reached"
                break
            act(*memory.steer(obs.odometry, info.linear, info.angular))
            if obs.collision:  # the bump sensor: back off a little, then replan from there,
                nav.penalize(info, config.collision_penalty)  # around the edge it was on
                memory.add(obs.odometry, backwards=info.linear < 0)
                away = 0.3 if info.linear < 0 else -0.3  # it may have backed into it
                for _ in range(backoff):
                    act(away, 0.0)
                # and look another way: where P points the same way from the same view, the
                # same push would follow
                bumps += 1
                side = 1.0 if bumps % 2 else -1.0
                for _ in range(int(math.ceil(config.bump_turn / TURN_RATE * rate))):
                    act(0.0, side * TURN_RATE)
            # progress is the plan's cost to the goal coming down (T(o_t, o_G) alone stays at
            # d_max until the goal is near, so a long trip would look stuck all the way)
            if info.plan_cost < best - 0.5:
                best, best_at = info.plan_cost, result.steps
                aimed = {}
            aimed[info.waypoint] = aimed.get(info.waypoint, 0) + 1
            if (
                stalled is not None
                and stalls < config.stall_max
                and (result.steps - best_at > stall_steps)
            ):
                # no way on (beyond the paper): what it aimed at is dearer, the plan is
                # redone around it from a fresh localization, and progress counts from here
                stalled(aimed, config.stall_penalty)
                stalls += 1
                best, best_at, aimed = math.inf, result.steps, {}
            if result.steps - best_at > stuck_steps:
                result.outcome = "stuck"
                break
            if result.collisions >= config.max_collisions:
                result.outcome = "collisions"
                break
    except RobotFault as e:  # the robot has stopped itself; the frames so far are kept
        result.outcome, result.fault = e.outcome, str(e)
    finally:
        robot.stop()
        watchdog.close()
    return result
