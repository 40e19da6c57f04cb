"""The camera's lens (sim/camera.py): the composed fisheye is the equidistant lens it says it
is, and the compass and the essential matrix read angles through it."""

import math

import numpy as np

from sim import camera
from sim.config import load_sim_config
from sim.layout import Thing
from tests.test_world import NOON, world_with

FISHEYE = {"camera": {"projection": "fisheye", "fisheye_hfov": 170.0}}


def test_rays_and_pixels_are_inverse_and_columns_are_angles():
    rng = np.random.default_rng(0)
    pts = rng.uniform((0, 0), (160, 120), (200, 2))
    for proj, hfov in (("pinhole", 106.0), ("fisheye", 170.0)):
        back = camera.project(camera.rays(pts, 160, 120, hfov, proj), 160, 120, hfov, proj)
        assert np.allclose(back, pts, atol=1e-6)
        # the image's edge on the centre row is half the field of view
        edge = camera.column_angle(80.0, 160, hfov, proj)
        assert math.isclose(math.degrees(edge), hfov / 2)
    # equidistant: angles grow linearly with the column; a pinhole's do not
    assert math.isclose(camera.column_angle(40.0, 160, 170.0, "fisheye"), math.radians(42.5))
    assert camera.column_angle(40.0, 160, 106.0, "pinhole") > math.radians(106 / 4)


def test_the_fisheye_sees_a_post_where_the_lens_puts_it():
    """A post 70 deg to the left, 4 m away: out of the pinhole's view (53 deg each side), and in
    the fisheye's at the pixel the equidistant model gives its direction (the camera tilted
    down 10 deg); the corners beyond the lens's field are black."""
    bearing, dist = math.radians(70.0), 4.0
    cfg = load_sim_config(FISHEYE)
    cam = cfg.camera
    post = Thing(
        "wall",
        "box",
        (dist * math.cos(bearing), dist * math.sin(bearing), 1.0),
        (0.08, 0.08, 1.0),
        "wall",
    )
    images = {}
    for name, config in (("pinhole", None), ("fisheye", cfg)):
        for with_post in (False, True):
            w = world_with(post, config=config) if with_post else world_with(config=config)
            w.reset(np.random.default_rng(0), pose=(0.0, 0.0, 0.0), conditions=NOON)
            images[name, with_post] = w.render_from((0.0, 0.0, 0.0), NOON).astype(int)
            w.close()
    assert images["fisheye", True].shape == (120, 160, 3)
    changed = {
        k: np.abs(images[k, True] - images[k, False]).sum(axis=2) > 30
        for k in ("pinhole", "fisheye")
    }
    assert not changed["pinhole"].any()
    # the post's axis at the camera's height, in the camera's axes (x right, y down, z ahead)
    pitch = math.radians(10.0)
    ahead, left = dist * math.cos(bearing) - cam.mount_forward, dist * math.sin(bearing)
    ray = np.array([-left, math.sin(pitch) * ahead, math.cos(pitch) * ahead])
    ((u, v),) = camera.project(ray / np.linalg.norm(ray), 160, 120, 170.0, "fisheye")
    row = changed["fisheye"][int(v)]
    assert row.any()
    assert abs(np.flatnonzero(row).mean() - u) < 3.0
    assert images["fisheye", False][:3, :3].max() == 0  # beyond the lens's field


def test_the_compass_reads_turns_through_the_fisheye():
    """The same view turned by up to 0.6 rad: the compass's angle through the fisheye's
    equidistant lens is the turn to within a few degrees."""
    from agent.geometry import Compass

    cfg = load_sim_config(FISHEYE)
    geo = Compass(160, 120, 170.0, 500, 10, "fisheye")
    w = world_with(
        *(
            Thing("wall", "box", (x, y, 0.6), (0.3, 0.3, 0.6 + 0.2 * k % 3), "wall")
            for k, (x, y) in enumerate([(4, -3), (5, 2), (3, 4), (6, -1), (2, -5), (7, 4)])
        ),
        config=cfg,
    )
    try:
        w.reset(np.random.default_rng(0), pose=(0.0, 0.0, 0.0), conditions=NOON)
        here = geo.features(w.render_from((0.0, 0.0, 0.0), NOON))
        errors = []
        for turn in (-0.6, -0.3, 0.2, 0.5):
            rel = geo.relative(here, geo.features(w.render_from((0.0, 0.0, turn), NOON)))
            assert rel is not None
            errors.append(abs(math.degrees(rel.turn - turn)))
    finally:
        w.close()
    assert np.median(errors) < 4.0
