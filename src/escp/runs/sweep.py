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
import pickle
import signal
import threading
import time
import traceback
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from multiprocessing import get_context, resource_tracker
from multiprocessing.connection import wait
from pathlib import Path
from types import FrameType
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
STOP_SIGNALS = {signal.SIGINT, signal.SIGTERM}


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
NOT_STARTED = {"outcome": "not started", "detail": "the sweep was stopped"}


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
        states = [_state(d, c) for d, c in zip(run_dirs, configs, strict=True)]
    except Exception as error:
        record([_failed(name, error, started) for name in names])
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
        return [_failed(n, error, started) for n in names]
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
    """Each pack in a process of its own, up to `workers` at a time: no process waits idle
    between packs for a signal to find, and one that dies (the out-of-memory killer) loses only
    the outcomes it had not sent yet; the sweep goes on."""
    queued, outcomes, packs = list(tasks), [], _PackProcesses()

    def record(new: list[dict]) -> None:
        for outcome in new:
            outcomes.append(outcome)
            report(outcome)

    def pass_on(signum: int) -> None:
        # In the signal handler. Each running run checkpoints on SIGTERM; a process between or
        # before its runs finds the mark and starts none; no process starts after this.
        _mark_stopping(tasks)
        packs.signal_all()

    stop.on_first = pass_on
    # A second signal: each run stops at once, keeping its last checkpoint; the sweep still
    # gathers every outcome and writes sweep.json.
    stop.on_again = lambda signum: packs.signal_all()
    while queued or packs.running:
        while queued and len(packs.running) < workers and stop.signum is None:
            record(packs.start(queued.pop(0)))
        if not packs.running:  # stopped before the rest could start
            break
        record(packs.wait_any(stop))
    record([{"name": name, **NOT_STARTED} for task in queued for name in task[0]])
    return outcomes


@dataclass
class _Pack:
    process: Any  # multiprocessing's Process
    names: list[str]
    told: set[str]  # the runs whose outcome it has sent


class _PackProcesses:
    """The running packs of a local sweep, a process each (spawn: a fresh interpreter, no torch
    state forked mid-use and nothing left from an earlier run), and the outcomes they send."""

    def __init__(self) -> None:
        self.spawn = get_context("spawn")
        self.running: dict[Any, _Pack] = {}  # the end it sends on -> the pack

    def start(self, task: Task) -> list[dict]:
        """Start a pack's process; the outcomes of its runs if it cannot start."""
        answer, send = self.spawn.Pipe(duplex=False)
        process = self.spawn.Process(target=_pack_process, args=(task, send, os.getpid()))
        # Signals wait until the process is in the table (pass_on reaches it), and, in the
        # process, until its own handlers are set: its start-up imports take seconds. The
        # resource tracker is started first: starting it unblocks them.
        resource_tracker.ensure_running()
        previous = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
        try:
            process.start()
            self.running[answer] = _Pack(process, task[0], set())
        except OSError as error:  # no memory or no process left for it
            answer.close()
            return [_failed(name, error, time.time()) for name in task[0]]
        finally:
            send.close()  # the process holds the other copy: its end closes the pipe
            signal.pthread_sigmask(signal.SIG_SETMASK, previous)  # pending handlers run here
        return []

    def signal_all(self) -> None:
        for pack in list(self.running.values()):
            pack.process.terminate()  # SIGTERM, unless it has been reaped already

    def wait_any(self, stop: StopOnSignal) -> list[dict]:
        """The outcomes that come next (blocks until one comes or a process ends)."""
        outcomes = []
        for answer in wait(list(self.running)):
            pack = self.running[answer]
            try:
                outcome = answer.recv()
            except (EOFError, OSError, pickle.UnpicklingError):  # it has ended
                del self.running[answer]
                answer.close()
                pack.process.join()
                code = pack.process.exitcode
                outcomes += [_died(n, code, stop.signum) for n in pack.names if n not in pack.told]
                continue
            pack.told.add(outcome["name"])
            outcomes.append(outcome)
        return outcomes


def _pack_process(task: Task, answer, sweep_pid: int) -> None:
    """A sweep's process for one pack, sending each run's outcome on `answer` as it is known.
    Ctrl-C in a terminal reaches every process of the group: the sweep alone takes it and
    passes SIGTERM on, so each run is asked once. Outside a run's own handler SIGTERM stops the
    pack where it lands: a run being set up is interrupted, and no other starts (the sweep has
    marked the folder); a process whose sweep is gone (killed outright) ends on it."""

    def outside_a_run(signum: int, frame: FrameType | None) -> None:
        if os.getppid() != sweep_pid:
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)
        raise Interrupted(signum)  # a run being set up records it as interrupted

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, outside_a_run)
    told: set[str] = set()

    def tell(outcome: dict[str, Any]) -> None:
        previous = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)  # a whole message
        try:
            answer.send(outcome)
            told.add(outcome["name"])
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, previous)

    try:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)  # blocked by the sweep at start
        run_pack(*task, tell=tell)
    except BaseException as error:  # outside every run's own handling
        stopped = isinstance(error, KeyboardInterrupt)  # the sweep's stop: not started
        with contextlib.suppress(OSError):  # the sweep is gone: nobody to tell
            for name in (n for n in task[0] if n not in told):
                failed = _failed(name, error, time.time())
                tell({"name": name, **NOT_STARTED} if stopped else failed)
    finally:
        answer.close()


def _died(name: str, exitcode: int | None, signalled: int | None) -> dict[str, Any]:
    """The outcome of a run whose process ended without sending it."""
    if signalled is not None and exitcode == -signal.SIGTERM:
        return {"name": name, "outcome": "interrupted", "signal": "SIGTERM"}
    if exitcode is not None and exitcode < 0:
        try:
            how = f"killed by {signal.Signals(-exitcode).name}"
        except ValueError:  # a real-time signal
            how = f"killed by signal {-exitcode}"
        if exitcode == -signal.SIGKILL:
            how += " (the out-of-memory killer sends it)"
    else:
        how = f"exit code {exitcode}"
    return _worker_died(name, how)


def _mark_stopping(tasks: list[Task]) -> None:
    """A run that a worker takes up from now on returns at once (run_pack reads the mark)."""
    if tasks:
        with contextlib.suppress(OSError):
            (Path(tasks[0][2]) / STOP_MARK).touch()


def _crashed(name: str, error: BaseException) -> dict[str, Any]:
    return _worker_died(name, repr(error))


def _worker_died(name: str, how: str) -> dict[str, Any]:
    return {"name": name, "outcome": "failed", "error": f"worker died: {how}"}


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
