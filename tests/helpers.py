"""Small hand-made worlds shared by tests."""

from sim.layout import Layout, Material


def open_layout(size=20.0):
    """An empty square place for physics tests: ground and the boundary walls only."""
    layout = Layout(place="test", seed=0, size=size, ground="ground")
    layout.add_material(Material("ground", (0.4, 0.5, 0.3, 1.0)))
    layout.add_material(Material("wall", (0.5, 0.5, 0.5, 1.0)))
    layout.add_material(Material("grass", (0.3, 0.6, 0.2, 1.0), tint="foliage"))
    return layout


def write_config(root, text: str) -> str:
    """A --config file of `text` under `root`; returns its path."""
    path = root / "config.yaml"
    path.write_text(text)
    return str(path)


def collect(
    site,
    place: str,
    minutes: float,
    config: str | None = None,
    driver: str = "teleop",
    seed: int = 0,
) -> None:
    """Record episodes into `site` with `ving collect` (in process)."""
    from agent.cli import main

    argv = [
        "collect",
        "--site",
        str(site),
        "--place",
        place,
        "--seed",
        str(seed),
        "--minutes",
        str(minutes),
        "--driver",
        driver,
        "--quiet",
    ]
    if config:
        argv += ["--config", config]
    assert main(argv) == 0


# goal photos that must be refused, with words the one-line error must contain
BAD_IMAGES = [
    (None, "no such file"),
    (b"not an image at all", "not a readable image"),
    ("tiny", "too small"),
    ("blank", "blank"),
]


def write_bad_image(path, content):
    """Write one of BAD_IMAGES' contents to `path` (None: write nothing)."""
    import cv2
    import numpy as np

    if isinstance(content, bytes):
        path.write_bytes(content)
    elif content == "tiny":
        cv2.imwrite(str(path), np.random.default_rng(0).integers(0, 255, (10, 12, 3), np.uint8))
    elif content == "blank":
        cv2.imwrite(str(path), np.full((240, 320, 3), 90, np.uint8))
    return path
