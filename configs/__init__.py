"""How ving's YAML configuration loads. The YAML files beside this module hold the values.

`ving.yaml` has one section per component (`sim`, `memory`, `collect`, ...); each component
owns one dataclass and this module turns a section into it. `draccus` (LeRobot's config
library) checks the mapping against the dataclass, so a wrong or misspelt key is refused with
its dotted path. Nothing here knows any component; every package may use it.
"""

from __future__ import annotations

from pathlib import Path

import draccus
import yaml


class ConfigError(ValueError):
    """A configuration file or mapping that does not match its dataclass."""


def config_dir() -> Path:
    return Path(__file__).resolve().parent


def read_yaml(path: str | Path) -> dict:
    """A YAML mapping from `path`, or ConfigError saying what is wrong and where."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise ConfigError(f"cannot read config {path}: {e.strerror or e}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        line = f" line {mark.line + 1}" if mark else ""
        raise ConfigError(f"{path}{line}: not valid YAML") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of keys, got {type(data).__name__}")
    return data


def merge(base: dict, over: dict) -> dict:
    """Recursive merge: `over` wins; nested mappings merge key by key."""
    out = dict(base)
    for k, v in over.items():
        out[k] = merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def decode(cls, data: dict, where: str):
    """Dataclass `cls` from mapping `data`; ConfigError naming `where` and the bad key."""
    try:
        return draccus.decode(cls, data)
    except Exception as e:  # draccus raises several types, and __post_init__ checks ValueError
        # draccus wraps a __post_init__ error ("Couldn't instantiate ..."): name the cause too
        parts, cause = [], e
        while cause is not None and len(parts) < 4:
            text = " ".join(str(cause).split()).rstrip(".")
            if text and text not in parts:
                parts.append(text)
            cause = cause.__cause__ or cause.__context__
        raise ConfigError(f"{where}: {': '.join(parts)}") from None


def defaults() -> dict:
    """Every section of configs/ving.yaml."""
    return read_yaml(config_dir() / "ving.yaml")


def load(section: str, cls, overrides: dict | None = None, base: dict | None = None):
    """Section `section` of ving.yaml (or of `base`), overrides merged on top, as `cls`."""
    data = (base if base is not None else defaults()).get(section, {})
    return decode(cls, merge(data, overrides or {}), f"config {section}")
