import numpy as np

from sim.drivers import RandomWalkDriver, TeleopDriver
from sim.world import Observation, SimWorld


def test_teleop_drives_routes_without_crashing():
    w, obs, gt, d = _teleop_in_park()
    travelled, bumps, last = 0.0, 0, gt.pose()
    for _ in range(400):
        obs = w.step(*d.act(obs))
        bumps += obs.collision
        p = gt.pose()
        travelled += float(np.hypot(*(p[:2] - last[:2])))
        last = p
    assert travelled > 35.0  # ~0.45 m/s or more over 80 s, with pauses and turns
    assert bumps <= 3
    assert d.routes >= 2  # it reached (or gave up on) its first route and planned another
    w.close()


def test_random_walk_backs_off_after_a_bump(sim_config):
    d = RandomWalkDriver(sim_config.robot, np.random.default_rng(0))
    img = np.zeros((120, 160, 3), np.uint8)
    free = Observation(img, np.zeros(3), False, 0.0)
    cmds = [d.act(free) for _ in range(40)]
    assert all(v > 0 for v, _ in cmds)  # forward on its own
    assert len({c for c in cmds}) > 1  # segments of different commands
    v, _ = d.act(Observation(img, np.zeros(3), True, 0.0))
    assert v < 0


def _teleop_in_park(**driver):
    """A park world reset with seed 1 and a teleop driver on it: (world, obs, truth, driver)."""
    w = SimWorld("park", 3)
    rng = np.random.default_rng(1)
    obs = w.reset(rng)
    gt = w.ground_truth()
    return w, obs, gt, TeleopDriver(gt, w.config.robot, rng, **driver)


def test_a_weaving_teleoperator_swings_about_its_route():
    """With `weave`, the robot turns much more (it swings to either side of the route and
    back), and still gets somewhere without crashing into things."""
    swings = {}
    for weave in (0.0, 1.0):
        w, obs, gt, d = _teleop_in_park(weave=weave)
        turns, bumps, start = [], 0, gt.pose()
        for _ in range(300):
            v, omega = d.act(obs)
            obs = w.step(v, omega)
            turns.append(omega)
            bumps += obs.collision
        swings[weave] = float(np.mean(np.abs(turns)))
        assert bumps <= 4 and np.hypot(*(gt.pose()[:2] - start[:2])) > 3.0
        w.close()
    assert swings[1.0] > 1.3 * swings[0.0], swings


def test_a_teleoperator_driving_back_sees_its_route_the_other_way():
    """With `drive_back`, a finished route is driven back the way it came: the robot passes
    the places it drove through facing the other way. Without it, the next route goes
    somewhere new."""
    back_views = {}
    for share in (0.0, 1.0):
        w, obs, gt, d = _teleop_in_park(route_length=(8.0, 15.0), drive_back=share)
        first, later = [], []
        for _ in range(500):
            obs = w.step(*d.act(obs))
            (first if d.routes <= 1 else later).append(gt.pose().copy())
            if d.routes > 2:
                break
        w.close()
        first, later = np.array(first), np.array(later)
        assert len(first) > 20 and len(later) > 20
        # later poses within 1 m of a pose of the first route, facing within 45 deg of its opposite
        near = np.hypot(*(later[:, None, :2] - first[None, :, :2]).transpose(2, 0, 1)) < 1.0
        turned = np.cos(later[:, None, 2] - first[None, :, 2]) < -np.cos(np.radians(45))
        back_views[share] = float(np.mean((near & turned).any(axis=1)))
    assert back_views[1.0] > 0.6, back_views
    assert back_views[0.0] < 0.3, back_views


def test_a_teleoperator_spinning_now_and_then_looks_every_way_from_one_spot():
    """With `spin_every`, after about that many metres the robot stops and turns a full turn
    on the spot: it stays within a few cm while its heading sweeps all the way round, once
    per stretch; without it no such turn comes."""
    spins = {}
    for every in (0.0, 6.0):
        w, obs, gt, d = _teleop_in_park(spin_every=every)
        poses = []
        for _ in range(300):
            obs = w.step(*d.act(obs))
            poses.append(gt.pose().copy())
        w.close()
        p = np.array(poses)
        # full turns on the spot: windows of 3 s or more over which the robot moved under
        # 15 cm and its heading (unwrapped) changed by at least 1.8 pi
        heading = np.unwrap(p[:, 2])
        found, k = 0, 0
        while k < len(p) - 15:
            end = k + 15
            while end < len(p) and np.hypot(*(p[end, :2] - p[k, :2])) < 0.15:
                end += 1
            if abs(heading[end - 1] - heading[k]) >= 1.8 * np.pi:
                found, k = found + 1, end
            else:
                k += 1
        travelled = float(np.sum(np.hypot(*np.diff(p[:, :2], axis=0).T)))
        spins[every] = (found, travelled)
    assert spins[0.0][0] == 0, spins
    found, travelled = spins[6.0]
    assert found >= 2 and found <= travelled / 6.0 + 1, spins
