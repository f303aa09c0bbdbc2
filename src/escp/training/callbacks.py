"""What happens around the training loop's units of work, as hooks on its events: the loop's own
(the train/ rows, the progress bar, the periodic evaluations and checkpoints) and a user's,
passed as `escp.train(config, run_dir, callbacks=[...])` (Stable-Baselines3's callbacks,
Tianshou's test_fn and stop_fn).

A hook sees the loop (loop.py's TrainingLoop): `loop.step`, `loop.config`, `loop.seats` (the
runs it writes: one, or packed seeds, each with `run_dir`, `config`, `step`). `on_step` and
`on_evaluation` may return True to end training early: the runs then checkpoint, are evaluated
over every test task as at their budget, and finish at that step (status.json says which
callback stopped them; `escp train --resume` with the same budget would train on).
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

from tqdm import tqdm

from escp.records import files

if TYPE_CHECKING:
    from escp.training.loop import TrainingLoop


class Callback:
    """Hooks on the training loop's events; each does nothing unless overridden."""

    def on_start(self, loop: TrainingLoop) -> None:
        """Before the first unit of work of this process (a resumed run starts at its step)."""

    def on_step(self, loop: TrainingLoop, before: int, rows: list[dict | None]) -> bool | None:
        """After each unit of work (an env step and its updates, or a meta-iteration), which
        took the loop from step `before` to `loop.step`; `rows`, per seat, the train/ values it
        gave (None where it gave none). True ends training."""

    def on_evaluation(self, loop: TrainingLoop, results: list[dict]) -> bool | None:
        """After each evaluation during training (every `eval_every` steps, over `eval_envs`
        envs a setting), with each seat's results (eval.json's form). True ends training."""

    def on_checkpoint(self, loop: TrainingLoop) -> None:
        """After the runs checkpointed during training."""

    def on_end(self, loop: TrainingLoop, results: list[dict]) -> None:
        """After the final evaluation, with each seat's results (before eval.json is written),
        or with [] where training stopped by a signal or an error."""


class Progress(Callback):
    """The progress bar (its line ends before any message that follows)."""

    def __init__(self, enabled: bool):
        self.enabled, self.bar = enabled, None

    def on_start(self, loop):
        total = loop.config.total_steps
        self.bar = tqdm(
            total=total,
            initial=min(loop.step, total),
            unit="step",
            dynamic_ncols=True,
            disable=not self.enabled,
            smoothing=0.05,
        )

    def on_step(self, loop, before, rows):
        if rows[0] is not None:
            self.bar.set_postfix(ret=f"{rows[0]['train/episode_return']:.1f}", refresh=False)
        total = loop.config.total_steps
        self.bar.update(min(loop.step, total) - min(before, total))

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


class Logging(Callback):
    """Each seat's train/ rows, with the loop's speed, into its run folder's metrics."""

    def on_start(self, loop):
        self.started, self.start_step = time.time(), loop.step

    def on_step(self, loop, before, rows):
        rate = (loop.step - self.start_step) / max(time.time() - self.started, 1e-9)
        timing = {"time/steps_per_second": rate, "time/updates": loop.learner.updates}
        for seat, row, folder in zip(loop.seats, rows, loop.folders, strict=True):
            if row is not None:
                folder.log(seat.step, {**row, **timing})


class Evaluation(Callback):
    """An evaluation of every seat when a multiple of `eval_every` is crossed (not at the
    budget: the final evaluation is the loop's), logged as eval/ rows, then told to every hook
    (`on_evaluation`)."""

    def on_step(self, loop, before, rows):
        cfg = loop.config
        if _crossed(before, loop.step, cfg.eval_every) and loop.step < cfg.total_steps:
            results = [seat.evaluate(cfg.eval_envs) for seat in loop.seats]
            for seat, result, folder in zip(loop.seats, results, loop.folders, strict=True):
                folder.log(seat.step, files.eval_scalars(result))
            return loop.evaluated(results)
        return None


class Checkpointing(Callback):
    """A checkpoint of every seat (and its status) once `checkpoint_every` steps have passed,
    at the first point after it where the loop resumes exactly (`ready_to_checkpoint`)."""

    def on_start(self, loop):
        self.next = _next_multiple(loop.step, loop.config.checkpoint_every)

    def on_step(self, loop, before, rows):
        if self.next is None or loop.step < self.next:
            return
        if not loop.ready_to_checkpoint(loop.step - self.next):
            return
        loop.checkpoint()
        self.next = _next_multiple(loop.step, loop.config.checkpoint_every)
        loop.checkpointed()


def _next_multiple(step: int, every: int) -> int | None:
    """The first multiple of `every` after `step` (None: `every` is 0, never)."""
    return (step // every + 1) * every if every else None


def _crossed(before: int, after: int, every: int) -> bool:
    """Whether a multiple of `every` (0: never) lies in (before, after]."""
    return bool(every) and after // every > before // every
