"""Procedural outdoor places, each generated from a seed.

`urban` is the source place (building blocks, sidewalks, parked cars, poles); `barracks`,
`industrial`, `park` and `tall_grass` are held out for adaptation, named after the paper's.
Every place mixes what geometry alone gets wrong: blocking things (walls, bushes, rocks) and
tall grass that hides the view but is driven through; `park`, `barracks` and `tall_grass`
also have leaf-covered pits (look like ground, cannot be crossed) and `park` low hedges.
Rows of near-identical things (containers, barracks, trees) make views honestly ambiguous;
a few unique landmarks per place make them learnable.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass

import numpy as np

import configs
from sim.config import PLACES
from sim.freespace import Grid
from sim.layout import Layout, Material, Thing


@dataclass
class PlaceConfig:
    """Generator parameters of one place (configs/places/<place>.yaml)."""

    size: float  # m, the square's side
    density: float  # multiplies the counts of scattered things (1 = as designed)
    landmarks: int  # unique landmark objects
    # urban: "varied" gives every building its own facade (wall, windows, doors) and shop
    # signs, drawn from the seed; "uniform" (shipped), every facade one of eight colours of
    # one pattern. The same streets and obstacles either way
    facades: str = "uniform"

    def __post_init__(self):
        if self.facades not in ("uniform", "varied"):
            raise ValueError(f"facades must be uniform or varied, not {self.facades!r}")


def load_place_config(place: str, overrides: dict | None = None) -> PlaceConfig:
    if place not in PLACES:
        raise configs.ConfigError(f"unknown place '{place}' (one of {', '.join(PLACES)})")
    data = configs.read_yaml(configs.config_dir() / "places" / f"{place}.yaml")
    return configs.decode(
        PlaceConfig, configs.merge(data, overrides or {}), f"config place {place}"
    )


def generate(place: str, seed: int, config: PlaceConfig | None = None) -> Layout:
    """The layout of `place` for `seed`: the same seed always gives the same place."""
    config = config or load_place_config(place)
    # Each place draws from its own stream, so urban/3 and park/3 are unrelated.
    rng = np.random.default_rng([zlib.crc32(place.encode()), seed])
    b = _Builder(Layout(place=place, seed=seed, size=config.size, ground=""), rng, config)
    _GENERATORS[place](b)
    return b.layout


# ----------------------------------------------------------------------------------------
# building blocks


def _tex(
    builtin, rgb1, rgb2=(0, 0, 0), mark="none", markrgb=(0, 0, 0), random=0.0, kind="2d", w=64, h=64
):
    return dict(
        builtin=builtin,
        rgb1=rgb1,
        rgb2=rgb2,
        mark=mark,
        markrgb=markrgb,
        random=random,
        type=kind,
        width=w,
        height=h,
    )


def _jitter(rng, rgb, amount=0.06):
    return tuple(float(np.clip(c + rng.uniform(-amount, amount), 0, 1)) for c in rgb)


class _Builder:
    """Adds things to a layout while keeping blocking things apart so the robot can pass."""

    def __init__(self, layout: Layout, rng: np.random.Generator, config: PlaceConfig):
        self.layout, self.rng, self.config = layout, rng, config
        self.h = layout.half
        # footprints of everything placed that blocks, on a coarse grid, to keep gaps open
        self._grid = Grid(layout.size, 0.25)
        self._occ = np.zeros((self._grid.n, self._grid.n), np.uint8)

    # materials -------------------------------------------------------------------------
    def mat(self, name, rgba, texture=None, texrepeat=(1, 1), tint="", specular=0.1) -> str:
        rgba = tuple(rgba) if len(rgba) == 4 else (*rgba, 1.0)
        return self.layout.add_material(
            Material(name, rgba, texture, tuple(texrepeat), tint, specular)
        )

    def palette(self, prefix, colors, texture_fn=None, texrepeat=(1, 1), tint="") -> list[str]:
        names = []
        for i, c in enumerate(colors):
            tex = texture_fn(c) if texture_fn else None
            names.append(
                self.mat(
                    f"{prefix}{i}", (*c, 1.0) if tex is None else (1, 1, 1, 1), tex, texrepeat, tint
                )
            )
        return names

    # placement --------------------------------------------------------------------------
    def fits(self, x, y, r, gap=1.2, margin=1.5) -> bool:
        """True if a disc of radius r at (x, y) keeps `gap` metres from all blocking things."""
        if abs(x) > self.h - margin - r or abs(y) > self.h - margin - r:
            return False
        g, R = self._grid, r + gap
        i, j = g.cell(x, y)
        k = int(math.ceil(R / g.res))
        i0, i1, j0, j1 = max(0, i - k), min(g.n, i + k + 1), max(0, j - k), min(g.n, j + k + 1)
        win = self._occ[i0:i1, j0:j1]
        if not win.any():
            return True
        ii, jj = np.nonzero(win)
        c = g.centre(ii + i0, jj + j0)
        return bool(np.all(np.hypot(c[:, 0] - x, c[:, 1] - y) > R))

    def reserve(self, thing: Thing):
        self._grid.draw(self._occ, thing)

    def spot(self, r, gap=1.2, tries=60, region=None):
        """A random (x, y) where a thing of radius r fits, or None."""
        lo, hi = region if region is not None else ((-self.h, -self.h), (self.h, self.h))
        for _ in range(tries):
            x, y = self.rng.uniform(lo[0], hi[0]), self.rng.uniform(lo[1], hi[1])
            if self.fits(x, y, r, gap):
                return float(x), float(y)
        return None

    def count(self, n) -> int:
        return max(0, int(round(n * self.config.density)))

    # things -----------------------------------------------------------------------------
    def add(
        self,
        kind,
        shape,
        pos,
        size,
        material,
        yaw=0.0,
        blocks=True,
        visible=True,
        axis="z",
        reserve=True,
    ):
        t = self.layout.add(
            Thing(
                kind,
                shape,
                tuple(map(float, pos)),
                tuple(map(float, size)),
                material,
                float(yaw),
                blocks,
                visible,
                axis,
            )
        )
        if blocks and reserve and t.reaches_robot():
            self.reserve(t)
        return t

    def box(self, kind, x, y, hx, hy, hz, material, yaw=0.0, z0=0.0, **kw):
        return self.add(kind, "box", (x, y, z0 + hz), (hx, hy, hz), material, yaw, **kw)

    def decal(self, kind, x, y, hx, hy, material, yaw=0.0, z=0.006):
        """A flat patch on the ground (road, path, leaves): seen, never felt."""
        return self.add(kind, "box", (x, y, z), (hx, hy, 0.004), material, yaw, blocks=False)

    def disc(self, kind, x, y, r, material, z=0.006):
        return self.add(kind, "cylinder", (x, y, z), (r, 0.004), material, blocks=False)

    def boundary(self, material, height=2.0, thickness=0.3):
        h, t = self.h, thickness
        for x, y, hx, hy in (
            (0, h, h + t, t),
            (0, -h, h + t, t),
            (h, 0, t, h + t),
            (-h, 0, t, h + t),
        ):
            self.box("wall", x, y, hx, hy, height / 2, material, reserve=False)

    def tree(self, x, y, trunk_mat, leaf_mats, scale=1.0, style=None):
        """A trunk that blocks and a canopy overhead that does not."""
        style = style if style is not None else int(self.rng.integers(0, 3))
        r = 0.18 * scale * self.rng.uniform(0.85, 1.2)
        height = 2.2 * scale * self.rng.uniform(0.9, 1.3)
        self.add("tree", "cylinder", (x, y, height / 2), (r, height / 2), trunk_mat)
        leaf = leaf_mats[int(self.rng.integers(len(leaf_mats)))]
        if style == 0:  # round
            cr = 1.8 * scale * self.rng.uniform(0.8, 1.2)
            self.add("canopy", "sphere", (x, y, height + cr * 0.7), (cr,), leaf, blocks=False)
        elif style == 1:  # tall, narrow (poplar)
            cr = 1.1 * scale
            self.add(
                "canopy",
                "ellipsoid",
                (x, y, height + 2.2 * scale),
                (cr, cr, 2.8 * scale),
                leaf,
                blocks=False,
            )
        else:  # conifer-ish: two stacked ellipsoids
            self.add(
                "canopy",
                "ellipsoid",
                (x, y, height + 0.8),
                (1.6 * scale, 1.6 * scale, 1.2 * scale),
                leaf,
                blocks=False,
            )
            self.add(
                "canopy",
                "ellipsoid",
                (x, y, height + 2.4 * scale),
                (0.9 * scale, 0.9 * scale, 1.0 * scale),
                leaf,
                blocks=False,
            )

    def bush(self, x, y, r, mat):
        return self.add(
            "bush",
            "ellipsoid",
            (x, y, r * 0.55),
            (r, r * self.rng.uniform(0.8, 1.2), r * 0.75),
            mat,
            yaw=self.rng.uniform(0, math.pi),
        )

    def rock(self, x, y, r, mat):
        return self.add(
            "rock",
            "ellipsoid",
            (x, y, r * 0.3),
            (r, r * self.rng.uniform(0.6, 1.0), r * 0.55),
            mat,
            yaw=self.rng.uniform(0, math.pi),
        )

    def pit(self, x, y, r, leaves_mat, hole_mat):
        """A leaf-covered pit: a leafy patch the camera reads as ground, and a hole under it."""
        self.disc("leaves", x, y, r, leaves_mat)
        self.add("pit", "cylinder", (x, y, 0.2), (r * 0.85, 0.2), hole_mat, visible=False)

    def grass_patch(self, cx, cy, radius, mats, spacing=0.9):
        """Tall grass: clumps taller than the camera that the robot drives through."""
        n = 0
        for gx in np.arange(cx - radius, cx + radius, spacing):
            for gy in np.arange(cy - radius, cy + radius, spacing):
                x, y = gx + self.rng.uniform(-0.3, 0.3), gy + self.rng.uniform(-0.3, 0.3)
                if math.hypot(x - cx, y - cy) > radius or max(abs(x), abs(y)) > self.h - 1:
                    continue
                hgt = self.rng.uniform(0.65, 1.05)
                mat = mats[int(self.rng.integers(len(mats)))]
                self.add(
                    "grass",
                    "box",
                    (x, y, hgt / 2),
                    (0.42, 0.42, hgt / 2),
                    mat,
                    yaw=self.rng.uniform(0, math.pi),
                    blocks=False,
                )
                n += 1
        return n

    def landmark(self, x, y, style, mats):
        """A unique object that tells one part of a place from another."""
        m = mats
        if style == 0:  # sculpture: stacked, turned blocks
            for k in range(3):
                self.box(
                    "landmark",
                    x,
                    y,
                    0.6 - 0.12 * k,
                    0.6 - 0.12 * k,
                    0.45,
                    m[k % len(m)],
                    yaw=0.4 * k,
                    z0=0.9 * k,
                )
        elif style == 1:  # billboard on two legs
            self.add("landmark", "cylinder", (x - 1.0, y, 1.5), (0.08, 1.5), m[0])
            self.add("landmark", "cylinder", (x + 1.0, y, 1.5), (0.08, 1.5), m[0])
            self.box("landmark", x, y, 1.6, 0.1, 0.9, m[1], z0=2.4, blocks=False)
        elif style == 2:  # tower
            self.add("landmark", "cylinder", (x, y, 4.0), (0.7, 4.0), m[2 % len(m)])
            self.add("landmark", "sphere", (x, y, 8.4), (1.0,), m[1], blocks=False)
        elif style == 3:  # kiosk
            self.box("landmark", x, y, 1.1, 1.1, 1.2, m[0])
            self.box("landmark", x, y, 1.5, 1.5, 0.15, m[1], z0=2.4, blocks=False)
        else:  # arch of coloured posts
            for k, dx in enumerate((-1.2, 1.2)):
                self.add("landmark", "cylinder", (x + dx, y, 1.4), (0.25, 1.4), m[k % len(m)])
            self.box("landmark", x, y, 1.5, 0.3, 0.3, m[2 % len(m)], z0=2.8, blocks=False)

    def landmarks(self, n, mats, gap=2.0):
        styles = self.rng.permutation(max(5, n))
        for i in range(n):
            s = self.spot(1.8, gap=gap, tries=200)
            if s is None:
                continue
            # each landmark gets its own colour triple, drawn from all landmark colours
            pick = [mats[j] for j in self.rng.choice(len(mats), 3, replace=False)]
            self.landmark(s[0], s[1], int(styles[i] % 5), pick)


def _landmark_mats(b: _Builder) -> list[str]:
    cols = [
        (0.85, 0.12, 0.1),
        (0.1, 0.3, 0.85),
        (0.95, 0.8, 0.1),
        (0.6, 0.15, 0.7),
        (0.1, 0.7, 0.6),
        (0.95, 0.45, 0.1),
        (0.95, 0.95, 0.95),
        (0.1, 0.1, 0.1),
    ]
    return b.palette("landmark", cols)


# ----------------------------------------------------------------------------------------
# the places


def _urban(b: _Builder):
    rng, h = b.rng, b.h
    b.layout.ground = b.mat(
        "asphalt",
        (1, 1, 1, 1),
        _tex(
            "flat",
            (0.24, 0.24, 0.25),
            mark="random",
            markrgb=(0.32, 0.32, 0.33),
            random=0.25,
            kind="2d",
            w=256,
            h=256,
        ),
        (8, 8),
        tint="ground",
    )
    curb = b.mat(
        "sidewalk",
        (1, 1, 1, 1),
        _tex("checker", (0.62, 0.61, 0.58), (0.56, 0.55, 0.52), kind="2d"),
        (1, 1),
        tint="ground",
    )
    paint = b.mat("paint", (0.92, 0.92, 0.88, 1))
    yellow = b.mat("yellowpaint", (0.9, 0.75, 0.15, 1))
    facade_cols = [
        (0.7, 0.55, 0.45),
        (0.75, 0.72, 0.65),
        (0.55, 0.3, 0.25),
        (0.45, 0.47, 0.52),
        (0.85, 0.8, 0.7),
        (0.6, 0.65, 0.55),
        (0.78, 0.6, 0.35),
        (0.35, 0.33, 0.32),
    ]
    facades = b.palette(
        "facade",
        facade_cols,
        lambda c: _tex("checker", c, (0.15, 0.18, 0.22)),
        texrepeat=(0.35, 0.35),
    )
    car_cols = [
        (0.75, 0.1, 0.1),
        (0.1, 0.2, 0.55),
        (0.85, 0.85, 0.85),
        (0.1, 0.1, 0.1),
        (0.5, 0.52, 0.55),
        (0.2, 0.45, 0.25),
    ]
    cars = b.palette("car", car_cols)
    glass = b.mat("glass", (0.2, 0.25, 0.3, 1), specular=0.6)
    metal = b.mat("pole", (0.3, 0.32, 0.33, 1), specular=0.4)
    trunk = b.mat("trunk", (0.35, 0.25, 0.17, 1))
    leaves = b.palette("leaf", [(0.35, 0.55, 0.25), (0.3, 0.5, 0.22)], tint="foliage")
    stone = b.mat("stone", (0.6, 0.58, 0.55, 1))
    water = b.mat("water", (0.2, 0.4, 0.6, 1), specular=0.8)
    red = b.mat("hydrant", (0.8, 0.1, 0.05, 1))
    lm = _landmark_mats(b)
    b.boundary(facades[3], height=6.0)
    # the buildings' own looks draw from a stream of their own: the town's geometry and
    # everything else in it are the same with uniform or varied facades
    looks = (
        np.random.default_rng([zlib.crc32(b"urban-facades"), b.layout.seed])
        if b.config.facades == "varied"
        else None
    )

    pitch, road = 20.0, 6.0
    n = max(1, int(round(b.layout.size / pitch)))
    lines = [-h + pitch * k for k in range(n + 1)]  # road centre lines, x and y alike
    centres = [-h + pitch * (k + 0.5) for k in range(n)]
    half_block = (pitch - road) / 2
    walk = 2.0
    # lane markings: dashed centre lines between intersections
    for c in lines[1:-1]:
        for k in range(n):
            for t in np.arange(
                -h + pitch * k + road / 2 + 1, -h + pitch * (k + 1) - road / 2 - 1, 3.0
            ):
                b.decal("marking", t + 0.75, c, 0.75, 0.08, yellow)
                b.decal("marking", c, t + 0.75, 0.08, 0.75, yellow)
    # crosswalks at the inner intersections
    for cx in lines[1:-1]:
        for cy in lines[1:-1]:
            for s in (-1, 1):
                for k in np.arange(-road / 2 + 0.5, road / 2, 1.0):
                    b.decal("crosswalk", cx + k, cy + s * (road / 2 + 0.8), 0.25, 0.7, paint)
                    b.decal("crosswalk", cx + s * (road / 2 + 0.8), cy + k, 0.7, 0.25, paint)
    plaza_done = False
    for bx in centres:
        for by in centres:
            b.box("sidewalk", bx, by, half_block, half_block, 0.01, curb, blocks=False)
            inner = half_block - walk
            plaza = rng.random() < 0.25 or (
                not plaza_done and bx == centres[-1] and by == centres[-1]
            )
            if plaza and inner > 2:
                plaza_done = True
                b.add("fountain", "cylinder", (bx, by, 0.4), (min(2.0, inner * 0.4), 0.4), stone)
                b.add(
                    "fountain",
                    "cylinder",
                    (bx, by, 0.81),
                    (min(1.7, inner * 0.34), 0.01),
                    water,
                    blocks=False,
                )
                for dx, dy in ((-1, -1), (1, 1), (-1, 1), (1, -1)):
                    tx, ty = bx + dx * inner * 0.7, by + dy * inner * 0.7
                    b.add("planter", "cylinder", (tx, ty, 0.3), (0.6, 0.3), stone)
                    b.tree(tx, ty, trunk, leaves, scale=0.9, style=0)
                continue
            if inner <= 1:
                continue
            # one building, or two with a drivable alley between them
            hz = rng.uniform(2.0, 7.0)
            if rng.random() < 0.5:
                alley = 3.0
                w = (2 * inner - alley) / 4
                along_x = rng.random() < 0.5
                for s in (-1, 1):
                    off = s * (alley / 2 + w)
                    fx, fy = (bx + off, by) if along_x else (bx, by + off)
                    hx, hy = (w, inner) if along_x else (inner, w)
                    bz = hz * rng.uniform(0.7, 1.3)
                    look = facades[int(rng.integers(len(facades)))]
                    if looks is not None:
                        look = _storefronts(b, looks, fx, fy, hx, hy, bz)
                    b.box("building", fx, fy, hx, hy, bz, look)
            else:
                look = facades[int(rng.integers(len(facades)))]
                if looks is not None:
                    look = _storefronts(b, looks, bx, by, inner, inner, hz)
                b.box("building", bx, by, inner, inner, hz, look)
    # parked cars along the kerbs, poles and hydrants on the sidewalks
    for c in lines:
        for k in range(n):
            a0, a1 = -h + pitch * k + road / 2 + 1.0, -h + pitch * (k + 1) - road / 2 - 1.0
            for side in (-1, 1):
                off = c + side * (road / 2 - 1.1)
                if abs(off) > h - 1.5:
                    continue
                t = a0 + rng.uniform(0, 4)
                while t + 4.4 < a1:
                    if rng.random() < 0.55:
                        col = cars[int(rng.integers(len(cars)))]
                        for horiz in (True, False):
                            x, y, yaw = (
                                (t + 2.1, off, 0.0) if horiz else (off, t + 2.1, math.pi / 2)
                            )
                            if b.fits(x, y, 2.0, gap=0.3, margin=0.5):
                                b.box("car", x, y, 2.1, 0.9, 0.45, col, yaw=yaw, z0=0.15)
                                b.box(
                                    "car",
                                    x,
                                    y,
                                    1.1,
                                    0.8,
                                    0.3,
                                    glass,
                                    yaw=yaw,
                                    z0=1.05,
                                    blocks=False,
                                )
                        t += 4.4 + rng.uniform(0.5, 2.0)
                    else:
                        t += rng.uniform(3, 9)
            # street lamps
            walk_off = c + road / 2 + walk * 0.5
            for t in np.arange(a0 + 2, a1, 9.0):
                for x, y in ((t, walk_off), (walk_off, t)):
                    if abs(x) < h - 1 and abs(y) < h - 1 and b.fits(x, y, 0.1, gap=0.8, margin=0.5):
                        b.add("pole", "cylinder", (x, y, 2.5), (0.08, 2.5), metal)
                        b.box("pole", x, y, 0.5, 0.12, 0.06, metal, z0=4.9, blocks=False)
    for _ in range(b.count(10)):
        s = b.spot(0.2, gap=1.0)
        if s:
            b.add("hydrant", "cylinder", (s[0], s[1], 0.35), (0.15, 0.35), red)
    b.landmarks(b.config.landmarks, lm)


# ----------------------------------------------------------------------------------------
# varied facades (urban): what tells one real street from the next

# MuJoCo maps a single-image cube texture once onto each face of a box (texuniform false),
# turned by a quarter turn per side: each side's image is turned back here so that up is up.
# Outward normal -> numpy rot90 turns (measured by rendering a box seen from each side).
_FACE_TURNS = {(1, 0): 1, (-1, 0): -1, (0, 1): 2, (0, -1): 0}
FACE_PX = 256  # a side's image (square, as MuJoCo wants a single-file cube texture)


def _png_cube(rgb: np.ndarray) -> dict:
    """A Material texture from a square RGB uint8 image (MuJoCo reads it from the model's
    assets; `rgb1`, its mean colour, is what the top-down map draws)."""
    import cv2

    ok, png = cv2.imencode(".png", np.ascontiguousarray(rgb[..., ::-1]))
    if not ok:
        raise RuntimeError("a facade texture could not be encoded")
    return {"type": "cube", "png": png.tobytes(), "rgb1": tuple(rgb.reshape(-1, 3).mean(0) / 255)}


def _lettering(img, rng, x0, x1, y0, y1, fg, bg) -> None:
    """Bars in the shape of a line of lettering across img[y0:y1, x0:x1]."""
    h = y1 - y0
    x = x0 + int(rng.integers(1, max(2, h)))
    while x < x1 - 2:
        cw = int(rng.integers(max(1, h // 4), max(2, h)))
        top, bot = (
            y0 + int(rng.integers(1, max(2, h // 3))),
            y1 - int(rng.integers(1, max(2, h // 3))),
        )
        img[top:bot, x : min(x + cw, x1 - 1)] = fg
        if rng.random() < 0.4:
            mid = (top + bot) // 2
            img[mid : mid + max(1, h // 8), x : min(x + cw, x1 - 1)] = bg
        x += cw + int(rng.integers(1, max(2, h // 2))) + (h if rng.random() < 0.15 else 0)


def _facade_image(rng, style: dict, length: float, height: float) -> np.ndarray:
    """One side of a building as a FACE_PX-square image standing for length x height m:
    the wall, its floors of windows in this building's style, a ground floor with a door
    and shop windows, and shop signs of their own between the first two floors."""
    n = FACE_PX
    img = np.empty((n, n, 3), np.float32)
    img[:] = style["wall"]
    img *= 1 + rng.uniform(-0.05, 0.05, (n, n, 1))  # weathering
    px_x, px_y = n / length, n / height  # pixels per metre
    if style["brick"]:
        img[:: max(2, int(0.25 * px_y))] *= 0.85
    bays = max(1, int(round(length / style["bay"])))
    floors = max(1, int(round(height / style["floor"])))
    bw, fh = n / bays, n / floors
    ww, wh, sill = style["window"]
    t = max(1, int(style["frame_m"] * px_x))
    for f in range(floors):
        top_floor = n - (f + 1) * fh  # image row 0 is the top
        for k in range(bays):
            x0, x1 = int(k * bw + (1 - ww) / 2 * bw), int(k * bw + (1 + ww) / 2 * bw)
            y1 = int(top_floor + fh * (1 - sill))
            y0 = int(y1 - wh * fh)
            if f == 0:
                if rng.random() < style["shop"]:  # a shop window, wider and lower
                    x0, x1 = int(k * bw + 0.08 * bw), int((k + 1) * bw - 0.08 * bw)
                    y0, y1 = int(n - 0.8 * fh), int(n - 0.12 * fh)
                elif rng.random() < 0.35:  # a door
                    dw = int(min(0.5 * bw, 1.1 * px_x))
                    x0 = int(k * bw + rng.uniform(0.1, 0.9) * (bw - dw))
                    x1, y0, y1 = x0 + dw, int(n - min(0.8 * fh, 2.1 * px_y)), n
                    img[y0:y1, x0:x1] = style["door"]
                    img[y0 + t : y1, x0 + t : x1 - t] *= 0.8
                    continue
            img[y0:y1, x0:x1] = style["frame"]
            img[y0 + t : y1 - t, x0 + t : x1 - t] = style["glass"]
            if style["mullion"]:
                xm = (x0 + x1) // 2
                img[y0:y1, xm - t // 2 : xm + (t + 1) // 2] = style["frame"]
    if floors > 1:  # signs over the ground floor
        y1 = int(n - fh + 0.15 * fh)
        x = int(rng.uniform(0, 0.3) * n)
        while x < n - 8:
            sw = int(rng.uniform(1.0, 3.5) * px_x)
            sh = int(rng.uniform(0.35, 0.6) * px_y)
            if rng.random() < 0.7 and x + sw < n:
                bg = rng.uniform(0.05, 1.0, 3)
                bg[int(rng.integers(3))] = rng.uniform(0.75, 1.0)
                fg = rng.uniform(0.0, 0.2, 3) if bg.mean() > 0.5 else rng.uniform(0.85, 1.0, 3)
                img[y1 - sh : y1, x : x + sw] = fg
                img[y1 - sh + 1 : y1 - 1, x + 1 : x + sw - 1] = bg
                _lettering(img, rng, x + 2, x + sw - 2, y1 - sh + 2, y1 - 2, fg, bg)
            x += sw + int(rng.uniform(0.5, 4.0) * px_x)
    return np.clip(img * 255, 0, 255).astype(np.uint8)


def _storefronts(b: _Builder, rng: np.random.Generator, x, y, hx, hy, hz) -> str:
    """Give the building at (x, y) (half sizes hx, hy, hz) a look of its own: a wall colour,
    windows of its own size, frame and glass, brick or plaster, and on each side a panel
    flat on the wall with its floors of windows, a ground floor of doors and shop windows,
    and shop signs, some under an awning. None of it blocks: the same buildings as with
    uniform facades, told apart as a real street's are. Returns the wall's material."""
    k = len(b.layout.materials)
    wall = tuple(float(c) for c in rng.uniform(0.3, 0.85, 3))
    style = {
        "wall": wall,
        "brick": rng.random() < 0.35,
        "bay": rng.uniform(1.8, 3.6),
        "floor": rng.uniform(2.8, 3.6),
        "window": (rng.uniform(0.3, 0.75), rng.uniform(0.35, 0.65), rng.uniform(0.15, 0.3)),
        "glass": [(0.12, 0.16, 0.22), (0.1, 0.14, 0.12), (0.7, 0.62, 0.42), (0.05, 0.05, 0.06)][
            int(rng.integers(4))
        ],
        "frame": [(0.92, 0.92, 0.9), (0.15, 0.15, 0.16), tuple(0.6 * np.asarray(wall))][
            int(rng.integers(3))
        ],
        "frame_m": rng.uniform(0.06, 0.15),
        "mullion": rng.random() < 0.5,
        "shop": rng.uniform(0.0, 0.8),
        "door": tuple(float(c) for c in rng.uniform(0.08, 0.45, 3)),
    }
    body = b.mat(f"wall_v{k}", (*wall, 1.0))
    height = 2 * hz
    for (nx, ny), turns in _FACE_TURNS.items():
        length = 2 * (hy if nx else hx)
        img = np.rot90(_facade_image(rng, style, length, height), turns)
        face = b.mat(f"face_v{k}_{nx}{ny}", (1, 1, 1, 1), _png_cube(np.ascontiguousarray(img)))
        d = 0.015
        px, py = x + nx * (hx + d), y + ny * (hy + d)
        sx, sy = (d, hy) if nx else (hx, d)
        b.box("facade", px, py, sx, sy, hz, face, blocks=False)
        if rng.random() < 0.5 and height > 3.0:  # an awning over part of the ground floor
            w = rng.uniform(0.8, min(3.0, 0.45 * length))
            u = rng.uniform(-length / 2 + w, length / 2 - w)  # w <= 0.45 length: it fits
            depth = rng.uniform(0.4, 0.8)
            ax, ay = (x + nx * (hx + depth), y + u) if nx else (x + u, y + ny * (hy + depth))
            awn = b.mat(f"awning_v{k}_{nx}{ny}", (*rng.uniform(0.1, 0.9, 3), 1.0))
            sx, sy = (depth, w) if nx else (w, depth)
            b.box("awning", ax, ay, sx, sy, 0.04, awn, z0=rng.uniform(2.1, 2.5), blocks=False)
    return body


def _barracks(b: _Builder):
    rng, h = b.rng, b.h
    b.layout.ground = b.mat(
        "gravel",
        (1, 1, 1, 1),
        _tex(
            "flat",
            (0.52, 0.47, 0.38),
            mark="random",
            markrgb=(0.38, 0.34, 0.28),
            random=0.35,
            kind="2d",
            w=256,
            h=256,
        ),
        (10, 10),
        tint="ground",
    )
    lawn = b.mat(
        "lawn",
        (1, 1, 1, 1),
        _tex(
            "flat",
            (0.45, 0.55, 0.3),
            mark="random",
            markrgb=(0.35, 0.45, 0.22),
            random=0.3,
            kind="2d",
        ),
        (4, 4),
        tint="lawn",
    )
    wall = b.mat(
        "barrack", (1, 1, 1, 1), _tex("checker", (0.78, 0.72, 0.58), (0.7, 0.64, 0.5)), (0.5, 0.5)
    )
    roof = b.mat("roof", (0.35, 0.38, 0.3, 1))
    door = b.mat("door", (0.25, 0.2, 0.15, 1))
    olive = b.mat("olive", (0.33, 0.36, 0.22, 1))
    sand = b.mat(
        "sandbag", (1, 1, 1, 1), _tex("checker", (0.6, 0.55, 0.42), (0.52, 0.47, 0.36)), (2, 2)
    )
    metal = b.mat("pole", (0.75, 0.75, 0.75, 1), specular=0.5)
    flag = b.mat("flag", (0.8, 0.1, 0.1, 1))
    trunk = b.mat("trunk", (0.35, 0.27, 0.18, 1))
    leaves = b.palette("leaf", [(0.3, 0.48, 0.22), (0.35, 0.52, 0.25)], tint="foliage")
    leafy = b.mat(
        "leaves",
        (1, 1, 1, 1),
        _tex(
            "flat",
            (0.5, 0.45, 0.32),
            mark="random",
            markrgb=(0.55, 0.35, 0.15),
            random=0.5,
            kind="2d",
        ),
        (1, 1),
        tint="ground",
    )
    lm = _landmark_mats(b)
    b.boundary(b.mat("fence", (0.5, 0.5, 0.45, 1)), height=2.2)
    # rows of identical barracks with doors every few metres
    cols = max(1, int((b.layout.size - 8) // 22))
    rows = max(1, int((b.layout.size - 8) // 13))
    xs = np.linspace(-h + 4 + 11, h - 4 - 11, cols) if cols > 1 else [0.0]
    ys = np.linspace(-h + 4 + 6.5, h - 4 - 6.5, rows) if rows > 1 else [0.0]
    parade = (int(rng.integers(len(xs))), int(rng.integers(len(ys))))
    for i, x in enumerate(xs):
        for j, y in enumerate(ys):
            if (i, j) == parade:
                b.decal("lawn", x, y, 8, 4.5, lawn)
                b.add("flagpole", "cylinder", (x, y, 4.0), (0.07, 4.0), metal)
                b.box("flagpole", x + 0.6, y, 0.6, 0.02, 0.35, flag, z0=7.2, blocks=False)
                continue
            hx, hy = 8.0, 3.0
            b.box("building", x, y, hx, hy, 1.8, wall)
            b.box("building", x, y, hx + 0.3, hy + 0.4, 0.15, roof, z0=3.6, blocks=False)
            for dx in np.arange(-hx + 2, hx - 1, 4.0):
                b.box("door", x + dx, y - hy - 0.02, 0.5, 0.03, 1.0, door, blocks=False)
            if rng.random() < 0.5:
                b.decal("lawn", x, y + hy + 1.8, hx, 1.2, lawn)
    b.landmarks(b.config.landmarks, lm)
    for _ in range(b.count(6)):
        s = b.spot(2.4, gap=1.5)
        if s:
            yaw = rng.choice([0.0, math.pi / 2])
            b.box("truck", s[0], s[1], 2.4, 1.0, 0.7, olive, yaw=yaw, z0=0.2)
            b.box(
                "truck",
                s[0] + 1.4 * math.cos(yaw),
                s[1] + 1.4 * math.sin(yaw),
                0.8,
                1.0,
                0.5,
                olive,
                yaw=yaw,
                z0=1.6,
                blocks=False,
            )
    for _ in range(b.count(6)):
        s = b.spot(2.0, gap=1.5)
        if s:
            b.box("sandbags", s[0], s[1], 2.0, 0.4, 0.35, sand, yaw=rng.uniform(0, math.pi))
    for _ in range(b.count(14)):
        s = b.spot(0.4, gap=2.0)
        if s:
            b.tree(s[0], s[1], trunk, leaves, style=1)
    for _ in range(b.count(3)):
        s = b.spot(1.4, gap=1.5)
        if s:
            b.pit(s[0], s[1], 1.3, leafy, olive)


def _industrial(b: _Builder):
    rng, h = b.rng, b.h
    b.layout.ground = b.mat(
        "concrete",
        (1, 1, 1, 1),
        _tex(
            "flat",
            (0.58, 0.58, 0.56),
            mark="random",
            markrgb=(0.45, 0.44, 0.42),
            random=0.2,
            kind="2d",
            w=256,
            h=256,
        ),
        (8, 8),
        tint="ground",
    )
    cont_cols = [
        (0.7, 0.18, 0.12),
        (0.15, 0.3, 0.6),
        (0.2, 0.45, 0.25),
        (0.85, 0.5, 0.1),
        (0.5, 0.5, 0.5),
    ]
    containers = b.palette(
        "container",
        cont_cols,
        lambda c: _tex("checker", c, tuple(0.8 * v for v in c)),
        texrepeat=(6, 1),
    )
    pipe = b.mat("pipe", (0.55, 0.5, 0.45, 1), specular=0.5)
    yellow = b.mat("yellow", (0.9, 0.75, 0.1, 1))
    mesh = b.mat("mesh", (0.6, 0.62, 0.62, 0.35), specular=0.5)
    post = b.mat("post", (0.45, 0.47, 0.48, 1))
    tank = b.mat("tank", (0.85, 0.85, 0.82, 1), specular=0.4)
    band = b.mat("band", (0.1, 0.35, 0.6, 1))
    shed = b.mat(
        "shed", (1, 1, 1, 1), _tex("checker", (0.55, 0.57, 0.6), (0.5, 0.52, 0.55)), (4, 1)
    )
    barrel = b.palette("barrel", [(0.1, 0.3, 0.7), (0.8, 0.6, 0.1), (0.2, 0.2, 0.2)])
    lane = b.mat("lane", (0.9, 0.8, 0.2, 1))
    lm = _landmark_mats(b)
    b.boundary(shed, height=3.0)
    # rows of containers, stacked one or two high, with aisles the robot can use
    for _ in range(b.count(7)):
        L = int(rng.integers(2, 6))
        yaw = rng.choice([0.0, math.pi / 2])
        s = b.spot(3.1 * L * 0.55 + 1.3, gap=2.5)
        if s is None:
            continue
        c, sn = math.cos(yaw), math.sin(yaw)
        for k in range(L):
            off = (k - (L - 1) / 2) * 2.5
            x, y = s[0] - sn * off, s[1] + c * off
            m = containers[int(rng.integers(len(containers)))]
            b.box("container", x, y, 3.05, 1.22, 1.3, m, yaw=yaw)
            if rng.random() < 0.4:
                b.box(
                    "container",
                    x,
                    y,
                    3.05,
                    1.22,
                    1.3,
                    containers[int(rng.integers(len(containers)))],
                    yaw=yaw,
                    z0=2.6,
                    blocks=False,
                )
    # storage tanks (landmark-sized, all alike)
    for _ in range(b.count(2)):
        s = b.spot(3.6, gap=2.5)
        if s:
            b.add("tank", "cylinder", (s[0], s[1], 4.0), (3.2, 4.0), tank)
            b.add("tank", "cylinder", (s[0], s[1], 5.5), (3.25, 0.4), band, blocks=False)
    b.landmarks(b.config.landmarks, lm)
    # pipe runs on low supports: they block
    for _ in range(b.count(5)):
        s = b.spot(5.0, gap=1.5)
        if s:
            yaw = rng.uniform(0, math.pi)
            b.add("pipe", "cylinder", (s[0], s[1], 0.4), (0.3, 4.5), pipe, yaw=yaw, axis="x")
    # chain-link fence lines with a gate gap
    for _ in range(b.count(3)):
        s = b.spot(6.0, gap=1.5)
        if not s:
            continue
        yaw = rng.choice([0.0, math.pi / 2])
        c, sn = math.cos(yaw), math.sin(yaw)
        for a, bnd in ((-6.0, -1.5), (1.5, 6.0)):
            mid, half = (a + bnd) / 2, (bnd - a) / 2
            b.box("fence", s[0] + c * mid, s[1] + sn * mid, half, 0.03, 1.0, mesh, yaw=yaw)
            for t in (a, bnd):
                b.add("fence", "cylinder", (s[0] + c * t, s[1] + sn * t, 1.0), (0.05, 1.0), post)
    for _ in range(b.count(6)):
        s = b.spot(0.8, gap=1.2)
        if s:
            for k in range(int(rng.integers(2, 5))):
                b.add(
                    "barrel",
                    "cylinder",
                    (s[0] + 0.65 * (k % 2), s[1] + 0.65 * (k // 2), 0.45),
                    (0.3, 0.45),
                    barrel[int(rng.integers(len(barrel)))],
                )
    for _ in range(b.count(2)):
        s = b.spot(1.2, gap=1.2)
        if s:
            b.box(
                "forklift", s[0], s[1], 1.1, 0.6, 0.6, yellow, yaw=rng.uniform(0, math.pi), z0=0.1
            )
    for _ in range(b.count(8)):
        x, y = rng.uniform(-h + 3, h - 3, 2)
        b.decal("marking", x, y, rng.uniform(2, 6), 0.08, lane, yaw=rng.choice([0.0, math.pi / 2]))


def _park(b: _Builder):
    rng, h = b.rng, b.h
    b.layout.ground = b.mat(
        "lawn",
        (1, 1, 1, 1),
        _tex(
            "flat",
            (0.42, 0.56, 0.28),
            mark="random",
            markrgb=(0.33, 0.46, 0.2),
            random=0.35,
            kind="2d",
            w=256,
            h=256,
        ),
        (10, 10),
        tint="lawn",
    )
    gravel = b.mat(
        "path",
        (1, 1, 1, 1),
        _tex(
            "flat",
            (0.72, 0.64, 0.5),
            mark="random",
            markrgb=(0.6, 0.52, 0.4),
            random=0.3,
            kind="2d",
        ),
        (2, 2),
        tint="ground",
    )
    trunk = b.mat("trunk", (0.33, 0.24, 0.16, 1))
    leaves = b.palette(
        "leaf", [(0.28, 0.5, 0.2), (0.35, 0.55, 0.22), (0.22, 0.42, 0.18)], tint="foliage"
    )
    shrub = b.palette("shrub", [(0.25, 0.42, 0.18), (0.3, 0.46, 0.2)], tint="foliage")
    hedge = b.mat(
        "hedge",
        (1, 1, 1, 1),
        _tex("flat", (0.3, 0.46, 0.2), mark="random", markrgb=(0.22, 0.36, 0.14), random=0.4),
        (2, 2),
        tint="foliage",
    )
    wood = b.mat("bench", (0.5, 0.33, 0.2, 1))
    iron = b.mat("iron", (0.12, 0.12, 0.12, 1), specular=0.5)
    water = b.mat("pond", (0.2, 0.38, 0.5, 1), specular=0.8)
    leafy = b.mat(
        "leaves",
        (1, 1, 1, 1),
        _tex(
            "flat",
            (0.42, 0.5, 0.26),
            mark="random",
            markrgb=(0.5, 0.36, 0.16),
            random=0.45,
            kind="2d",
        ),
        (1, 1),
        tint="lawn",
    )
    stone = b.mat("stone", (0.65, 0.63, 0.6, 1))
    lm = _landmark_mats(b)
    b.boundary(hedge, height=1.6)
    # winding paths: polylines of gravel segments between random points
    nodes = [rng.uniform(-h + 4, h - 4, 2) for _ in range(max(3, b.count(6)))]
    for a, c in zip(nodes, nodes[1:] + nodes[:1], strict=True):
        mid = (a + c) / 2 + rng.uniform(-6, 6, 2)
        pts = [a + (mid - a) * t for t in np.linspace(0, 1, 4)] + [
            mid + (c - mid) * t for t in np.linspace(0, 1, 4)[1:]
        ]
        for p, q in zip(pts, pts[1:], strict=False):
            d = q - p
            L = float(np.hypot(*d))
            if L > 0.1:
                b.decal("path", *(p + q) / 2, L / 2 + 0.6, 1.1, gravel, yaw=math.atan2(d[1], d[0]))
    # a pond (water blocks) and a gazebo
    s = b.spot(4.0, gap=2.0)
    if s:
        b.add("pond", "cylinder", (s[0], s[1], 0.01), (3.5, 0.01), water, blocks=False)
        b.add("pond", "cylinder", (s[0], s[1], 0.25), (3.4, 0.25), water, visible=False)
    b.landmarks(b.config.landmarks, lm)
    # trees: avenues of alike trees and loose clusters
    for _ in range(b.count(3)):
        s = b.spot(0.5, gap=2.0)
        if not s:
            continue
        yaw = rng.uniform(0, math.pi)
        style = int(rng.integers(0, 3))
        for k in range(int(rng.integers(4, 8))):
            x, y = s[0] + math.cos(yaw) * 5 * k, s[1] + math.sin(yaw) * 5 * k
            if b.fits(x, y, 0.35, gap=2.0):
                b.tree(x, y, trunk, leaves, style=style)
    for _ in range(b.count(25)):
        s = b.spot(0.35, gap=2.0)
        if s:
            b.tree(s[0], s[1], trunk, leaves)
    for _ in range(b.count(18)):
        r = rng.uniform(0.5, 1.1)
        s = b.spot(r, gap=1.5)
        if s:
            b.bush(s[0], s[1], r, shrub[int(rng.integers(len(shrub)))])
    # low hedges: a green strip lower than the camera that still stops the robot
    for _ in range(b.count(5)):
        s = b.spot(3.5, gap=1.5)
        if s:
            b.box(
                "hedge",
                s[0],
                s[1],
                rng.uniform(2, 4),
                0.35,
                0.2,
                hedge,
                yaw=rng.uniform(0, math.pi),
            )
    for _ in range(b.count(8)):
        s = b.spot(1.0, gap=1.5)
        if s:
            yaw = rng.uniform(0, math.pi)
            b.box("bench", s[0], s[1], 0.9, 0.25, 0.25, wood, yaw=yaw, z0=0.1)
            if rng.random() < 0.4:  # a lamp post beside it
                lx, ly = s[0] - 1.3 * math.sin(yaw), s[1] + 1.3 * math.cos(yaw)
                b.add("lamp", "cylinder", (lx, ly, 1.6), (0.06, 1.6), iron)
    for _ in range(b.count(4)):
        s = b.spot(1.4, gap=1.5)
        if s:
            b.pit(s[0], s[1], rng.uniform(1.0, 1.5), leafy, stone)


def _tall_grass(b: _Builder):
    rng, h = b.rng, b.h
    b.layout.ground = b.mat(
        "meadow",
        (1, 1, 1, 1),
        _tex(
            "flat",
            (0.5, 0.58, 0.32),
            mark="random",
            markrgb=(0.4, 0.46, 0.24),
            random=0.4,
            kind="2d",
            w=256,
            h=256,
        ),
        (10, 10),
        tint="lawn",
    )
    grass = b.palette(
        "tallgrass",
        [(0.45, 0.6, 0.28), (0.52, 0.62, 0.3), (0.4, 0.55, 0.25)],
        lambda c: _tex("gradient", c, tuple(0.55 * v for v in c)),
        tint="foliage",
    )
    shrub = b.palette("shrub", [(0.36, 0.52, 0.24), (0.42, 0.56, 0.27)], tint="foliage")
    rockm = b.palette("rock", [(0.5, 0.5, 0.48), (0.42, 0.4, 0.38)])
    trunk = b.mat("trunk", (0.35, 0.26, 0.17, 1))
    leaves = b.palette("leaf", [(0.3, 0.48, 0.2)], tint="foliage")
    dirt = b.mat(
        "trail",
        (1, 1, 1, 1),
        _tex(
            "flat",
            (0.55, 0.45, 0.32),
            mark="random",
            markrgb=(0.45, 0.36, 0.25),
            random=0.3,
            kind="2d",
        ),
        (2, 2),
        tint="ground",
    )
    wood = b.mat("wood", (0.45, 0.33, 0.22, 1))
    hay = b.mat("hay", (0.8, 0.7, 0.35, 1))
    leafy = b.mat(
        "leaves",
        (1, 1, 1, 1),
        _tex(
            "flat",
            (0.5, 0.56, 0.3),
            mark="random",
            markrgb=(0.52, 0.4, 0.2),
            random=0.45,
            kind="2d",
        ),
        (1, 1),
        tint="lawn",
    )
    lm = _landmark_mats(b)
    b.boundary(wood, height=1.2)
    # a dirt trail across
    pts = [np.array([-h + 2, rng.uniform(-h / 2, h / 2)])]
    while pts[-1][0] < h - 4:
        pts.append(pts[-1] + np.array([rng.uniform(4, 7), rng.uniform(-3, 3)]))
    for p, q in zip(pts, pts[1:], strict=False):
        d = q - p
        b.decal(
            "path",
            *(p + q) / 2,
            float(np.hypot(*d)) / 2 + 0.5,
            1.0,
            dirt,
            yaw=math.atan2(d[1], d[0]),
        )
    b.landmarks(b.config.landmarks, lm)
    # rocks, bushes (they look like the grass but block), trees, hay bales, pits
    for _ in range(b.count(14)):
        r = rng.uniform(0.4, 1.0)
        s = b.spot(r, gap=1.5)
        if s:
            b.rock(s[0], s[1], r, rockm[int(rng.integers(len(rockm)))])
    for _ in range(b.count(16)):
        r = rng.uniform(0.55, 0.9)
        s = b.spot(r, gap=1.5)
        if s:
            b.bush(s[0], s[1], r, shrub[int(rng.integers(len(shrub)))])
    for _ in range(b.count(6)):
        s = b.spot(0.35, gap=2.0)
        if s:
            b.tree(s[0], s[1], trunk, leaves, style=0)
    for _ in range(b.count(4)):
        s = b.spot(0.9, gap=1.5)
        if s:
            b.add(
                "hay",
                "cylinder",
                (s[0], s[1], 0.6),
                (0.6, 0.6),
                hay,
                yaw=rng.uniform(0, math.pi),
                axis="x",
            )
    for _ in range(b.count(4)):
        s = b.spot(1.3, gap=1.5)
        if s:
            b.pit(s[0], s[1], rng.uniform(1.0, 1.3), leafy, wood)
    # tall grass last, in patches, around whatever stands there (clumps never block)
    for _ in range(b.count(7)):
        cx, cy = rng.uniform(-h + 4, h - 4, 2)
        b.grass_patch(cx, cy, rng.uniform(3.0, 6.0), grass)


def _add_grass_everywhere(generator, patches):
    """Wrap a generator so that a few tall-grass patches grow in that place too."""

    def gen(b: _Builder):
        generator(b)
        mats = b.palette(
            "tallgrass",
            [(0.45, 0.6, 0.28), (0.5, 0.6, 0.3)],
            lambda c: _tex("gradient", c, tuple(0.55 * v for v in c)),
            tint="foliage",
        )
        for _ in range(b.count(patches)):
            s = b.spot(2.5, gap=0.5)
            if s:
                b.grass_patch(s[0], s[1], b.rng.uniform(2.0, 3.5), mats)

    return gen


_GENERATORS = {
    "urban": _add_grass_everywhere(_urban, 2),
    "barracks": _add_grass_everywhere(_barracks, 2),
    "industrial": _add_grass_everywhere(_industrial, 1),
    "park": _add_grass_everywhere(_park, 3),
    "tall_grass": _tall_grass,
}
