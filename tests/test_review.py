"""Episode recordings in Rerun, read back with Rerun's own reader; inspection scores."""

import json
import math

import cv2
import numpy as np
import pytest

from agent import review
from agent.inspection import discrepancy
from memory.index import Index
from tests.test_cli import one_line_error, run


@pytest.fixture(scope="module")
def navigated(mission_site):
    root, s, cfg = mission_site
    import agent.cli

    assert agent.cli.main(
        ["navigate", "--site", s, "--goal", "7", "--config", cfg, "--seed", "4"]
    ) in (0, 1)
    row = Index(root / "site" / "index.db").episodes(kind="navigate")[-1]
    return root, s, cfg, row


def test_a_navigation_episode_is_recorded(navigated):
    root, s, cfg, row = navigated
    path = root / "site" / "recordings" / f"{row['id']}.rrd"
    assert row["recording"] == str(path) and path.is_file()
    c = review.read(path)
    for entity in (
        "/camera",
        "/goal",
        "/map/odometry",
        "/map/waypoint",
        "/nav/state",
        "/nav/localized_image",
        "/plots/to_goal",
        "/plots/linear",
        "/plots/angular",
        "/events",
        "/truth/path",
    ):
        assert entity in c, entity
    steps = len(c["/plots/to_goal"])  # one per control step
    assert steps >= 5 and len(review.images(c, "camera")) == steps
    assert review.images(c, "camera")[0].shape == (120, 160, 3)
    # the recorded T-to-goal is the one the episode ended with
    assert review.scalars(c, "plots/to_goal")[-1] == pytest.approx(
        json.loads(row["info"])["to_goal"], abs=0.01
    )
    ev = review.events(c)
    assert ev[0] == "start" and ev[-1] == f"outcome: {row['outcome']}"
    state = c["/nav/state"][0]
    assert state["scope"][0] in ("local", "global") and isinstance(state["localized"][0], int)
    # the true path is the sim's and moves with the odometry (scale: same metres)
    odo, tru = review.points(c, "map/odometry"), review.points(c, "truth/path")
    assert len(odo) == len(tru) == steps
    d_odo = np.linalg.norm(odo[-1] - odo[0])
    d_tru = np.linalg.norm(tru[-1] - tru[0])
    assert abs(d_odo - d_tru) < 0.5 + 0.3 * d_tru


def test_review_save_and_picture(capsys, navigated, tmp_path):
    root, s, cfg, row = navigated
    out = tmp_path / "copy.rrd"
    rc, text, err = run(capsys, "review", str(row["id"]), "--site", s, "--save", str(out))
    assert rc == 0, err
    assert review.read(out).keys() == review.read(row["recording"]).keys()
    png = tmp_path / "review.png"
    rc, text, err = run(capsys, "review", str(row["id"]), "--site", s, "--png", str(png))
    assert rc == 0, err
    img = cv2.imread(str(png))
    assert img is not None and img.shape[1] > 600


def test_review_bad_input(capsys, navigated, tmp_path):
    root, s, cfg, row = navigated
    rc, _, err = run(capsys, "review", "9999", "--site", s)
    assert rc == 2
    one_line_error(err, "no episode 9999")
    rec = root / "site" / "recordings" / f"{row['id']}.rrd"
    kept = rec.read_bytes()
    try:
        rec.write_bytes(b"not a recording")
        rc, _, err = run(
            capsys, "review", str(row["id"]), "--site", s, "--png", str(tmp_path / "x.png")
        )
        assert rc == 2
        one_line_error(err, "not a readable Rerun recording")
        rec.unlink()
        rc, _, err = run(capsys, "review", str(row["id"]), "--site", s)
        assert rc == 2
        one_line_error(err, "has no recording")
    finally:
        rec.write_bytes(kept)


def test_episode_filters(capsys, navigated):
    root, s, cfg, row = navigated
    day = row["started_at"][:10]
    rc, out, _ = run(
        capsys, "episodes", "--site", s, "--kind", "navigate", "--since", day, "--until", day
    )
    ids = [ln.split()[0] for ln in out.splitlines() if ln.strip() and ln.split()[0].isdigit()]
    assert rc == 0 and str(row["id"]) in ids
    rc, out, _ = run(capsys, "episodes", "--site", s, "--until", "2000-01-01")
    assert "matching the filter" in out
    rc, _, err = run(capsys, "episodes", "--site", s, "--since", "yesterday")
    assert rc == 2
    one_line_error(err, "not a date")


def test_inspection_sees_an_added_obstacle():
    """Same view under other light, with and without a box 2.5 m ahead: the box raises the
    discrepancy in (nearly) every view, in a town and in a park."""
    from configs.schema import load_config
    from sim.conditions import Conditions
    from sim.places import load_place_config
    from sim.world import SimWorld

    cfg = load_config()
    for place in ("urban", "park"):
        w = SimWorld(place, 0, cfg.sim, load_place_config(place, {"size": 24.0, "density": 0.5}))
        rng = np.random.default_rng(3)
        pairs = []
        while len(pairs) < 8:
            xy = w.free.sample(rng)[0]
            yaw = rng.uniform(-math.pi, math.pi)
            ox, oy = xy[0] + 2.5 * math.cos(yaw), xy[1] + 2.5 * math.sin(yaw)
            if not bool(w.free.is_free(ox, oy)):
                continue
            ca, cb = (Conditions.sample(rng, cfg.sim.conditions) for _ in range(2))
            w.set_obstacles([])
            remembered = w.render_from((*xy, yaw), ca)
            same = w.render_from((*xy, yaw), cb)
            w.set_obstacles([(ox, oy, 0.4)])
            changed = w.render_from((*xy, yaw), cb)
            pairs.append(
                (discrepancy(same, remembered)["score"], discrepancy(changed, remembered)["score"])
            )
        w.close()
        p = np.array(pairs)
        assert (p[:, 1] > p[:, 0]).sum() >= 7, (place, p)
        assert (p[:, 1] - p[:, 0]).mean() > 0.03, (place, p)


def test_discrepancy_on_arrays():
    rng = np.random.default_rng(0)
    img = cv2.GaussianBlur(rng.integers(0, 255, (120, 160, 3), np.uint8), (0, 0), 2)
    assert discrepancy(img, img)["score"] < 1e-3
    darker = (img * 0.6).astype(np.uint8)  # other light: structure kept
    shifted = np.roll(img, 6, axis=1)  # stopped a little to the side
    assert discrepancy(darker, img)["score"] < 0.05
    assert discrepancy(shifted, img)["score"] < 0.35
    other = cv2.GaussianBlur(rng.integers(0, 255, (120, 160, 3), np.uint8), (0, 0), 2)
    assert discrepancy(other, img)["score"] > 0.8
    d = discrepancy(other, img)
    assert d["cells"].shape == (4, 4)


def test_exploration_episodes_are_recorded_too(tmp_path):
    from tests.helpers import collect

    cfg = tmp_path / "c.yaml"
    cfg.write_text("place: {size: 24.0, density: 0.5}\ncollect: {episode_minutes: 0.1}\n")
    collect(tmp_path / "s", "park", 0.2, str(cfg), driver="random")
    eps = Index(tmp_path / "s" / "index.db").episodes(kind="explore")
    assert len(eps) == 2
    for e in eps:
        c = review.read(e["recording"])
        assert len(review.images(c, "camera")) == e["steps"] == len(review.points(c, "truth/path"))
        assert len(review.scalars(c, "plots/linear")) == e["steps"]
        assert review.events(c)[-1] == "outcome: completed"
