"""The whole configuration of the `ving` command: every component's section, checked at once.

Each section's dataclass lives with its component; this module only puts them together, so
that a wrong key anywhere in a `--config` file is refused whichever command reads it. It is
imported by the command lines, never by the components themselves.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import configs
from agent.config import (
    CollectConfig,
    EvalConfig,
    MissionConfig,
    NavConfig,
    PracticeConfig,
    RobotsConfig,
)
from learner.config import LearnerConfig, TrainConfig
from memory.episodes import MemoryConfig
from memory.graph import GraphConfig
from models.config import ModelConfig
from sim.config import SimConfig

PROFILES = ("cpu", "paper")  # cpu: configs/cpu.yaml over the paper's defaults in ving.yaml


@dataclass
class VingConfig:
    sim: SimConfig
    # overrides of the sim place generator (configs/places/<place>.yaml), e.g. {size: 20}
    place: dict[str, float | str]
    memory: MemoryConfig
    collect: CollectConfig
    model: ModelConfig
    train: TrainConfig
    graph: GraphConfig
    nav: NavConfig
    eval: EvalConfig
    mission: MissionConfig
    robots: RobotsConfig
    practice: PracticeConfig
    learner: LearnerConfig

    def __post_init__(self):
        cam, tc = self.sim.camera, self.train
        if cam.projection == "fisheye" and (
            tc.camera_projection != "fisheye" or tc.camera_hfov != cam.fisheye_hfov
        ):
            raise ValueError(
                "sim.camera.projection is fisheye: train.camera_projection must be fisheye and "
                f"train.camera_hfov {cam.fisheye_hfov:g} (the lens the compass and P read)"
            )


def load_config(
    path: str | Path | None = None, profile: str = "cpu", overrides: dict | None = None
) -> VingConfig:
    """Defaults (ving.yaml), the profile, then `path`, then `overrides`; validated as a whole."""
    if profile not in PROFILES:
        raise configs.ConfigError(f"unknown profile '{profile}' (one of {', '.join(PROFILES)})")
    data = configs.defaults()
    if profile != "paper":
        data = configs.merge(data, configs.read_yaml(configs.config_dir() / f"{profile}.yaml"))
    where = "config"
    if path is not None:
        data = configs.merge(data, configs.read_yaml(path))
        where = f"config {path}"
    if overrides:
        data = configs.merge(data, overrides)
    return configs.decode(VingConfig, data, where)
