import math

import numpy as np

from sim.freespace import FreeSpace
from sim.layout import Thing
from tests.helpers import open_layout


def test_open_square_distance_is_straight_line():
    layout = open_layout(20.0)
    free = FreeSpace(layout, 0.1, 0.3)
    d = free.shortest_path_distance((-5, -5), (5, 5))
    assert math.hypot(10, 10) - 0.05 <= d <= math.hypot(10, 10) * 1.09


def test_wall_forces_a_detour_and_a_closed_room_is_unreachable():
    layout = open_layout(20.0)
    layout.add(Thing("wall", "box", (0, -2, 1), (0.2, 6.0, 1), "wall"))  # wall from y=-8 to 4
    free = FreeSpace(layout, 0.1, 0.3)
    d = free.shortest_path_distance((-3, 0), (3, 0))
    assert d > 2 * math.hypot(3, 4.3)  # around the end of the wall at y=4
    path = free.shortest_path((-3, 0), (3, 0))
    assert len(path) > 10 and np.all(free.is_free(path[:, 0], path[:, 1], main_only=False))
    assert path[:, 1].max() > 4.0

    room = open_layout(20.0)
    for x, y, hx, hy in ((5, 3, 3, 0.2), (5, -3, 3, 0.2), (2, 0, 0.2, 3), (8, 0, 0.2, 3)):
        room.add(Thing("wall", "box", (x, y, 1), (hx, hy, 1), "wall"))
    fr = FreeSpace(room, 0.1, 0.3)
    assert fr.shortest_path_distance((-5, 0), (5, 0)) == math.inf
    assert len(fr.shortest_path((-5, 0), (5, 0))) == 0
    assert not fr.is_free(5, 0)  # the room is not in the main component


def test_comfort_path_keeps_away_from_walls():
    layout = open_layout(20.0)
    layout.add(Thing("wall", "box", (0, -1.0, 1), (6, 0.2, 1), "wall"))
    free = FreeSpace(layout, 0.1, 0.3)
    plain = free.shortest_path((-6, -0.3), (6, -0.3))
    comfy = free.shortest_path((-6, -0.3), (6, -0.3), comfort=True)
    mid = lambda p: p[np.argmin(np.abs(p[:, 0]))]  # noqa: E731
    assert mid(comfy)[1] > mid(plain)[1] + 0.3


def test_sampled_points_are_free_and_in_bounds(rng):
    free = FreeSpace(open_layout(20.0), 0.2, 0.35)
    pts = free.sample(rng, 500)
    assert np.all(free.is_free(pts[:, 0], pts[:, 1]))
    assert np.all(np.abs(pts) < 10)
