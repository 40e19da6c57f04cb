import numpy as np
import pytest

from sim import places
from sim.config import PLACES
from sim.freespace import FreeSpace


@pytest.mark.parametrize("place", PLACES)
def test_same_seed_same_place_other_seed_other_place(place):
    a, b, c = places.generate(place, 5), places.generate(place, 5), places.generate(place, 6)
    assert a.things == b.things
    assert a.things != c.things


@pytest.mark.parametrize("place", PLACES)
def test_place_is_bounded_walled_and_mostly_reachable(place):
    layout = places.generate(place, 1)
    assert layout.size == 60.0
    for t in layout.things:
        assert abs(t.pos[0]) <= layout.half + 1 and abs(t.pos[1]) <= layout.half + 1, t
    assert layout.kinds()["wall"] == 4
    free = FreeSpace(layout, 0.2, 0.35)
    # one connected drivable region covers most of what is not built on
    assert free.main.sum() > 0.6 * free.free.sum()
    assert 0.4 < free.free_fraction() < 0.97


@pytest.mark.parametrize("place", PLACES)
def test_traversability_that_geometry_gets_wrong(place):
    layout = places.generate(place, 2)
    grass = [t for t in layout.things if t.kind == "grass"]
    blocking = [t for t in layout.things if t.blocks and t.reaches_robot()]
    assert grass, "tall grass grows in every place"
    # grass stands taller than the camera (0.45 m) and never blocks
    assert all(not t.blocks and t.pos[2] + t.size[2] > 0.45 for t in grass)
    assert len(blocking) > 20


@pytest.mark.parametrize("place", ["park", "tall_grass", "barracks"])
def test_pits_look_like_ground_but_block(place):
    layout = places.generate(place, 2)
    pits = [t for t in layout.things if t.kind == "pit"]
    leaves = [t for t in layout.things if t.kind == "leaves"]
    assert pits and len(pits) == len(leaves)
    assert all(p.blocks and not p.visible for p in pits)
    assert all(not t.blocks and t.visible and t.pos[2] < 0.02 for t in leaves)


def test_repeated_structures_and_landmarks():
    ind = places.generate("industrial", 0)
    containers = [t for t in ind.things if t.kind == "container"]
    assert len(containers) >= 10 and len({t.material for t in containers}) <= 5
    bar = places.generate("barracks", 0)
    assert len({t.material for t in bar.things if t.kind == "building"}) <= 2
    for place in PLACES:
        lm = [t for t in places.generate(place, 0).things if t.kind == "landmark"]
        assert len(lm) >= 4, place


def test_place_config_overrides_and_errors():
    small = places.load_place_config("park", {"size": 20.0})
    layout = places.generate("park", 0, small)
    assert layout.size == 20.0 and all(abs(t.pos[0]) <= 11 for t in layout.things)
    with pytest.raises(ValueError, match="unknown place"):
        places.load_place_config("mars")
    with pytest.raises(ValueError, match="sizee"):
        places.load_place_config("park", {"sizee": 3})


def test_footprints_rasterize_where_things_stand():
    layout = places.generate("urban", 0)
    free = FreeSpace(layout, 0.2, 0.0)
    for t in layout.things:
        if t.kind in ("building", "car") and t.blocks:
            assert free.obstacles[free.grid.cell(t.pos[0], t.pos[1])], t
    grass = next(t for t in layout.things if t.kind == "grass")
    assert free.grass[free.grid.cell(grass.pos[0], grass.pos[1])]
    assert np.any(free.grass)


def test_urban_buildings_each_look_their_own_on_the_same_streets():
    import cv2

    varied = places.generate("urban", 4, places.load_place_config("urban", {"facades": "varied"}))
    uniform = places.generate("urban", 4)

    def blocking(layout):
        return [(t.kind, t.pos, t.size, t.yaw) for t in layout.things if t.blocks]

    # the looks draw from a stream of their own: the same town to drive in either way
    assert blocking(varied) == blocking(uniform)
    buildings = [t for t in varied.things if t.kind == "building"]
    faces = [t for t in varied.things if t.kind == "facade"]
    assert buildings and len(faces) == 4 * len(buildings)
    assert not any(t.blocks for t in faces) and not any(t.kind == "facade" for t in uniform.things)
    images = [
        cv2.imdecode(np.frombuffer(varied.materials[t.material].texture["png"], np.uint8), 1)
        for t in faces
    ]
    # every side its own picture (signs and doors differ even within one building) ...
    flat = np.stack([i.astype(np.float32).ravel() for i in images])
    gaps = np.abs(flat[:, None] - flat[None]).mean(axis=2)
    assert gaps[~np.eye(len(flat), dtype=bool)].min() > 5.0
    # ... where the uniform town has at most eight looks for all its buildings
    assert len({t.material for t in uniform.things if t.kind == "building"}) <= 8
    with pytest.raises(ValueError, match="facades must be uniform or varied"):
        places.load_place_config("urban", {"facades": "plain"})
