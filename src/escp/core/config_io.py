"""Configurations as plain data and back: config.json's text, flat dotted names, differences.

`from_dict` is where stored configurations come in (config.json, checkpoints, exported policies,
a sweep's workers): unknown names and ill-typed values raise ConfigError, never a TypeError.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import fields
from typing import Any

from escp.core.config import SETTING_TYPES, Config, check_names, is_section, kind_of
from escp.errors import ConfigError


def to_dict(config: Config) -> dict[str, Any]:
    """The configuration as plain JSON-able data."""
    return dataclasses.asdict(config)


def from_dict(data: dict[str, Any], cls: type[Config]) -> Config:
    """Rebuild a config of the settings type `cls` from `to_dict` output; unknown or ill-typed
    keys raise ConfigError (algos.upgrades_config picks the type of a stored one)."""
    if not isinstance(data, dict):
        raise ConfigError(f"a configuration must be a JSON object, got {type(data).__name__}")
    try:
        return _build(cls, data, "")
    except TypeError as error:
        raise ConfigError(f"invalid configuration: {error}") from error


def _build(cls: type, data: dict[str, Any], prefix: str) -> Any:
    check_names(cls, data, prefix)
    values = {}
    for f in fields(cls):
        if f.name not in data:
            continue
        value = data[f.name]
        if not is_section(f):  # JSON has lists, the config tuples
            values[f.name] = SETTING_TYPES[kind_of(f)].from_json(value)
        elif isinstance(value, dict):
            values[f.name] = _build(f.default_factory, value, f"{prefix}{f.name}.")
        else:
            raise ConfigError(
                f"configuration section {prefix + f.name!r} must be a JSON object, got "
                f"{type(value).__name__}"
            )
    return cls(**values)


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
