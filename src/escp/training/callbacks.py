"""A user's own code in the training loop: hooks on its events, passed as
`escp.train(config, run_dir, callbacks=[...])` (Stable-Baselines3's callbacks, Tianshou's
test_fn and stop_fn). They run after the loop's own work on each event (its train/ rows, the
progress bar, the evaluations and checkpoints on their schedules: loop.py), in their order.

A hook sees the loop by what `Loop` names: `loop.step`, `loop.config`, `loop.seats` (the runs
it writes: one, or packed seeds, each with `run_dir`, `config`, `step`). `on_step` and
`on_evaluation` may return True to end training early: the runs then checkpoint, are evaluated
over every test task as at their budget, and finish at that step (status.json says which
callback stopped them; `escp train --resume` with the same budget would train on).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Protocol

from escp.core.config import Config


class SeatView(Protocol):
    """One run the loop writes, as a hook reads it (loop.py's Checkpointed)."""

    config: Config
    run_dir: Path
    step: int


class Loop(Protocol):
    """What a hook sees of the training loop (escp.training.loop.TrainingLoop is the one; the
    hooks sit below it and know it by this alone)."""

    @property
    def config(self) -> Config: ...

    @property
    def step(self) -> int: ...

    @property
    def seats(self) -> Sequence[SeatView]: ...


class Callback:
    """Hooks on the training loop's events; each does nothing unless overridden."""

    def on_start(self, loop: Loop) -> None:
        """Before the first unit of work of this process (a resumed run starts at its step)."""

    def on_step(self, loop: Loop, before: int, rows: list[dict | None]) -> bool | None:
        """After each unit of work (an env step and its updates, or a meta-iteration), which
        took the loop from step `before` to `loop.step`; `rows`, per seat, the train/ values it
        gave (None where it gave none). True ends training."""

    def on_evaluation(self, loop: Loop, results: list[dict]) -> bool | None:
        """After each evaluation during training (every `eval_every` steps, over `eval_envs`
        envs a setting), with each seat's results (eval.json's form). True ends training."""

    def on_checkpoint(self, loop: Loop) -> None:
        """After the runs checkpointed during training."""

    def on_end(self, loop: Loop, results: list[dict]) -> None:
        """After the final evaluation, with each seat's results (before eval.json is written),
        or with [] where training stopped by a signal or an error."""
