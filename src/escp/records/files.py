"""Run folders: config.json, metrics (CSV + TensorBoard), atomic checkpoints, status, resume.

A run folder holds:
  config.json      the resolved configuration (the run's only input)
  status.json      "fresh" (config only), "running" (with the step of the last checkpoint and
                   the writer's pid and host), "interrupted" (by a signal, with its name),
                   "failed" (with the error), "finished" (with `wall_seconds`, the training
                   time of all its processes); `read_status` tells a dead
                   "running" apart ("killed" is what versions before "interrupted" wrote)
  .lock            held by the one command that writes into the folder (escp.records.safety)
  metrics.csv      one row per logged value: step, wall time, key, value
  tb/              TensorBoard event files of the same values
  checkpoint.pt    the latest checkpoint, replaced atomically
  eval.json        the final evaluation
"""

from __future__ import annotations

import contextlib
import csv
import importlib.util
import json
import math
import os
import socket
import time
from collections import deque
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import torch

from escp.core.config import Config
from escp.core.config_io import flatten, to_dict
from escp.errors import ConfigError
from escp.records.provenance import provenance
from escp.records.safety import (
    LIVE_STATES,
    TEMPORARY_SUFFIX,
    WriteFailed,
    free_bytes,
    liveness,
    megabytes,
)

CHECKPOINT_FORMAT = 1
METRICS_HEADER = ["step", "time", "key", "value"]


class RunError(ConfigError):
    """A run folder or checkpoint that cannot be used as asked."""


def is_run(path: Path) -> bool:
    return (path / "config.json").is_file()


PROVENANCE_KEYS = ("provenance", "resumed")  # config.json's keys that are not settings


def write_config(run_dir: Path, config: Config) -> None:
    """Create the folder if needed and write config.json: the settings, what started the run
    (`provenance`) and, for each resume, what continued it (`resumed`)."""
    path = Path(run_dir) / "config.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    data = to_dict(config)
    earlier = _stored_provenance(path)
    if earlier.get("provenance") is None:
        data["provenance"] = provenance()
    else:  # a resume: the start's provenance stays, this one joins the list
        data["provenance"] = earlier["provenance"]
        data["resumed"] = [*earlier.get("resumed", []), provenance()]
    atomic_write_text(path, json.dumps(data, indent=2) + "\n")


def _stored_provenance(path: Path) -> dict:
    try:
        stored = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):  # no config.json yet (or one a kill cut short)
        return {}
    return {
        key: stored[key] for key in PROVENANCE_KEYS if isinstance(stored, dict) and key in stored
    }


def atomic_write_text(path: Path, text: str) -> None:
    """Write through a temporary file and a rename: a kill leaves the old file or the new."""
    tmp = path.with_name(path.name + TEMPORARY_SUFFIX)
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    except BaseException:  # a failed write or a signal: the old file stays, the copy goes
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def json_safe(data: Any) -> Any:
    """`data` with every non-finite float replaced by None, so that the JSON is valid (null)."""
    if isinstance(data, dict):
        return {key: json_safe(value) for key, value in data.items()}
    if isinstance(data, (list, tuple)):
        return [json_safe(value) for value in data]
    if isinstance(data, float) and not math.isfinite(data):
        return None
    return data


def write_json(path: Path, data: Any) -> None:
    """Write valid JSON (null for NaN or inf, never a bare NaN) atomically."""
    atomic_write_text(Path(path), json.dumps(json_safe(data), indent=2, allow_nan=False) + "\n")


def eval_record(step: int, results: dict, **about: Any) -> dict[str, Any]:
    """What eval.json holds: the training step of the evaluated networks, what describes the
    evaluation (wall time, period, ...), the evaluating code's provenance and the results."""
    return {"step": step, **about, "provenance": provenance(), "results": results}


def write_eval(run_dir: Path, step: int, results: dict, **about: Any) -> None:
    """A run's eval.json (`eval_record`), written whole."""
    write_json(Path(run_dir) / "eval.json", eval_record(step, results, **about))


def write_status(run_dir: Path, state: str, step: int, **extra: Any) -> None:
    """status.json; a live state (fresh, running) also names the process and its host."""
    data = {"state": state, "step": step, "time": time.time(), **extra}
    if state in LIVE_STATES:
        data.update(pid=os.getpid(), host=socket.gethostname())
    path = Path(run_dir) / "status.json"
    try:
        write_json(path, data)
    except OSError:
        if not path.is_file():
            raise
        # A full disk has no room for a second copy, but the old file's own space is enough for
        # a few hundred bytes. The status is a record, never needed to resume.
        path.write_text(json.dumps(json_safe(data), indent=2) + "\n", encoding="utf-8")


def read_status(run_dir: Path) -> dict[str, Any]:
    """status.json as a reader should take it (safety.liveness: a "running" folder that no
    process holds is "dead"); {"state": "unknown"} when it is missing or unreadable."""
    try:
        status = json.loads((Path(run_dir) / "status.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {"state": "unknown"}
    if not isinstance(status, dict):
        return {"state": "unknown"}
    return liveness(run_dir, status)


def _tensor_bytes(data: Any) -> int:
    if isinstance(data, torch.Tensor):
        return data.numel() * data.element_size()
    if isinstance(data, dict):
        return sum(_tensor_bytes(value) for value in data.values())
    if isinstance(data, (list, tuple)):
        return sum(_tensor_bytes(value) for value in data)
    return 0


def save_checkpoint(run_dir: Path, state: dict[str, Any]) -> None:
    """Write checkpoint.pt atomically: a kill mid-write leaves the previous one intact. A write
    that fails (a full disk: torch reports it as a RuntimeError) removes its temporary file and
    raises WriteFailed with the space it needed."""
    path = Path(run_dir) / "checkpoint.pt"
    tmp = path.with_name("checkpoint.pt" + TEMPORARY_SUFFIX)
    try:
        torch.save({"format": CHECKPOINT_FORMAT, **state}, tmp)
        os.replace(tmp, path)
    except BaseException as error:  # a failed write or a signal: the old checkpoint stays
        with contextlib.suppress(OSError):
            tmp.unlink()
        if not isinstance(error, (OSError, RuntimeError)):
            raise
        lines = str(error).strip().splitlines()
        reason = getattr(error, "strerror", None) or (lines[0] if lines else repr(error))
        raise WriteFailed(
            f"could not write {path}: {reason}; a checkpoint of this run needs about "
            f"{megabytes(_tensor_bytes(state))}, {megabytes(free_bytes(run_dir))} are free there"
        ) from error


def has_checkpoint(run_dir: Path) -> bool:
    """Whether a run got as far as its first checkpoint (else it is fresh: config only)."""
    return (Path(run_dir) / "checkpoint.pt").is_file()


def load_checkpoint(run_dir: Path) -> dict[str, Any]:
    """Read checkpoint.pt onto the CPU with weights_only loading (no arbitrary pickles); RNG
    states must stay CPU tensors, and load_state_dict moves the rest to the model's device."""
    path = Path(run_dir) / "checkpoint.pt"
    if not path.is_file():
        policy = Path(run_dir) / "policy.pt"
        if policy.is_file():  # a saved record (a study's runs/): the policy without the training
            raise RunError(
                f"{run_dir} has no checkpoint, only its exported policy: evaluate that with "
                f"`escp eval {policy}`, load it with escp.load_policy"
            )
        raise RunError(
            f"{run_dir} is a fresh run: it has no checkpoint yet; continue it with "
            f"`escp train --resume {run_dir}`"
        )
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # torch raises many types for corrupt or foreign files
        lines = str(error).strip().splitlines() or [""]
        reason = "a pickle that needs an unsafe loader" if "Weights only" in lines[0] else lines[0]
        raise RunError(
            f"{path} is not a readable escp checkpoint (damaged, truncated or not written by "
            f"escp: {type(error).__name__}: {reason[:160]})"
        ) from error
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise RunError(f"{path} is not an escp checkpoint of format {CHECKPOINT_FORMAT}")
    if not isinstance(state.get("step"), int) or not isinstance(state.get("learner"), dict):
        raise RunError(f"{path} is an escp checkpoint with missing or damaged fields")
    return state


def _row_step(row: list[str]) -> int | None:
    """The step of a metrics row, or None for a row that is not one (cut by a kill, edited)."""
    if len(row) != len(METRICS_HEADER):
        return None
    try:
        return int(row[0])
    except ValueError:
        return None


def metric_rows(path: Path) -> Iterator[tuple[int, float, str, float]]:
    """metrics.csv's rows as (step, seconds, name, value), in order; a row that does not parse
    (cut short by a kill, read while it is written, edited) is skipped."""
    with path.open(newline="", encoding="utf-8", errors="replace") as file:
        for row in csv.reader(file):
            step = _row_step(row)
            if step is not None:
                with contextlib.suppress(ValueError):
                    yield step, float(row[1]), row[2], float(row[3])


def _row_seconds(path: Path) -> Iterator[float]:
    """The seconds column of metrics.csv's rows, in order."""
    return (seconds for _, seconds, _, _ in metric_rows(path))


def _last_seconds(path: Path) -> float:
    return next(iter(deque(_row_seconds(path), maxlen=1)), 0.0)


def training_seconds(run_dir: Path) -> float | None:
    """Wall time spent training the run as it stands, from metrics.csv: its last row's
    seconds, the clock going on across resumes; in runs of older versions, whose clock began at
    0 in each process, the last seconds of every stretch summed (a resume found where the
    clock goes back). What a killed process trained after its last checkpoint is not counted
    (a resume drops those rows); a resume loses at most a logging interval. None without a
    metrics row."""
    path = Path(run_dir) / "metrics.csv"
    if not path.is_file():
        return None
    total, last = 0.0, None
    for now in _row_seconds(path):
        if last is not None and now < last:  # an older version's resumed process
            total += last
        last = now
    return None if last is None else round(total + last, 1)


def finished_training_seconds(run_dir: Path) -> float | None:
    """What a finished run's training took, every process summed (training_seconds; for a run
    without metrics rows, status.json's own figure); None for a run not finished (one resumed
    towards a longer budget is not)."""
    status = read_status(run_dir)
    if status.get("state") != "finished":
        return None
    return training_seconds(run_dir) or status.get("wall_seconds")


def _truncate_csv(path: Path, last_step: int) -> None:
    """Drop the rows a killed run logged after its last checkpoint (they will be logged again),
    and any row that is not a metrics row (a line cut short by the kill)."""
    with path.open(newline="", encoding="utf-8", errors="replace") as file:
        rows = list(csv.reader(file))
    body = [row for row in rows[1:] if (step := _row_step(row)) is not None and step <= last_step]
    kept = [METRICS_HEADER, *body]
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="") as file:
        csv.writer(file).writerows(kept)
    os.replace(tmp, path)


class MetricsLogger:
    """Namespaced scalars ("train/return") to metrics.csv and TensorBoard.

    `resume_step` continues a run from its checkpoint at that step: later rows are dropped
    from the CSV and purged from TensorBoard, so nothing is counted twice, and the clock goes
    on from the last row kept, so the CSV's seconds are the run's training time so far (older
    versions started it at 0 in each process: `training_seconds` reads both).
    """

    def __init__(
        self,
        run_dir: Path,
        tensorboard: bool = True,
        resume_step: int | None = None,
        tracker: Tracker | None = None,
    ):
        self._tracker = tracker
        path = Path(run_dir) / "metrics.csv"
        if resume_step is not None and path.exists():
            _truncate_csv(path, resume_step)
        new = not path.exists()
        earlier = 0.0 if new or resume_step is None else _last_seconds(path)
        self._file = path.open("a", newline="")
        self._csv = csv.writer(self._file)
        if new:
            self._csv.writerow(METRICS_HEADER)
        self._start = time.monotonic() - earlier  # monotonic: a clock set back is no resume
        self._tb = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            purge = None if resume_step is None else resume_step + 1
            self._tb = SummaryWriter(str(Path(run_dir) / "tb"), purge_step=purge)

    def log(self, step: int, values: dict[str, float]) -> None:
        now = round(time.monotonic() - self._start, 3)
        for key, value in values.items():
            self._csv.writerow([step, now, key, f"{value:.6g}"])
            if self._tb is not None:
                self._tb.add_scalar(key, value, step)
        if self._tracker is not None:
            self._tracker.log(step, values)
        self._file.flush()

    def hparams(self, config: Config, final: dict[str, float]) -> None:
        """The run's settings and its final returns as TensorBoard hparams (the HPARAMS tab
        compares runs by them)."""
        if self._tb is None:
            return
        settings = {
            key: value if isinstance(value, (int, float, str, bool)) else str(value)
            for key, value in flatten(to_dict(config)).items()
        }
        returns = {f"hparam/{k}": v for k, v in final.items() if k.endswith("/return_mean")}
        self._tb.add_hparams(settings, returns, run_name=".")

    def close(self) -> None:
        self._file.close()
        if self._tb is not None:
            self._tb.close()
        if self._tracker is not None:
            self._tracker.close()
            self._tracker = None


class Tracker:
    """An experiment tracker beside metrics.csv: Weights & Biases (`--track wandb`). The run's
    W&B id is kept in RUN/wandb-id, so that a resumed run continues the same W&B run."""

    def __init__(self, run_dir: Path, config: Config):
        check_tracker(config)
        import wandb

        id_file = Path(run_dir) / "wandb-id"
        run_id = id_file.read_text().strip() if id_file.is_file() else wandb.util.generate_id()
        atomic_write_text(id_file, run_id + "\n")
        self._run = wandb.init(
            project=config.track_project,
            name=Path(run_dir).name,
            id=run_id,
            resume="allow",
            dir=str(run_dir),
            config=to_dict(config),
        )

    def log(self, step: int, values: dict[str, float]) -> None:
        self._run.log(values, step=step)

    def close(self) -> None:
        self._run.finish()


def check_tracker(config: Config) -> None:
    """ConfigError, before anything is written, when the tracker asked for is not installed."""
    if config.track == "wandb" and importlib.util.find_spec("wandb") is None:
        raise ConfigError('--track wandb needs Weights & Biases: pip install -e ".[track]"')


def tracker(run_dir: Path, config: Config) -> Tracker | None:
    """The experiment tracker `config.track` asks for (None for none)."""
    return Tracker(run_dir, config) if config.track == "wandb" else None


# eval.json's tables by task id: figures for the report, not scalars to log
PER_TASK = ("task_rewards", "reward_by_new_task", "changes_by_new_task")


def eval_scalars(results: dict[str, object], prefix: str = "eval") -> dict[str, float]:
    """The numbers of an evaluation (nested dicts flattened to a/b/c keys; curves and the
    per-task tables left out)."""
    scalars: dict[str, float] = {}
    for key, value in results.items():
        if key in PER_TASK:
            continue
        if isinstance(value, dict):
            scalars.update(eval_scalars(value, f"{prefix}/{key}"))
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            scalars[f"{prefix}/{key}"] = float(value)
    return scalars
