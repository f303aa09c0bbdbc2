"""Configurations as plain data and back: config.json's text, flat dotted names, differences.

`from_dict` is where stored configurations come in (config.json, checkpoints, exported policies,
a sweep's workers): unknown names and ill-typed values raise ConfigError, never a TypeError.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import fields
from typing import Any

from escp.config import SECTIONS, SETTING_TYPES, Config, check_names
from escp.errors import ConfigError


def to_dict(config: Config) -> dict[str, Any]:
    """The configuration as plain JSON-able data."""
    return dataclasses.asdict(config)


def from_dict(data: dict[str, Any]) -> Config:
    """Rebuild a Config from `to_dict` output; unknown or ill-typed keys raise ConfigError."""
    if not isinstance(data, dict):
        raise ConfigError(f"a configuration must be a JSON object, got {type(data).__name__}")
    try:
        sections = {}
        for f in fields(Config):
            if f.name in SECTIONS:
                cls = SECTIONS
                section = data.get(f.name, {})
                if not isinstance(section, dict):
                    raise ConfigError(
                        f"configuration section {f.name!r} must be a JSON object, got "
                        f"{type(section).__name__}"
                    )
                section = dict(section)
                check_names(cls[f.name], section, f.name + ".")
                for setting in fields(cls[f.name]):  # JSON has lists, the config tuples
                    if setting.name in section:
                        kind = SETTING_TYPES[setting.type]
                        section[setting.name] = kind.from_json(section[setting.name])
                sections[f.name] = cls[f.name](**section)
        top = {k: v for k, v in data.items() if k not in sections}
        check_names(Config, top, "")
        return Config(**top, **sections)
    except TypeError as error:
        raise ConfigError(f"invalid configuration: {error}") from error


def diff(a: Config, b: Config) -> list[str]:
    """Lines 'name: a -> b' for every setting that differs."""
    flat_a, flat_b = flatten(to_dict(a)), flatten(to_dict(b))
    return [f"{k}: {flat_a[k]!r} -> {flat_b[k]!r}" for k in flat_a if flat_a[k] != flat_b[k]]


def flatten(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in data.items():
        if isinstance(value, dict):
            out.update(flatten(value, f"{prefix}{key}."))
        else:
            out[prefix + key] = value
    return out


def dumps(config: Config) -> str:
    """config.json text."""
    return json.dumps(to_dict(config), indent=2) + "\n"
