"""A run folder's configuration, read back and checked: config.json (or a checkpoint's copy)
in today's names with its algorithm known to the registry (algos.upgrades_config), against what a
command asks for (a resume, a checkpoint copied from another run).

It sits above the registry because reading a stored configuration needs it; the folder's files
themselves (escp.records.files) sit below, for the trainers to write.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from escp.algos import stored_config
from escp.core.config import Config
from escp.core.config_io import diff
from escp.errors import ConfigError
from escp.records.files import PROVENANCE_KEYS, RunError, is_run
from escp.records.safety import LOCK_NAME


def read_config(run_dir: Path) -> Config:
    """The configuration a run was started with."""
    path = Path(run_dir) / "config.json"
    if not Path(run_dir).exists():
        raise RunError(f"{run_dir} does not exist: give a run folder (escp train's --out)")
    if not path.is_file():
        raise RunError(f"{run_dir} is not an escp run (no config.json){_what_it_is(run_dir)}")
    return read_config_file(path)


def _what_it_is(path: Path) -> str:
    """A hint for a path that is not a run folder: an exported policy, or a folder of runs."""
    path = Path(path)
    if path.is_file():
        return "; it is a file: an exported policy (escp export) loads with escp.load_policy(PATH)"
    runs = sorted(p.parent.name for p in path.glob("*/config.json")) if path.is_dir() else []
    if runs:  # packed seeds' parent (seed-S) or a sweep's folder
        shown = ", ".join(runs[:4]) + (", ..." if len(runs) > 4 else "")
        return f"; it holds runs: name one of them ({shown})"
    return ""


def damage(run_dir: Path) -> str:
    """What of a run folder's records cannot be read ('' when they all can): its config.json,
    or an eval.json that exists but is not a complete evaluation."""
    run_dir = Path(run_dir)
    try:
        read_config(run_dir)
    except RunError as error:
        return str(error)
    path = run_dir / "eval.json"
    if path.is_file():
        try:
            record = json.loads(path.read_text(encoding="utf-8"))
            if not isinstance(record, dict) or not isinstance(record.get("results"), dict):
                return f"{path} has no results; `escp eval {run_dir}` writes it again"
        except (json.JSONDecodeError, UnicodeDecodeError) as error:
            return f"{path} is damaged ({error}); `escp eval {run_dir}` writes it again"
    return ""


def read_config_file(path: Path) -> Config:
    """The configuration in a run's config.json (its provenance aside), from any path."""
    path = Path(path)
    if not path.is_file():
        raise RunError(f"{path} is not a file")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        if isinstance(data, dict):
            data = {key: value for key, value in data.items() if key not in PROVENANCE_KEYS}
        return stored_config(data)
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise RunError(f"{path} is not valid UTF-8 JSON: {error}") from error
    except ConfigError as error:
        raise RunError(f"{path}: {error}") from error


def check_run_dir(run_dir: Path, config: Config, resume: bool) -> None:
    """Check the folder against the request; writes nothing.

    A new run needs a missing or empty folder; a resumed one needs an escp run whose
    configuration matches (only total_steps and device may change).
    """
    run_dir = Path(run_dir)
    if resume:
        stored = read_config(run_dir)
        changes = unresumable_changes(stored, config)
        if changes:
            raise RunError(
                "--resume with a configuration that differs from the run's:\n  "
                + "\n  ".join(changes)
            )
    elif run_dir.exists() and (
        not run_dir.is_dir() or any(p.name != LOCK_NAME for p in run_dir.iterdir())
    ):
        if is_run(run_dir):
            raise RunError(
                f"{run_dir} already holds an escp run; use --resume {run_dir} to "
                f"continue it or choose another --out"
            )
        raise RunError(
            f"{run_dir} exists and is not an empty folder or an escp run; choose another --out"
        )


# what --resume may change: the budget, and where the run computes and logs
RESUMABLE_CHANGES = ("total_steps:", "device:", "track:", "track_project:")


def unresumable_changes(stored: Config, config: Config) -> list[str]:
    """The differences 'name: a -> b' that --resume does not allow."""
    return [line for line in diff(stored, config) if not line.startswith(RESUMABLE_CHANGES)]


def check_checkpoint_config(run_dir: Path, state: dict[str, Any], config: Config) -> None:
    """Refuse a checkpoint written by a run of another configuration (a file copied from
    another run folder). Checkpoints from before this check carry no configuration."""
    if "config" not in state:
        return
    try:
        stored = stored_config(state["config"])
    except ConfigError as error:
        raise RunError(f"{run_dir}/checkpoint.pt has a damaged configuration: {error}") from error
    changes = unresumable_changes(stored, config)
    if changes:
        raise RunError(
            f"{run_dir}/checkpoint.pt belongs to another run: its configuration differs from "
            f"config.json ({'; '.join(changes)})"
        )
