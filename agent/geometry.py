"""Geometry of two views for the controller: which way the waypoint's camera looked and
where it stood, seen from here.

Beyond the paper (whose P is learned only), two ways (`nav.geometry_method`):
- `compass` (the default, `Compass`): the turn between the two views from the sideways
  shift of their matched features; heading by it is teach-and-repeat's bearing-only
  steering. `benchmarks/graph_quality.py` has its numbers.
- `essential` (`TwoView`): when the current view and the waypoint's view share enough
  matched features, the bearing of the waypoint (and the turn between the two views) comes
  from OpenCV's five-point essential matrix with RANSAC.
Either way P supplies the distance, which two views alone cannot (their translation has no
scale). The matched features' count also verifies a global localization
(`Navigator.verify`).

Why: P learns from pairs along one trajectory, where the waypoint nearly always lies ahead.
A robot beside the remembered path asks P about a waypoint off to the side, and P answers
"ahead". `benchmarks/graph_quality.py` (urban seed 10, a site-finetuned P; views from two
episodes, the waypoint 1-4 m away): where the true bearing exceeds 20 deg, P's median
bearing error is 44 deg (always "straight ahead": 48) and the essential matrix's 18 deg,
but it solves only 41% of those pairs, and costs 54 ms per step. The compass solves almost
all of them, in a few ms, but reads the turn, not the bearing.

ORB, `cv2.findEssentialMat` and `cv2.recoverPose` are OpenCV's, the exact Hamming
nearest neighbours faiss's (`cross_matches`); this module only converts between the
camera's axes and the robot's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import faiss
import numpy as np

from sim import camera


def cross_matches(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Binary descriptors `a` and `b` (rows of uint8) matched both ways by Hamming distance:
    the rows of `a` whose nearest row of `b` has them as its nearest row of `a` (a cross
    check), in order; returns their indices in `a`, in `b`, and the distances. The same
    matches, ties alike, as OpenCV's `BFMatcher(NORM_HAMMING, crossCheck=True)`
    (tests/test_geometry.py), from faiss's exact binary index, which answers 400 x 340 ORB
    descriptors in 0.8 ms on one thread against OpenCV's 2.9 ms (1.6 ms on 2 threads); a
    control step makes several (benchmarks/NAVIGATION.md)."""
    if len(a) == 0 or len(b) == 0:
        none = np.zeros(0, np.int64)
        return none, none, np.zeros(0, np.int32)
    a, b = np.ascontiguousarray(a), np.ascontiguousarray(b)
    ia, ib = faiss.IndexBinaryFlat(8 * a.shape[1]), faiss.IndexBinaryFlat(8 * b.shape[1])
    ia.add(a)
    ib.add(b)
    dist, ahead = ib.search(a, 1)  # each row of a's nearest in b
    _, back = ia.search(b, 1)  # and each row of b's nearest in a
    ahead = ahead[:, 0]
    q = np.nonzero(back[ahead, 0] == np.arange(len(a)))[0]
    return q, ahead[q], dist[q, 0]


@dataclass
class Features:
    points: np.ndarray  # K x 2 float32 pixel positions
    descriptors: np.ndarray  # K x 32 uint8 ORB descriptors


@dataclass
class Relative:
    bearing: float  # rad, direction of the other camera's position, robot frame (left +)
    turn: float  # rad, the other view's heading relative to this one (left +)
    inliers: int


class TwoView:
    def __init__(
        self,
        width: int,
        height: int,
        hfov_deg: float,
        features: int,
        min_inliers: int,
        projection: str = "pinhole",
    ):
        f = camera.focal(width, hfov_deg, projection)
        self.K = np.array([[f, 0, width / 2], [0, f, height / 2], [0, 0, 1]], float)
        self.size = (width, height)
        self.hfov_deg, self.projection = hfov_deg, projection
        self.min_inliers = min_inliers
        # small images: small patches and a low FAST threshold, or a 160x120 frame has few corners
        self.orb = cv2.ORB_create(
            nfeatures=features, edgeThreshold=8, patchSize=15, fastThreshold=5
        )
        # faiss on one thread (process-wide): its OpenMP pool spins on the other core for
        # milliseconds after each search, which took that core from the renderer, the ORB
        # worker and any other process (two diagnosis runs went about 10x slower). One
        # thread: 0.8 ms a match, nothing left spinning
        faiss.omp_set_num_threads(1)

    def features(self, image: np.ndarray) -> Features | None:
        img = np.asarray(image)
        if img.shape[1::-1] != self.size:
            img = cv2.resize(img, self.size, interpolation=cv2.INTER_AREA)
        gray = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY) if img.ndim == 3 else img
        kps, desc = self.orb.detectAndCompute(np.ascontiguousarray(gray), None)
        if desc is None or len(kps) < 8:
            return None
        return Features(np.float32([k.pt for k in kps]), desc)

    def relative(self, here: Features | None, there: Features | None) -> Relative | None:
        """Where `there` was taken from, seen from `here`; None when too few inliers agree."""
        if here is None or there is None:
            return None
        i, j, _ = cross_matches(here.descriptors, there.descriptors)
        if len(i) < max(8, self.min_inliers):
            return None
        a = self._pinhole(here.points[i])
        b = self._pinhole(there.points[j])
        keep = np.isfinite(a).all(1) & np.isfinite(b).all(1)
        a, b = a[keep], b[keep]
        if len(a) < max(8, self.min_inliers):
            return None
        # 100 RANSAC rounds: OpenCV's five-point solver makes a round cost ~0.5 ms here; on sim
        # views 100 rounds gave a median bearing error of 8 deg in 50 ms, 200 rounds 6 deg in 78
        E, mask = cv2.findEssentialMat(
            a, b, self.K, method=cv2.RANSAC, prob=0.99, threshold=1.0, maxIters=100
        )
        if E is None or E.shape[0] < 3:
            return None
        E = E[:3]  # findEssentialMat may stack several 3x3 solutions; take the first
        n, R, t, _ = cv2.recoverPose(E, a, b, self.K, mask=mask)
        if n < self.min_inliers:
            return None
        # X_there = R X_here + t, camera axes x right, y down, z ahead; robot axes x ahead, y left
        c = -R.T @ t.ravel()  # the other camera's centre in this camera's frame
        return Relative(
            bearing=math.atan2(-c[0], c[2]),
            turn=math.atan2(R[0, 2], R[2, 2]),
            inliers=int(n),
        )

    def _pinhole(self, points: np.ndarray) -> np.ndarray:
        """Pixel positions as a pinhole camera of focal `K` would see them (a fisheye's
        points moved along their rays; those more than 78 deg off the axis dropped as NaN)."""
        if self.projection == "pinhole":
            return points
        w, h = self.size
        r = camera.rays(points, w, h, self.hfov_deg, self.projection)
        z = np.where(r[:, 2] > 0.2, r[:, 2], np.nan)
        return (self.K[0, 0] * r[:, :2] / z[:, None] + (w / 2, h / 2)).astype(np.float32)


class Compass(TwoView):
    """A visual compass: the turn between two views from the horizontal shift of their
    matched features (the mode of the shifts' histogram, as in Krajnik et al.'s bearing-only
    teach-and-repeat navigation, JFR 2010).

    It measures where the other camera looked, not where it stood; but a robot beside the
    remembered path sees the scene shifted towards the path (parallax), so heading by it
    also pulls the robot back onto the path. No RANSAC and no pose solve: a few ms a step.
    `bearing` and `turn` are the same angle."""

    def relative(self, here: Features | None, there: Features | None) -> Relative | None:
        if here is None or there is None:
            return None
        # only close descriptors (Hamming <= 48 of 256 bits): a chance match between two
        # unrelated ORB descriptors differs in about half their bits
        i, j, dist = cross_matches(here.descriptors, there.descriptors)
        close = dist <= 48
        if close.sum() < self.min_inliers:
            return None
        d = here.points[i[close]] - there.points[j[close]]
        w, h = self.size
        dx = d[np.abs(d[:, 1]) < h / 10, 0]  # a turn about the vertical axis moves points sideways
        hist, edges = np.histogram(dx, bins=32, range=(-w / 2, w / 2))
        k = int(np.argmax(hist))
        agree = dx[np.abs(dx - 0.5 * (edges[k] + edges[k + 1])) < w / 16]
        if len(agree) < self.min_inliers:
            return None
        angle = -float(camera.column_angle(np.median(agree), w, self.hfov_deg, self.projection))
        return Relative(bearing=angle, turn=angle, inliers=len(agree))


def blend(pose: np.ndarray, rel: Relative | None) -> np.ndarray:
    """P's relative pose with the geometric bearing and turn put in: P's distance kept."""
    if rel is None:
        return pose
    rho = float(math.hypot(pose[0], pose[1]))
    return np.array(
        [rho * math.cos(rel.bearing), rho * math.sin(rel.bearing), rel.turn], dtype=pose.dtype
    )


FEATURES_FILE = "features.npz"


def make(config, image_size) -> TwoView:
    """The configured geometry (`nav.geometry_method`) for frames of `image_size` (w, h)."""
    w, h = image_size
    kind = {"essential": TwoView, "compass": Compass}[config.nav.geometry_method]
    return kind(
        w,
        h,
        config.train.camera_hfov,
        config.nav.geometry_features,
        config.nav.geometry_min_inliers,
        config.train.camera_projection,
    )


def _orb_settings(geo: TwoView) -> np.ndarray:
    return np.array([*geo.size, geo.orb.getMaxFeatures()], np.int64)


def pack(geo: TwoView, feats: list) -> dict[str, np.ndarray]:
    """Nodes' features (a list in node order, None where a frame has none) as flat arrays
    for the graph's `features.npz`: one offset per node into the points and descriptors."""
    sizes = [0 if f is None else len(f.points) for f in feats]
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    kept = [f for f in feats if f is not None]
    return {
        "offsets": offsets,
        "points": np.concatenate([f.points for f in kept]) if kept else np.zeros((0, 2), "f4"),
        "descriptors": (
            np.concatenate([f.descriptors for f in kept]) if kept else np.zeros((0, 32), "u1")
        ),
        "orb": _orb_settings(geo),
    }


def unpack(geo: TwoView, arrays) -> list | None:
    """`pack`'s arrays back to one Features (or None) per node; None when they were
    computed with other ORB settings (image size, feature count) than `geo`'s."""
    if not np.array_equal(arrays["orb"], _orb_settings(geo)):
        return None
    o, pts, desc = arrays["offsets"], arrays["points"], arrays["descriptors"]
    return [
        Features(pts[a:b], desc[a:b]) if b > a else None for a, b in zip(o[:-1], o[1:], strict=True)
    ]


class NodeFeatures:
    """node -> the ORB features of its recorded frame. From the graph's `features.npz`
    (computed with the graph build, in the learner, so that the control step never decodes
    video or runs ORB on a node) where the graph has it; else computed from the frame on
    first use, and kept."""

    def __init__(self, geo: TwoView, node_image=None, stored: list | None = None):
        self.geo, self.node_image = geo, node_image
        self.known: dict = dict(enumerate(stored)) if stored is not None else {}
        self.stored = stored is not None

    def __call__(self, node: int) -> Features | None:
        if node not in self.known:
            img = self.node_image(node) if self.node_image is not None else None
            self.known[node] = None if img is None else self.geo.features(img)
        return self.known[node]


def node_images(store, graph):
    """node -> its recorded frame at camera size, from the site's frame cache."""
    from functools import partial

    from memory.frames import FrameCache

    return partial(FrameCache(store, tuple(store.image_size)).node_image, graph)


def for_site(config, store, graph, graph_dir=None):
    """The TwoView and NodeFeatures a Navigator needs for `nav.geometry` (else None, None):
    the graph's stored features (in `graph_dir`) where they match the settings."""
    if not config.nav.geometry:
        return None, None
    geo = make(config, store.image_size)
    stored = None
    path = None if graph_dir is None else Path(graph_dir) / FEATURES_FILE
    if path is not None and path.exists():
        try:
            with np.load(path) as arrays:
                stored = unpack(geo, arrays)
        except (OSError, ValueError, KeyError):  # damaged: compute them as needed instead
            stored = None
        if stored is not None and len(stored) != graph.number_of_nodes():
            stored = None
    return geo, NodeFeatures(geo, node_images(store, graph), stored)
