"""The `ving` command's configuration: every component's section of configs/ving.yaml.

`--config FILE` merges a YAML file of the same shape on top of the defaults; a key no
component knows is refused with its dotted path (exit status 2).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import configs
from memory.episodes import MemoryConfig
from sim.config import SimConfig


@dataclass
class CollectConfig:
    episode_minutes: float  # longest episode; longer collections are split into several
    route_min: float  # m, shortest route the scripted teleoperator drives
    route_max: float  # m, longest


@dataclass
class VingConfig:
    sim: SimConfig
    place: dict[str, float]  # overrides of the sim place generator (configs/places/<place>.yaml)
    memory: MemoryConfig
    collect: CollectConfig


def load_config(path: str | Path | None = None, overrides: dict | None = None) -> VingConfig:
    data = configs.defaults()
    where = "config"
    if path is not None:
        data = configs.merge(data, configs.read_yaml(path))
        where = f"config {path}"
    if overrides:
        data = configs.merge(data, overrides)
    return configs.decode(VingConfig, data, where)
