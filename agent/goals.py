"""Named goals: photos of destinations, kept in the site's index.

A goal is an image, whatever its size (the model resizes it), stored as PNG in the `goals`
table. A goal made from a remembered observation (`--node ID` of the newest graph) stores
that observation's image too: graph node ids change with every rebuild, the image does not.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from memory.site import SiteError


class GoalError(Exception):
    """A goal image or name that cannot be used."""


MIN_SIDE = 16  # px: smaller is not a picture of a place
MIN_STD = 2.0  # grey levels: less is one colour


def check_image(rgb: np.ndarray | None, what: str) -> np.ndarray:
    if rgb is None:
        raise GoalError(f"{what}: not a readable image")
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise GoalError(f"{what}: not a colour image")
    if min(rgb.shape[:2]) < MIN_SIDE:
        raise GoalError(f"{what}: {rgb.shape[1]}x{rgb.shape[0]} is too small to recognise a place")
    if float(rgb.std()) < MIN_STD:
        raise GoalError(f"{what}: blank (one colour)")
    return np.ascontiguousarray(rgb)


def read_image(path: str | Path) -> np.ndarray:
    """A goal photo file as RGB, refused if missing, unreadable, tiny or blank."""
    p = Path(path)
    if not p.is_file():
        raise GoalError(f"goal image {path}: no such file")
    img = cv2.imread(str(p), cv2.IMREAD_COLOR)
    return check_image(
        None if img is None else cv2.cvtColor(img, cv2.COLOR_BGR2RGB), f"goal image {path}"
    )


def encode_png(rgb: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise GoalError("could not encode the goal image")
    return buf.tobytes()


def decode_png(data: bytes) -> np.ndarray:
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def node_image(store, graph, node: int) -> np.ndarray:
    """The remembered observation behind graph node `node`, at the camera's size."""
    from memory.frames import FrameCache

    if node not in graph:
        raise GoalError(f"node {node} is not in the graph ({graph.number_of_nodes()} nodes)")
    return FrameCache(store).node_image(graph, node)


def add(index, name: str, image: np.ndarray, source: str, node: int | None = None) -> int:
    if not name or not name.replace("-", "").replace("_", "").isalnum():
        raise GoalError(f"goal name '{name}': use letters, digits, '-' and '_'")
    image = check_image(image, f"goal '{name}'")
    try:
        return index.add_goal(
            name=name,
            image_png=encode_png(image),
            width=int(image.shape[1]),
            height=int(image.shape[0]),
            node_id=node,
            source=source,
        )
    except SiteError as e:
        raise GoalError(str(e)) from None


def load(index, name: str) -> tuple[dict, np.ndarray]:
    row = index.goal(name)
    if row is None:
        known = ", ".join(g["name"] for g in index.goals()) or "none yet"
        raise GoalError(f"unknown goal '{name}' (this site has: {known})")
    return row, decode_png(row["image_png"])
