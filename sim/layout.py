"""What a place is made of: materials and things, before any of it becomes MuJoCo XML.

A `Layout` is plain data: `places.py` writes it from a seed, `mjcf.py` turns it into a model,
`freespace.py` rasterizes what blocks the robot into the ground-truth free-space map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

# Robot-height band: a thing blocks the robot only if it reaches below this height.
BLOCK_BELOW = 0.45


@dataclass(frozen=True)
class Material:
    """A surface look. `texture` is a MuJoCo builtin texture spec or None for plain colour.

    `tint` names the seasonal tint applied at render time: "foliage" (leaves, bushes, grass
    clumps), "lawn" (grass ground), "ground" (bare ground, lightened by frost in winter),
    or "" for none.
    """

    name: str
    rgba: tuple[float, float, float, float]
    texture: dict | None = None
    texrepeat: tuple[float, float] = (1.0, 1.0)
    tint: str = ""
    specular: float = 0.1


@dataclass(frozen=True)
class Thing:
    """One geom. Sizes follow MuJoCo (half sizes; cylinder = radius, half height).

    `axis` is "z" for upright shapes, "x" for a cylinder lying along its yaw direction.
    `blocks` makes it collide with the robot; `visible=False` hides it from the camera (the
    hole under a leaf-covered pit). `kind` is a word for maps and tests ("building", "grass").
    """

    kind: str
    shape: str
    pos: tuple[float, float, float]
    size: tuple[float, ...]
    material: str
    yaw: float = 0.0
    blocks: bool = True
    visible: bool = True
    axis: str = "z"

    @property
    def bottom(self) -> float:
        if self.shape == "box":
            return self.pos[2] - self.size[2]
        if self.shape in ("cylinder", "capsule"):
            if self.axis == "x":
                return self.pos[2] - self.size[0]
            extra = self.size[0] if self.shape == "capsule" else 0.0
            return self.pos[2] - self.size[1] - extra
        if self.shape == "sphere":
            return self.pos[2] - self.size[0]
        if self.shape == "ellipsoid":
            return self.pos[2] - self.size[2]
        raise ValueError(f"unknown shape {self.shape}")

    def reaches_robot(self) -> bool:
        return self.bottom < BLOCK_BELOW

    def footprint(self) -> tuple[str, tuple]:
        """Ground footprint: ("poly", corners Nx2) or ("ellipse", (cx, cy, rx, ry, yaw))."""
        x, y, _ = self.pos
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        if self.shape == "box" or (self.shape in ("cylinder", "capsule") and self.axis == "x"):
            if self.shape == "box":
                hx, hy = self.size[0], self.size[1]
            else:
                hx, hy = (
                    self.size[1] + (self.size[0] if self.shape == "capsule" else 0),
                    self.size[0],
                )
            local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
            rot = np.array([[c, -s], [s, c]])
            return "poly", local @ rot.T + np.array([x, y])
        if self.shape in ("cylinder", "capsule", "sphere"):
            return "ellipse", (x, y, self.size[0], self.size[0], 0.0)
        if self.shape == "ellipsoid":
            return "ellipse", (x, y, self.size[0], self.size[1], self.yaw)
        raise ValueError(f"unknown shape {self.shape}")

    def radius(self) -> float:
        """Radius of a circle around the footprint (for spacing things apart)."""
        kind, fp = self.footprint()
        if kind == "poly":
            return float(np.max(np.linalg.norm(fp - np.array(self.pos[:2]), axis=1)))
        return float(max(fp[2], fp[3]))


@dataclass
class Layout:
    """A place: its name and seed, square extent (metres, centred on 0), ground and things."""

    place: str
    seed: int
    size: float
    ground: str  # material name of the ground plane
    materials: dict[str, Material] = field(default_factory=dict)
    things: list[Thing] = field(default_factory=list)

    def add_material(self, m: Material) -> str:
        self.materials.setdefault(m.name, m)
        return m.name

    def add(self, thing: Thing) -> Thing:
        if thing.material not in self.materials:
            raise KeyError(f"material {thing.material!r} not in layout")
        self.things.append(thing)
        return thing

    def kinds(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for t in self.things:
            out[t.kind] = out.get(t.kind, 0) + 1
        return out

    @property
    def half(self) -> float:
        return self.size / 2.0
