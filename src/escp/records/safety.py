"""How a run folder survives the ways runs really end: one writer at a time, signals from a
scheduler, and writes that fail.

- `RunLock`: an exclusive `flock` on DIR/.lock for every command that writes into DIR. The
  kernel releases it when the process ends, however it ends (kill -9 included), so a folder
  whose status says "running" while nobody holds its lock is a dead run (`liveness`).
- `StopOnSignal`: SIGINT and SIGTERM (what Slurm, Kubernetes, Ray and `timeout` send) ask the
  run to stop at its next safe point, where it checkpoints; a second signal, or one while
  nothing is left to save, ends it at once (`Interrupted`). Every file is replaced through a
  rename, so ending at once corrupts nothing.
- `WriteFailed`: a write that failed (a full disk, an I/O error, the folder removed), said in
  one line with what it needed.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
import signal
import socket
import threading
import time
from collections.abc import Callable
from pathlib import Path
from types import FrameType
from typing import Any

from escp.errors import ConfigError

LOCK_NAME = ".lock"
REPEAT_WINDOW_S = 1.0  # a signal repeated sooner is the same request (StopOnSignal)
TEMPORARY_SUFFIX = ".tmp"  # what an atomic write leaves behind when it is cut off


class RunInUse(ConfigError):
    """Another process writes into the run folder: the command changes nothing."""


class WriteFailed(RuntimeError):
    """A file of the run could not be written; the message says which, why and what it needs."""


class Interrupted(KeyboardInterrupt):
    """The run was asked to stop by a signal; `exit_code` is the shell's 128 + signal. A
    KeyboardInterrupt, so that no `except Exception` swallows it and code that catches Ctrl-C
    around `escp.train` still does."""

    def __init__(self, signum: int):
        self.signum = signum
        self.name = signal.Signals(signum).name
        self.exit_code = 128 + signum
        super().__init__(self.name)


def _holder(path: Path) -> str:
    try:
        info = json.loads(path.read_text(encoding="utf-8"))
        return f"process {info['pid']} on {info['host']} ({info['command']}, since {info['since']})"
    except (OSError, ValueError, KeyError, TypeError):
        return "another process"


class RunLock:
    """Holds DIR/.lock exclusively for as long as the `with` block runs; the file names the
    holder while it is held and is empty otherwise. Taking it creates the folder if needed; a
    folder this lock created and that holds nothing else at the end (the command failed before
    writing) is removed again."""

    def __init__(self, run_dir: str | Path, command: str):
        self.run_dir, self.command = Path(run_dir), command
        self.path = self.run_dir / LOCK_NAME
        self._fd: int | None = None
        self._created = False

    def __enter__(self) -> RunLock:
        self._created = not self.run_dir.exists()
        try:
            self.run_dir.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as error:
            raise WriteFailed(f"cannot take {self.path}: {error.strerror}") from error
        if not _try_lock(fd):
            holder = _holder(self.path)
            os.close(fd)
            raise RunInUse(
                f"{self.run_dir} is in use by {holder}; one command writes into a run folder at "
                "a time: wait for it to end or stop it"
            )
        info = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "command": self.command,
            "since": time.strftime("%Y-%m-%d %H:%M:%S"),
        }
        with contextlib.suppress(OSError):  # who holds it is for messages only
            os.ftruncate(fd, 0)
            os.write(fd, json.dumps(info).encode())
        self._fd = fd
        return self

    def __exit__(self, *exc: object) -> None:
        if self._fd is None:
            return
        with contextlib.suppress(OSError):  # the folder may be gone: nothing to tidy then
            if self._created and [p.name for p in self.run_dir.iterdir()] == [LOCK_NAME]:
                self.path.unlink()
                self.run_dir.rmdir()
        with contextlib.suppress(OSError):  # who held it is of no use once it is free
            os.ftruncate(self._fd, 0)
        os.close(self._fd)  # closing releases the flock
        self._fd = None


def _try_lock(fd: int, tries: int = 5) -> bool:
    """Take the flock; a few tries apart, since a reader's probe (`lock_is_held`) holds it for
    an instant."""
    for attempt in range(tries):
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return True
        except BlockingIOError:
            if attempt + 1 < tries:
                time.sleep(0.05)
    return False


def lock_holder(run_dir: str | Path) -> dict[str, Any] | None:
    """What DIR's lock file says of the live process that holds it ({} when it says nothing),
    or None when no process holds it (or the folder has no lock file)."""
    path = Path(run_dir) / LOCK_NAME
    try:
        fd = os.open(path, os.O_RDWR)
    except PermissionError:  # another user's folder: a read-only probe works on local disks
        try:
            fd = os.open(path, os.O_RDONLY)
        except OSError:
            return None
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        try:
            info = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            info = {}
        return info if isinstance(info, dict) else {}
    except OSError:  # a file system without flock: nothing can be told
        return None
    finally:
        os.close(fd)  # releases the probe's lock, if it got one
    return None


def lock_is_held(run_dir: str | Path) -> bool:
    """Whether a live process holds DIR's lock (False for a folder without one)."""
    return lock_holder(run_dir) is not None


LIVE_STATES = ("fresh", "running")  # the states a live writer leaves in status.json


def liveness(run_dir: str | Path, status: dict[str, Any]) -> dict[str, Any]:
    """`status` as a reader should take it: a live state that no live process stands behind is
    `dead` (killed without a chance to say so), with the state it claimed. Only the writer's
    own host can tell: elsewhere the state stays as written, with `elsewhere` set."""
    if status.get("state") not in LIVE_STATES:
        return status
    if status.get("host", socket.gethostname()) != socket.gethostname():
        return {**status, "elsewhere": True}
    holder = lock_holder(run_dir)
    if holder is None or holder.get("pid", status.get("pid")) != status.get("pid"):
        return {**status, "state": "dead", "claimed": status.get("state"), "holder": holder}
    return status


def remove_temporaries(run_dir: str | Path) -> list[str]:
    """Delete what cut-off atomic writes left (checkpoint.pt.tmp, ...); their names."""
    removed = []
    for path in Path(run_dir).glob(f"*{TEMPORARY_SUFFIX}"):
        with contextlib.suppress(OSError):
            path.unlink()
            removed.append(path.name)
    return removed


def free_bytes(path: str | Path) -> int | None:
    """Free bytes on the file system of `path` (or of its nearest existing parent)."""
    path = Path(path)
    while not path.exists() and path != path.parent:
        path = path.parent
    try:
        return shutil.disk_usage(path).free
    except OSError:
        return None


def megabytes(size: int | None) -> str:
    return "?" if size is None else f"{size / 1e6:.1f} MB"


class StopOnSignal:
    """While active (in the main thread; elsewhere it does nothing), SIGINT and SIGTERM set
    `signum` and the run stops at its next `check_point`; a second one, or any once `at_once`
    is set (nothing left to save: the final evaluation), raises Interrupted where it lands."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, on_first: Callable[[int], None] | None = None) -> None:
        self.signum: int | None = None
        self.at_once = False
        self.on_first = on_first  # called with the first signal (a sweep passes it on)
        self.on_again: Callable[[int], None] | None = None  # set: called instead of raising
        self._first_at = 0.0
        self._previous: dict[int, Any] = {}

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        # The same signal again within a second is the same request, sent twice (a scheduler
        # signals every process of a job, and a sweep passes the signal on to its workers).
        now = time.monotonic()
        if signum == self.signum and now - self._first_at < REPEAT_WINDOW_S and not self.at_once:
            return
        again = self.signum is not None
        self.signum, self._first_at = signum, now
        if again and self.on_again is not None:  # a sweep: it passes "at once" on, and ends
            self.on_again(signum)
            return
        if again or self.at_once:
            raise Interrupted(signum)
        if self.on_first is not None:
            self.on_first(signum)

    def check_point(self) -> None:
        """Raise Interrupted if a signal came (the caller has saved what it needs)."""
        if self.signum is not None:
            raise Interrupted(self.signum)

    def __enter__(self) -> StopOnSignal:
        if threading.current_thread() is threading.main_thread():
            for signum in self.SIGNALS:
                if signal.getsignal(signum) is signal.SIG_IGN:  # a background job: stay deaf
                    continue
                self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for signum, handler in self._previous.items():
            # None: a handler installed outside Python, which cannot be put back
            signal.signal(signum, signal.SIG_DFL if handler is None else handler)
        self._previous.clear()


@contextlib.contextmanager
def quiet_failed_writes_in_threads():
    """TensorBoard writes from a thread of its own; when a write there fails (a full disk, the
    folder removed), it prints a traceback and raises the same error again at the next call
    from the run, where it becomes the one-line WriteFailed. This keeps the traceback away."""
    previous = threading.excepthook

    def hook(args: threading.ExceptHookArgs) -> None:
        if not isinstance(args.exc_value, OSError):
            previous(args)

    threading.excepthook = hook
    try:
        yield
    finally:
        threading.excepthook = previous
