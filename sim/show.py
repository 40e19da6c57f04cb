"""Pictures of a place: first-person views and a top-down map (for people, not the method)."""

from __future__ import annotations

import math

import cv2
import numpy as np

from sim.conditions import Conditions
from sim.layout import Layout
from sim.world import SimWorld

# Colours of the map (BGR for cv2 drawing, converted at the end).
_MAP_COLOURS = {
    "block": (60, 60, 60),
    "grass": (120, 200, 120),
    "hazard": (40, 40, 220),
    "free": (235, 235, 235),
}
SHOW_CONDITIONS = (
    Conditions(8.0, "winter"),
    Conditions(12.0, "summer"),
    Conditions(17.0, "autumn"),
    Conditions(10.0, "spring"),
)


def _mat_bgr(layout: Layout, name: str) -> tuple[int, int, int]:
    m = layout.materials[name]
    rgb = m.texture["rgb1"] if m.texture else m.rgba[:3]
    return tuple(int(255 * c) for c in reversed(rgb))


def top_down(world: SimWorld, px_per_m: float = 8.0, poses=(), paths=()) -> np.ndarray:
    """A map of the place: ground decals in their colours, what blocks in dark grey, tall
    grass in light green, hazards that look drivable (pits) outlined in red, and the
    ground-truth free space of the robot's centre shaded. RGB uint8."""
    layout, free = world.layout, world.free
    n = int(layout.size * px_per_m)
    img = np.full((n, n, 3), _MAP_COLOURS["free"], np.uint8)

    def px(xy):
        xy = np.asarray(xy, float)
        return np.stack(
            [(xy[..., 0] + layout.half) * px_per_m, (layout.half - xy[..., 1]) * px_per_m], -1
        )

    def draw(t, colour, filled=True):
        kind, fp = t.footprint()
        if kind == "poly":
            pts = np.round(px(fp) * 16).astype(np.int32)
            if filled:
                cv2.fillPoly(img, [pts], colour, cv2.LINE_AA, shift=4)
            else:
                cv2.polylines(img, [pts], True, colour, 2, cv2.LINE_AA, shift=4)
        else:
            cx, cy, rx, ry, yaw = fp
            c = tuple(int(v) for v in np.round(px((cx, cy)) * 16))
            ax = (max(1, int(rx * px_per_m * 16)), max(1, int(ry * px_per_m * 16)))
            cv2.ellipse(
                img,
                c,
                ax,
                -math.degrees(yaw),
                0,
                360,
                colour,
                -1 if filled else 2,
                cv2.LINE_AA,
                shift=4,
            )

    # shade what the robot's centre cannot reach (obstacles inflated by its clearance)
    blocked = cv2.resize((~free.free).astype(np.uint8), (n, n), interpolation=cv2.INTER_NEAREST)[
        ::-1
    ]
    img[blocked.astype(bool)] = (215, 215, 215)
    for t in layout.things:  # flat decals first (roads, paths, leaves)
        if not t.blocks and t.pos[2] < 0.05:
            draw(t, _mat_bgr(layout, t.material))
    for t in layout.things:
        if t.kind == "grass":
            draw(t, _MAP_COLOURS["grass"])
    for t in layout.things:
        if t.blocks and t.reaches_robot() and t.visible:
            draw(t, _MAP_COLOURS["block"])
    for t in layout.things:
        if t.blocks and not t.visible:
            draw(t, _MAP_COLOURS["hazard"], filled=False)
    for path in paths:
        pts = np.round(px(np.asarray(path)) * 16).astype(np.int32)
        cv2.polylines(img, [pts], False, (200, 120, 0), 2, cv2.LINE_AA, shift=4)
    for pose in poses:
        x, y, th = pose
        c = px((x, y))
        tip = px((x + 1.6 * math.cos(th), y + 1.6 * math.sin(th)))
        cv2.circle(img, tuple(int(v) for v in c), 5, (0, 140, 255), -1, cv2.LINE_AA)
        cv2.line(
            img, tuple(int(v) for v in c), tuple(int(v) for v in tip), (0, 140, 255), 2, cv2.LINE_AA
        )
    return img[..., ::-1].copy()


def picture(world: SimWorld, pose=None, rng: np.random.Generator | None = None) -> np.ndarray:
    """First-person views from one pose under four conditions, beside the top-down map."""
    rng = rng if rng is not None else np.random.default_rng(world.seed)
    if pose is None:  # an open spot, looking across the place
        pts = world.free.sample(rng, 200)
        i, j = world.free.grid.cell(pts[:, 0], pts[:, 1])
        x, y = pts[int(np.argmax(world.free.clearance_map[i, j] - 0.1 * np.hypot(*pts.T)))]
        pose = (x, y, math.atan2(-y, -x) + rng.uniform(-0.6, 0.6))
    if world.conditions is None:
        world.reset(rng, pose=pose, conditions=SHOW_CONDITIONS[0])
    views = []
    for cond in SHOW_CONDITIONS:
        v = cv2.resize(
            world.render_from(pose, cond), None, fx=2, fy=2, interpolation=cv2.INTER_NEAREST
        )
        label = f"{cond.hour:04.1f}h {cond.season}"
        cv2.putText(
            v, label, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA
        )
        views.append(v)
    h, w = views[0].shape[:2]
    grid = np.vstack([np.hstack(views[:2]), np.hstack(views[2:])])
    m = top_down(world, px_per_m=2 * h / world.layout.size, poses=[pose])
    canvas = np.hstack([grid, cv2.resize(m, (2 * h, 2 * h), interpolation=cv2.INTER_AREA)])
    title = f"{world.place}  seed {world.seed}  ({world.layout.size:.0f} m)"
    bar = np.full((26, canvas.shape[1], 3), 30, np.uint8)
    cv2.putText(
        bar, title, (8, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1, cv2.LINE_AA
    )
    return np.vstack([bar, canvas])


def save_png(path, rgb: np.ndarray) -> None:
    if not cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
        raise OSError(f"could not write {path}")
