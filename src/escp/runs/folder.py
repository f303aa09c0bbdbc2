"""The owner of a run folder while `escp train` writes into it: every write of the folder's
files (escp/records/files.py's formats) goes through one `RunFolder`, in the order a run's life
takes.

    folder = RunFolder(run_dir, config, resume)   # checks the request; writes nothing
    with folder:                                  # the lock, checked again, temporaries gone
        state = folder.saved_state()              # a resume's checkpoint (None: from step 0)
        folder.open(seat)                         # config.json, metrics, status fresh/running
        folder.log(step, values)                  # metrics rows
        folder.checkpoint()                       # checkpoint.pt, status running
        folder.finish(results, ...)               # eval.json, the final row, status finished
    # an exception out of the block after `open`: status interrupted (a signal) or failed

A refusal before `open` (a resume whose checkpoint does not fit, another writer) leaves the
folder as it was: nothing is written before every check has passed.
"""

from __future__ import annotations

import contextlib
import time
from pathlib import Path
from typing import Any, Protocol

from escp.core.config import Config
from escp.records import files
from escp.records.safety import Interrupted, RunLock, remove_temporaries
from escp.runs import stored


class Seat(Protocol):
    """What a folder reads of the run it records (training/loop.py's Checkpointed)."""

    step: int

    def checkpoint_state(self) -> dict[str, Any]: ...


class RunFolder:
    """One run folder, from the check of a request to its last status (module docstring)."""

    def __init__(self, run_dir: str | Path, config: Config, resume: bool):
        self.run_dir, self.config, self.resume = Path(run_dir), config, resume
        self.saved_step: int | None = None  # the step of the checkpoint on disk, once known
        self._lock = RunLock(self.run_dir, "escp train")
        self._seat: Seat | None = None
        self._logger: files.MetricsLogger | None = None
        self._earlier_seconds = 0.0
        self._opened_at = 0.0
        self.check()  # before anything is written

    def check(self) -> None:
        """The folder against the request (stored.check_run_dir): RunError if it cannot
        be used as asked."""
        stored.check_run_dir(self.run_dir, self.config, self.resume)

    def __enter__(self) -> RunFolder:
        self._lock.__enter__()
        try:
            self.check()  # again: no other process writes now
            remove_temporaries(self.run_dir)  # of a write that a kill cut off
        except BaseException:
            self._lock.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None, _) -> None:
        try:
            if error is not None and self._seat is not None:
                self._record_ending(error)
        finally:
            if self._logger is not None:
                with contextlib.suppress(OSError):
                    self._logger.close()
                self._logger = None
            self._lock.__exit__(kind, error, _)

    def has_checkpoint(self) -> bool:
        """Whether this request continues from a checkpoint (a resume of a run that has one)."""
        return self.resume and files.has_checkpoint(self.run_dir)

    def saved_state(self) -> dict[str, Any] | None:
        """The checkpoint a resume continues from, checked to belong to this run; None where
        the run starts at step 0."""
        if not self.has_checkpoint():
            return None
        state = files.load_checkpoint(self.run_dir)
        stored.check_checkpoint_config(self.run_dir, state, self.config)
        self.saved_step = state["step"]
        return state

    def open(self, seat: Seat) -> None:
        """Start recording `seat` (restored where it resumes): config.json (only once its
        checkpoint fits), the metrics logger (a resume drops the rows past its checkpoint),
        and the status."""
        self._seat = seat
        files.write_config(self.run_dir, self.config)
        self._logger = files.MetricsLogger(
            self.run_dir,
            resume_step=seat.step if self.resume else None,
            tracker=files.tracker(self.run_dir, self.config),
        )
        # the earlier processes' training time (their rows past the checkpoint are gone now)
        self._earlier_seconds = files.training_seconds(self.run_dir) or 0.0
        state = "running" if self.saved_step is not None else "fresh"
        files.write_status(self.run_dir, state, seat.step)
        self._opened_at = time.time()

    def log(self, step: int, values: dict[str, float]) -> None:
        self._opened()[1].log(step, values)

    def checkpoint(self) -> None:
        """checkpoint.pt of the seat as it stands, and the status that names its step."""
        seat = self._opened()[0]
        files.save_checkpoint(self.run_dir, seat.checkpoint_state())
        self.saved_step = seat.step
        files.write_status(self.run_dir, "running", seat.step)

    def checkpoint_unless_saved(self) -> None:
        """A checkpoint of the current step unless it is on disk (nothing before the first)."""
        seat = self._opened()[0]
        if self.saved_step != seat.step and seat.step > 0:
            self.checkpoint()

    def finish(self, results: dict, updates: int, stopped_by: str | None = None) -> None:
        """The run's final record: eval.json, the final evaluation's row (CSV, TensorBoard and
        its hparams), and the status `finished` with the training time of all its processes."""
        seat, logger = self._opened()
        total = round(self._earlier_seconds + time.time() - self._opened_at, 1)
        files.write_eval(self.run_dir, seat.step, results, wall_seconds=total, updates=updates)
        final = files.eval_scalars(results)
        logger.log(seat.step, final)
        logger.hparams(self.config, final)
        logger.close()
        self._logger = None
        early = {"stopped_by": stopped_by} if stopped_by else {}
        files.write_status(self.run_dir, "finished", seat.step, wall_seconds=total, **early)
        self._seat = None  # recorded: nothing is left for __exit__ to say

    def _record_ending(self, error: BaseException) -> None:
        remove_temporaries(self.run_dir)  # a write that it cut off
        seat = self._seat
        if isinstance(error, KeyboardInterrupt):  # a signal (Interrupted), or Ray's cancel
            name = error.name if isinstance(error, Interrupted) else "SIGINT"
            files.write_status(self.run_dir, "interrupted", self.saved_step or 0, signal=name)
            return
        with contextlib.suppress(OSError):  # on a full disk even the status may not fit
            files.write_status(self.run_dir, "failed", seat.step, error=_one_line(error))

    def _opened(self) -> tuple[Seat, files.MetricsLogger]:
        if self._seat is None or self._logger is None:
            raise RuntimeError(f"{self.run_dir} is not open for recording: call open(seat)")
        return self._seat, self._logger


def _one_line(error: BaseException) -> str:
    text = str(error).strip().splitlines()
    return f"{type(error).__name__}: {text[0]}" if text else repr(error)
