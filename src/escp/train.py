"""train(config, run_dir): the one entry point. It checks the run folders, builds the trainer
of the run's registry entry (escp.algos: the replay trainer, escp.replay_trainer, or an entry's
own), holds the folders' locks, resumes from checkpoints, and writes config, metrics, status
and eval.json around the trainer's loop (escp.trainer_base.TrainingLoop).

A run trains one seed, or several packed in one learner (`seeds`: packed_learner.py), each seed
into its own run folder.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import torch

from escp import run_config, runs
from escp.algos import ALGOS, check_algo, make_trainer, uses_bf16
from escp.callbacks import Callback
from escp.config import Config
from escp.evaluate import format_table
from escp.safety import (
    Interrupted,
    RunLock,
    StopOnSignal,
    WriteFailed,
    quiet_failed_writes_in_threads,
    remove_temporaries,
)
from escp.trainer_base import TrainingLoop, seed_runs


def say_precision(config: Config, device: torch.device) -> None:
    """Where `--precision bf16` cannot run as asked, say what the run does instead."""
    if config.precision != "bf16":
        return
    if device.type != "cpu":
        print(
            f"escp: --precision bf16 applies on the CPU; on {device.type} this run trains in fp32",
            file=sys.stderr,
        )
    elif not uses_bf16(config):
        print(
            "escp: this CPU has no bf16 matrix units (AVX512-BF16 or AMX), where bf16 would "
            "be emulated and slower; this run trains in fp32",
            file=sys.stderr,
        )


def say_no_updates(config: Config) -> None:
    """A replay-based run whose budget ends before its first update: said, not trained silently
    (`--total-steps 2000` under the paper preset's 20,000 learning starts)."""
    if ALGOS[config.algo].on_policy or config.learning_starts < config.total_steps:
        return
    print(
        f"escp: learning_starts {config.learning_starts} >= total_steps {config.total_steps}: "
        "this run makes no gradient update (lower --learning-starts, or use --preset quick)",
        file=sys.stderr,
    )


def train(
    config: Config,
    run_dir: str | Path,
    resume: bool = False,
    progress: bool = True,
    seeds: tuple[int, ...] | None = None,
    run_dirs: list[Path] | None = None,
    callbacks: Sequence[Callback] = (),
):
    """Train `config` into `run_dir` (or continue it) and return the final evaluation.

    `callbacks` (escp.callbacks.Callback) hook the user's own code onto the loop's events:
    after each step, each evaluation during training, each checkpoint, and at the end; one
    may end training early (docs/extending.md has an early stop on a target return).

    With `seeds`, the seeds of `config` train together in one process, their networks packed
    (packed_learner.py), each into run_dir/seed-S/ (the folder of a single run: evaluate,
    export or resume it alone; `run_dirs` names them instead); then it returns {seed: final
    evaluation}.

    It holds each folder's lock throughout (safety.RunLock: a second writer is refused); SIGINT
    and SIGTERM checkpoint at the next step and raise safety.Interrupted; a write that fails
    raises safety.WriteFailed, leaving the last good checkpoint as it was."""
    check_algo(config.algo)
    configs, run_dirs = seed_runs(config, Path(run_dir), seeds, run_dirs)
    for seed_config, seed_dir in zip(configs, run_dirs, strict=True):
        run_config.check_run_dir(seed_dir, seed_config, resume)  # before anything is written
    runs.check_tracker(config)
    say_no_updates(config)
    trainer = make_trainer(config, Path(run_dir), progress, seeds, run_dirs)
    with contextlib.ExitStack() as held:
        for seed_dir in run_dirs:
            held.enter_context(RunLock(seed_dir, "escp train"))
        stop = held.enter_context(StopOnSignal())
        held.enter_context(quiet_failed_writes_in_threads())
        for seed_config, seed_dir in zip(configs, run_dirs, strict=True):
            run_config.check_run_dir(seed_dir, seed_config, resume)  # again: no one else writes now
            remove_temporaries(seed_dir)  # of a write that a kill cut off
        continuing = _continuing(run_dirs, resume)
        if continuing:
            states = [runs.load_checkpoint(seed_dir) for seed_dir in run_dirs]
            _check_lockstep(run_dirs, states)
            for seat, state in zip(trainer.seats, states, strict=True):
                run_config.check_checkpoint_config(seat.run_dir, state, seat.config)
                seat.restore(state)
            for seed_config, seed_dir in zip(configs, run_dirs, strict=True):
                say_if_finished(seed_dir, seed_config)
        if ALGOS[config.algo].window_encoder:  # the only products that bf16 reaches
            say_precision(config, trainer.device)  # once all checks passed: one-line refusals
        try:
            results = _train_locked(trainer, resume, continuing, stop, callbacks)
        except OSError as error:  # a write of the metrics, the status or eval.json
            what = os.fsdecode(error.filename) if error.filename else run_dir
            raise WriteFailed(f"could not write {what}: {error.strerror or error}") from error
    if seeds is None:
        return results[0]
    return dict(zip(seeds, results, strict=True))


def say_if_finished(run_dir: Path, config: Config) -> None:
    """Resuming a finished run at its budget trains nothing: it evaluates the run again and
    rewrites eval.json and the status (how a damaged record is rebuilt). Say so."""
    status = runs.read_status(run_dir)
    step = status.get("step")
    if status.get("state") == "finished" and isinstance(step, int) and step >= config.total_steps:
        print(
            f"escp: {run_dir} had finished at step {step}: nothing to train at "
            f"--total-steps {config.total_steps}; evaluating it again (eval.json is rewritten). "
            "A larger --total-steps trains it further",
            file=sys.stderr,
        )


def _continuing(run_dirs: list[Path], resume: bool) -> bool:
    """Whether the runs continue from checkpoints (else they start at step 0): all or none."""
    saved = [resume and runs.has_checkpoint(d) for d in run_dirs]
    if any(saved) and not all(saved):
        missing = [str(d) for d, has in zip(run_dirs, saved, strict=True) if not has]
        raise runs.RunError(
            f"packed seeds continue together, but {', '.join(missing)} has no checkpoint while "
            "the others have: resume each seed alone (escp train --resume DIR/seed-S)"
        )
    return all(saved)


def _check_lockstep(run_dirs: list[Path], states: list[dict]) -> None:
    steps = {state.get("step") for state in states}
    if len(steps) > 1:
        found = ", ".join(
            f"{d} at step {state.get('step')}" for d, state in zip(run_dirs, states, strict=True)
        )
        raise runs.RunError(
            f"packed seeds continue together from one step, but their checkpoints differ "
            f"({found}): resume each seed alone (escp train --resume DIR/seed-S)"
        )


def _train_locked(
    trainer: TrainingLoop,
    resume: bool,
    continuing: bool,
    stop: StopOnSignal,
    callbacks: Sequence[Callback],
) -> list[dict]:
    seats, loggers = trainer.seats, []
    try:
        for seat in seats:
            runs.write_config(seat.run_dir, seat.config)  # only once the checkpoint fits
            loggers.append(
                runs.MetricsLogger(
                    seat.run_dir,
                    resume_step=seat.step if resume else None,
                    tracker=runs.tracker(seat.run_dir, seat.config),
                )
            )
            runs.write_status(seat.run_dir, "running" if continuing else "fresh", seat.step)
        # the earlier processes' training time (their rows past the checkpoint are dropped by now)
        before = [runs.training_seconds(seat.run_dir) or 0.0 for seat in seats]
        started = time.time()
        results = trainer.run(loggers, stop, callbacks)
        elapsed = time.time() - started
        totals = [round(earlier + elapsed, 1) for earlier in before]
        for seat, logger, result, total in zip(seats, loggers, results, totals, strict=True):
            runs.write_eval(
                seat.run_dir,
                seat.step,
                result,
                wall_seconds=total,
                updates=trainer.learner.updates,
            )
            final = runs.eval_scalars(result)
            logger.log(seat.step, final)  # the final evaluation, in the CSV and TensorBoard
            logger.hparams(seat.config, final)
        for seat, logger, total in zip(seats, loggers, totals, strict=True):
            logger.close()
            early = {"stopped_by": trainer.stopped_by} if trainer.stopped_by else {}
            runs.write_status(seat.run_dir, "finished", seat.step, wall_seconds=total, **early)
        loggers = []
        return results
    except KeyboardInterrupt as error:  # a signal (Interrupted), or Ray's cancel of a task
        name = error.name if isinstance(error, Interrupted) else "SIGINT"
        for seat in seats:
            remove_temporaries(seat.run_dir)  # a write that it cut off
            runs.write_status(seat.run_dir, "interrupted", seat.saved_step or 0, signal=name)
        raise
    except BaseException as error:
        for seat in seats:
            remove_temporaries(seat.run_dir)
            with contextlib.suppress(OSError):  # on a full disk even the status may not fit
                runs.write_status(seat.run_dir, "failed", seat.step, error=_one_line(error))
        raise
    finally:
        for logger in loggers:
            with contextlib.suppress(OSError):
                logger.close()


def _one_line(error: BaseException) -> str:
    text = str(error).strip().splitlines()
    return f"{type(error).__name__}: {text[0]}" if text else repr(error)


def print_results(results: dict[str, dict[str, object]], run_dir: Path) -> None:
    print(format_table(results))
    print(f"run folder: {run_dir}")
