"""Checkpoints: safetensors weights + a JSON card, published by write-then-rename.

    <dir>/model.safetensors   the weights of T and P (and their shared encoder)
    <dir>/checkpoint.json     id, model config, parent, training data summary, metrics,
                              sha256 of the weights

A published checkpoint is never edited. Loading checks the hash and the config and refuses
a damaged or mismatched file with a one-line reason.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import uuid
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path

from safetensors.torch import load_file, save_file

import configs
from models.config import CheckpointError, ModelConfig
from models.networks import ViNGNet

__all__ = [
    "CheckpointError",
    "Checkpoint",
    "load",
    "publish",
    "listing",
    "copy_to",
    "read_card",
    "write",
]

WEIGHTS = "model.safetensors"
CARD = "checkpoint.json"
FORMAT = "ving-checkpoint/1"


@dataclass
class Checkpoint:
    id: str
    path: Path
    config: ModelConfig
    card: dict
    model: ViNGNet | None = None

    @property
    def metrics(self) -> dict:
        return self.card.get("metrics", {})


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write(model: ViNGNet, directory: Path, card: dict) -> dict:
    """Write weights and card into `directory` (which must not be published yet)."""
    directory.mkdir(parents=True, exist_ok=True)
    weights = directory / WEIGHTS
    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    save_file(state, str(weights))
    card = {**card, "format": FORMAT, "config": asdict(model.config), "sha256": _sha256(weights)}
    with open(directory / CARD, "w") as f:
        json.dump(card, f, indent=2, sort_keys=True)
        f.flush()
        os.fsync(f.fileno())
    return card


def publish(model: ViNGNet, root: str | Path, card: dict) -> Checkpoint:
    """Write a new checkpoint under `root/<id>/` atomically (temp dir, then rename)."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    tmp = root / f".tmp-{uuid.uuid4().hex}"
    created = datetime.now(UTC)
    card = write(model, tmp, {**card, "created_at": created.isoformat(timespec="seconds")})
    cid = f"{created:%Y%m%d-%H%M%S}-{card['sha256'][:8]}"
    card["id"] = cid
    with open(tmp / CARD, "w") as f:
        json.dump(card, f, indent=2, sort_keys=True)
        f.flush()
        os.fsync(f.fileno())
    final = root / cid
    os.rename(tmp, final)
    _fsync_dir(root)
    return Checkpoint(cid, final, model.config, card, model)


def copy_to(ckpt: Checkpoint, directory: str | Path) -> Path:
    """Copy a published checkpoint elsewhere (e.g. models/pretrained/), replacing it."""
    directory = Path(directory)
    tmp = directory.with_name(f".{directory.name}.tmp-{uuid.uuid4().hex}")
    shutil.copytree(ckpt.path, tmp)
    if directory.exists():
        shutil.rmtree(directory)
    os.rename(tmp, directory)
    return directory


def read_card(path: str | Path) -> dict:
    path = Path(path)
    card_path = path / CARD
    if not card_path.is_file():
        raise CheckpointError(f"{path} is not a ving checkpoint (no {CARD})")
    try:
        card = json.loads(card_path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise CheckpointError(f"{card_path} is damaged: {e}") from None
    if card.get("format") != FORMAT:
        raise CheckpointError(f"{path} has format {card.get('format')!r}, not {FORMAT}")
    return card


PINHOLE = ("pinhole", 106.0)  # the camera of every checkpoint whose card names none


def lens(card: dict) -> tuple[str, float]:
    """The camera (projection, horizontal field of view) whose images a checkpoint learnt."""
    tc = card.get("train", {})
    return tc.get("camera_projection", PINHOLE[0]), float(tc.get("camera_hfov", PINHOLE[1]))


def camera_of(config) -> tuple[str, float]:
    """The camera a `VingConfig` describes, as `lens` gives a checkpoint's."""
    return config.train.camera_projection, float(config.train.camera_hfov)


def load(
    path: str | Path,
    expect: ModelConfig | None = None,
    with_model: bool = True,
    camera: tuple[str, float] | None = None,
) -> Checkpoint:
    """Load a checkpoint; refuse a damaged file or one made for another model config, or
    (with `camera`, as `lens` gives it) one that learnt another projection's images: a
    fisheye's and a pinhole's views of one place hardly look alike. (Another field of view
    of the same projection is let through: a real robot's camera is never the sim's.)"""
    path = Path(path)
    card = read_card(path)
    if camera is not None and lens(card)[0] != camera[0]:
        (p, h), (wp, wh) = lens(card), camera
        raise CheckpointError(
            f"checkpoint {path.name} learnt a {p} camera of {h:g} deg; the config's is a "
            f"{wp} of {wh:g} deg (train.camera_projection): finetune one for it"
        )
    try:
        config = configs.decode(ModelConfig, card["config"], f"checkpoint {path} config")
    except (configs.ConfigError, KeyError) as e:
        raise CheckpointError(str(e)) from None
    if expect is not None and asdict(expect) != asdict(config):
        diff = [
            f"{k} {v!r} (config wants {asdict(expect)[k]!r})"
            for k, v in asdict(config).items()
            if asdict(expect)[k] != v
        ]
        raise CheckpointError(
            f"checkpoint {path.name} was made for another model config: " + ", ".join(diff)
        )
    weights = path / WEIGHTS
    if not weights.is_file():
        raise CheckpointError(f"checkpoint {path} has no {WEIGHTS}")
    if _sha256(weights) != card.get("sha256"):
        raise CheckpointError(
            f"checkpoint {path} is damaged: {WEIGHTS} does not match its recorded sha256"
        )
    ckpt = Checkpoint(card.get("id", path.name), path, config, card)
    if with_model:
        model = ViNGNet(config)
        try:
            model.load_state_dict(load_file(str(weights)), strict=True)
        except (RuntimeError, OSError) as e:
            raise CheckpointError(
                f"checkpoint {path} does not fit its config: {str(e).splitlines()[0]}"
            ) from None
        model.eval()
        ckpt.model = model
    return ckpt


def listing(root: str | Path) -> list[dict]:
    """Cards of the checkpoints published under `root`, oldest first (damaged ones skipped)."""
    root = Path(root)
    cards = []
    if root.is_dir():
        for d in sorted(root.iterdir()):
            if d.is_dir() and not d.name.startswith("."):
                try:
                    cards.append({**read_card(d), "path": str(d)})
                except CheckpointError:
                    continue
    return sorted(cards, key=lambda c: c.get("created_at", ""))


def pretrained_dir() -> Path:
    return Path(__file__).resolve().parent / "pretrained"
