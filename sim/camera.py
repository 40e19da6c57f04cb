"""The robot's camera as a lens: pinhole (MuJoCo's own cameras) or the paper's wide fisheye.

The paper's Jackal carries "a forward-facing 170 degree field-of-view camera" (IV-A); a
MuJoCo camera is a pinhole, and a pinhole cannot see 170 degrees (its image grows as
tan of the angle). So the fisheye is composed: `SUBCAMERAS` pinhole cameras, turned left
and right about the lens's vertical axis, are rendered into one mosaic and resampled into an
equidistant fisheye image (pixel radius proportional to the angle off the axis, the usual
model of such lenses) with one `cv2.remap` through a map computed once. Beyond the lens's
field (the image's corners) the image is black, as a real fisheye's is.

The same lens model converts image columns to angles for the visual compass
(`agent.geometry`) and the training's view shift (`learner.train`): `column_angle`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

SUBCAMERAS = 3  # turned -YAW, 0, +YAW about the lens's vertical axis
YAW = math.radians(60.0)
SUB_HFOV = math.radians(66.0)  # each sub-camera's horizontal field: 3 x 60 + margin covers 170
SUB_VFOV = math.radians(132.0)  # the lens sees 64 deg up and down at the image's centre column


def focal(width: int, hfov_deg: float, projection: str) -> float:
    """Pixels per unit: tan for a pinhole (px / tan(angle)), radians for the equidistant
    fisheye (px / rad)."""
    half = math.radians(hfov_deg) / 2
    if projection == "fisheye":
        return (width / 2) / half
    return (width / 2) / math.tan(half)


def column_angle(px, width: int, hfov_deg: float, projection: str):
    """The angle (rad, right +) of a point `px` pixels right of the image's centre, on the
    horizon row."""
    f = focal(width, hfov_deg, projection)
    if projection == "fisheye":
        return np.asarray(px, float) / f
    return np.arctan(np.asarray(px, float) / f)


def rays(points: np.ndarray, width: int, height: int, hfov_deg: float, projection: str):
    """Unit rays (x right, y down, z ahead: OpenCV's camera axes) through pixel `points`."""
    p = np.asarray(points, float).reshape(-1, 2) - (width / 2, height / 2)
    f = focal(width, hfov_deg, projection)
    if projection == "fisheye":
        r = np.hypot(p[:, 0], p[:, 1])
        theta = r / f
        s = np.where(r > 1e-9, np.sin(theta) / np.maximum(r, 1e-9), 1.0 / f)
        out = np.column_stack([p[:, 0] * s, p[:, 1] * s, np.cos(theta)])
    else:
        out = np.column_stack([p / f, np.ones(len(p))])
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def project(ray: np.ndarray, width: int, height: int, hfov_deg: float, projection: str):
    """Pixel positions of rays (x right, y down, z ahead), the inverse of `rays`."""
    r = np.asarray(ray, float).reshape(-1, 3)
    f = focal(width, hfov_deg, projection)
    if projection == "fisheye":
        side = np.hypot(r[:, 0], r[:, 1])
        theta = np.arctan2(side, r[:, 2])
        s = np.where(side > 1e-12, f * theta / np.maximum(side, 1e-12), 0.0)
        return np.column_stack([width / 2 + r[:, 0] * s, height / 2 + r[:, 1] * s])
    return np.column_stack([width / 2 + f * r[:, 0] / r[:, 2], height / 2 + f * r[:, 1] / r[:, 2]])


@dataclass
class Fisheye:
    """An equidistant fisheye image of `width` x `height` across `hfov_deg`, resampled from
    `SUBCAMERAS` pinhole renders of `sub_width` x `sub_height` each, tiled in `yaws` order."""

    width: int
    height: int
    hfov_deg: float

    def __post_init__(self):
        if not 0 < self.hfov_deg <= 170:
            raise ValueError(f"fisheye field of view {self.hfov_deg} deg: must be in (0, 170]")
        f = focal(self.width, self.hfov_deg, "fisheye")
        # each sub-camera keeps at least the fisheye's resolution at the lens's centre
        self.sub_width = int(math.ceil(2 * f * math.tan(SUB_HFOV / 2)))
        self.sub_height = int(math.ceil(2 * f * math.tan(SUB_VFOV / 2)))
        self.sub_fovy = math.degrees(SUB_VFOV)
        self.yaws = [YAW * (k - (SUBCAMERAS - 1) / 2) for k in range(SUBCAMERAS)]  # left +
        self.map_x, self.map_y = self._maps()

    def _maps(self) -> tuple[np.ndarray, np.ndarray]:
        ys, xs = np.mgrid[0 : self.height, 0 : self.width]
        pts = np.column_stack([xs.ravel() + 0.5, ys.ravel() + 0.5])
        ray = rays(pts, self.width, self.height, self.hfov_deg, "fisheye")
        off = np.hypot(pts[:, 0] - self.width / 2, pts[:, 1] - self.height / 2)
        inside = off <= focal(self.width, self.hfov_deg, "fisheye") * math.radians(
            self.hfov_deg / 2
        )
        # MuJoCo's focal length comes from fovy; the width only widens the view
        fs = (self.sub_height / 2) / math.tan(SUB_VFOV / 2)
        best = np.full(len(ray), -np.inf)
        mx = np.full(len(ray), -1.0, np.float32)
        my = np.full(len(ray), -1.0, np.float32)
        for k, yaw in enumerate(self.yaws):
            # the ray in sub-camera k's axes: k is the lens turned `yaw` to the left
            c, s = math.cos(yaw), math.sin(yaw)
            x = c * ray[:, 0] + s * ray[:, 2]
            z = -s * ray[:, 0] + c * ray[:, 2]
            y = ray[:, 1]
            with np.errstate(divide="ignore", invalid="ignore"):
                u = self.sub_width / 2 + fs * x / z
                v = self.sub_height / 2 + fs * y / z
            ok = (
                inside
                & (z > 1e-6)
                & (u >= 0)
                & (u <= self.sub_width - 1)
                & (v >= 0)
                & (v <= self.sub_height - 1)
            )
            take = ok & (z > best)  # the sub-camera the ray is most central to
            best[take] = z[take]
            mx[take] = u[take] + k * self.sub_width
            my[take] = v[take]
        self.covered = inside & np.isfinite(best)
        if not np.all(self.covered[inside]):
            raise ValueError(f"fisheye of {self.hfov_deg} deg: sub-cameras leave part uncovered")
        return mx.reshape(self.height, self.width), my.reshape(self.height, self.width)

    def compose(self, renders: list[np.ndarray]) -> np.ndarray:
        """The fisheye image from the sub-cameras' renders, in the order of `yaws`."""
        mosaic = np.concatenate(renders, axis=1)
        return cv2.remap(
            mosaic,
            self.map_x,
            self.map_y,
            interpolation=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0,
        )
