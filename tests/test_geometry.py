"""Two-view geometry for the controller (agent/geometry.py), on views rendered by the sim."""

import math
from dataclasses import replace

import cv2
import faiss
import networkx as nx
import numpy as np
import pytest
import torch

from agent.geometry import Compass, NodeFeatures, Relative, TwoView, blend, cross_matches
from agent.navigate import GOAL, Navigator, compose
from agent.robot import SimRobot
from configs.schema import load_config
from models.config import ModelConfig
from models.networks import ViNGNet
from tests.test_navigate import NAV, ChainNavigator, controller

# the plan's start as the paper joins it: at whichever of T's 5 best nodes is cheapest to the
# goal (`nav.start_odometry` and `nav.start_connect` off), where a test's chain is laid out
# for that
JOINED = replace(NAV, start_connect=0, start_odometry=0.0)


def view_pairs(geo, tries, offset):
    """Pairs of views rendered in urban seed 3: the robot at a random free pose, the other
    view `offset(rng)` = (ahead, left, turn) from it in the robot's frame. Yields the offset
    and `geo`'s relative pose (None where too few features agree)."""
    cfg = load_config()
    robot = SimRobot("urban", 3, cfg)
    try:
        robot.start_episode(seed=1)
        free, world = robot.ground_truth().free_space, robot.env.world
        rng = np.random.default_rng(0)
        for _ in range(tries):
            x, y, th = rng.uniform(-25, 25), rng.uniform(-25, 25), rng.uniform(-math.pi, math.pi)
            ahead, left, dth = offset(rng)
            bx = x + math.cos(th) * ahead - math.sin(th) * left
            by = y + math.sin(th) * ahead + math.cos(th) * left
            if not (free.is_free(x, y) and free.is_free(bx, by)):
                continue
            yield (
                (ahead, left, dth),
                geo.relative(
                    geo.features(world.render_from((x, y, th))),
                    geo.features(world.render_from((bx, by, th + dth))),
                ),
            )
    finally:
        robot.close()


def test_bearing_and_turn_of_a_view_beside_the_path():
    """A second view 1.5-4 m ahead and 1-2 m to one side, turned a little: the geometry's
    bearing is far better than "straight ahead" (what P says across passes) and the turn is
    a few degrees off."""
    geo = TwoView(160, 120, load_config().train.camera_hfov, 800, 30)

    def offset(rng):
        ahead, left = rng.uniform(1.5, 4), rng.choice([-1, 1]) * rng.uniform(1, 2)
        return ahead, left, rng.uniform(-0.4, 0.4)

    bearing_err, turn_err, ahead_err = [], [], []
    for (dx, dy, dth), rel in view_pairs(geo, 60, offset):
        if rel is None:
            continue
        true = math.atan2(dy, dx)
        bearing_err.append(abs(math.degrees(math.remainder(rel.bearing - true, 2 * math.pi))))
        ahead_err.append(abs(math.degrees(true)))
        turn_err.append(abs(math.degrees(math.remainder(rel.turn - dth, 2 * math.pi))))
    assert len(bearing_err) >= 5
    assert np.median(bearing_err) < 0.6 * np.median(ahead_err)
    assert np.median(turn_err) < 6.0


def test_the_compass_reads_the_turn_and_pulls_towards_the_path():
    """Views 2-4 m apart: the compass's angle is the second view's turn to within a few
    degrees; and seen from 1-2 m beside the remembered path, heading the same way, it turns
    the robot towards the path (the parallax of what the path passes)."""
    geo = Compass(160, 120, load_config().train.camera_hfov, 500, 10)

    def offset(rng):  # the path's view `ahead`, and `side` to the robot's right
        ahead, side, dth = rng.uniform(2, 4), rng.choice([-1, 1]) * rng.uniform(1, 2), 0.0
        if rng.random() < 0.5:  # on the path, turned: the turn is what it reads
            side, dth = 0.0, rng.uniform(-0.4, 0.4)
        return ahead, -side, dth

    turn_err, p_like, towards = [], [], []
    for (_, left, dth), rel in view_pairs(geo, 80, offset):
        if rel is None:
            continue
        if left == 0.0:
            turn_err.append(abs(math.degrees(rel.turn - dth)))
            p_like.append(abs(math.degrees(dth)))  # "straight on" reads no turn
        else:
            towards.append(np.sign(rel.bearing) == np.sign(left))
    assert len(turn_err) >= 8 and len(towards) >= 8
    assert np.median(turn_err) < 8.0 and np.median(turn_err) < 0.6 * np.median(p_like)
    assert np.mean(towards) > 0.75


def test_cross_matches_are_opencvs_cross_checked_matches():
    """faiss's binary index gives exactly the matches OpenCV's cross-checked brute-force
    matcher gives, in the same order, and the same tie-breaking: on the ORB features of sim
    views, and on descriptors with a few bits set, where most distances tie."""
    bf = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True)
    geo = Compass(160, 120, load_config().train.camera_hfov, 400, 10)
    robot = SimRobot("urban", 3, load_config())
    try:
        robot.start_episode(seed=1)
        world = robot.env.world
        views = [geo.features(world.render_from((x, 0.5 * x, 0.2 * x))) for x in range(-6, 7, 2)]
    finally:
        robot.close()
    rng = np.random.default_rng(0)
    sparse = []
    for _ in range(12):
        d = np.zeros((int(rng.integers(8, 300)), 32), np.uint8)
        rows = np.repeat(np.arange(len(d)), 2)
        d[rows, rng.integers(0, 32, len(rows))] |= (1 << rng.integers(0, 8, len(rows))).astype(
            np.uint8
        )
        sparse.append(d)
    pairs = [(a.descriptors, b.descriptors) for a in views for b in views if a is not b]
    pairs += list(zip(sparse[:-1], sparse[1:], strict=True))
    matched = 0
    for a, b in pairs:
        ref = bf.match(a, b)
        i, j, dist = cross_matches(a, b)
        assert [(m.queryIdx, m.trainIdx, int(m.distance)) for m in ref] == list(
            zip(i.tolist(), j.tolist(), dist.tolist(), strict=True)
        )
        matched += len(i)
    assert matched > 1000  # the views share features: the check is not of empty lists
    assert faiss.omp_get_max_threads() == 1  # no OpenMP pool left spinning on the other core
    assert all(len(x) == 0 for x in cross_matches(np.zeros((0, 32), np.uint8), sparse[0]))


def test_too_few_matches_give_nothing():
    geo = TwoView(160, 120, 106.0, 800, 30)
    flat = np.full((120, 160, 3), 128, np.uint8)
    assert geo.features(flat) is None
    noise = np.random.default_rng(0).integers(0, 255, (120, 160, 3), np.uint8)
    other = np.random.default_rng(1).integers(0, 255, (120, 160, 3), np.uint8)
    assert geo.relative(geo.features(noise), geo.features(other)) is None  # nothing agrees
    assert geo.relative(None, geo.features(noise)) is None
    compass = Compass(160, 120, 106.0, 800, 10)
    assert compass.relative(compass.features(noise), compass.features(other)) is None


def test_blend_keeps_p_distance_and_takes_the_bearing():
    pose = np.array([3.0, 0.0, 0.1], np.float32)
    out = blend(pose, Relative(bearing=math.radians(30), turn=-0.2, inliers=50))
    assert math.hypot(out[0], out[1]) == pytest.approx(3.0, rel=1e-5)
    assert math.degrees(math.atan2(out[1], out[0])) == pytest.approx(30.0, abs=1e-3)
    assert out[2] == pytest.approx(-0.2)
    assert blend(pose, None) is pose


def textured_chain(weight: float):
    """A small model, a 10-node chain with edges of `weight` steps, node embeddings, and
    one textured camera frame (every node's recorded view, where a test wants one)."""
    torch.manual_seed(0)
    model = ViNGNet(ModelConfig("compact", "late", 48, 36, 16, 16, 20, [8, 8, 8, 16])).eval()
    g = nx.DiGraph()
    for k in range(9):
        g.add_edge(k, k + 1, weight=weight)
    emb = np.random.default_rng(0).normal(size=(10, 16)).astype(np.float32)
    texture = np.random.default_rng(2).integers(0, 255, (120, 160, 3), np.uint8)
    return model, g, emb, texture


class Fixed(TwoView):
    """The real class with a fixed answer for `relative` (the wiring is under test)."""

    def relative(self, here, there):
        return None if there is None else Relative(math.radians(-40), 0.0, 99)


def test_navigator_steers_by_the_geometric_bearing():
    model, g, emb, texture = textured_chain(3.0)
    asked = []

    def node_image(n):
        asked.append(n)
        return texture

    geo = Fixed(160, 120, 106.0, 500, 30)
    nav = Navigator(model, g, emb, NAV, controller(), geo, NodeFeatures(geo, node_image))
    nav.set_goal(node=9)
    s = nav.step(texture, np.zeros(3))
    assert s.inliers == 99 and math.degrees(math.atan2(s.pose[1], s.pose[0])) == pytest.approx(
        -40, abs=1e-3
    )
    assert s.angular < 0  # turns right, towards it
    assert asked  # the waypoint's (or goal's) recorded frame was looked up
    plain = Navigator(model, g, emb, NAV, controller())
    plain.set_goal(node=9)
    assert plain.step(texture, np.zeros(3)).inliers == 0
    assert not plain.goal_verifiable  # no geometry: T alone says "reached"


def test_the_goal_s_features_are_matched_where_t_says_it_is_near_whatever_the_plan():
    """The goal's features are matched once the plan puts the goal within T's range, or
    where T says the goal is near (its "reached" needs them), and not otherwise."""
    model, g, emb, texture = textured_chain(30.0)  # 30 steps a hop along to the goal, node 9
    geo = Fixed(160, 120, 106.0, 500, 30)
    c = replace(NAV, goal_matches=0)  # every frame matches here: the goal joins by T alone

    def first_step(t: float):
        nav = Navigator(model, g, emb, c, controller(), geo, NodeFeatures(geo, lambda n: texture))
        nav._t_from_nodes = lambda e, nodes: np.where(nodes == 9, 0.0, 40.0)  # joined at 9
        nav.set_goal(node=9)
        nav.direct_penalty = 100.0  # bumped going straight at it: the plan goes by the nodes
        nav._t_to_goal = lambda e: t
        return nav, nav.step(texture, np.zeros(3))

    for t, matched in ((20.0, 0), (NAV.reach_threshold - 1, 99)):
        nav, s = first_step(t)
        assert s.localized != 9 and s.plan_cost >= nav.bins[-1] and s.goal_matches == matched


class Marks:
    """Geometry whose features are an image's mark (its first pixel): only the same place
    matches. T (ChainNavigator's table) cannot tell the place from its look-alike."""

    def features(self, image):
        return int(np.asarray(image)[0, 0, 0])

    def relative(self, here, there):
        return Relative(0.0, 0.0, 50) if here is not None and here == there else None


def test_verification_picks_the_place_over_a_look_alike():
    nav = ChainNavigator()
    nav.geo = Marks()
    nav.node_features = NodeFeatures(nav.geo, lambda n: np.full((36, 48, 3), n, np.uint8))
    nav._t_from_nodes = nav._t_to_nodes  # the table, for the goal too
    view = np.full((36, 48, 3), 20, np.uint8)  # the goal truly is at node 20 ...
    nav.at, nav.alias = 20, {5: 0.0}  # ... and node 5 looks just like it
    joined = dict(nav.set_goal(view)["joined"])
    assert list(joined)[0] == 20 and 5 not in joined
    nav.c = replace(NAV, verify=0, goal_matches=0)  # T alone: the look-alike draws the plan
    assert list(dict(nav.set_goal(view)["joined"]))[0] == 5
    nav.c = replace(NAV, verify=0)  # the photo's 50 features still join it to its place
    assert NAV.goal_matches <= 50 and list(dict(nav.set_goal(view)["joined"]))[0] == 20
    nav.c = NAV
    e = nav.embed(view)
    nav.at, nav.alias = 30, {12: 0.0}
    nodes, _, at = nav.localize_once(e, here=30)
    assert at == 30 and 12 not in nodes  # the candidates around the verified node only
    assert nav.localize_once(e)[2] == 12  # no features: T's best, the look-alike


def test_mid_trip_the_robot_moves_only_to_a_verified_place():
    """With the nodes' features stored, a global relocalization mid-trip goes only to a
    node whose frame the view verifies (`nav.relocalize_matches`); a view that verifies
    nothing keeps o_t where it was, and the search is tried again the next step."""

    def navigator(config):
        nav = ChainNavigator(config=config)
        nav.geo = Marks()
        nav.node_features = NodeFeatures(nav.geo, stored=list(range(nav.n)))
        nav.set_goal(node=39)
        nav.at = 5
        assert nav.step(np.full((36, 48, 3), 5, np.uint8), np.zeros(3)).localized == 5
        nav.at, nav.alias = 30, {12: 0.0}  # kidnapped to 30; T prefers a look-alike at 12
        return nav

    unknown = np.full((36, 48, 3), 99, np.uint8)  # a view that no node's frame matches
    driven = [0.0]

    def driving():  # the kidnapped robot drives on (a still one is not searched for)
        driven[0] += 0.2
        return np.array([driven[0], 0.0, 0.0])

    nav = navigator(NAV)
    steps = [nav.step(unknown, driving()) for _ in range(NAV.relocalize_after + 2)]
    # never sent to the look-alike: o_t stays among the nodes around 5 (local_radius)
    assert all(s.scope == "local" and s.localized in nav.local_nodes(5) for s in steps)
    assert 12 not in nav.local_nodes(5)
    s = nav.step(np.full((36, 48, 3), 30, np.uint8), driving())  # the place, seen
    assert s.scope == "global" and s.localized == 30  # at once: the search runs every step
    plain = navigator(replace(NAV, relocalize_matches=0))  # T's best, verified or not
    steps = [plain.step(unknown, driving()) for _ in range(NAV.relocalize_after + 1)]
    assert steps[-1].scope == "global" and steps[-1].localized == 12


def test_a_trip_started_on_an_unverified_match_looks_again_on_its_first_steps():
    """A trip whose first localization no node's features verified (`nav.recheck_start`)
    searches globally on its first `relocalize_after` steps: where the nodes around a wrong
    first match look right to T, the temporal prior alone would hold the robot there."""

    def started(config):
        nav = ChainNavigator(config=config)
        nav.geo = Marks()
        nav.node_features = NodeFeatures(nav.geo, stored=list(range(nav.n)))
        nav.set_goal(node=39)
        nav.at, nav.alias = 30, {12: 0.0}  # truly at 30; T prefers a look-alike at 12
        first = nav.step(np.full((36, 48, 3), 99, np.uint8), np.zeros(3))  # nothing verifies
        assert first.scope == "global" and first.localized == 12
        assert nav.tentative == config.recheck_start
        return nav

    view = np.full((36, 48, 3), 30, np.uint8)  # the place's own features
    nav = started(NAV)
    s = nav.step(view, np.zeros(3))
    assert s.scope == "global" and s.localized == 30 and not nav.tentative
    nav.at, nav.alias = 31, {}  # verified: from here on the temporal prior as before
    assert nav.step(np.full((36, 48, 3), 99, np.uint8), np.zeros(3)).scope == "local"
    held = started(replace(NAV, recheck_start=False))
    s = held.step(view, np.zeros(3))
    assert s.scope == "local" and s.localized == 12  # the look-alike's neighbourhood holds it
    # the rechecks last the trip's first `relocalize_after` steps (each is a global search)
    late = started(NAV)
    unknown = np.full((36, 48, 3), 99, np.uint8)
    for _ in range(NAV.relocalize_after):
        assert late.step(unknown, np.zeros(3)).localized == 12
    assert not late.tentative
    assert late.step(view, np.zeros(3)).localized == 12


class Toggle(TwoView):
    """The real class with a switchable answer: a match at -40 deg, or nothing."""

    match = True

    def relative(self, here, there):
        return Relative(math.radians(-40), math.radians(-40), 60) if self.match else None


def test_turns_in_place_to_find_a_waypoint_whose_features_do_not_match():
    model, g, emb, texture = textured_chain(6.0)
    geo = Toggle(160, 120, 106.0, 500, 10)
    c = JOINED  # the chain's T is an untrained net's: 20 joined nodes reach the goal's
    nav = Navigator(model, g, emb, c, controller(), geo, NodeFeatures(geo, lambda n: texture))
    nav._t_to_goal = lambda e: 50.0  # the goal is far: the waypoint is a node
    nav.set_goal(node=9)
    assert nav.goal_verifiable  # its frame has features: they confirm T's "reached"
    s = nav.step(texture, np.zeros(3))
    assert s.waypoint != "goal" and s.inliers == 60 and s.angular < 0  # seen, to the right
    geo.match = False  # the waypoint's features are gone (it is behind)
    turn = math.ceil(2 * math.pi / (NAV.search_turn * 0.2))
    assert turn * NAV.search_turn * 0.2 >= NAV.spin_max  # a full turn spends the spin budget
    moved = np.array([NAV.spin_reset, 0.0, 0.0])  # odometry: driven on from where it turned

    def odometry(k):
        return moved if k >= NAV.search_after + 2 * turn else np.zeros(3)

    steps = [nav.step(texture, odometry(k)) for k in range(NAV.search_after + 2 * turn + 1)]
    waiting, searching = steps[: NAV.search_after], steps[NAV.search_after :][:turn]
    assert all(s.linear > 0 or s.angular != -NAV.search_turn for s in waiting)  # P, a moment
    # then a full turn in place, to the side the features last put it ...
    assert all(s.linear == 0 and s.angular == -NAV.search_turn for s in searching)
    after = steps[NAV.search_after + turn :]  # ... then P again for as long, then search
    assert not any(s.linear == 0 and abs(s.angular) == NAV.search_turn for s in after[:-1])
    assert after[-1].linear == 0 and after[-1].angular == -NAV.search_turn
    # not before the robot has driven `spin_reset` from where it turned: another search
    # turn on the spot it has spun round on already would only spin it round again
    nav.set_goal(node=9)
    geo.match = True
    nav.step(texture, np.zeros(3))
    geo.match = False
    again = [nav.step(texture, np.zeros(3)) for _ in range(NAV.search_after + 2 * turn + 1)]
    assert [s.angular == -NAV.search_turn and s.linear == 0 for s in again] == [
        s.angular == -NAV.search_turn and s.linear == 0 for s in steps
    ][:-1] + [False]
    geo.match = True  # found: steering by the features at once
    assert nav.step(texture, np.zeros(3)).inliers == 60
    off = Navigator(
        model, g, emb, replace(NAV, search_turn=0.0), controller(), geo, nav.node_features
    )
    off._t_to_goal = nav._t_to_goal
    off.set_goal(node=9)
    geo.match = False
    assert not any(
        s.linear == 0 and s.angular != 0 for s in [off.step(texture, np.zeros(3)) for _ in range(8)]
    )


class Ahead(TwoView):
    """The real class with a fixed answer: every recorded view straight ahead, 50 matches."""

    def relative(self, here, there):
        return None if there is None else Relative(0.0, 0.0, 50)


def at_start(nav):
    """T as a table: the robot stands at node 0 of a chain, 3 steps a node; the goal, node
    9, is far."""
    nav._t_to_nodes = lambda e, nodes: 3.0 * np.asarray(nodes, float)
    nav._t_from_nodes = lambda e, nodes: np.full(len(nodes), 50.0)
    nav._t_to_goal = lambda e: 50.0
    nav.set_goal(node=9)
    return nav


def test_along_one_episode_the_waypoint_is_where_its_odometry_put_it():
    """A chain driven as one episode that curves left (each edge: 1 m on, then 0.4 rad
    left, by its odometry). The compass puts the route's first node straight ahead; the
    waypoint beyond it is where the episode drove from there, to the left, not straight
    ahead as its own view's compass reading alone would say."""
    model, g, emb, texture = textured_chain(3.0)
    for u, v in g.edges:
        g[u][v]["rel"] = [1.0, 0.0, 0.4]
    geo = Ahead(160, 120, 106.0, 500, 10)
    feats = NodeFeatures(geo, lambda n: texture)
    on = replace(NAV, odometry_edges=True, odometry_anchor="p", carrot_m=0.0)
    nav = at_start(Navigator(model, g, emb, on, controller(), geo, feats))
    s = nav.step(texture, np.zeros(3))
    assert s.route == [0, 1, 2] and s.waypoint == 2
    e = nav.embed(texture)
    with torch.no_grad():
        at = nav.head_p(e[None], nav.emb[s.route[0]][None])[0].numpy()
    at = np.array([math.hypot(at[0], at[1]), 0.0, 0.0])  # P's distance, the compass's way
    want = at
    for _ in s.route[1:]:
        want = compose(want, np.array([1.0, 0.0, 0.4]))
    assert s.pose == pytest.approx(want, abs=1e-4)
    assert s.pose[1] > 0.3 and s.angular > 0  # to the left: turning left towards it
    off = Navigator(model, g, emb, replace(on, odometry_edges=False), controller(), geo, feats)
    assert at_start(off).step(texture, np.zeros(3)).pose[1] == pytest.approx(0.0, abs=1e-6)
    del g[0][1]["rel"]  # an edge across episodes: no odometry to go by
    nav.set_goal(node=9)
    assert nav.step(texture, np.zeros(3)).pose[1] == pytest.approx(0.0, abs=1e-6)


def test_a_plan_across_episodes_starts_from_the_far_node_its_view_matches():
    """`nav.cross_seen`: the plan's first edge, 0 -> 1, is a verified link across episodes
    (no odometry), the rest node 1's episode (1 m on and 0.4 rad left an edge). Node 1's
    frame shares 50 agreeing features with the view: the plan starts there, node 1 stands
    at the robot and the waypoint is where its episode drove from it. Off, or asking for
    more features than match, the plan starts at node 0 and the waypoint's own view
    (straight ahead) steers."""
    model, g, emb, texture = textured_chain(3.0)
    for u, v in g.edges:
        g[u][v].update(kind="along", rel=[1.0, 0.0, 0.4])
    g[0][1]["kind"] = "verified"
    del g[0][1]["rel"]
    geo = Ahead(160, 120, 106.0, 500, 10)
    feats = NodeFeatures(geo, lambda n: texture)
    shipped = replace(NAV, odometry_edges=True, odometry_anchor="robot", carrot_m=0.0)
    steps = {}
    for seen in (0, 20, 60):
        c = replace(shipped, cross_seen=seen)
        nav = at_start(Navigator(model, g, emb, c, controller(), geo, feats))
        steps[seen] = nav.step(texture, np.zeros(3))
    s = steps[20]
    assert s.route == [1, 2] and s.waypoint == 2 and s.inliers == 50
    assert s.pose == pytest.approx([1.0, 0.0, 0.4], abs=1e-5)  # node 1 at the robot, 1 m on
    for seen in (0, 60):
        s = steps[seen]
        assert s.route == [0, 1, 2] and s.waypoint == 2
        assert s.pose[1] == pytest.approx(0.0, abs=1e-6)  # straight ahead, by 2's own view
    nav = Navigator(model, g, emb, replace(shipped, cross_seen=20), controller(), geo, feats)
    assert nav._crossed_to([1, 2, 3], "view") == [1, 2, 3]  # along its episode first
    assert nav._crossed_to([0, GOAL], "view") == [0, GOAL]
    assert nav._crossed_to([0, 1, 2], None) == [0, 1, 2]  # no features this view


class Faint(TwoView):
    """Every recorded view straight ahead, by 20 agreeing features."""

    def relative(self, here, there):
        return None if there is None else Relative(0.0, 0.0, 20)


def test_a_plan_back_along_an_episode_is_driven_committed_by_its_odometry():
    """`nav.back_leg`: the plan goes back along the episode that drove the chain the other
    way (each next node 1 m behind the last by its odometry). From node 0, whose frame the
    view matches straight ahead (by 50 features), the robot turns round and drives the
    whole stretch by the wheels: the carrot 2 m on, not replanned from the view on the
    way, until the stretch's last node is reached; then it plans again. Off, with a
    stretch shorter than asked for, or with 20 features, the plan's own waypoint is
    steered to, 2 m behind the robot whichever way it faces. The stretch stops at the
    first node the plan puts within `LEG_GOAL` of the goal; with `nav.back_links` a
    verified link within the episode is part of it (placed by the episode's odometry
    the other way), a link across episodes is not."""
    model, g, emb, texture = textured_chain(3.0)
    for u, v in g.edges:
        g[u][v].update(kind="along", rel=[-1.0, 0.0, 0.0])
    g[8][9]["weight"] = 30.0  # the goal (node 9) beyond the stretch's reach of it (`LEG_GOAL`)
    geo = Ahead(160, 120, 106.0, 500, 10)
    feats = NodeFeatures(geo, lambda n: texture)
    off = replace(NAV, odometry_edges=True, odometry_anchor="robot", back_leg=0.0)
    off = replace(off, back_links=False)
    nav = at_start(Navigator(model, g, emb, replace(off, back_leg=3.0), controller(), geo, feats))
    s = nav.step(texture, np.zeros(3))
    assert s.waypoint == 2 and s.route == [0, 1, 2]  # 2 m back: the carrot
    assert s.pose == pytest.approx([-2.0, 0.0, math.pi], abs=1e-6)
    assert abs(s.linear) < 0.05 and abs(s.angular) > 0.5  # turning round first
    turned = np.array([-3.2, 0.1, math.pi])  # halfway, facing the way it goes
    s = nav.step(texture, turned)  # the same view: it would plan from node 0 again
    assert s.waypoint == 6 and s.localized == 3 and s.linear > 0.5  # o_t: the nearest
    assert s.route == [3, 4, 5, 6]
    assert s.pose[:2] == pytest.approx([2.8, 0.1], abs=1e-6)  # node 6, 6 m back: 2.8 m ahead
    assert s.plan_cost == pytest.approx(nav.dist[6])
    assert s.path == [6, 7, 8, 9, GOAL]  # the stretch's nodes on, then the plan from its end
    nav._leg["steps"] = nav._leg["limit"]  # held up: out of steps, o_t looked for afresh
    s = nav.step(texture, turned)
    assert s.scope == "global" and s.localized == 0 and nav._leg["steps"] == 1  # begun anew
    nav._leg = nav._back_stretch(list(range(10)), np.zeros(3), 50, np.zeros(3))  # as before
    s = nav.step(texture, np.array([-8.6, 0.0, math.pi]))  # at the end: planned afresh
    assert nav._leg is None and s.scope != "leg" and s.localized == 9  # (T's table: node 9)
    for c in (off, replace(off, back_leg=20.0)):  # off, or more than the 9 m there
        nav = at_start(Navigator(model, g, emb, c, controller(), geo, feats))
        s = nav.step(texture, np.zeros(3))
        assert nav._leg is None and s.route == [0, 1, 2]  # the same carrot, not committed:
        s = nav.step(texture, turned)  # the view planned from again: node 0 at the robot,
        assert s.scope != "leg" and s.route == [0, 1, 2]  # the waypoint 2 m behind it again
        assert s.pose[:2] == pytest.approx([-2.0, 0.0], abs=1e-6) and s.linear < 0.05
    few = Faint(160, 120, 106.0, 500, 10)  # 20 agreeing features: too few to commit on
    c = replace(off, back_leg=3.0)
    nav = at_start(
        Navigator(model, g, emb, c, controller(), few, NodeFeatures(few, lambda n: texture))
    )
    s = nav.step(texture, np.zeros(3))
    assert nav._leg is None and s.route == [0, 1, 2] and s.inliers == 20
    g[8][9]["weight"] = 3.0  # the goal 3 steps on: the stretch ends where it is near (18)
    nav = at_start(Navigator(model, g, emb, replace(off, back_leg=3.0), controller(), geo, feats))
    nav.step(texture, np.zeros(3))
    assert nav._leg["nodes"] == [0, 1, 2, 3] and nav.dist[3] < 20 <= nav.dist[2]
    # `nav.back_links`: the first edge a verified link within the episode (no odometry of
    # its own), the episode's drive the other way along 1 -> 0
    g.add_edge(1, 0, weight=3.0, kind="along", rel=[1.0, 0.0, 0.0])
    g[0][1]["kind"] = "verified"
    del g[0][1]["rel"]
    for k in g:
        g.nodes[k]["episode"] = 0
    for links in (False, True):
        c = replace(off, back_leg=3.0, back_links=links)
        nav = at_start(Navigator(model, g, emb, c, controller(), geo, feats))
        s = nav.step(texture, np.zeros(3))
        stretch = nav._leg["nodes"] if nav._leg else None
        assert stretch == ([0, 1, 2, 3] if links else None)
    g.nodes[1]["episode"] = 1  # a link across episodes: no odometry joins them
    nav = at_start(Navigator(model, g, emb, c, controller(), geo, feats))
    nav.step(texture, np.zeros(3))
    assert nav._leg is None
    for u, v in g.edges:  # the way the episode drove: nothing to turn round for
        g[u][v]["rel"] = [1.0, 0.0, 0.0]
    nav = at_start(Navigator(model, g, emb, replace(off, back_leg=3.0), controller(), geo, feats))
    nav.step(texture, np.zeros(3))
    assert nav._leg is None


class Turned(TwoView):
    """Every recorded view turned 0.3 rad left of the robot's, 50 matches (the compass's
    reading: the turn between the views, given as the bearing too)."""

    def relative(self, here, there):
        return None if there is None else Relative(0.3, 0.3, 50)


def test_the_route_can_start_where_the_robot_stands():
    """`nav.odometry_anchor: robot`: the route's first node stands at the robot, turned as
    the features say, and the waypoint is where the episode drove from there; `p` puts
    that node at P's distance in the features' direction, so the route starts off to the
    side when the views are turned."""
    model, g, emb, texture = textured_chain(3.0)
    for u, v in g.edges:
        g[u][v]["rel"] = [1.0, 0.0, 0.0]  # a straight street, 1 m a node
    geo = Turned(160, 120, 106.0, 500, 10)
    feats = NodeFeatures(geo, lambda n: texture)
    poses = {}
    for anchor in ("robot", "p"):
        c = replace(NAV, odometry_edges=True, odometry_anchor=anchor)
        nav = at_start(Navigator(model, g, emb, c, controller(), geo, feats))
        s = nav.step(texture, np.zeros(3))
        assert s.route == [0, 1, 2]
        poses[anchor] = s.pose
        if anchor == "p":
            e = nav.embed(texture)
            with torch.no_grad():
                rho = float(np.hypot(*nav.head_p(e[None], nav.emb[0][None])[0, :2].numpy()))
    # two metres down the street, the street turned 0.3 rad left of the robot's heading
    assert poses["robot"] == pytest.approx([2 * math.cos(0.3), 2 * math.sin(0.3), 0.3], abs=1e-5)
    start = np.array([rho * math.cos(0.3), rho * math.sin(0.3), 0.3])
    assert poses["p"] == pytest.approx(compose(compose(start, [1, 0, 0]), [1, 0, 0]), abs=1e-5)
    with pytest.raises(ValueError, match="odometry_anchor"):
        replace(NAV, odometry_anchor="somewhere")


def test_the_waypoint_is_carried_on_along_the_episodes_odometry():
    """`nav.carrot_m`: T's waypoint (the first node 5 steps on, 2 m down a street of 1 m
    nodes) is pushed on to the first node at least `carrot_m` along the episode's
    odometry, no further than that odometry goes."""
    model, g, emb, texture = textured_chain(3.0)
    for u, v in g.edges:
        g[u][v]["rel"] = [1.0, 0.0, 0.0]
    geo = Turned(160, 120, 106.0, 500, 10)
    feats = NodeFeatures(geo, lambda n: texture)

    def route(carrot):  # T's table puts every node equally far from the goal: T's start
        c = replace(JOINED, odometry_edges=True, odometry_anchor="robot", carrot_m=carrot)
        nav = at_start(Navigator(model, g, emb, c, controller(), geo, feats))
        s = nav.step(texture, np.zeros(3))
        return s.route, s.pose

    assert route(0.0)[0] == [0, 1, 2]  # T's waypoint
    r, pose = route(3.5)
    assert r == [0, 1, 2, 3, 4] and pose[:2] == pytest.approx(
        [4 * math.cos(0.3), 4 * math.sin(0.3)]
    )
    g[2][3]["rel"] = [1.0, 0.0, 0.7]  # a corner at node 3: the carrot stops there
    assert route(3.5)[0] == [0, 1, 2, 3]
    g[2][3]["rel"] = [1.0, 0.0, 0.0]
    del g[3][4]["rel"]  # the episode's odometry ends at node 3 (another episode from there)
    assert route(3.5)[0] == [0, 1, 2, 3]
    del g[1][2]["rel"]  # and before T's waypoint: T's waypoint stays
    assert route(3.5)[0] == [0, 1, 2]


class Level:
    """Geometry that matches any two views, at no turn (the robot faces the way the
    episode drove), except a node whose features are None (a blank frame)."""

    def features(self, image):
        return 1

    def relative(self, here, there):
        return None if there is None else Relative(0.0, 0.0, 50)


def test_the_route_is_placed_from_o_ts_node_by_the_episodes_odometry():
    """`nav.odometry_anchor: localized`: o_t joins the graph by the nodes T puts a few
    steps ahead, and the plan starts at the one cheapest to the goal, here 2 m ahead of
    where the robot is. `robot` stands that node where the robot is, so the waypoint
    comes 2 m short; `localized` stands o_t's own node there and places the route's first
    node from it by the episode's odometry. (With `nav.start_odometry`, the shipped
    start, the plan starts at o_t's node itself, and `robot` puts the waypoint right.)"""
    poses = {}
    for anchor in ("robot", "localized", "blank", "start_odometry"):
        c = NAV if anchor == "start_odometry" else JOINED
        c = replace(c, odometry_anchor="localized" if anchor in ("localized", "blank") else "robot")
        nav = ChainNavigator(n=20, config=replace(c, carrot_m=3.0, verify=0))  # T localizes
        g = nx.DiGraph()
        for k in range(19):  # one episode, 1 m a node, 4 steps a node (T: 3 a node)
            g.add_edge(k, k + 1, weight=4.0, kind="along", rel=[1.0, 0.0, 0.0])
            g.add_edge(k + 1, k, weight=4.0, kind="along", rel=[-1.0, 0.0, 0.0])
        nav.g, nav.rev = g, g.reverse(copy=False)
        nav.geo = Level()
        # "blank": o_t's node's frame has no features; the route's first node's has
        nav.node_features = NodeFeatures(
            nav.geo, stored=[1] * 5 + [None if anchor == "blank" else 1] + [1] * 14
        )
        nav._t_from_nodes = nav._t_to_nodes
        nav.at = 19  # the goal: node 19's photo
        nav.set_goal(node=19)
        nav.at = 5
        s = nav.step(np.zeros((36, 48, 3), np.uint8), np.zeros(3))
        first = 5 if anchor == "start_odometry" else 7  # o_t's node; T's nearest
        assert s.localized == 5 and s.route[0] == first  # the plan's start
        poses[anchor] = (s.waypoint, s.pose)
    (w_robot, robot), (w_loc, loc) = poses["robot"], poses["localized"]
    assert w_robot == w_loc == 10  # the carrot: 3 m on from the route's first node
    assert robot[0] == pytest.approx(3.0) and loc[0] == pytest.approx(5.0)  # truly 5 m ahead
    assert robot[1] == pytest.approx(0.0) and loc[1] == pytest.approx(0.0)
    # o_t's node's frame matches nothing: the route's first node stands at the robot again
    assert poses["blank"][1] == pytest.approx(robot)
    w, pose = poses["start_odometry"]  # 3 m on from o_t's node, truly 3 m ahead
    assert w == 8 and pose[:2] == pytest.approx([3.0, 0.0])
    nav = ChainNavigator(n=20)
    nav.g = g
    assert nav._lead(5, 7) == pytest.approx([2.0, 0.0, 0.0])
    assert nav._lead(5, 3) == pytest.approx([-2.0, 0.0, 0.0])
    assert nav._lead(5, 5) == pytest.approx([0.0, 0.0, 0.0])
    assert nav._lead(5, 15) is None  # beyond a few hops: odometry drifts
    assert nav._lead(None, 7) is None
    g.add_edge(5, 12, weight=4.0, kind="shortcut")  # across episodes: no odometry
    assert nav._lead(5, 12) is None


def test_a_route_whose_first_frame_matches_nothing_is_placed_by_p_and_its_odometry():
    """`nav.anchor_unmatched`: no frame matches a feature. `waypoint`, the waypoint's pose is P's
    answer about the waypoint itself; `p`, the route's first node stands at the robot
    turned as P says about it, and the waypoint is where the episode's odometry put it
    from there (two edges of 1 m on and 0.4 rad left)."""
    model, g, emb, texture = textured_chain(3.0)
    for u, v in g.edges:
        g[u][v]["rel"] = [1.0, 0.0, 0.4]
    geo = Ahead(160, 120, 106.0, 500, 10)
    feats = NodeFeatures(geo, lambda n: None)  # blank frames: nothing to match
    poses = {}
    for how in ("waypoint", "p", "odometry"):
        c = replace(
            NAV, odometry_edges=True, odometry_anchor="robot", carrot_m=0.0, anchor_unmatched=how
        )
        nav = at_start(Navigator(model, g, emb, c, controller(), geo, feats))
        s = nav.step(texture, np.zeros(3))
        assert s.route == [0, 1, 2] and s.inliers == 0
        e = nav.embed(texture)
        with torch.no_grad():
            p = {n: nav.head_p(e[None], nav.emb[n][None])[0].numpy() for n in (0, 2)}
        poses[how] = s.pose, p
    pose, p = poses["waypoint"]
    assert pose == pytest.approx(p[2], abs=1e-5)
    pose, p = poses["p"]
    want = compose(compose(np.array([0.0, 0.0, p[0][2]]), [1.0, 0.0, 0.4]), [1.0, 0.0, 0.4])
    assert pose == pytest.approx(want, abs=1e-5)
    assert not np.allclose(poses["p"][0], poses["waypoint"][0], atol=1e-2)
    # no frame ever matched: `odometry` has nothing to carry, and falls back on P
    assert poses["odometry"][0] == pytest.approx(poses["p"][0], abs=1e-5)
    with pytest.raises(ValueError, match="anchor_unmatched"):
        replace(NAV, anchor_unmatched="yes")


def test_an_unmatched_route_is_placed_where_the_odometry_carried_the_last_match():
    """`nav.anchor_unmatched: odometry`: the route's first node matched (straight ahead at
    the robot), then the robot turned a quarter turn left on the spot and its frames
    match nothing: that node now lies turned a quarter right, by the wheels, and the
    waypoint is where its episode drove from there. Past `FIX_STEPS` steps, P again."""
    from agent.navigate import FIX_STEPS

    model, g, emb, texture = textured_chain(3.0)
    for u, v in g.edges:
        g[u][v]["rel"] = [1.0, 0.0, 0.4]
    geo = Ahead(160, 120, 106.0, 500, 10)
    blank = {"on": False}
    feats = NodeFeatures(geo, lambda n: None if blank["on"] else texture)
    c = replace(
        NAV, odometry_edges=True, odometry_anchor="robot", carrot_m=0.0, anchor_unmatched="odometry"
    )
    nav = at_start(Navigator(model, g, emb, c, controller(), geo, feats))
    s = nav.step(texture, np.zeros(3))
    assert s.route == [0, 1, 2] and s.inliers == 50
    blank["on"] = True
    feats.known.clear()  # the frames' features, as a blank camera would have given them
    turned = np.array([0.0, 0.0, math.pi / 2])
    s = nav.step(texture, turned)
    assert s.route == [0, 1, 2] and s.inliers == 0
    edge = np.array([1.0, 0.0, 0.4])
    want = compose(compose(np.array([0.0, 0.0, -math.pi / 2]), edge), edge)
    assert s.pose == pytest.approx(want, abs=1e-5)
    for _ in range(FIX_STEPS):
        s = nav.step(texture, turned)
    e = nav.embed(texture)
    with torch.no_grad():
        p0 = nav.head_p(e[None], nav.emb[0][None])[0].numpy()
    assert s.pose == pytest.approx(
        compose(compose(np.array([0.0, 0.0, p0[2]]), edge), edge), abs=1e-5
    )
