"""`escp sweep`: the grid suites x algorithms x seeds, one run folder each, on local worker
processes (one torch thread each) or on a Ray cluster.

A sweep can be called again over the same folder: finished runs are skipped, killed or failed
ones that left a checkpoint resume from it, and the rest start fresh. One run that raises does
not stop the others; its error is recorded in DIR/sweep.json beside every run's outcome.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import time
import traceback
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from escp import runs
from escp.config import Config, from_dict, to_dict
from escp.errors import ConfigError
from escp.safety import Interrupted, RunInUse, StopOnSignal

EXECUTORS = ("local", "ray")
STOP_MARK = ".stopping"  # in the sweep's folder while a signalled sweep winds down


@dataclass(frozen=True)
class SweepRun:
    """One run of a sweep: its folder name and configuration."""

    name: str
    config: Config


def plan(
    suites: Iterable[str],
    algos: Iterable[str],
    seeds: Iterable[int],
    make_config: Callable[[str, str, int], Config],
) -> list[SweepRun]:
    """Every (suite, algo, seed), named SUITE-ALGO-SEED; `make_config` builds (and so checks)
    each configuration before anything runs. Seed by seed: every method of the first seed
    runs before the second seed's, so a sweep cut short holds whole comparisons. A repeated
    suite, algo or seed is an error: two processes would train into one folder."""
    for kind, values in (("suite", suites), ("algo", algos), ("seed", seeds)):
        values = list(values)
        repeated = sorted({str(v) for v in values if values.count(v) > 1})
        if repeated:
            raise ConfigError(f"--{kind}s names {', '.join(repeated)} more than once")
    return [
        SweepRun(f"{suite}-{algo}-{seed}", make_config(suite, algo, seed))
        for seed in seeds
        for suite in suites
        for algo in algos
    ]


def _state(run_dir: Path, config: Config) -> str:
    """finished (with this configuration, to at least its total_steps), resumable (a checkpoint
    to continue from; a run of other settings fails there, naming them), or fresh."""
    status = run_dir / "status.json"
    if status.is_file() and (run_dir / "eval.json").is_file():
        try:
            finished = json.loads(status.read_text(encoding="utf-8")).get("state") == "finished"
            stored = runs.read_config(run_dir)
            same = not runs.unresumable_changes(stored, config)
            if finished and same and stored.total_steps >= config.total_steps:
                return "finished"
        except (json.JSONDecodeError, UnicodeDecodeError, ConfigError):
            pass
    if runs.is_run(run_dir) and runs.has_checkpoint(run_dir):
        return "resumable"
    return "fresh"


def run_one(name: str, config_data: dict[str, Any], out: str) -> dict[str, Any]:
    """Train one run to its end in this process; never raises: the outcome says what happened.
    Arguments are plain data so that any executor can ship them."""
    from escp.train import train

    run_dir = Path(out) / name
    started = time.time()
    if (Path(out) / STOP_MARK).exists():  # the sweep was stopped before this run's turn
        return {"name": name, "outcome": "not started", "detail": "the sweep was stopped"}
    try:
        config = from_dict(config_data)
        state = _state(run_dir, config)
        if state == "finished":
            return {"name": name, "outcome": "skipped", "detail": "already finished"}
        # A run killed before its first checkpoint starts over, as `escp train --resume` does.
        train(config, run_dir, resume=runs.is_run(run_dir), progress=False)
        outcome = "resumed" if state == "resumable" else "trained"
        return {"name": name, "outcome": outcome, "wall_seconds": round(time.time() - started, 1)}
    except RunInUse as error:  # another process trains it: leave it to that one
        return {"name": name, "outcome": "in use", "detail": str(error)}
    except KeyboardInterrupt as stop:  # a signal, or Ray's cancel: the next sweep resumes it
        signal_name = stop.name if isinstance(stop, Interrupted) else "SIGINT"
        return {"name": name, "outcome": "interrupted", "signal": signal_name}
    except Exception as error:  # isolate it: the sweep goes on
        return {
            "name": name,
            "outcome": "failed",
            "error": f"{type(error).__name__}: {error}",
            "traceback": traceback.format_exc(limit=8),
            "wall_seconds": round(time.time() - started, 1),
        }


def _local(tasks: list[tuple[str, dict, str]], workers: int, report, stop: StopOnSignal):
    # spawn: a fresh interpreter per worker, no torch state forked mid-use
    spawn = get_context("spawn")
    with ProcessPoolExecutor(workers, spawn, initializer=_deaf_to_ctrl_c) as pool:
        futures = {pool.submit(run_one, *task): task[0] for task in tasks}

        def pass_on(signum: int) -> None:
            # In the signal handler: nothing that takes a lock the interrupted loop may hold.
            # Each running run checkpoints on SIGTERM; the queued ones see the mark and return.
            _mark_stopping(tasks)
            try:
                workers = list(getattr(pool, "_processes", {}).values())
            except RuntimeError:  # the pool changed its table meanwhile: ask again in a moment
                workers = []
            for process in workers:
                with contextlib.suppress(OSError):
                    os.kill(process.pid, signal.SIGTERM)

        stop.on_first = pass_on
        outcomes = []
        for future in as_completed(futures):
            try:
                outcomes.append(future.result())
            except Exception as error:  # the worker died (memory, a signal): record it
                outcomes.append(_crashed(futures[future], error))
            report(outcomes[-1])
        return outcomes


def _deaf_to_ctrl_c() -> None:
    """In each worker: Ctrl-C in a terminal reaches every process of the group; the parent
    alone takes it and passes SIGTERM on, so each run is asked once."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _mark_stopping(tasks: list[tuple[str, dict, str]]) -> None:
    """A run that a worker takes up from now on returns at once (run_one reads the mark)."""
    if tasks:
        with contextlib.suppress(OSError):
            (Path(tasks[0][2]) / STOP_MARK).touch()


def _crashed(name: str, error: BaseException) -> dict[str, Any]:
    return {"name": name, "outcome": "failed", "error": f"worker died: {error!r}"}


def _connect_ray(address: str):
    try:
        import ray
    except ImportError as error:
        raise ConfigError(
            'the ray executor needs Ray: pip install -e ".[ray]" (or use --executor local)'
        ) from error
    try:
        ray.init(address=address, ignore_reinit_error=True, log_to_driver=False)
    except Exception as error:  # Ray raises several types for an unreachable cluster
        raise ConfigError(f"cannot connect to the Ray cluster at {address}: {error}") from error
    return ray


def _ray(ray, tasks: list[tuple[str, dict, str]], report, stop: StopOnSignal):
    remote = ray.remote(num_cpus=1)(run_one)
    pending = {remote.remote(*task): task[0] for task in tasks}

    stop.on_first = lambda signum: _mark_stopping(tasks)  # queued runs return at once
    outcomes, cancelled = [], False
    while pending:
        if stop.signum is not None and not cancelled:
            # Ray raises KeyboardInterrupt in a running task: it stops, keeping its last checkpoint
            for ref in list(pending):
                ray.cancel(ref)
            cancelled = True
        done, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
        if not done:
            continue
        try:
            outcomes.append(ray.get(done[0]))
        except Exception as error:  # the worker or its node died
            outcomes.append(_crashed(pending[done[0]], error))
        del pending[done[0]]
        report(outcomes[-1])
    return outcomes


def sweep(
    planned: list[SweepRun],
    out: Path,
    *,
    workers: int = 2,
    executor: str = "local",
    address: str | None = None,
    report: Callable[[dict[str, Any]], None] = lambda outcome: None,
) -> list[dict[str, Any]]:
    """Run every planned run into out/NAME and write out/sweep.json: each run's outcome
    (trained, resumed, skipped, in use by another process, interrupted by a signal, or failed
    with its error), in plan order."""
    if executor not in EXECUTORS:
        raise ConfigError(f"unknown executor {executor!r}; valid: {', '.join(EXECUTORS)}")
    if executor == "ray" and not address:
        raise ConfigError("--executor ray needs --address HOST:PORT of the cluster's head")
    if workers < 1:
        raise ConfigError(f"--workers must be an integer >= 1, got {workers}")
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out} exists and is not a folder")
    ray = _connect_ray(address) if executor == "ray" else None  # before anything is written
    out.mkdir(parents=True, exist_ok=True)
    (out / STOP_MARK).unlink(missing_ok=True)  # of an earlier sweep that was stopped
    tasks = [(run.name, to_dict(run.config), str(out)) for run in planned]

    with StopOnSignal() as stop:  # the executors pass a signal on to their runs
        outcomes = _ray(ray, tasks, report, stop) if ray else _local(tasks, workers, report, stop)
    order = {run.name: i for i, run in enumerate(planned)}
    outcomes.sort(key=lambda outcome: order[outcome["name"]])
    runs.write_json(out / "sweep.json", {"runs": outcomes})
    (out / STOP_MARK).unlink(missing_ok=True)
    if stop.signum is not None:
        raise Interrupted(stop.signum)
    return outcomes
