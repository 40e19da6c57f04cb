"""The agent's own configuration sections (the whole config is put together in configs.schema)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class CollectConfig:
    episode_minutes: float  # longest episode; longer collections are split into several
    route_min: float  # m, shortest route the scripted teleoperator drives
    route_max: float  # m, longest
