import math
import os
import time
from collections import deque
from dataclasses import replace

import networkx as nx
import numpy as np
import pytest
import torch

from agent.localize import GraphFilter
from agent.navigate import (
    DIRECT,
    GOAL,
    GoalNotLocalized,
    Navigator,
    StepInfo,
    Watchdog,
    WaypointController,
)
from agent.robot import Observation
from agent.run import BumpMemory, drive, look_around
from configs.schema import load_config
from models.config import ModelConfig
from models.networks import ViNGNet

NAV = load_config().nav


def controller():
    return WaypointController(NAV, 1.0, 1.5, 5.0)


def test_pd_controller_drives_towards_the_waypoint():
    c = controller()
    v, w = c.command(np.zeros(3), np.array([3.0, 1.0, 0.0]))  # ahead, to the left
    assert v > 0.3 and w > 0
    c.reset()
    v, w = c.command(np.zeros(3), np.array([2.0, -2.0, 0.0]))
    assert w < 0
    c.reset()
    v, w = c.command(np.zeros(3), np.array([-3.0, 0.1, 0.0]))  # behind: turn, do not drive
    assert v < 0.05 and abs(w) == pytest.approx(1.5)
    c.reset()
    v, w = c.command(np.array([5.0, 5.0, math.pi / 2]), np.array([50.0, 0.0, 0.0]))
    assert v == pytest.approx(1.0) and abs(w) < 1e-6  # speed limit, straight ahead in its frame


def test_face_near_turns_to_a_waypoint_at_the_robot_s_feet():
    """`nav.face_near`: a turn edge's far node stands where the robot is, 1.2 rad to its
    right; its bearing is noise, so without the rule the robot stands still (as on the
    diagnosis, until a stall), and with it turns on the spot to face it."""
    at_feet = np.array([0.0, 0.0, -1.2])  # as on the diagnosis: the episode turned there
    c = controller()
    v, w = c.command(np.zeros(3), at_feet)
    assert abs(v) < 0.05 and abs(w) < 0.3  # stands
    c = WaypointController(replace(NAV, face_near=0.3), 1.0, 1.5, 5.0)
    v, w = c.command(np.array([1.0, 2.0, 0.5]), at_feet)
    assert v == 0.0 and w == pytest.approx(-1.5)  # the right way, as fast as it turns
    c.reset()
    v, w = c.command(np.array([1.0, 2.0, 0.5]), np.array([2.0, 0.0, -1.2]))
    assert v > 0.5 and abs(w) < 0.2  # a waypoint ahead is driven to, whatever its heading


def test_face_hold_keeps_the_target_the_robot_turns_to():
    """`nav.face_hold`: a waypoint behind the robot, and then, as the robot turns on the
    spot, the plan's waypoints elsewhere: the target turned to stays until faced (or a full
    turn's time has gone); off, each step's waypoint is taken at once."""

    def turn(c, steps):
        odo, out = np.zeros(3), []
        for k in range(steps):
            rel = np.array([-3.0, 0.3, 0.0]) if k == 0 else np.array([0.5, -3.0, 0.0])
            # the later waypoints: 3 m to the right of where the robot faces, in its frame
            v, w = c.command(odo, rel)
            odo = np.array([0.0, 0.0, odo[2] + w * 0.2])
            out.append((v, w, odo[2]))
        return out

    held = WaypointController(replace(NAV, face_hold=1.0), 1.0, 1.5, 5.0)
    out = turn(held, 12)
    assert all(w > 0 for _, w, _ in out[:7])  # turning left, to the target behind
    # until it faces it within face_hold (the target, (-3, 0.3), lies at 174 deg), and
    # only then does the plan's waypoint of the moment take over
    back = next(k for k, (_, w, _) in enumerate(out) if w < 0)
    assert out[back - 1][2] > math.atan2(0.3, -3.0) - 1.0
    plain = WaypointController(replace(NAV, face_hold=0.0), 1.0, 1.5, 5.0)
    out = turn(plain, 3)
    assert out[0][1] > 0 and out[1][1] < 0  # the next waypoint, on the right: turns back
    # held no longer than a full turn's steps (2 pi at 1.5 rad/s, 5 Hz: 21)
    held = WaypointController(replace(NAV, face_hold=1.0), 1.0, 1.5, 5.0)
    held.command(np.zeros(3), np.array([-3.0, 0.3, 0.0]))
    for _ in range(30):  # the odometry never turns (a robot that cannot): held, then not
        held.command(np.zeros(3), np.array([0.5, -3.0, 0.0]))
    assert held.held < 21 and held.target[1] < 0
    with pytest.raises(ValueError, match="face_hold: -1 is below 0"):
        replace(NAV, face_hold=-1)


class CountingRobot:
    rate_hz = 5.0

    def __init__(self):
        self.stops = 0
        self.commands = []

    def stop(self):
        self.stops += 1


def test_watchdog_stops_a_robot_without_commands():
    r = CountingRobot()
    wd = Watchdog(r, 0.5)  # kicks 10x as often as it needs (a loaded CI machine oversleeps)
    for _ in range(6):
        time.sleep(0.05)
        wd.kick()
    assert r.stops == 0
    time.sleep(1.5)
    wd.close()
    assert r.stops >= 1 and wd.fired >= 1


def tiny_navigator(n=30):
    torch.manual_seed(0)
    model = ViNGNet(ModelConfig("compact", "late", 48, 36, 16, 16, 20, [8, 8, 8, 16])).eval()
    g = nx.DiGraph()
    for k in range(n - 1):
        g.add_edge(k, k + 1, weight=3.0)
    emb = np.random.default_rng(0).normal(size=(n, 16)).astype(np.float32)
    return Navigator(model, g, emb, NAV, controller()), model


def test_navigator_steps_and_refuses_unknown_goals():
    nav, _ = tiny_navigator()
    with pytest.raises(RuntimeError):
        nav.step(np.zeros((120, 160, 3), np.uint8), np.zeros(3))
    info = nav.set_goal(node=29)
    assert info["joined"][0] == (29, 0.0) and info["reachable_nodes"] == 30
    assert nav.path_from(25)[-1] == GOAL
    img = np.random.default_rng(1).integers(
        0, 255, (120, 160, 3), np.uint8
    )  # camera size: fit() resizes
    s = nav.step(img, np.zeros(3))
    assert isinstance(s, StepInfo) and (s.waypoint == GOAL or s.waypoint in nav.g)
    assert abs(s.linear) <= 1.0 and abs(s.angular) <= 1.5 and s.timings["step_ms"] > 0
    with pytest.raises(GoalNotLocalized):
        nav.set_goal(node=99)
    strict = Navigator(
        nav.model,
        nav.g,
        nav.emb.numpy(),
        type(NAV)(**{**NAV.__dict__, "goal_cutoff": -1.0}),
        controller(),
    )
    with pytest.raises(GoalNotLocalized, match="matches no remembered place"):
        strict.set_goal(goal_image=img)


class FakeRobot:
    rate_hz = 5.0

    def __init__(self, bump_every=0):
        self.t, self.bump_every, self.commands, self.stopped = 0, bump_every, [], 0

    def observe(self):
        bump = bool(self.bump_every and self.t and self.t % self.bump_every == 0)
        return Observation(
            np.zeros((36, 48, 3), np.uint8), np.array([0.1 * self.t, 0, 0]), bump, self.t / 5
        )

    def act(self, v, w):
        self.commands.append((v, w))
        self.t += 1

    def stop(self):
        self.stopped += 1


class FakeNav:
    def __init__(self, distances):
        self.d = list(distances)
        self.penalized = []

    def penalize(self, info, penalty):
        self.penalized.append((info.localized, info.path[0], penalty))

    def step(self, image, odometry):
        d = self.d.pop(0) if len(self.d) > 1 else self.d[0]
        return StepInfo(
            0.5, 0.0, 0, "local", 1, [1, GOAL], np.zeros(3), d, d, timings={"step_ms": 1.0}
        )


def test_drive_outcomes():
    r = drive(FakeRobot(), FakeNav([20, 15, 10, 4, 4, 4]), NAV)
    assert r.outcome == "reached" and r.steps == 6  # 3 steps under the threshold, then stop
    robot = FakeRobot()
    r = drive(robot, FakeNav([20.0]), NAV)
    assert r.outcome == "stuck" and r.steps == int(NAV.stuck_s * 5) + 2 and robot.stopped >= 1
    robot = FakeRobot(bump_every=3)
    nav = FakeNav([30 - 0.01 * k for k in range(2000)])
    r = drive(robot, nav, replace(NAV, bump_turn=0.0))
    assert r.outcome == "collisions" and r.collisions == NAV.max_collisions
    assert (-0.3, 0.0) in robot.commands  # it backed off after bumps ...
    assert len(nav.penalized) >= NAV.max_collisions // 2  # ... and replanned around the edge
    assert not [c for c in robot.commands if c[0] == 0.0 and c[1] != 0.0]  # bump_turn 0: no turn
    robot = FakeRobot(bump_every=3)
    drive(robot, FakeNav([30 - 0.01 * k for k in range(2000)]), replace(NAV, bump_turn=0.8))
    turns = [c for c in robot.commands if c[0] == 0.0 and c[1] != 0.0]
    assert {w for _, w in turns} == {-1.0, 1.0}  # in place, left and right on alternate bumps
    assert len(turns) >= 8 and len(turns) % 4 == 0  # 0.8 rad at 1 rad/s: 4 control periods each
    fast = type(NAV)(**{**NAV.__dict__, "timeout_s": 2.0})
    r = drive(FakeRobot(), FakeNav([30 - k for k in range(30)]), fast)
    assert r.outcome == "timeout" and r.steps == 10


class TurningRobot(FakeRobot):
    """Turns on the spot: its odometry heading follows the commands."""

    def __init__(self):
        super().__init__()
        self.heading = 0.0

    def observe(self):
        return Observation(
            np.zeros((36, 48, 3), np.uint8), np.array([0.0, 0.0, self.heading]), False, self.t / 5
        )

    def act(self, v, w):
        super().act(v, w)
        self.heading = math.remainder(self.heading + w / self.rate_hz, 2 * math.pi)


class LookingNav:
    """Matches by the robot's heading: `views` maps a heading (rad) to agreeing features."""

    geo = object()

    def __init__(self, robot, views):
        self.robot, self.views, self.asked = robot, views, []

    def start_match(self, image):
        h = self.robot.heading
        self.asked.append(h)
        near = [m for a, m in self.views.items() if abs(math.remainder(h - a, 2 * math.pi)) < 0.3]
        return 0, max(near, default=0)


class RoutingNav(LookingNav):
    """`LookingNav` with its goal set: `plans` maps a heading to the plan's cost from there."""

    dist = {}

    def __init__(self, robot, views, plans):
        super().__init__(robot, views)
        self.plans = plans

    def start_plan(self, image):
        h = self.robot.heading
        near = [c for a, c in self.plans.items() if abs(math.remainder(h - a, 2 * math.pi)) < 0.3]
        return (*self.start_match(image), min(near, default=math.inf))


def test_a_weak_start_looks_around_and_faces_the_best_view():
    cfg = replace(NAV, look_around=8, look_matches=60, look_enough=60)
    robot = TurningRobot()
    # no view matches well: a full look (8 stops), then back to the best, 3/8 of a turn round
    looked = look_around(robot, LookingNav(robot, {0.0: 20, 3 * math.pi / 4: 45}), cfg, robot.act)
    assert {k: looked[k] for k in ("stops", "first_matches", "best_matches")} == {
        "stops": 8,
        "first_matches": 20,
        "best_matches": 45,
    }
    assert looked["seconds"] == len(robot.commands) / robot.rate_hz
    assert abs(math.remainder(robot.heading - 3 * math.pi / 4, 2 * math.pi)) < 0.1
    assert all(v == 0.0 for v, _ in robot.commands)  # on the spot
    # a view that matches well ends the look there
    robot = TurningRobot()
    nav = LookingNav(robot, {math.pi / 2: 70})
    assert look_around(robot, nav, cfg, robot.act)["stops"] == 3 and len(nav.asked) == 3
    assert abs(math.remainder(robot.heading - math.pi / 2, 2 * math.pi)) < 0.2
    # a start that matches well, or look_around off: no turning at all
    robot = TurningRobot()
    assert look_around(robot, LookingNav(robot, {0.0: 80}), cfg, robot.act) is None
    assert look_around(robot, LookingNav(robot, {}), replace(cfg, look_around=0), robot.act) is None
    assert robot.commands == []
    # a trip too short for a look (the budget, in control periods) does not look
    robot = TurningRobot()
    short = replace(cfg, timeout_s=6.0, look_share=0.45)  # 13 control periods at most
    assert look_around(robot, LookingNav(robot, {}), short, robot.act) is None
    assert robot.commands == []
    whole = replace(cfg, timeout_s=6.0, look_share=1.0)  # 30
    looked = look_around(robot, LookingNav(robot, {2.0: 30}), whole, robot.act)
    assert looked["stops"] == 8 and len(robot.commands) <= 30
    # the shipped thresholds: looking starts under look_matches, ends early at look_enough
    cfg2 = replace(NAV, look_around=8, look_matches=20, look_enough=60)
    robot = TurningRobot()
    assert look_around(robot, LookingNav(robot, {0.0: 30}), cfg2, robot.act) is None
    robot = TurningRobot()
    looked = look_around(robot, LookingNav(robot, {0.0: 10, math.pi / 2: 40}), cfg2, robot.act)
    assert looked["stops"] == 8 and looked["best_matches"] == 40
    assert abs(math.remainder(robot.heading - math.pi / 2, 2 * math.pi)) < 0.1
    # drive() looks first, in its own control periods (recorded, counted in the trip's steps)
    robot = TurningRobot()
    nav = LookingNav(robot, {math.pi: 50})
    nav.step = FakeNav([4.0]).step
    nav.penalize = lambda *a: None
    r = drive(robot, nav, cfg)
    assert r.looked["best_matches"] == 50 and r.outcome == "reached"
    assert r.steps == len(robot.commands) + 1 >= 8 * 4


def test_a_look_for_the_route_faces_the_cheapest_verified_plan():
    cfg = replace(NAV, look_around=8, look_matches=20, look_enough=60, look_for="route")
    # a start that matches well looks anyway, all the way round, and faces the way whose
    # plan is cheapest among the views that verify (the cheaper one at 3/4 matches too few)
    robot = TurningRobot()
    views = {0.0: 80, math.pi / 2: 30, 3 * math.pi / 4: 10, math.pi: 70}
    plans = {0.0: 120.0, math.pi / 2: 60.0, 3 * math.pi / 4: 20.0, math.pi: 90.0}
    looked = look_around(robot, RoutingNav(robot, views, plans), cfg, robot.act)
    assert looked["stops"] == 8 and looked["cost"] == 60.0 and looked["first_matches"] == 80
    assert abs(math.remainder(robot.heading - math.pi / 2, 2 * math.pi)) < 0.1
    assert looked["turned"] == pytest.approx(math.pi / 2, abs=0.1)
    # the start's own way cheapest: back to it
    robot = TurningRobot()
    looked = look_around(
        robot, RoutingNav(robot, views, {0.0: 10.0, math.pi: 40.0}), cfg, robot.act
    )
    assert looked["cost"] == 10.0 and abs(math.remainder(robot.heading, 2 * math.pi)) < 0.1
    # no verified view reaches the goal: the best-matched view, as `match` would
    robot = TurningRobot()
    looked = look_around(robot, RoutingNav(robot, {math.pi: 50}, {}), cfg, robot.act)
    assert looked["cost"] is None and looked["best_matches"] == 50
    assert abs(math.remainder(robot.heading - math.pi, 2 * math.pi)) < 0.1
    # before a goal is set (practice looks before choosing one), the look is `match`'s
    robot = TurningRobot()
    nav = RoutingNav(robot, {0.0: 80}, {math.pi: 5.0})
    nav.dist = None
    assert look_around(robot, nav, cfg, robot.act) is None and robot.commands == []
    with pytest.raises(ValueError, match="look_for: 'goal' is not one of match, route"):
        replace(NAV, look_for="goal")


class ChainNavigator(Navigator):
    """A navigator over a chain 0..n-1 whose T is a table: node k is 3 steps per node from
    where the robot truly is, and `alias` looks like the robot's place (the repeated
    structures of a town). Only localization and planning are under test."""

    def __init__(self, n=40, config=NAV):
        nav, _ = tiny_navigator(n)
        super().__init__(nav.model, nav.g, nav.emb.numpy(), config, controller())
        self.at, self.alias, self.goal_node = 0, {}, n - 1

    def _t(self, nodes):
        d = 3.0 * np.abs(np.asarray(nodes, float) - self.at)
        for k, v in self.alias.items():
            d[np.asarray(nodes) == k] = v
        return np.minimum(d, 50.0)

    def _t_to_nodes(self, e, nodes):
        return self._t(nodes)

    def _t_probs_to_nodes(self, e, nodes):  # all of T's mass on the table's bin
        d = np.minimum(np.rint(self._t(nodes)).astype(int), len(self.bins) - 1)
        return torch.nn.functional.one_hot(torch.as_tensor(d), len(self.bins)).float()

    def _nearest(self, e, k):
        return np.arange(min(k, self.n))

    def _t_to_goal(self, e):
        return float(self._t([self.goal_node])[0])


def test_temporal_prior_resists_look_alikes_and_relocalizes_when_lost():
    nav = ChainNavigator()
    nav.set_goal(node=39)
    img = np.zeros((36, 48, 3), np.uint8)
    nav.at = 5
    first = nav.step(img, np.zeros(3))
    assert first.scope == "global" and first.localized == 5  # nothing to go on at the start
    nav.alias = {30: 0.5}  # a look-alike far along the chain, better than the true match
    s = nav.step(img, np.zeros(3))
    assert s.scope == "local" and s.localized == 5
    # kidnapped: the robot is really at 30 now, driving on; after relocalize_after bad
    # local steps the global search finds it
    nav.alias, nav.at = {}, 30
    scopes = [
        nav.step(img, np.array([0.2 * k, 0.0, 0.0])) for k in range(1, NAV.relocalize_after + 2)
    ]
    assert [s.scope for s in scopes[:-1]] == ["local"] * NAV.relocalize_after
    assert scopes[-1].scope == "global" and scopes[-1].localized == 30


def test_where_nothing_around_matches_o_t_moves_by_nav_unmatched():
    """`nav.unmatched`: the robot is kidnapped to node 20, so nothing around node 5
    matches. With `best`, o_t walks to T's best of those poor matches each step, up to
    `local_radius` (15 steps, 5 nodes) at a time: here that walk is the right way and
    matches again at node 20 (on a town's look-alikes it is not). With `hold`, o_t stays
    on node 5 until the global search finds node 20."""
    img = np.zeros((36, 48, 3), np.uint8)
    for mode, want in (
        ("best", [(10, "local"), (15, "local"), (20, "local")]),
        ("hold", [(5, "local")] * NAV.relocalize_after + [(20, "global")]),
    ):
        nav = ChainNavigator(config=replace(NAV, unmatched=mode))
        nav.set_goal(node=39)
        nav.at = 5
        assert nav.step(img, np.zeros(3)).localized == 5
        nav.at = 20
        steps = [nav.step(img, np.array([0.2 * k, 0.0, 0.0])) for k in range(1, len(want) + 1)]
        assert [(s.localized, s.scope) for s in steps] == want


def test_unmatched_driven_follows_the_episode_as_far_as_the_robot_drove():
    """`nav.unmatched: driven`: matched at node 5, the robot drives 3 m while its view
    matches nothing well; the look-alike across the merge (node 26) is T's best of the
    poor matches. `best` goes there, `hold` stays on 5, `driven` takes node 8, 3 m on
    along node 5's episode by its odometry (1 m an edge)."""

    e = torch.zeros(16)
    for mode, at in (("best", 26), ("hold", 5), ("driven", 8)):
        nav = BlurredMerge(0, {})
        nav.c = replace(nav.c, unmatched=mode)
        nav.set_goal(node=19)
        nav.last, nav.at = 5, 8.0
        nav._matched = (5, np.zeros(2))
        nav._trail.append(np.array([3.0, 0.0]))
        nodes, d, scope, localized = nav.localize(e)
        assert scope == "local" and localized == at and d.min() >= NAV.local_threshold
    assert nav._as_far(5, 3.0, band=0.5).tolist() == [8, 2]  # either way along it
    assert nav._as_far(5, 30.0).size == 0  # beyond the episode's end: nothing (hold)


def test_unmatched_verified_goes_where_the_features_agree_or_stays():
    """`nav.unmatched: verified`: matched at node 5, nothing around it matches well, and
    T's best poor match is the look-alike across the merge (node 26). o_t goes to
    whichever of T's 4 best poor matches shares the most agreeing features with the view
    (node 9 over the look-alike), stays on 5 where none shares any, and takes T's best
    where there are no features to check."""

    e = torch.zeros(16)
    for matches, here, at in (
        ({9: 30, 26: 12}, "the view", 9),
        ({}, "the view", 5),
        ({}, None, 26),
    ):
        nav = BlurredMerge(0, matches)
        nav.c = replace(nav.c, unmatched="verified")
        nav.set_goal(node=19)
        nav.last, nav.at = 5, 8.0
        nav.verified = 7  # the trip's first search's figure, which the rechecks read
        nodes, d, scope, localized = nav.localize(e, here=here)
        assert scope == "local" and localized == at and d.min() >= NAV.local_threshold
        assert nav.verified == 7
    nav = BlurredMerge(0, {6: 30})  # a match outside T's 4 best (26, 8, 7, 9) is not asked
    nav.c = replace(nav.c, unmatched="verified")
    nav.set_goal(node=19)
    nav.last, nav.at = 5, 8.0
    assert nav.localize(e, here="the view")[3] == 5


def test_a_poor_local_match_the_features_confirm_holds_off_the_global_search():
    """`nav.local_matches`: nothing around node 5 matches under `local_threshold`, but
    the verified pick (node 9) shares 30 agreeing features with the view. Without the
    rule a global search follows `relocalize_after` such steps; with it at 25 the steps
    count as matched and none does; at 40 the 30 features are not enough."""
    e = torch.zeros(16)
    n = NAV.relocalize_after + 2
    for need, want in (
        (0, ["local"] * NAV.relocalize_after + ["global"]),
        (25, ["local"] * n),
        (40, ["local"] * NAV.relocalize_after + ["global"]),
    ):
        nav = BlurredMerge(0, {9: 30})
        nav.c = replace(nav.c, unmatched="verified", local_matches=need)
        nav.set_goal(node=19)
        nav.last, nav.at = 5, 8.0
        scopes = [nav.localize(e, here="the view")[2] for _ in range(len(want))]
        assert scopes == want
    nav = BlurredMerge(0, {9: 30})
    nav.c = replace(nav.c, unmatched="verified", local_matches=25)
    nav.set_goal(node=19)
    nav.last, nav.at = 5, 8.0
    nav.localize(e, here="the view")
    assert nav.lost == 0
    nav.localize(e, here=None)  # no features this view: a poor step as before
    assert nav.lost == 1


def test_a_view_is_matched_with_each_node_once():
    """The verified poor matches, the global search's candidates, o_t's node and the
    route's first node are often the same nodes: `_rel` matches each with a view once,
    and a new view (or a new localization) afresh."""
    nav = FeaturedChain(NAV)
    calls = []

    def relative(here, there):
        calls.append((here, there))
        return type("Rel", (), {"inliers": nav.matches.get(there, 0)})

    nav.geo.relative = relative
    nav.matches = {5: 30, 6: 12}
    view, other = object(), object()
    assert [nav._rel(view, n).inliers for n in (5, 6, 5, 6)] == [30, 12, 30, 12]
    assert calls == [(view, 5), (view, 6)]
    assert nav._rel(other, 5).inliers == 30 and calls[-1] == (other, 5)
    nav.set_goal(node=39)
    nav.last, nav.at = 5, 5.0
    nav.matches = {5: 40}
    nav.localize(torch.zeros(16), here=other)  # a localization starts afresh
    assert nav._rel(other, 5).inliers == 40


def test_a_step_makes_at_most_match_budget_feature_matches():
    """`nav.match_budget`: verification asks T's best candidates in turn until the view has
    been matched with that many nodes; after that only nodes it already matched with."""
    e = torch.zeros(16)
    for budget, asked, at in ((0, [26, 8, 7, 9], 9), (2, [26, 8], 26), (1, [26], 26)):
        nav = BlurredMerge(0, {9: 30, 26: 12})
        nav.c = replace(nav.c, unmatched="verified", match_budget=budget)
        nav.set_goal(node=19)
        nav.last, nav.at = 5, 8.0
        assert nav.localize(e, here="the view")[3] == at
        assert list(nav._rels) == asked
    # the budget spent on other nodes: a candidate matched already is still free to ask
    nav = BlurredMerge(0, {9: 30, 26: 12})
    nav.c = replace(nav.c, unmatched="verified", match_budget=2)
    view = object()
    nav._rel(view, 9), nav._rel(view, 30)
    cand = np.array([26, 8, 7, 9])
    assert nav.verify(view, cand, np.arange(4.0), math.inf) == 3 and list(nav._rels) == [9, 30]


def test_verify_by_cosine_asks_the_nodes_that_look_most_alike():
    """`nav.verify_by`: the robot is truly at node 30, but T puts four look-alikes (10-13)
    nearest and the true place past its 4 best; the embeddings put nodes 29-31 nearest
    the view. By T the search asks the look-alikes and takes node 10, whose frame shares a
    few features; by cosine it asks 30, 29, 31 and then the next alike under the cutoff,
    and takes 30. A node beyond `goal_cutoff` is not asked, however alike it looks."""
    e = torch.zeros(16)
    e[0] = 2.0
    for by, asked, at in (("t", [10, 11, 12, 13], 10), ("cosine", [30, 29, 31, 12], 30)):
        nav = FeaturedChain(replace(NAV, verify_by=by, match_budget=0))
        nav.at = 30
        nav.alias = {10: 0.5, 11: 0.6, 12: 0.7, 13: 0.8, 29: 18.0, 30: 18.0, 31: 18.0, 5: 30.0}
        nav.matches = {30: 40, 29: 20, 10: 12}
        alike = torch.full((40,), 0.1)  # each node's cosine with the view
        alike[[30, 29, 31, 5, 12]] = torch.tensor([1.0, 0.9, 0.9, 0.95, 0.5])
        nav.unit = torch.zeros(40, 16)
        nav.unit[:, 0], nav.unit[:, 1] = alike, torch.sqrt(1 - alike**2)
        here = object()
        _, _, node = nav.localize_once(e, here)
        assert node == at and list(nav._rels) == asked
    with pytest.raises(ValueError, match="verify_by: 'appearance' is not one of t, cosine"):
        replace(NAV, verify_by="appearance")


@pytest.mark.filterwarnings("ignore:This process .* is multi-threaded:DeprecationWarning")
def test_the_step_s_feature_worker_runs_in_a_forked_child():
    """The view's ORB runs on a worker thread beside the embedding. A forked child does
    not have the parent's thread: it gets its own worker, and its steps do not hang."""
    nav = ChainNavigator(config=NAV)
    assert nav._worker().submit(lambda: 7).result(timeout=10) == 7  # the parent's, running
    pid = os.fork()
    if pid == 0:  # the child: exit 0 only if its worker answers
        try:
            os._exit(0 if nav._worker().submit(lambda: 7).result(timeout=10) == 7 else 1)
        except BaseException:
            os._exit(1)
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0


def test_a_robot_turning_on_the_spot_is_not_relocalized_elsewhere():
    nav = ChainNavigator(config=replace(NAV, still_m=0.5))
    nav.set_goal(node=39)
    img = np.zeros((36, 48, 3), np.uint8)
    nav.at = 5
    assert nav.step(img, np.zeros(3)).localized == 5
    # the view stops matching anything near node 5 (say, the robot turns to face a wall)
    # while its wheels say it has not moved: no global search sends it to node 30
    nav.at = 30
    turning = [
        nav.step(img, np.array([0.0, 0.0, 0.3 * k])) for k in range(2 * NAV.relocalize_after)
    ]
    assert all(s.scope == "local" and s.localized <= 10 for s in turning)
    # once it drives, the global search goes ahead and finds the place
    moved = [
        nav.step(img, np.array([0.2 * k, 0.0, 0.0])) for k in range(1, NAV.relocalize_after + 2)
    ]
    assert [s.scope for s in moved].count("global") == 1 and moved[-1].localized == 30


def test_the_filter_keeps_its_place_against_a_look_alike_and_follows_a_kidnap():
    nav = ChainNavigator(config=replace(NAV, localization="filter"))
    nav.set_goal(node=39)
    img = np.zeros((36, 48, 3), np.uint8)
    nav.at = 5
    first = nav.step(img, np.zeros(3))
    assert first.scope == "filter" and first.localized == 5
    # a look-alike far along the chain matches as well as the true place, frame after frame:
    # the belief, which came along the chain, stays
    nav.alias = {30: 0.0}
    for at in (5, 6, 6, 7):
        nav.at = at
        s = nav.step(img, np.zeros(3))
        assert s.localized == at and 30 not in s.route
    # kidnapped to 30: the belief there grows frame by frame until it wins
    nav.alias, nav.at = {}, 30
    found = [nav.step(img, np.zeros(3)).localized for _ in range(10)]
    assert found[0] != 30 and found[-1] == 30
    # set_goal() starts afresh: the first frame decides
    nav.set_goal(node=39)
    nav.at = 12
    assert nav.step(img, np.zeros(3)).localized == 12


def test_the_filter_on_a_small_graph():
    g = nx.DiGraph()
    for k in range(9):
        g.add_edge(k, k + 1, weight=6.0)
    f = GraphFilter(g, 10, move=0.5, floor=0.0, uniform=0.0)
    assert f.support(f.predict(), 5).size == 0  # no belief yet: only the global candidates
    b = f.update(f.predict(), np.array([4]), np.array([1.0]))
    assert np.argmax(b) == 4 and b.sum() == pytest.approx(1.0)
    moved = f.predict()
    assert moved.sum() == pytest.approx(1.0)
    # either way along its two edges (1/6 each, a third in all), the rest stays
    assert moved[[3, 4, 5]] == pytest.approx([1 / 6, 2 / 3, 1 / 6])
    assert set(f.support(moved, 3)) == {3, 4, 5} and moved[[0, 1, 2, 6, 7, 8, 9]].sum() == 0
    f.update(moved, np.array([3, 4, 5]), np.full(3, 0.5))  # a frame that says nothing new
    # a frame that cannot tell 2 from 7: the one next to where it was wins
    b = f.update(f.predict(), np.array([2, 7]), np.array([0.9, 0.9]))
    assert np.argmax(b) == 2 and b[7] == 0
    # nothing believed where T looks: the frame alone decides
    b = f.update(f.predict(), np.array([8, 9]), np.array([0.2, 0.6]))
    assert np.argmax(b) == 9 and b.sum() == pytest.approx(1.0)


def test_waypoint_is_ahead_of_the_robot_on_the_shortest_path():
    nav = ChainNavigator()
    nav.set_goal(node=39)
    nav.at = 10
    s = nav.step(np.zeros((36, 48, 3), np.uint8), np.zeros(3))
    # nodes are 3 steps apart: the first one at least waypoint_min steps from o_t
    assert s.waypoint == 10 + math.ceil(NAV.waypoint_min / 3)
    assert s.path[-1] == GOAL and s.path[0] == s.waypoint


def test_a_bump_makes_the_edge_dearer_and_the_plan_goes_around():
    torch.manual_seed(0)
    model = ViNGNet(ModelConfig("compact", "late", 48, 36, 16, 16, 20, [8, 8, 8, 16])).eval()
    g = nx.DiGraph()  # 0 -> 1 -> 3 (short) and 0 -> 2 -> 3 (a little longer)
    g.add_edge(0, 1, weight=3.0)
    g.add_edge(1, 3, weight=3.0)
    g.add_edge(0, 2, weight=4.0)
    g.add_edge(2, 3, weight=4.0)
    emb = np.random.default_rng(0).normal(size=(4, 16)).astype(np.float32)
    nav = Navigator(model, g, emb, NAV, controller())
    nav.set_goal(node=3)
    nav._joined = {3: 0.0}  # the untrained model's T would join o_G anywhere: only at 3
    nav._plan()
    assert nav.path_from(0)[:2] == [0, 1]
    info = StepInfo(0.5, 0.0, 0, "local", 1, [1, 3, GOAL], np.zeros(3), 10.0, 6.0)
    assert nav.penalize(info, 20.0) == (0, 1)
    assert nav.weight(0, 1) == 23.0 and nav.path_from(0)[:2] == [0, 2]
    # the penalty is this trip's: the graph (shared by trials and trips) is not changed, and
    # a new goal starts without it
    assert g[0][1]["weight"] == 3.0
    nav.set_goal(node=3)
    nav._joined = {3: 0.0}
    nav._plan()
    assert nav.weight(0, 1) == 3.0 and nav.path_from(0)[:2] == [0, 1]
    # the waypoint two nodes on (a lookahead): the edge the robot was on is its route's first
    ahead = StepInfo(0.5, 0.0, 0, "local", 3, [3, GOAL], np.zeros(3), 10.0, 6.0, route=[0, 1, 3])
    assert nav.penalize(ahead, 20.0) == (0, 1)
    assert nav.weight(0, 1) == 23.0 and nav.path_from(0)[:2] == [0, 2]
    assert nav.penalize(info, 0.0) is None  # switched off


def test_across_steps_keep_the_route_on_one_episode_unless_a_change_saves_as_much():
    torch.manual_seed(0)
    model = ViNGNet(ModelConfig("compact", "late", 48, 36, 16, 16, 20, [8, 8, 8, 16])).eval()
    g = nx.DiGraph()  # episode 0: 0 -> 1 -> 3; a shortcut 0 -> 2 into episode 1's 2 -> 3
    for n, e in [(0, 0), (1, 0), (3, 0), (2, 1)]:
        g.add_node(n, episode=e, dataset_episode=e, frame=n)
    for u, v, w in [(0, 1, 5.0), (1, 3, 5.0), (0, 2, 3.0), (2, 3, 4.0)]:
        g.add_edge(u, v, weight=w)
    emb = np.random.default_rng(0).normal(size=(4, 16)).astype(np.float32)

    def first_two(across):
        nav = Navigator(model, g, emb, replace(NAV, across_steps=across), controller())
        nav.set_goal(node=3)
        nav._joined = {3: 0.0}
        nav._plan()
        return nav, nav.path_from(0)[:2]

    nav, path = first_two(0.0)  # T's weights: across, 7 steps against 10
    assert path == [0, 2] and nav.weight(0, 2) == 3.0
    nav, path = first_two(2.0)  # two edges across (0 -> 2, 2 -> 3) at 2 more each: 11
    assert path == [0, 1] and nav.weight(0, 2) == 5.0 and nav.weight(0, 1) == 5.0
    assert nav.dist[0] == pytest.approx(10.0) and g[0][2]["weight"] == 3.0
    nav, path = first_two(1.0)  # 9 against 10: the change saves more than it costs
    assert path == [0, 2]
    with pytest.raises(ValueError, match="across_steps"):
        replace(NAV, across_steps=-1.0)


def test_a_stall_makes_the_nodes_aimed_at_dearer_and_localizes_afresh():
    torch.manual_seed(0)
    model = ViNGNet(ModelConfig("compact", "late", 48, 36, 16, 16, 20, [8, 8, 8, 16])).eval()
    g = nx.DiGraph()  # 0 -> 1 -> 3 (a false link at 1, say) and 0 -> 2 -> 3, a little longer
    for u, v, w in [(0, 1, 3.0), (1, 3, 3.0), (0, 2, 4.0), (2, 3, 4.0), (4, 1, 1.0)]:
        g.add_edge(u, v, weight=w)
    emb = np.random.default_rng(0).normal(size=(5, 16)).astype(np.float32)
    nav = Navigator(model, g, emb, NAV, controller())
    nav.set_goal(node=3)
    nav._joined = {3: 0.0}
    nav._plan()
    nav.last = 0
    assert nav.path_from(0)[:2] == [0, 1]
    # aimed at 1 for 40 steps, at 0 for 5 (under a fifth): only 1 is made dearer, by every
    # edge into it, and o_t's localization starts over
    assert nav.stalled({1: 40, 0: 5}, 20.0) == [1]
    assert nav.weight(0, 1) == 23.0 and nav.weight(4, 1) == 21.0 and nav.weight(1, 3) == 3.0
    assert nav.path_from(0)[:2] == [0, 2] and nav.last is None
    # the goal's own node and the goal itself (straight at it) are made dearer their ways
    assert nav.stalled({3: 10, GOAL: 10}, 20.0) == [3, GOAL]
    assert nav._joined[3] == 20.0 and nav.direct_penalty == 20.0
    assert nav.dist[3] == 20.0
    assert g[0][1]["weight"] == 3.0  # the trip's own: the shared graph is not changed
    nav.set_goal(node=3)
    assert nav.penalties == {} and nav.direct_penalty == 0.0


class StallingNav(FakeNav):
    def __init__(self, distances):
        super().__init__(distances)
        self.stalls = []

    def stalled(self, aimed, penalty):
        self.stalls.append((dict(aimed), penalty))


def test_a_trip_without_progress_replans_around_a_stall_then_gives_up():
    config = replace(NAV, stall_s=4.0, stall_max=2, stuck_s=10.0)
    nav = StallingNav([20.0])
    r = drive(FakeRobot(), nav, config)
    # 4 s at 5 Hz without progress: a stall, twice; then 10 s more without: stuck
    assert [s[0] for s in nav.stalls] == [{1: 22}, {1: 22}]
    assert nav.stalls[0][1] == config.stall_penalty
    assert r.outcome == "stuck" and r.steps == 2 * 22 + 52
    nav = StallingNav([20.0])  # off
    r = drive(FakeRobot(), nav, replace(config, stall_s=0.0))
    assert nav.stalls == [] and r.outcome == "stuck" and r.steps == 52


def test_a_bump_on_the_way_straight_at_the_goal_makes_that_way_dearer():
    nav = ChainNavigator()
    nav.set_goal(node=39)
    nav.at = 35  # T puts the goal 12 steps off, as the path does: straight at it
    img = np.zeros((36, 48, 3), np.uint8)
    s = nav.step(img, np.zeros(3))
    assert s.waypoint == GOAL and s.route == []
    assert nav.penalize(s, 20.0) == (DIRECT, GOAL) and nav.direct_penalty == 20.0
    after = nav.step(img, np.zeros(3))  # 12 + 20 steps straight: the graph's way now
    assert after.waypoint != GOAL and after.route[0] == 35
    nav.set_goal(node=39)  # a new trip starts without it
    assert nav.direct_penalty == 0.0


def test_goal_joins_one_place_not_a_look_alike_elsewhere():
    class GoalChain(ChainNavigator):
        def _t_from_nodes(self, e, nodes):
            return self._t(nodes)

        def embed(self, image):
            return self.emb[0]

    nav = GoalChain()
    nav.at, nav.alias = 20, {5: 2.0}  # the goal is at node 20; node 5 looks much like it
    joined = [n for n, _ in nav.set_goal(np.zeros((36, 48, 3), np.uint8))["joined"]]
    assert joined[0] == 20 and {19, 21} <= set(joined)
    assert 5 not in joined  # 45 steps from the best match along the chain
    nav.c = type(NAV)(**{**NAV.__dict__, "join_radius": 100.0})
    assert 5 in [n for n, _ in nav.set_goal(np.zeros((36, 48, 3), np.uint8))["joined"]]


def test_the_waypoint_is_never_a_node_already_passed():
    """T is directed: a node just behind the robot is 'far' from it (not traversable that
    way), so by T(o_t, n) alone it would be the waypoint, and P and the compass would steer
    on past it. With `nav.skip_passed` a node that T puts nearer to o_t than o_t to it is
    skipped: the robot stands between nodes 10 and 11 of a one-way chain."""
    nav = ChainNavigator()
    nav.set_goal(node=39)
    here = 10.5

    def ahead(nodes):  # T(o_t, n): 3 steps per node ahead, d_max behind
        k = np.asarray(nodes, float)
        return np.where(k >= here, 3.0 * (k - here), 50.0)

    def behind(nodes):  # T(n, o_t): the other way round
        k = np.asarray(nodes, float)
        return np.where(k <= here, 3.0 * (here - k), 50.0)

    nav._t_to_nodes = lambda e, nodes: ahead(nodes)
    nav._t_from_nodes = lambda e, nodes: behind(nodes)
    e = nav.emb[0]
    path = [9, 10, 11, 12, 13, 14]
    assert NAV.skip_passed and path[nav.lookahead(e, path)] == 13  # first >= 5 steps ahead
    nav.c = replace(NAV, skip_passed=False)
    assert path[nav.lookahead(e, path)] == 9  # the paper's: "far", though behind


class WallRobot:
    """A unicycle at 5 Hz, its front 0.3 m ahead of its centre, before a wall 3 m long
    across its way (x 2.0-2.2, y -1.5-1.5): a move that would put the front in it does not
    happen, and the bumper says so. The odometry is the truth."""

    rate_hz = 5.0

    def __init__(self):
        self.pose, self.bump, self.commands, self.stopped = np.zeros(3), False, [], 0

    def observe(self):
        return Observation(np.zeros((36, 48, 3), np.uint8), self.pose.copy(), self.bump, 0.0)

    def act(self, v, w):
        self.commands.append((v, w))
        th = self.pose[2] + w / self.rate_hz
        x, y = self.pose[:2] + v / self.rate_hz * np.array([math.cos(th), math.sin(th)])
        fx, fy = x + 0.3 * math.cos(th), y + 0.3 * math.sin(th)
        self.bump = 2.0 <= fx <= 2.2 and abs(fy) <= 1.5
        self.pose = (
            np.array([self.pose[0], self.pose[1], th]) if self.bump else np.array([x, y, th])
        )

    def stop(self):
        self.stopped += 1


class StraightAtGoalNav(FakeNav):
    """Heads straight for a goal 4 m ahead, behind the wall (P and the compass pointing the
    same way after every bump); T calls it near within half a metre."""

    def __init__(self):
        super().__init__([0.0])

    def step(self, image, odometry):
        x, y, th = odometry
        gap = math.hypot(4.0 - x, y)
        w = float(
            np.clip(2.0 * math.remainder(math.atan2(-y, 4.0 - x) - th, 2 * math.pi), -1.5, 1.5)
        )
        t = 1.0 if gap < 0.5 else 40.0
        return StepInfo(
            0.8, w, 0, "local", GOAL, [GOAL], np.zeros(3), t, 10 * gap, timings={"step_ms": 1.0}
        )


def test_a_remembered_bump_turns_the_robot_along_what_it_hit():
    """Without the memory the robot bumps into the wall on its way to the goal, backs off,
    turns and is pointed at the wall again, until the bumps end the trip; with it, it
    slides along the wall and around its end to the goal."""
    off = drive(WallRobot(), StraightAtGoalNav(), replace(NAV, bump_memory_m=0.0, timeout_s=120))
    assert off.outcome == "collisions" and off.collisions == NAV.max_collisions
    robot = WallRobot()
    on = drive(robot, StraightAtGoalNav(), replace(NAV, timeout_s=120))  # as shipped
    assert NAV.bump_memory_m > 0 and on.outcome == "reached" and on.collisions < NAV.max_collisions
    assert math.hypot(robot.pose[0] - 4.0, robot.pose[1]) < 0.5


def test_bump_memory_turns_away_only_from_a_bump_ahead():
    m = BumpMemory(reach=1.0, clearance=0.35, turn=1.0)
    assert m.steer(np.zeros(3), 0.8, 0.2) == (0.8, 0.2)  # nothing remembered
    m.add(np.array([0.0, 0.1, 0.0]))  # touched at (0.3, 0.1): ahead, a little left
    v, w = m.steer(np.array([-0.2, 0.0, 0.0]), 0.8, 0.2)
    assert 0 < v < 0.8 and w == -1.0  # slower, and turning right, away from it
    v_near, _ = m.steer(np.array([0.0, 0.0, 0.0]), 0.8, 0.2)
    assert v_near < v  # slower still, nearer
    assert m.steer(np.array([-0.2, 0.0, math.pi]), 0.8, 0.2) == (0.8, 0.2)  # behind
    assert m.steer(np.array([-0.2, 1.0, 0.0]), 0.8, 0.2) == (0.8, 0.2)  # beside, clear
    assert m.steer(np.array([-2.0, 0.0, 0.0]), 0.8, 0.2) == (0.8, 0.2)  # beyond its reach
    assert m.steer(np.array([-0.2, 0.0, 0.0]), -0.3, 0.0) == (-0.3, 0.0)  # backing up
    m = BumpMemory(reach=1.0, clearance=0.35, turn=1.0)
    m.add(np.array([0.0, 0.0, 0.0]))  # dead ahead: the way the command already turns
    assert m.steer(np.array([-0.2, 0.0, 0.0]), 0.8, 0.3)[1] == 1.0
    assert m.steer(np.array([-0.2, 0.0, 0.0]), 0.8, -0.3)[1] == -1.0
    m.add(np.array([0.5, 0.0, math.pi]), backwards=True)  # backed into: behind it, (0.8, 0)
    assert len(m.points) == 2 and np.allclose(m.points[1], [0.8, 0.0])


class SeenGoalNav(FakeNav):
    """T never calls the goal near (`t` steps, slowly less); the goal image's features match
    `matches[k]` at step k."""

    def __init__(self, matches, t=20.0, plan=None, verifiable=False):
        super().__init__([t - 0.01 * k for k in range(400)])
        self.matches, self.plan = list(matches), plan
        self.goal_verifiable = verifiable  # the goal image has features to match

    def step(self, image, odometry):
        s = super().step(image, odometry)
        s.goal_matches = self.matches.pop(0) if len(self.matches) > 1 else self.matches[0]
        s.plan_cost = s.plan_cost if self.plan is None else self.plan
        return s


def test_the_goal_is_also_reached_when_its_image_is_seen_again():
    seen = [0, 20, 70, 65, 80, 0]  # 3 steps in a row with >= reach_matches (60)
    r = drive(FakeRobot(), SeenGoalNav(seen), NAV)
    assert NAV.reach_matches == 60 and r.outcome == "reached" and r.steps == 5
    r = drive(FakeRobot(), SeenGoalNav([0, 70, 30, 70, 70, 0]), replace(NAV, timeout_s=4.0))
    assert r.outcome == "timeout"  # never 3 in a row
    r = drive(FakeRobot(), SeenGoalNav(seen), replace(NAV, timeout_s=4.0, reach_matches=0))
    assert r.outcome == "timeout"  # off: T alone, as in the paper
    # where T would not even join o_t to the goal, matches are distant features down the
    # same street, not the goal
    r = drive(FakeRobot(), SeenGoalNav(seen, t=40.0, plan=60.0), replace(NAV, timeout_s=4.0))
    assert NAV.goal_cutoff < 40 and r.outcome == "timeout"
    # ... unless the plan puts the goal near: T calls a goal the robot has just passed far
    r = drive(FakeRobot(), SeenGoalNav(seen, t=40.0, plan=30.0), replace(NAV, timeout_s=4.0))
    assert NAV.reach_plan > 30 and r.outcome == "reached" and r.steps == 5


def test_t_says_reached_only_where_some_of_the_goals_features_match():
    """With geometry, T's "near the goal" needs `geometry_min_inliers` of the goal image's
    features as well (T alone called look-alikes 5-22 m off reached); a goal image without
    features, or geometry off, leaves T alone, as in the paper."""
    short = replace(NAV, timeout_s=4.0)
    k = NAV.geometry_min_inliers
    r = drive(FakeRobot(), SeenGoalNav([0], t=3.0, verifiable=True), short)
    assert NAV.reach_threshold > 3 and r.outcome == "timeout"
    r = drive(FakeRobot(), SeenGoalNav([k], t=3.0, verifiable=True), short)
    assert r.outcome == "reached" and r.steps == 3
    r = drive(FakeRobot(), SeenGoalNav([0], t=3.0, verifiable=False), short)
    assert r.outcome == "reached" and r.steps == 3
    r = drive(
        FakeRobot(), SeenGoalNav([0], t=3.0, verifiable=True), replace(short, reach_matches=0)
    )
    assert r.outcome == "reached" and r.steps == 3


class NearGoalNav(SeenGoalNav):
    """T's distance to the goal step by step (`t`), and the goal's matches (`matches`)."""

    def __init__(self, t, matches, plan=None, verifiable=True):
        super().__init__(matches, plan=plan, verifiable=verifiable)
        self.d = list(t)


def test_t_s_near_counts_where_the_goal_s_features_matched_within_the_reach_window():
    """The view of a goal a metre off matches its features on some steps and not on the
    next: T's "near" counts where they matched on one of the last `reach_window` steps,
    not only on the same step."""
    k, w = NAV.geometry_min_inliers, NAV.reach_window
    short = replace(NAV, timeout_s=6.0)
    # matched once, then T near from the step after, for good
    r = drive(FakeRobot(), NearGoalNav([20, 3.0], [0, k, 0]), short)
    assert w >= 4 and r.outcome == "reached" and r.steps == 4  # steps 1..3 near, the match at 1
    r = drive(FakeRobot(), NearGoalNav([20, 3.0], [0, k, 0]), replace(short, reach_window=1))
    assert r.outcome == "timeout"  # the same step's matches only: never
    # a match older than the window does not count: T near only from step w + 1 on
    t = [20.0] * (w + 1) + [3.0]
    r = drive(FakeRobot(), NearGoalNav(t, [k] + [0]), short)
    assert r.outcome == "timeout"
    r = drive(FakeRobot(), NearGoalNav(t, [k] + [0] * (w - 3) + [k] + [0]), short)
    assert r.outcome == "reached" and r.steps == w + 4  # the second match, w - 2 steps on
    with pytest.raises(ValueError, match="reach_window: 0 is below 1"):
        replace(NAV, reach_window=0)


def test_the_plan_s_cost_counts_as_t_s_near_where_the_goal_s_features_match():
    """o_t at a node the goal joins (the plan's cost under `reach_joined`) counts as T's
    near, with the goal's features matched as T's near needs them; without them, or with
    no features to match, the plan alone does not say "reached"."""
    k, short = NAV.geometry_min_inliers, replace(NAV, timeout_s=4.0)
    assert NAV.reach_joined > 2.0 and NAV.goal_cutoff < 30
    r = drive(FakeRobot(), NearGoalNav([30.0], [0, k, 0], plan=2.0), short)
    assert r.outcome == "reached" and r.steps == 4  # near from the match at step 1 on
    for nav, c in (
        (NearGoalNav([30.0], [0, k, 0], plan=2.0), replace(short, reach_joined=0.0)),
        (NearGoalNav([30.0], [0], plan=2.0), short),
        (NearGoalNav([30.0], [k], plan=2.0, verifiable=False), short),
        (NearGoalNav([30.0], [k], plan=NAV.reach_joined), short),
    ):
        assert drive(FakeRobot(), nav, c).outcome == "timeout"
    with pytest.raises(ValueError, match="reach_joined: -1 is below 0"):
        replace(NAV, reach_joined=-1)


def test_fewer_of_the_goal_s_features_count_where_the_plan_puts_the_robot_at_the_goal():
    """`reach_close`: o_t at a node the goal joins (the plan's cost under it),
    `reach_close_matches` agreeing features with the goal image on `reach_steps` steps in
    a row say "reached", where T alone calls the goal far and `reach_matches` are not
    there; further off by the plan, or with fewer features, they do not."""
    close = replace(NAV, timeout_s=4.0, reach_close=6.0, reach_close_matches=40)
    assert NAV.reach_matches > 40 and NAV.reach_joined < 5.0 and NAV.reach_threshold < 30
    r = drive(FakeRobot(), NearGoalNav([30.0], [40], plan=5.0), close)
    assert r.outcome == "reached" and r.steps == 3
    r = drive(FakeRobot(), NearGoalNav([30.0], [0, 40, 40, 40], plan=5.0), close)
    assert r.outcome == "reached" and r.steps == 4  # from the first match on
    for nav, c in (
        (NearGoalNav([30.0], [40], plan=5.0), replace(close, reach_close=0.0)),
        (NearGoalNav([30.0], [40], plan=6.0), close),
        (NearGoalNav([30.0], [39], plan=5.0), close),
        (NearGoalNav([30.0], [40, 40, 0], plan=5.0), close),  # never 3 in a row
    ):
        assert drive(FakeRobot(), nav, c).outcome == "timeout"
    with pytest.raises(ValueError, match="reach_close: -1 is below 0"):
        replace(NAV, reach_close=-1)
    with pytest.raises(ValueError, match="reach_close_matches: 0 is below 1"):
        replace(NAV, reach_close_matches=0)


class StreetNavigator(ChainNavigator):
    """A street driven both ways: nodes 0..9 facing east, 10..19 facing west at the same
    places (node 10 + k beside node k), the east way ending at 9 and the west way at 10.
    T's table sees along one way only."""

    def __init__(self, turn: bool):
        super().__init__(n=20)
        g = nx.DiGraph()
        for k in range(9):
            g.add_edge(k, k + 1, weight=3.0, kind="along")
            g.add_edge(19 - k, 18 - k, weight=3.0, kind="along")
        if turn:
            g.add_edge(5, 15, weight=10.0, kind="turn", turn=3.1)
        self.g, self.rev = g, g.reverse(copy=False)
        self.at = self.goal_node = 10  # the goal's photo is taken at node 10
        self._t_from_nodes = self._t_to_nodes

    def _t(self, nodes):
        nodes = np.asarray(nodes)
        same = (nodes >= 10) == (self.at >= 10)
        return np.where(same, np.minimum(3.0 * np.abs(nodes - self.at), 50.0), 50.0)


def test_a_turn_edge_turns_the_robot_on_the_spot():
    img = np.zeros((36, 48, 3), np.uint8)
    plain = StreetNavigator(turn=False)
    plain.set_goal(node=10)  # the west way's end, behind the robot
    plain.at = 5
    assert not np.isfinite(plain.dist.get(5, np.inf))  # no way there facing east
    nav = StreetNavigator(turn=True)
    nav.set_goal(node=10)
    nav.at = 5
    assert 15 in nav.local_nodes(5)  # the view after the turn is looked for there
    steps = [nav.step(img, np.zeros(3)) for _ in range(20)]
    rate = min(NAV.search_turn, 1.5)  # the search turn's speed, within the robot's limit
    turn = math.ceil((3.1 + 0.5) / (rate * 0.2) - 1e-9)  # as far as odometry turned, and 0.5 rad
    assert steps[0].route[:2] == [5, 15]
    assert all(s.linear == 0.0 and s.angular == rate for s in steps[:turn])  # left, on the spot
    assert not any(s.linear == 0.0 and s.angular == rate for s in steps[turn:])  # then no more
    nav.at = 15  # turned round: the view is the west way's
    s = nav.step(img, np.zeros(3))
    assert s.localized == 15 and 5 not in s.route and s.plan_cost < 20
    assert not (s.linear == 0.0 and s.angular == rate)  # on along the west way


def test_a_turn_already_faced_is_done():
    """`nav.turn_seen`: a plan starting with the turn edge 5 -> 15 starts from node 15
    where the view already shares that many agreeing features with node 15's frame and
    faces its way by the compass; not where it shares fewer, faces another way, or where
    the plan starts along the street."""
    from agent.geometry import Relative

    def nav_seeing(matches, turn, seen=25):
        nav = StreetNavigator(turn=True)
        nav.c = replace(nav.c, turn_seen=seen)
        nav.geo = type("Features", (), {})()
        nav.geo.relative = lambda here, there: (
            Relative(bearing=turn, turn=turn, inliers=matches) if there == 15 else None
        )
        nav.node_features = lambda node: node
        return nav

    turned = [5, 15, 14, 13]
    assert nav_seeing(40, 0.1)._turned_to(turned, "view") == [15, 14, 13]
    assert nav_seeing(40, -0.2)._turned_to(turned, "view") == [15, 14, 13]
    assert nav_seeing(40, 1.0)._turned_to(turned, "view") == turned  # not faced yet
    assert nav_seeing(10, 0.1)._turned_to(turned, "view") == turned  # not seen
    assert nav_seeing(40, 0.1, seen=0)._turned_to(turned, "view") == turned  # off
    assert nav_seeing(40, 0.1)._turned_to(turned, None) == turned  # no features this view
    assert nav_seeing(40, 0.1)._turned_to([4, 5, 15], "view") == [4, 5, 15]  # along first


def test_a_turn_on_the_spot_goes_on_the_way_it_started():
    """`nav.turn_commit`: o_t changes as the robot turns, and the new node's plan may want
    the other way; the turn keeps its way for up to a full turn, then may change."""
    tiny, _ = tiny_navigator()
    nav = Navigator(tiny.model, tiny.g, tiny.emb.numpy(), replace(NAV, turn_commit=False), tiny.ctl)
    committed = Navigator(
        tiny.model, tiny.g, tiny.emb.numpy(), replace(NAV, turn_commit=True), tiny.ctl
    )
    for n, keep in ((nav, False), (committed, True)):
        assert n._committed(0.0, 1.2) == 1.2  # a turn on the spot, to the left
        assert n._committed(0.0, -1.2) == (1.2 if keep else -1.2)  # the plan wants right
    steps = math.ceil(2 * math.pi / (1.2 * committed.ctl.dt))  # a full turn at 1.2 rad/s
    for _ in range(steps - 2):
        assert committed._committed(0.0, -1.2) == 1.2
    assert committed._committed(0.0, -1.2) == -1.2  # a full turn done: the plan's way now
    assert committed._committed(0.8, 0.4) == 0.4  # driving: no turn on the spot to keep
    assert committed._committed(0.0, 1.2) == 1.2  # a new turn starts its own way
    assert committed._committed(0.05, -0.9) == 0.9  # (creeping while turning is turning)


class UTurnNavigator(StreetNavigator):
    """The street, turned round at nodes 5 and 6: each has a turn edge to node 15 on the
    west way, 5's turning left by 3.0 rad and 6's right by 3.1 (two views of one place,
    each a little off its own way round), as the turn edges of a place an episode turned
    round at come out of its odometry."""

    def __init__(self, hold: float):
        super().__init__(turn=False)
        self.g.add_edge(5, 15, weight=10.0, kind="turn", turn=3.0)
        self.g.add_edge(6, 15, weight=10.0, kind="turn", turn=-3.1)
        self.c = replace(NAV, turn_hold=hold, turn_commit=False)  # turn_hold alone


def test_a_turn_near_a_half_turn_keeps_the_way_the_robot_turns():
    """`nav.turn_hold`: as the robot turns round, o_t moves to the neighbouring view,
    whose own turn edge to the far node goes the other way. Off, the robot turns back
    (on the diagnosis, to and fro for hundreds of steps); on, the turn goes on."""
    img = np.zeros((36, 48, 3), np.uint8)
    rate = min(NAV.search_turn, 1.5)
    for hold, way in ((0.0, -1.0), (2.5, 1.0)):
        nav = UTurnNavigator(hold)
        nav.set_goal(node=10)
        nav.at = 5
        first = [nav.step(img, np.zeros(3)) for _ in range(3)]
        assert all(s.route[:2] == [5, 15] for s in first)
        assert all(s.linear == 0.0 and s.angular == rate for s in first)  # left, from 5
        nav.at = 6  # the view turning: T puts o_t at the neighbour
        s = nav.step(img, np.zeros(3))
        assert s.localized == 6 and s.route[:2] == [6, 15]
        assert s.linear == 0.0 and s.angular == way * rate
    # the turn goes on as far as the first node's did: 3.0 rad and half a radian more
    more = [nav.step(img, np.zeros(3)) for _ in range(20)]
    turned = (4 + sum(1 for s in more if s.linear == 0.0 and s.angular == rate)) * rate * 0.2
    assert 3.5 <= turned < 3.5 + rate * 0.2
    # from a standstill, or on a smaller turn, each node's own way
    nav = UTurnNavigator(2.5)
    nav.set_goal(node=10)
    nav.at = 6
    assert nav.step(img, np.zeros(3)).angular == -rate
    nav._spin_sign = 1.0
    assert nav._held(-1.0) == -1.0 and nav._held(3.0) == 3.0
    assert nav._held(-3.1) == pytest.approx(2 * math.pi - 3.1)
    nav._spin_sign = 0.0
    assert nav._held(-3.1) == -3.1


def test_a_waypoint_about_behind_keeps_the_way_the_robot_turns():
    """`nav.turn_hold` on P's way: a waypoint behind the robot, a little left and then a
    little right (P's estimate, or the waypoint changing), turns the robot on the spot
    one way on; off, the PD turns left, then right."""
    for hold, second in ((0.0, -1.5), (2.5, 1.5)):
        nav = ChainNavigator(config=replace(NAV, turn_hold=hold, turn_commit=False, smoothing=0.0))
        nav.ctl.c = nav.c
        nav.set_goal(node=nav.goal_node)
        img = np.zeros((36, 48, 3), np.uint8)
        ws = []
        for y in (0.3, -0.3, -1.9):  # behind-left, behind-right, then right beside (-2.4 rad)
            nav.head_p = lambda a, b, y=y: torch.tensor([[-2.0, y, 0.0]])
            s = nav.step(img, np.zeros(3))
            assert s.linear == 0.0
            ws.append(s.angular)
        assert ws == [1.5, second, -1.5]


class MergedNavigator(ChainNavigator):
    """Two episodes' streets, nodes 0..19 and 20..39, each joined along by edges with that
    episode's odometry; a merge links node 5 of the first to node 26 of the second, a
    look-alike 20 m away (across episodes no edge has odometry). The frames' features are
    a table: `matches[node]` agreeing features with any view."""

    def __init__(self, cross: int, matches: dict):
        super().__init__(n=40, config=replace(NAV, cross_matches=cross))
        g = nx.DiGraph()
        for first, last in ((0, 19), (20, 39)):
            for k in range(first, last):
                g.add_edge(k, k + 1, weight=3.0, kind="along", rel=[1.0, 0.0, 0.0])
        g.add_edge(5, 26, weight=3.0, kind="along")
        g.add_edge(26, 5, weight=3.0, kind="along")
        self.g, self.rev = g, g.reverse(copy=False)
        self.geo = type("Features", (), {})()
        self.geo.relative = lambda here, there: type("Rel", (), {"inliers": matches.get(there, 0)})
        self.node_features = lambda node: node
        self.node_features.stored = True


class BlurredMerge(MergedNavigator):
    """The merged streets where every view matches poorly, the look-alike (node 26) least."""

    def _t(self, nodes):
        d = 10.0 + 3.0 * np.abs(np.asarray(nodes, float) - self.at)
        return np.where(np.asarray(nodes) == 26, 9.5, d)


def test_a_local_step_leaves_its_episode_only_where_the_features_agree():
    """`nav.cross_matches`: T calls the look-alike across the merge nearer than the robot's
    own place; o_t goes there only where its frame shares enough features with the view."""
    e = torch.zeros(16)
    for cross, matches, at in ((0, {}, 26), (25, {26: 10}, 5), (25, {26: 40}, 26)):
        nav = MergedNavigator(cross, matches)
        nav.set_goal(node=19)
        nav.last, nav.at, nav.alias = 5, 5.4, {26: 0.5}  # 1.2 steps from node 5
        nodes, d, scope, localized = nav.localize(e, here="the view")
        assert scope == "local" and localized == at
        assert (26 in nodes) == (at == 26)  # an unverified look-alike joins no edge of o_t
        assert {4, 5, 6} <= set(nodes.tolist())
    # no features to check with: T decides, as before
    nav = MergedNavigator(25, {26: 10})
    nav.set_goal(node=19)
    nav.last, nav.at, nav.alias = 5, 5.4, {26: 0.5}
    assert nav.localize(e, here=None)[3] == 26


class FeaturedChain(ChainNavigator):
    """The chain, with its frames' features a table: `matches[node]` agreeing features with
    the view (set per step)."""

    def __init__(self, config):
        super().__init__(n=40, config=config)
        self.matches = {}
        self.geo = type("Features", (), {})()
        self.geo.relative = lambda here, there: type(
            "Rel", (), {"inliers": self.matches.get(there, 0)}
        )
        self.node_features = lambda node: node
        self.node_features.stored = True


def test_goal_matches_join_the_place_the_goal_photo_s_features_show():
    """`nav.goal_matches`: the goal photo is truly at node 20, taken at another hour, and T
    calls every node d_max from it but a look-alike, node 5. By T the goal joins node 5
    (its frame shares a few features), or no node at all where there is no look-alike; with
    goal_matches 40 it joins node 20 and node 21, whose frames share 60 and 45 features,
    at "reached"'s distance, and node 5, 45 steps along the chain, is another place."""

    class Far(FeaturedChain):
        def _t_from_nodes(self, e, nodes):
            return np.array([self.alias.get(int(n), 50.0) for n in nodes])

    photo = np.zeros((36, 48, 3), np.uint8)
    for gm, alias, want in (
        (0, {5: 10.0}, [5]),
        (0, {}, None),
        (40, {5: 10.0}, [20, 21]),
        (40, {}, [20, 21]),
    ):
        nav = Far(replace(NAV, goal_matches=gm, match_budget=4))
        nav.geo.features = lambda image: "the goal photo"
        nav.alias, nav.matches = alias, {20: 60, 21: 45, 19: 30, 5: 12}
        if want is None:
            with pytest.raises(GoalNotLocalized, match="matches no remembered place"):
                nav.set_goal(photo)
            continue
        joined = nav.set_goal(photo)["joined"]
        assert [n for n, _ in joined] == want
        if gm:
            assert [d for _, d in joined] == [NAV.reach_threshold] * 2
            assert np.isfinite(nav.dist[19]) and nav.dist[19] < nav.dist[5]
    with pytest.raises(ValueError, match="goal_matches: -1 is below 0"):
        replace(NAV, goal_matches=-1)


def test_a_relocalization_waits_for_the_searches_to_agree():
    """`nav.relocalize_agree`: the robot, localized at node 5, is truly at 30; the first
    verified search lands on a look-alike at 12 (one frame's features agree with it), the
    next ones on 30. With 1 o_t goes to the look-alike; with 2 it waits and goes to 30."""
    e = torch.zeros(16)
    for agree, want in ((1, ["global 12"]), (2, ["local", "local", "global 30"])):
        nav = FeaturedChain(replace(NAV, relocalize_agree=agree))
        nav.set_goal(node=39)
        nav.last, nav.at = 5, 30
        for _ in range(NAV.relocalize_after):  # nothing around node 5 matches
            assert nav.localize(e, here="the view")[2] == "local"
        got = []
        for alias, matches in (({12: 0.5}, {12: 40, 30: 30}), ({}, {30: 40}), ({}, {30: 40})):
            nav.alias, nav.matches = alias, matches
            _, _, scope, at = nav.localize(e, here="the view")
            got.append(f"global {at}" if scope == "global" else scope)
            if scope == "global":
                break
        assert got == want
        # while it waits, o_t stays where it was
        assert nav.last == 5


class ViewChain(FeaturedChain):
    """The featured chain, with T reading the view: a view is (the node it was taken at,
    a flag: 1 if nothing was recorded facing so, and T puts it at least 20 steps from
    every node; 2 if T reads nothing from it, every node as far), and `alias` fools T
    about the newest view only."""

    def _t_to_nodes(self, e, nodes):
        at, flag = float(e[0]), float(e[1])
        d = np.minimum(3.0 * np.abs(np.asarray(nodes, float) - at), 50.0)
        if flag == 1.0:  # nothing matches well, the place itself least badly
            d = np.minimum(d + 20.0, 50.0)
        elif flag == 2.0:
            d = np.full(len(d), 50.0)
        if at == self.at:
            for k, v in self.alias.items():
                d[np.asarray(nodes) == k] = v
        return d


def test_a_relocalization_must_explain_the_view_from_a_few_steps_back():
    """`nav.relocalize_trail`: the robot drove 3..5, localized as it went, and now sees a
    view that was never recorded (nothing around 5 matches it); a verified search lands on
    a look-alike at 30. The view from 8 steps back, taken at node 3, fits around 5, not
    around 30: o_t stays at 5 (off, it goes to 30). Kidnapped instead, the robot drove
    21..29 while o_t stayed at 5, and is at 30: the view back fits around 30, and o_t goes
    there."""
    trail = 8

    def step(nav, node, unrecorded=False):
        nav.at = node
        view = torch.tensor([float(node), float(unrecorded)] + [0.0] * 14)
        _, _, scope, nav.last = nav.localize(view, here="the view")
        return scope, nav.last

    for k, want in ((0, ("global", 30)), (trail, ("local", 5))):
        nav = ViewChain(replace(NAV, relocalize_trail=k))
        nav.set_goal(node=39)
        nav.matches = {3: 40}  # the trip's first view verifies: no rechecks
        assert [step(nav, n)[1] for n in (3, 4, 5)] == [3, 4, 5]
        nav.alias, nav.matches = {30: 0.5}, {30: 40}
        for _ in range(NAV.relocalize_after):
            assert step(nav, 5, unrecorded=True)[0] == "local"
        assert step(nav, 5, unrecorded=True) == want
    nav = ViewChain(replace(NAV, relocalize_trail=trail))
    nav.set_goal(node=39)
    nav.matches = {5: 40}
    assert step(nav, 5) == ("global", 5)
    nav.matches = {}
    for node in range(21, 30):  # kidnapped: nothing around 5 matches
        assert step(nav, node)[0] == "local"
        nav.last = 5  # o_t held there (the lost steps keep T's best around it)
    nav.matches = {30: 40}
    assert step(nav, 30) == ("global", 30)


def test_by_features_the_view_back_must_share_as_many_with_the_new_place():
    """`nav.trail_by: features`: the look-alike above, but T reads nothing from the
    views back (every node as far for each); their frames' features do: the view taken
    at node k shares 40 with nodes k-1..k+1 and none elsewhere. The view from 8 steps
    back, at node 3, shares 40 with the nodes around 5 and none with those around 30: o_t
    stays at 5 (by T, the two sides tie and it goes to 30)."""
    trail = 8
    blind = torch.tensor([-100.0, 2.0] + [0.0] * 14)

    def step(nav, node, here, unrecorded=False):
        nav.at = node
        view = torch.tensor([float(node), float(unrecorded)] + [0.0] * 14)
        _, _, scope, nav.last = nav.localize(view, here=here)
        return scope, nav.last

    for by, want in (("t", ("global", 30)), ("features", ("local", 5))):
        nav = ViewChain(replace(NAV, relocalize_trail=trail, trail_by=by))
        nav.set_goal(node=39)

        def relative(here, there, nav=nav):
            if isinstance(here, int):  # a view the robot took at node `here`
                inliers = 40 if abs(there - here) <= 1 else 0
            else:
                inliers = nav.matches.get(there, 0)
            return type("Rel", (), {"inliers": inliers})

        nav.geo.relative = relative
        nav.matches = {3: 40}
        assert [step(nav, n, here=n)[1] for n in (3, 4, 5)] == [3, 4, 5]
        # what T makes of those views now: nothing (their features are kept as they were)
        nav._views = deque(((blind, h) for _, h in nav._views), maxlen=nav._views.maxlen)
        nav.alias, nav.matches = {30: 0.5}, {30: 40}
        for _ in range(NAV.relocalize_after):
            assert step(nav, 5, here="blank", unrecorded=True)[0] == "local"
        assert step(nav, 5, here="blank", unrecorded=True) == want


class BackingNavigator(ChainNavigator):
    """One episode's street, 1 m a node, recorded driving east: along edges both ways,
    each with that episode's odometry (`rel`), the way back as cheap as T makes it."""

    def __init__(self, config):
        super().__init__(n=20, config=config)
        g = nx.DiGraph()
        for k in range(19):
            g.add_edge(k, k + 1, weight=3.0, kind="along", rel=[1.0, 0.0, 0.0])
            g.add_edge(k + 1, k, weight=3.0, kind="along", rel=[-1.0, 0.0, 0.0])
        self.g, self.rev = g, g.reverse(copy=False)
        self.head_p = lambda a, b: torch.zeros(1, 3)  # P: o_t is at the route's first node
        self._t_from_nodes = self._t_to_nodes


def test_a_plan_back_along_an_episode_backs_up_along_it():
    """`nav.reverse_speed`: the goal is behind, back along the street the episode drove
    east; the robot backs up towards the node `REVERSE_LEAD` m back by the episode's
    odometry, at most that fast, and drives forward again where the plan does; off, it
    never backs up (it turns, and faces the way no episode looked)."""
    from agent.navigate import REVERSE_LEAD

    img = np.zeros((36, 48, 3), np.uint8)
    for speed in (0.0, 0.4):
        nav = BackingNavigator(replace(NAV, reverse_speed=speed, search_turn=0.0))
        nav.at = nav.goal_node = 0  # the goal: node 0's photo, 36 steps back by T
        nav.set_goal(node=0)
        nav.at = 12
        s = nav.step(img, np.zeros(3))
        assert s.localized == 12 and s.path[-1] == GOAL
        assert s.route[:2] == [12, 11]  # back along the street
        if speed == 0:
            assert s.linear >= 0  # the paper's controller: it never backs up
            continue
        back = math.ceil(REVERSE_LEAD)  # nodes 1 m apart
        assert s.route == list(range(12, 12 - back - 1, -1)) and s.waypoint == 12 - back
        assert s.pose[0] == pytest.approx(-back) and s.pose[1] == pytest.approx(0.0)
        assert -0.4 <= s.linear < -0.2 and abs(s.angular) < 0.05  # straight back
        nav.at = nav.goal_node = 19
        nav.set_goal(node=19)  # and a goal ahead: forward
        nav.at = 6
        s = nav.step(img, np.zeros(3))
        assert s.linear >= 0 and s.route[:2] == [6, 7]


def test_a_place_s_way_out_is_chosen_once_and_turned_to_by_odometry():
    """`nav.place_exit`: o_t at node 0 (facing east) of a spot also seen facing west (node
    1, a turn edge of pi). East leads away from the goal, west towards it: the way out is
    node 1 and on to node 3, turned to by odometry; it holds however o_t changes, until
    the robot is 1.5 m from the spot, and is not chosen again at that spot."""
    from types import SimpleNamespace

    g = nx.DiGraph()
    g.add_edge(0, 1, weight=10.0, kind="turn", turn=math.pi, rel=[0.0, 0.0, math.pi])
    g.add_edge(1, 0, weight=10.0, kind="turn", turn=-math.pi, rel=[0.0, 0.0, -math.pi])
    g.add_edge(0, 2, weight=5.0, kind="along", rel=[1.0, 0.0, 0.0])  # east: away
    g.add_edge(1, 3, weight=5.0, kind="along", rel=[1.0, 0.0, 0.0])  # west: to the goal
    g.add_edge(1, 4, weight=1.0, kind="along", rel=[-1.0, 0.0, 0.0])  # behind node 1
    nav = SimpleNamespace(
        g=g,
        dist={0: 60.0, 1: 45.0, 2: 80.0, 3: 40.0, 4: 0.0},
        last=0,
        c=replace(NAV, place_exit=True),
        ctl=controller(),
        _exit=None,
        _left=None,
    )

    def way(odo):
        return Navigator._place_way(nav, np.asarray(odo, float))

    w = way([0.0, 0.0, 0.3])
    # node 4 is cheapest but lies behind node 1 the way its episode drove: not a way out
    assert (w["node"], w["next"]) == (1, 3)
    assert w["heading"] == pytest.approx(0.3 + math.pi)
    nav.last = 1  # the view turned, o_t with it: the way out holds
    assert way([0.0, 0.0, 2.0]) is w and w["steps"] == 1
    assert way([1.0, 0.2, 3.4]) is w  # 1 m out
    assert way([-1.6, 0.0, 3.4]) is None  # 1.6 m from the spot: left to the plan
    nav.last = 0
    assert way([-1.0, 0.0, 0.0]) is None  # back within 1.5 m of that spot: not again
    assert way([-3.0, 0.0, 0.0])["node"] == 1  # another spot (o_t's node the same)
    nav._exit, nav._left, nav.last = None, None, 2  # a node with no turn edges: no place
    assert way([0.0, 0.0, 0.0]) is None


class ForkedNavigator(ChainNavigator):
    """Two streets, nodes 0..19 and 20..39, each driven one way; a merge joins node 5 of
    the first to node 26 of the second (a look-alike 20 m away, both ways). The goal is at
    the first street's end."""

    def __init__(self, config):
        super().__init__(n=40, config=config)
        g = nx.DiGraph()
        for first, last in ((0, 19), (20, 39)):
            for k in range(first, last):
                g.add_edge(k, k + 1, weight=3.0, kind="along")
        g.add_edge(5, 26, weight=3.0, kind="along")
        g.add_edge(26, 5, weight=3.0, kind="along")
        self.g, self.rev = g, g.reverse(copy=False)
        self.goal_node = 19

    def _t_from_nodes(self, e, nodes):  # the goal photo is node 19's
        return np.minimum(3.0 * np.abs(np.asarray(nodes, float) - self.goal_node), 50.0)


def test_following_the_route_keeps_o_t_off_a_look_alike_beside_it():
    """`nav.follow_route`: a look-alike across a merge, which T calls nearer than the
    robot's place, takes o_t there from the whole neighbourhood of its node, not from the
    plan's own nodes; a robot truly elsewhere leaves the plan after `relocalize_after`
    steps without a match on it, and the global search finds it (the plan started at T's
    best joined node, `nav.start_odometry` off: from o_t's node the merge's street is
    within `local_radius`, and the local search finds it there)."""
    img = np.zeros((36, 48, 3), np.uint8)
    for follow, want in ((0, 26), (8, 5)):
        nav = ForkedNavigator(replace(NAV, follow_route=follow, start_odometry=0.0))
        nav.set_goal(node=19)
        nav.at = 5.4
        first = nav.step(img, np.zeros(3))
        assert first.scope == "global" and first.localized == 5
        assert first.path[-1] == GOAL
        nav.alias = {26: 0.5}
        s = nav.step(img, np.array([0.2, 0.0, 0.0]))
        assert s.scope == "local" and s.localized == want
    assert set(nav.route_nodes().tolist()) >= {5, 6, 7} and 26 not in nav.route_nodes()
    nav.alias, nav.at = {}, 30  # kidnapped onto the other street
    steps = [
        nav.step(img, np.array([0.2 * k, 0.0, 0.0])) for k in range(2, NAV.relocalize_after + 4)
    ]
    scopes = [s.scope for s in steps]
    assert scopes[: NAV.relocalize_after] == ["local"] * NAV.relocalize_after
    assert all(s.localized < 20 for s in steps[: NAV.relocalize_after])  # on the plan still
    assert "global" in scopes[NAV.relocalize_after :] and steps[-1].localized == 30


def test_a_route_margin_keeps_o_t_on_the_plan_unless_another_node_is_clearly_nearer():
    """`nav.route_margin`: the look-alike across the merge, 0.7 steps nearer by T than the
    robot's node on the plan, takes o_t off the plan without a margin and not with one;
    where the robot truly is across the merge, T puts the plan's nodes far, and o_t goes."""
    img = np.zeros((36, 48, 3), np.uint8)
    for margin, want in ((0.0, 26), (4.0, 5)):
        nav = ForkedNavigator(replace(NAV, route_margin=margin))
        nav.set_goal(node=19)
        nav.at = 5.4
        assert nav.step(img, np.zeros(3)).localized == 5
        nav.alias = {26: 0.5}
        s = nav.step(img, np.array([0.2, 0.0, 0.0]))
        assert s.scope == "local" and s.localized == want
    assert nav.off_route(np.array([5, 6, 26])).tolist() == [0.0, 0.0, 4.0]
    nav.alias, nav.at = {}, 26
    s = nav.step(img, np.array([0.4, 0.0, 0.0]))
    assert s.scope == "local" and s.localized == 26


def test_the_motion_gate_keeps_o_t_where_the_odometry_puts_the_robot():
    """`nav.motion_gate`: from a node the view matched well, the wheel odometry places the
    robot along that node's episode; a look-alike across the merge (another episode's
    node) and a node of the episode far from where the robot has driven cost more, so o_t
    stays on the robot's street; without the gate the look-alike takes it. The anchor
    goes once the robot has driven `gate_m` from it, and a new strong match moves it."""
    from agent.geometry import Relative

    img = np.zeros((36, 48, 3), np.uint8)
    for gate, want in ((0.0, 26), (1.0, 6)):
        nav = ForkedNavigator(replace(NAV, motion_gate=gate, gate_m=5.0))
        for u, v in nav.g.edges:  # each street's nodes a metre apart by its odometry
            if abs(u - v) == 1:
                nav.g.edges[u, v]["rel"] = [1.0, 0.0, 0.0]
        nav.set_goal(node=19)
        nav.at = 5.0
        assert nav.step(img, np.zeros(3)).localized == 5
        nav._rels_here, nav._rels = "view", {5: Relative(bearing=0.0, turn=0.0, inliers=50)}
        nav._gate_from([5])  # the view matched node 5's frame with 50 agreeing features
        assert (nav._gate is not None) == (gate > 0)
        nav.at, nav.alias = 6.4, {26: 0.5}
        s = nav.step(img, np.array([1.0, 0.0, 0.0]))
        assert s.scope == "local" and s.localized == want
    # the robot 1 m on from node 5: node 6 where it is, 12 six metres on, 3 behind, 26 elsewhere
    nav._odo = np.array([1.0, 0.0, 0.0])
    nav._gate["driven"] = 0.0
    assert nav.gated(np.array([6, 12, 3, 26])).tolist() == pytest.approx([0.0, 25.0, 10.0, 4.0])
    nav._rels = {}
    nav._odo = np.array([6.5, 0.0, 0.0])  # 5.5 m driven: the anchor is gone
    nav._gate_from([6])
    assert nav._gate is None and nav.gated(np.array([6, 26])).tolist() == [0.0, 0.0]
    nav.last, nav._rels = 12, {12: Relative(bearing=0.0, turn=0.5, inliers=45)}
    nav._gate_from([12])  # a new strong match: the robot at node 12, turned 0.5 rad from it
    nav._odo = np.array([7.5, 0.0, 0.0])  # 1 m on the way it faces, 0.5 rad right of 12's
    x, y = math.cos(0.5), -math.sin(0.5)  # where that puts it in node 12's frame
    assert math.hypot(1.0 - x, y) < 1.0  # node 13 within the gate's metre
    want = [0.0, 5.0 * (math.hypot(3.0 - x, y) - 1.0)]
    assert nav.gated(np.array([13, 15])).tolist() == pytest.approx(want)


def test_the_gate_holds_a_global_search_off_a_place_the_odometry_rules_out():
    """`nav.gate_global`: after `relocalize_after` poor local steps a verified global search
    takes o_t to node 35, on the other street; with the gate anchored on node 5 of its own
    street, o_t stays on node 5 instead, and without an anchor it goes."""
    from agent.geometry import Relative

    class Stored:
        stored = True

        def __call__(self, node):
            return node

    e = torch.zeros(1)
    for gate_global, anchored, want in ((False, True, 35), (True, True, 5), (True, False, 35)):
        nav = ForkedNavigator(replace(NAV, motion_gate=1.0, gate_global=gate_global))
        for u, v in nav.g.edges:
            if abs(u - v) == 1:
                nav.g.edges[u, v]["rel"] = [1.0, 0.0, 0.0]
        nav.node_features = Stored()
        nav.last, nav.at, nav._odo = 5, 35.0, np.zeros(3)
        if anchored:
            nav._rels_here, nav._rels = "view", {5: Relative(0.0, 0.0, 50)}
            nav._gate_from([5])
        nav.localize_once = lambda e, here, need: (np.array([35, 36]), np.array([0.0, 3.0]), 35)
        nav.lost = NAV.relocalize_after
        nodes, d, scope, at = nav.localize(e, "view")
        assert (scope, at) == (("global", 35) if want == 35 else ("local", 5))


def test_the_plan_starts_at_o_t_s_node_with_plan_from_o_t():
    """`nav.plan_from`: o_t's node is 5 (the robot at 5.4), yet the joined plan starts a
    node or two on, where T's distance and the way on add up to less; from o_t it starts
    at node 5, and goes the same way."""
    img = np.zeros((36, 48, 3), np.uint8)
    starts = {}
    for plan_from in ("joined", "o_t"):
        nav = ForkedNavigator(replace(NAV, plan_from=plan_from))
        nav.set_goal(node=19)
        nav.at = 5.4
        s = nav.step(img, np.zeros(3))
        assert s.localized == 5
        starts[plan_from] = s.route[0] if s.route else s.waypoint
        assert s.path[-1] == GOAL and all(n > 5 for n in s.path if n != GOAL)
    assert starts["joined"] in (6, 7) and starts["o_t"] == 5
    with pytest.raises(ValueError, match="plan_from"):
        replace(NAV, plan_from="nearest")


def test_start_odometry_weighs_the_spot_s_nodes_by_the_turn_and_drive_to_them():
    """`nav.start_odometry`: o_t's node 2 stands on a street (0..4, a metre apart, 8 frames
    an edge); node 5 is the same spot seen a quarter turn left (a turn edge), node 6 a
    metre on from it. Each candidate costs the steps to turn to it, drive there and turn to
    its heading by the episode's odometry, at the graph's own 8 steps a metre and 10 a
    half turn, from where the robot stands (turned as the compass says). Node 4, 2 m off
    and not one of T's candidates, is not added; node 8, off the episode, keeps T's
    distance."""
    from agent.geometry import Relative

    nav, _ = tiny_navigator(10)
    nav.c = replace(NAV, start_odometry=1.5)
    g = nx.DiGraph()
    for k in range(7):
        g.add_node(k, frame=8 * k, dataset_episode=0)
    for k in range(4):
        g.add_edge(k, k + 1, weight=3.0, kind="along", rel=[1.0, 0.0, 0.0])
    half = math.pi / 2
    g.add_edge(2, 5, weight=5.0, kind="turn", turn=half, rel=[0.0, 0.0, half])
    g.add_edge(5, 2, weight=5.0, kind="turn", turn=-half, rel=[0.0, 0.0, -half])
    g.add_edge(5, 6, weight=3.0, kind="along", rel=[1.0, 0.0, 0.0])
    g.add_edge(7, 8, weight=3.0, kind="along")  # another episode: no odometry to it
    nav.g, nav.rev, nav.last = g, g.reverse(copy=False), 2
    assert nav._step_scale() == (8.0, 10.0)
    nodes, d = nav._by_odometry(None, np.array([3, 8]), np.array([3.0, 2.0]))
    cost = dict(zip(nodes.tolist(), d.tolist(), strict=True))
    assert set(cost) == {1, 2, 3, 5, 6, 8}  # T's two, and the episode's within 1.5 m
    assert cost[2] == 0.0 and cost[3] == pytest.approx(8.0) and cost[5] == pytest.approx(5.0)
    assert cost[1] == pytest.approx(8.0 + 20.0)  # behind: turn round, drive, turn back
    assert cost[6] == pytest.approx(8.0 + 5.0) and cost[8] == 2.0
    # the compass puts node 2's frame 0.5 rad left of the view: the robot faces 0.5 right
    nav.geo, nav._rels_here, nav._rels = object(), "view", {2: Relative(0.0, 0.5, 50)}
    nodes, d = nav._by_odometry("view", np.array([3]), np.array([3.0]))
    cost = dict(zip(nodes.tolist(), d.tolist(), strict=True))
    assert cost[2] == pytest.approx(10 * 0.5 / math.pi)
    assert cost[5] == pytest.approx(10 * (half + 0.5) / math.pi)
