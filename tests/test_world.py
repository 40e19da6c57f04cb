import math

import numpy as np
import pytest

from sim.conditions import Conditions
from sim.layout import Thing
from sim.world import SimWorld
from tests.helpers import open_layout

NOON = Conditions(12.0, "summer")


def world_with(*things, config=None):
    layout = open_layout(20.0)
    for t in things:
        layout.add(t)
    return SimWorld("test", 0, config, layout=layout)


def drive(world, v, w, steps):
    obs = []
    for _ in range(steps):
        obs.append(world.step(v, w))
    return obs


def odom_in_world(start, odo):
    """Odometry (episode frame) expressed in the world frame of the start pose."""
    c, s = math.cos(start[2]), math.sin(start[2])
    return np.array([start[0] + c * odo[0] - s * odo[1], start[1] + s * odo[0] + c * odo[1]])


def test_free_driving_moves_as_commanded_and_odometry_drifts(rng):
    w = world_with()
    first = w.reset(rng, pose=(-6.0, 0.0, 0.0), conditions=NOON)
    assert first.image.shape == (120, 160, 3) and first.image.dtype == np.uint8
    assert np.all(first.odometry == 0)
    obs = drive(w, 1.0, 0.0, 25)  # 5 s at 1 m/s (with acceleration limits)
    gt = w.ground_truth().pose()
    assert 4.0 < gt[0] + 6.0 < 5.2 and abs(gt[1]) < 0.05
    assert not any(o.collision for o in obs)
    # a circle: odometry follows the truth closely but not exactly
    drive(w, 0.6, 0.4, 100)
    err = np.linalg.norm(
        odom_in_world((-6.0, 0.0, 0.0), w.step(0, 0).odometry) - w.ground_truth().pose()[:2]
    )
    assert 0.005 < err < 1.0, err
    assert abs(obs[-1].time - 5.0) < 1e-6


def test_walls_block_and_wheels_slip(rng):
    wall = Thing("wall", "box", (3.0, 0.0, 0.5), (0.1, 3.0, 0.5), "wall")
    w = world_with(wall)
    w.reset(rng, pose=(0.0, 0.0, 0.0), conditions=NOON)
    obs = drive(w, 1.0, 0.0, 30)
    x = w.ground_truth().pose()[0]
    assert x < 3.0 - 0.1 - 0.2, "the robot does not pass through the wall"
    assert any(o.collision for o in obs[-10:])
    # pushing on: wheels spin, odometry keeps counting the metres the robot did not make
    assert obs[-1].odometry[0] > x + 1.0


def test_tall_grass_is_driven_through_slowly_and_hides_the_view(rng):
    grass = [
        Thing("grass", "box", (x, y, 0.45), (0.42, 0.42, 0.45), "grass", blocks=False)
        for x in np.arange(2, 6, 0.8)
        for y in np.arange(-2, 2.1, 0.8)
    ]
    w = world_with(*grass)
    w.reset(rng, pose=(-2.0, 0.0, 0.0), conditions=NOON)
    before = w.render()
    obs = drive(w, 1.0, 0.0, 35)
    x = w.ground_truth().pose()[0]
    assert not any(o.collision for o in obs)
    assert x > 2.0  # into the patch
    w2 = world_with()
    w2.reset(rng, pose=(-2.0, 0.0, 0.0), conditions=NOON)
    drive(w2, 1.0, 0.0, 35)
    assert x < w2.ground_truth().pose()[0] - 0.3  # grass slows it down
    inside = w.render()
    green = lambda im: np.mean((im[..., 1] > im[..., 0]) & (im[..., 1] > im[..., 2]))  # noqa: E731
    assert green(inside) > 0.7  # from inside, the view is all grass
    assert green(before) < 0.7


def test_same_pose_looks_different_under_other_conditions(rng):
    from sim import places

    w = SimWorld("park", 0, place_config=places.load_place_config("park"))
    xy = w.free.sample(rng)[0]
    pose = (xy[0], xy[1], 0.3)
    w.reset(rng, pose=pose, conditions=NOON)
    a = w.render_from(pose, NOON).astype(float)
    a2 = w.render_from(pose, NOON).astype(float)
    b = w.render_from(pose, Conditions(7.5, "winter")).astype(float)
    c = w.render_from(pose, Conditions(12.0, "autumn")).astype(float)
    assert np.array_equal(a, a2)
    assert np.abs(a - b).mean() > 12
    assert np.abs(a - c).mean() > 4
    # conditions are drawn per episode from the configured ranges
    seen = {w.reset(np.random.default_rng(k)).image.mean() for k in range(3)}
    assert len(seen) == 3
    assert 7.0 <= w.conditions.hour <= 19.0


def test_relighting_changes_the_picture_and_nothing_else(rng):
    """`relight` (source data across light) keeps the robot's moment: the same pose,
    odometry and clock, and the next steps are those of a world that was never relit."""
    from sim import places

    pc = places.load_place_config("park")
    a, b = SimWorld("park", 0, place_config=pc), SimWorld("park", 0, place_config=pc)
    xy = a.free.sample(rng)[0]
    for w in (a, b):
        w.reset(np.random.default_rng(5), pose=(xy[0], xy[1], 0.3), conditions=NOON)
        drive(w, 0.6, 0.2, 4)
    before = b.render().astype(float)
    winter = Conditions(7.5, "winter")
    o = b.relight(winter)
    assert b.conditions == winter
    assert np.abs(o.image.astype(float) - before).mean() > 12
    assert np.array_equal(b.render_from(b.ground_truth().pose(), winter), o.image)
    assert np.allclose(a.ground_truth().pose(), b.ground_truth().pose())
    ga, gb = drive(a, 0.6, 0.2, 3), drive(b, 0.6, 0.2, 3)
    assert np.allclose(a.ground_truth().pose(), b.ground_truth().pose(), atol=1e-9)
    assert np.array_equal(ga[-1].odometry, gb[-1].odometry) and ga[-1].time == gb[-1].time
    with pytest.raises(RuntimeError):
        SimWorld("park", 0, place_config=pc).relight(winter)


def test_an_outing_keeps_its_season_and_its_clock_runs_round_the_day():
    from sim.conditions import later

    start = {"hour": 18.5, "season": "winter"}
    assert later(start, 0.0, (7.0, 19.0)) == start
    assert later(start, 900.0, (7.0, 19.0)) == {"hour": 18.75, "season": "winter"}
    assert later(start, 3600.0, (7.0, 19.0)) == {"hour": 7.5, "season": "winter"}


def test_pit_under_leaves_stops_the_robot(rng):
    w = SimWorld("park", 2)
    pit = next(t for t in w.layout.things if t.kind == "pit")
    start = (pit.pos[0] - pit.size[0] - 2.0, pit.pos[1], 0.0)
    w.reset(rng, pose=start, conditions=NOON)
    obs = drive(w, 0.8, 0.0, 25)
    assert any(o.collision for o in obs)
    assert w.ground_truth().pose()[0] < pit.pos[0] - 0.5 * pit.size[0]


def test_step_before_reset_and_command_limits(rng, sim_config):
    w = world_with()
    with pytest.raises(RuntimeError):
        w.step(0.1, 0.0)
    w.reset(rng, pose=(0, 0, 0), conditions=NOON)
    drive(w, 50.0, 0.0, 30)  # far above the limit
    w.reset(rng, pose=(0, 0, 0), conditions=NOON)
    obs = drive(w, 50.0, 0.0, 10)
    dist = w.ground_truth().pose()[0]
    assert dist <= sim_config.robot.max_linear * 2.0 + 0.05
    assert obs[-1].odometry[0] > 0


def test_varied_facades_reach_the_camera():
    from sim import places

    def view(facades):
        w = SimWorld(
            "urban", 4, place_config=places.load_place_config("urban", {"facades": facades})
        )
        b = next(t for t in w.layout.things if t.kind == "building")
        # across the street from the building's +x side, facing it
        pose = (b.pos[0] + b.size[0] + 12.0, b.pos[1], math.pi)
        return w.render_from(pose, NOON).astype(float)

    uniform, varied, again = view("uniform"), view("varied"), view("varied")
    top = slice(0, uniform.shape[0] // 2)  # the wall, above the horizon
    assert np.abs(uniform[top] - varied[top]).mean() > 8
    assert np.array_equal(varied, again)  # drawn from the seed
