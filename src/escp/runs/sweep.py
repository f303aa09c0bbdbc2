"""`escp sweep`: the grid suites x algorithms x seeds, one run folder each, on local worker
processes (one torch thread each) or on a Ray cluster.

A sweep can be called again over the same folder: finished runs are skipped, killed or failed
ones that left a checkpoint resume from it, and the rest start fresh. One run that raises does
not stop the others; its error is recorded in DIR/sweep.json beside every run's outcome.

With `pack` K, the seeds of each (suite, algo) train K at a time in one worker, their networks
packed (escp/training/seed_group.py); each still has its own folder, and goes on alone where its
pack cannot continue together (its seeds' checkpoints at different steps).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import threading
import time
import traceback
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from multiprocessing import get_context
from multiprocessing.connection import wait
from pathlib import Path
from typing import Any

import torch

from escp.algos import ALGOS, packable, stored_config
from escp.core.config import Config
from escp.core.config_io import to_dict
from escp.errors import ConfigError
from escp.records import files
from escp.records.safety import Interrupted, RunInUse, StopOnSignal
from escp.runs import stored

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
            previous = stored.read_config(run_dir)
            same = not stored.unresumable_changes(previous, config)
            if finished and same and previous.total_steps >= config.total_steps:
                return "finished"
        except (json.JSONDecodeError, UnicodeDecodeError, ConfigError):
            pass
    if files.is_run(run_dir) and files.has_checkpoint(run_dir):
        return "resumable"
    return "fresh"


Task = tuple[list[str], list[dict], str]  # run_pack's arguments: names, configs, the sweep's folder
SKIPPED = {"outcome": "skipped", "detail": "already finished"}


def _all_finished(group: list[SweepRun], out: Path) -> bool:
    """Whether every run of a pack is finished; a folder that cannot be read is left to the
    worker, which records why."""
    try:
        return all(_state(out / run.name, run.config) == "finished" for run in group)
    except Exception:
        return False


def _tasks(planned: list[SweepRun], pack: int, out: Path) -> tuple[list[Task], list[dict]]:
    """The packs to run, as run_pack's arguments, and the outcomes of those already finished:
    no worker is started for them (run_pack would skip them too)."""
    tasks, skipped = [], []
    for group in packs(planned, pack):
        if _all_finished(group, out):
            skipped += [{"name": run.name, **SKIPPED} for run in group]
        else:
            tasks.append(([r.name for r in group], [to_dict(r.config) for r in group], str(out)))
    return tasks, skipped


def run_pack(names: list[str], configs_data: list[dict[str, Any]], out: str) -> list[dict]:
    """Train runs that differ only by seed together, packed in this process (one run: alone);
    each run's outcome, never raising. Arguments are plain data so that any executor can ship
    them. A finished run is skipped; the rest train together when
    they can (all fresh, or all resumable), else each alone."""
    from escp.runs.train import train

    if (Path(out) / STOP_MARK).exists():  # the sweep was stopped before this pack's turn
        return [
            {"name": n, "outcome": "not started", "detail": "the sweep was stopped"} for n in names
        ]
    started = time.time()
    try:
        configs = [stored_config(data) for data in configs_data]
        run_dirs = [Path(out) / name for name in names]
        states = [_state(d, c) for d, c in zip(run_dirs, configs, strict=True)]
    except Exception as error:
        return [_failed(name, error, started) for name in names]
    outcomes = {
        n: {"name": n, **SKIPPED}
        for n, state in zip(names, states, strict=True)
        if state == "finished"
    }
    left = [i for i, state in enumerate(states) if state != "finished"]
    # together: all fresh, or all with checkpoints of one step (a pack continues in lockstep),
    # and none that failed before (a divergence or a failed write: those go on seed by seed)
    starts = {_start(run_dirs[i], states[i]) for i in left}
    together = len(left) > 1 and len(starts) == 1 and None not in starts
    groups = [left] if together else [[i] for i in left]
    for group in groups:
        group_names = [names[i] for i in group]
        try:
            # A run killed before its first checkpoint starts over, as `escp train --resume` does.
            resume = any(files.is_run(run_dirs[i]) for i in group)  # together: all or none
            if len(group) == 1:
                train(configs[group[0]], run_dirs[group[0]], resume=resume, progress=False)
            else:
                seeds = tuple(configs[i].seed for i in group)
                dirs = [run_dirs[i] for i in group]
                train(configs[group[0]], Path(out), resume, False, seeds, dirs)
            for i in group:
                outcome = "resumed" if states[i] == "resumable" else "trained"
                wall = round(time.time() - started, 1)
                outcomes[names[i]] = {"name": names[i], "outcome": outcome, "wall_seconds": wall}
        except RunInUse as error:  # another process trains it: leave it to that one
            outcomes.update(
                {n: {"name": n, "outcome": "in use", "detail": str(error)} for n in group_names}
            )
        except KeyboardInterrupt as stop:  # a signal, or Ray's cancel: the next sweep resumes it
            signal_name = stop.name if isinstance(stop, Interrupted) else "SIGINT"
            outcomes.update(
                {
                    n: {"name": n, "outcome": "interrupted", "signal": signal_name}
                    for n in group_names
                }
            )
            break
        except Exception as error:  # isolate it: the sweep goes on
            outcomes.update({n: _failed(n, error, started) for n in group_names})
    for name in names:  # after a signal, the rest of the pack waits for the next sweep
        outcomes.setdefault(name, {"name": name, "outcome": "not started", "detail": "stopped"})
    return [outcomes[name] for name in names]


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


def _failed(name: str, error: BaseException, started: float) -> dict[str, Any]:
    return {
        "name": name,
        "outcome": "failed",
        "error": f"{type(error).__name__}: {error}",
        "traceback": traceback.format_exc(limit=8),
        "wall_seconds": round(time.time() - started, 1),
    }


def packs(planned: list[SweepRun], size: int) -> list[list[SweepRun]]:
    """The planned runs in groups of up to `size` runs that differ only by their seed, in plan
    order (by each group's first run)."""
    groups: dict[str, list[list[SweepRun]]] = {}
    for run in planned:  # runs alike but for their seed
        alike = json.dumps({**to_dict(run.config), "seed": None}, sort_keys=True)
        chunks = groups.setdefault(alike, [[]])
        if len(chunks[-1]) == size:
            chunks.append([])
        chunks[-1].append(run)
    ordered = [chunk for chunks in groups.values() for chunk in chunks]
    first = {run.name: i for i, run in enumerate(planned)}
    return sorted(ordered, key=lambda chunk: first[chunk[0].name])


def _local(tasks: list[Task], workers: int, report, stop: StopOnSignal) -> list[dict]:
    """Each pack in a process of its own, up to `workers` at a time. No process waits idle
    between packs, so a signal finds each one in its run; a process that dies (the
    out-of-memory killer) fails its own runs only, and the sweep goes on."""
    queued, outcomes, packs = list(tasks), [], _PackProcesses()

    def pass_on(signum: int) -> None:
        # In the signal handler. Each running run checkpoints on SIGTERM; a process started a
        # moment ago finds the mark before its run begins; none starts after this.
        _mark_stopping(tasks)
        packs.signal_all()

    stop.on_first = pass_on
    try:
        while queued or packs.running:
            while queued and len(packs.running) < workers and stop.signum is None:
                packs.start(queued.pop(0))
            if not packs.running:  # stopped before the rest could start
                break
            for outcome in packs.wait_any(stop):
                outcomes.append(outcome)
                report(outcome)
    except BaseException:  # a second signal: each run stops at once (it has checkpointed)
        packs.signal_all()
        packs.join_all()
        raise
    stopped = [
        {"name": name, "outcome": "not started", "detail": "the sweep was stopped"}
        for task in queued
        for name in task[0]
    ]
    for outcome in stopped:
        report(outcome)
    return outcomes + stopped


class _PackProcesses:
    """The running packs of a local sweep, a process each (spawn: a fresh interpreter, no torch
    state forked mid-use and nothing left from an earlier run), and their answers."""

    def __init__(self) -> None:
        self.spawn = get_context("spawn")
        self.running: dict[Any, tuple[Any, Task]] = {}  # the end it answers on -> (it, its pack)

    def start(self, task: Task) -> None:
        answer, send = self.spawn.Pipe(duplex=False)
        process = self.spawn.Process(target=_pack_process, args=(task, send), daemon=False)
        process.start()
        send.close()  # the process holds the other copy: its end closes the pipe
        self.running[answer] = (process, task)

    def signal_all(self) -> None:
        for process, _ in list(self.running.values()):
            with contextlib.suppress(OSError):
                os.kill(process.pid, signal.SIGTERM)

    def wait_any(self, stop: StopOnSignal) -> list[dict]:
        """The outcomes of the packs that end next (at least one)."""
        outcomes = []
        for answer in wait(list(self.running)):
            process, task = self.running.pop(answer)
            try:
                done = answer.recv()
            except EOFError:  # it died before it could answer
                done = None
            answer.close()
            process.join()
            outcomes += done or [_died(name, process.exitcode, stop.signum) for name in task[0]]
        return outcomes

    def join_all(self) -> None:
        for process, _ in self.running.values():
            process.join()


def _pack_process(task: Task, answer) -> None:
    """A sweep's process for one pack: its runs' outcomes sent back on `answer`. Ctrl-C in a
    terminal reaches every process of the group; the sweep alone takes it and passes SIGTERM
    on, so each run is asked once."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    answer.send(run_pack(*task))
    answer.close()


def _died(name: str, exitcode: int | None, signalled: int | None) -> dict[str, Any]:
    """The outcome of a run whose process ended without answering."""
    if signalled is not None and exitcode == -signal.SIGTERM:  # before its run took the signal
        return {"name": name, "outcome": "interrupted", "signal": "SIGTERM"}
    if exitcode is not None and exitcode < 0:
        how = f"killed by {signal.Signals(-exitcode).name}"
        if exitcode == -signal.SIGKILL:
            how += " (the out-of-memory killer sends it)"
    else:
        how = f"exit code {exitcode}"
    return {"name": name, "outcome": "failed", "error": f"worker died: {how}"}


def _mark_stopping(tasks: list[Task]) -> None:
    """A run that a worker takes up from now on returns at once (run_pack reads the mark)."""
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


def _run_pack_on_ray(*task: Any) -> list[dict[str, Any]]:
    """run_pack in a Ray worker, listening to SIGINT: Ray's cancel arrives as SIGINT, which
    Python drops where it is ignored, as in every worker of a cluster started in the background
    (`nohup ray start --head &`); the run would then train on to its end."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.default_int_handler)
    return run_pack(*task)


def _ray(ray, tasks: list[Task], report, stop: StopOnSignal):
    remote = ray.remote(num_cpus=1)(_run_pack_on_ray)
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
            finished = ray.get(done[0])
        except Exception as error:  # the worker or its node died
            finished = [_crashed(name, error) for name in pending[done[0]]]
        del pending[done[0]]
        for outcome in finished:
            outcomes.append(outcome)
            report(outcome)
    return outcomes


def sweep(
    planned: list[SweepRun],
    out: Path,
    *,
    workers: int = 2,
    executor: str = "local",
    address: str | None = None,
    pack: int = 1,
    report: Callable[[dict[str, Any]], None] = lambda outcome: None,
    on_start: Callable[[], None] = lambda: None,
) -> list[dict[str, Any]]:
    """Run every planned run into out/NAME and write out/sweep.json: each run's outcome
    (trained, resumed, skipped, in use by another process, interrupted by a signal, or failed
    with its error), in plan order; `report` hears the skipped ones first, then each as it
    ends. `pack` K: up to K seeds of a (suite, algo) train together
    in one worker (see the module's note). `on_start` is called once every option has been
    checked, before anything is written."""
    if executor not in EXECUTORS:
        raise ConfigError(f"unknown executor {executor!r}; valid: {', '.join(EXECUTORS)}")
    if executor == "ray" and not address:
        raise ConfigError("--executor ray needs --address HOST:PORT of the cluster's head")
    if workers < 1:
        raise ConfigError(f"--workers must be an integer >= 1, got {workers}")
    if pack < 1:
        raise ConfigError(f"--pack must be an integer >= 1, got {pack}")
    if pack > 1:
        refused = [run.config for run in planned if not packable(run.config)]
        if refused:
            raise ConfigError(f"--pack: {ALGOS[refused[0].algo].packing_refusal(refused[0])}")
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out} exists and is not a folder")
    ray = _connect_ray(address) if executor == "ray" else None  # before anything is written
    on_start()
    out.mkdir(parents=True, exist_ok=True)
    (out / STOP_MARK).unlink(missing_ok=True)  # of an earlier sweep that was stopped
    tasks, skipped = _tasks(planned, pack, out)
    for outcome in skipped:
        report(outcome)

    with StopOnSignal() as stop:  # the executors pass a signal on to their runs
        outcomes = _ray(ray, tasks, report, stop) if ray else _local(tasks, workers, report, stop)
    outcomes += skipped
    order = {run.name: i for i, run in enumerate(planned)}
    outcomes.sort(key=lambda outcome: order[outcome["name"]])
    files.write_json(out / "sweep.json", {"runs": outcomes})
    (out / STOP_MARK).unlink(missing_ok=True)
    if stop.signum is not None:
        raise Interrupted(stop.signum)
    return outcomes
