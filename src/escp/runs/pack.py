"""One pack of a sweep, trained in the process that calls `run_pack`: runs that differ only by
their seed, packed when they can be (escp/training/seed_group.py), else one by one; each run's
outcome as soon as it is known. Its arguments are plain data, so that any executor
(executors.py) can ship them.
"""

from __future__ import annotations

import json
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from escp.algos import stored_config
from escp.core.config import Config
from escp.errors import ConfigError
from escp.records import files
from escp.records.safety import Interrupted, RunInUse
from escp.runs import stored

STOP_MARK = ".stopping"  # in the sweep's folder while a signalled sweep winds down


Task = tuple[list[str], list[dict], str]  # run_pack's arguments: names, configs, the sweep's folder
SKIPPED = {"outcome": "skipped", "detail": "already finished"}
NOT_STARTED = {"outcome": "not started", "detail": "the sweep was stopped"}


def run_state(run_dir: Path, config: Config) -> str:
    """finished (with this configuration, to at least its total_steps), resumable (a checkpoint
    to continue from; a run of other settings fails there, naming them), or fresh."""
    status = run_dir / "status.json"
    if status.is_file() and (run_dir / "eval.json").is_file():
        try:
            finished = json.loads(status.read_text(encoding="utf-8")).get("state") == "finished"
            previous = stored.read_config(run_dir)
            same = not stored.unresumable_changes(previous, config)
            if finished and same and previous.total_steps >= config.total_steps:
                return "finished"
        except (json.JSONDecodeError, UnicodeDecodeError, ConfigError):
            pass
    if files.is_run(run_dir) and files.has_checkpoint(run_dir):
        return "resumable"
    return "fresh"


def run_pack(
    names: list[str],
    configs_data: list[dict[str, Any]],
    out: str,
    tell: Callable[[dict[str, Any]], None] = lambda outcome: None,
) -> list[dict]:
    """Train runs that differ only by seed together, packed in this process (one run: alone);
    each run's outcome, never raising. Arguments are plain data so that any executor can ship
    them. A finished run is skipped; the rest train together when they can (all fresh, or all
    resumable), else each alone. Each outcome is also passed to `tell` as soon as it is known:
    a local sweep's process sends it on at once, so that its death later loses none."""
    outcomes: dict[str, dict[str, Any]] = {}

    def record(new: list[dict[str, Any]]) -> None:
        for outcome in new:
            outcomes[outcome["name"]] = outcome
            tell(outcome)

    started = time.time()
    try:
        configs = [stored_config(data) for data in configs_data]
        run_dirs = [Path(out) / name for name in names]
        states = [run_state(d, c) for d, c in zip(run_dirs, configs, strict=True)]
    except Exception as error:
        record([failed_outcome(name, error, started) for name in names])
        return [outcomes[name] for name in names]
    record([{"name": n, **SKIPPED} for n, s in zip(names, states, strict=True) if s == "finished"])
    for group in _groups(run_dirs, states):
        if (Path(out) / STOP_MARK).exists():  # the sweep was stopped: no run starts now
            break
        done = _train_group(
            [names[i] for i in group],
            [configs[i] for i in group],
            [run_dirs[i] for i in group],
            [states[i] for i in group],
            started,
        )
        record(done)
        if any(outcome["outcome"] == "interrupted" for outcome in done):
            break  # the rest of the pack waits for the next sweep
    record([{"name": name, **NOT_STARTED} for name in names if name not in outcomes])
    return [outcomes[name] for name in names]


def _groups(run_dirs: list[Path], states: list[str]) -> list[list[int]]:
    """The runs left to train, as groups that train together: all of them where they are all
    fresh, or all with checkpoints of one step (a pack continues in lockstep), and none failed
    before (a divergence or a failed write: those go on seed by seed); else one by one."""
    left = [i for i, state in enumerate(states) if state != "finished"]
    starts = {_start(run_dirs[i], states[i]) for i in left}
    together = len(left) > 1 and len(starts) == 1 and None not in starts
    return [left] if together else [[i] for i in left]


def _train_group(
    names: list[str], configs: list[Config], run_dirs: list[Path], states: list[str], started: float
) -> list[dict[str, Any]]:
    """Train one group (one run, or seeds packed in this process); each run's outcome."""
    from escp.runs.train import train

    try:
        # A run killed before its first checkpoint starts over, as `escp train --resume` does.
        resume = any(files.is_run(d) for d in run_dirs)  # together: all or none
        if len(names) == 1:
            train(configs[0], run_dirs[0], resume=resume, progress=False)
        else:
            seeds = tuple(config.seed for config in configs)
            train(configs[0], run_dirs[0].parent, resume, False, seeds, run_dirs)
    except RunInUse as error:  # another process trains it: leave it to that one
        return [{"name": n, "outcome": "in use", "detail": str(error)} for n in names]
    except KeyboardInterrupt as stop:  # a signal, or Ray's cancel: the next sweep resumes it
        signal_name = stop.name if isinstance(stop, Interrupted) else "SIGINT"
        return [{"name": n, "outcome": "interrupted", "signal": signal_name} for n in names]
    except Exception as error:  # isolate it: the sweep goes on
        return [failed_outcome(n, error, started) for n in names]
    wall = round(time.time() - started, 1)
    return [
        {"name": n, "outcome": "resumed" if s == "resumable" else "trained", "wall_seconds": wall}
        for n, s in zip(names, states, strict=True)
    ]


def _start(run_dir: Path, state: str) -> tuple[str, bool, int] | None:
    """Where a run would start: (its state, whether its folder is a run, its checkpoint's step);
    None where it failed before or its checkpoint cannot be read."""
    try:
        status = json.loads((run_dir / "status.json").read_text(encoding="utf-8"))
        if status.get("state") == "failed":
            return None
    except (OSError, ValueError, AttributeError):
        pass  # no status yet
    if state != "resumable":
        return state, files.is_run(run_dir), 0
    path = run_dir / "checkpoint.pt"
    try:  # mmap: its step alone, not its replay
        saved = torch.load(path, map_location="cpu", weights_only=True, mmap=True)
        return state, True, int(saved["step"])
    except Exception:  # damaged: its own run reports it
        return None


def failed_outcome(name: str, error: BaseException, started: float) -> dict[str, Any]:
    return {
        "name": name,
        "outcome": "failed",
        "error": f"{type(error).__name__}: {error}",
        "traceback": traceback.format_exc(limit=8),
        "wall_seconds": round(time.time() - started, 1),
    }
