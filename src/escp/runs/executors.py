"""Where a sweep's packs run (pack.py's `run_pack` each): on this machine, each pack in a process
of its own, or on a Ray cluster; and how a signal to the sweep reaches their runs (each running
run checkpoints and stops; no pack starts after it; a second signal stops them at once).
"""

from __future__ import annotations

import contextlib
import os
import pickle
import signal
import threading
import time
from dataclasses import dataclass
from multiprocessing import get_context, resource_tracker
from multiprocessing.connection import wait
from pathlib import Path
from types import FrameType
from typing import Any

from escp.errors import ConfigError
from escp.records.safety import Interrupted, StopOnSignal
from escp.runs.pack import NOT_STARTED, STOP_MARK, Task, failed_outcome, run_pack

EXECUTORS = ("local", "ray")
STOP_SIGNALS = {signal.SIGINT, signal.SIGTERM}


def run_packs(tasks: list[Task], workers: int, report, stop: StopOnSignal, ray=None) -> list[dict]:
    """Every pack's outcomes, each passed to `report` as it comes: on the Ray cluster that `ray`
    is connected to (connect_ray), else in up to `workers` local processes."""
    if ray is not None:
        return run_on_ray(ray, tasks, report, stop)
    return run_local(tasks, workers, report, stop)


def run_local(tasks: list[Task], workers: int, report, stop: StopOnSignal) -> list[dict]:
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
        mark_stopping(tasks)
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
            return [failed_outcome(name, error, time.time()) for name in task[0]]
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
                failed = failed_outcome(name, error, time.time())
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


def mark_stopping(tasks: list[Task]) -> None:
    """A run that a worker takes up from now on returns at once (run_pack reads the mark)."""
    if tasks:
        with contextlib.suppress(OSError):
            (Path(tasks[0][2]) / STOP_MARK).touch()


def _crashed(name: str, error: BaseException) -> dict[str, Any]:
    return _worker_died(name, repr(error))


def _worker_died(name: str, how: str) -> dict[str, Any]:
    return {"name": name, "outcome": "failed", "error": f"worker died: {how}"}


def connect_ray(address: str):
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


def run_on_ray(ray, tasks: list[Task], report, stop: StopOnSignal):
    remote = ray.remote(num_cpus=1)(_run_pack_on_ray)
    pending = {remote.remote(*task): task[0] for task in tasks}

    stop.on_first = lambda signum: mark_stopping(tasks)  # queued runs return at once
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
