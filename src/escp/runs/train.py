"""train(config, run_dir): the one entry point. It builds the trainer of the run's registry
entry (escp.algos: the replay trainer, escp.training.replay_trainer, or an entry's own), opens
each run folder (escp.runs.folder: the check, the lock, the checkpoint it resumes from, every
record it writes), runs the trainer's loop (escp.training.loop.TrainingLoop) and records the
result.

A run trains one seed, or several packed in one learner (`seeds`: escp/training/seed_group.py),
each seed into its own run folder.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Sequence
from pathlib import Path

import torch

from escp.algos import ALGOS, check_config, make_trainer, uses_bf16
from escp.core.config import Config, OffPolicyConfig
from escp.evaluation.evaluate import format_table
from escp.records import files
from escp.records.safety import StopOnSignal, WriteFailed, quiet_failed_writes_in_threads
from escp.runs.folder import RunFolder
from escp.training.callbacks import Callback
from escp.training.loop import seed_runs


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
    if not isinstance(config, OffPolicyConfig) or config.learning_starts < config.total_steps:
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

    `callbacks` (escp.training.callbacks.Callback) hook the user's own code onto the loop's events:
    after each step, each evaluation during training, each checkpoint, and at the end; one
    may end training early (docs/extending.md has an early stop on a target return).

    With `seeds`, the seeds of `config` train together in one process, their networks packed
    (escp/training/seed_group.py), each into run_dir/seed-S/ (the folder of a single run: evaluate,
    export or resume it alone; `run_dirs` names them instead); then it returns {seed: final
    evaluation}.

    It holds each folder's lock throughout (safety.RunLock: a second writer is refused); SIGINT
    and SIGTERM checkpoint at the next step and raise safety.Interrupted; a write that fails
    raises safety.WriteFailed, leaving the last good checkpoint as it was."""
    check_config(config)
    configs, run_dirs = seed_runs(config, Path(run_dir), seeds, run_dirs)
    # each checks the request on the way in, before anything is written
    folders = [RunFolder(d, c, resume) for c, d in zip(configs, run_dirs, strict=True)]
    files.check_tracker(config)
    say_no_updates(config)
    trainer = make_trainer(config, Path(run_dir), progress, seeds, run_dirs)
    try:
        with contextlib.ExitStack() as held:
            stop = held.enter_context(StopOnSignal())
            held.enter_context(quiet_failed_writes_in_threads())
            for folder in folders:
                held.enter_context(folder)  # its lock, held throughout
            states = _saved_states(folders)
            for seat, folder, state in zip(trainer.seats, folders, states, strict=True):
                if state is not None:
                    seat.restore(state)
                    say_if_finished(folder.run_dir, seat.config)
            if ALGOS[config.algo].window_encoder:  # the only products that bf16 reaches
                say_precision(config, trainer.device)  # once all checks passed: one-line refusals
            for seat, folder in zip(trainer.seats, folders, strict=True):
                folder.open(seat)
            results = trainer.run(folders, stop, callbacks)
            for folder, result in zip(folders, results, strict=True):
                folder.finish(result, trainer.learner.updates, trainer.stopped_by)
    except OSError as error:  # a write of the metrics, the status or eval.json
        what = os.fsdecode(error.filename) if error.filename else run_dir
        raise WriteFailed(f"could not write {what}: {error.strerror or error}") from error
    if seeds is None:
        return results[0]
    return dict(zip(seeds, results, strict=True))


def say_if_finished(run_dir: Path, config: Config) -> None:
    """Resuming a finished run at its budget trains nothing: it evaluates the run again and
    rewrites eval.json and the status (how a damaged record is rebuilt). Say so."""
    status = files.read_status(run_dir)
    step = status.get("step")
    if status.get("state") == "finished" and isinstance(step, int) and step >= config.total_steps:
        print(
            f"escp: {run_dir} had finished at step {step}: nothing to train at "
            f"--total-steps {config.total_steps}; evaluating it again (eval.json is rewritten). "
            "A larger --total-steps trains it further",
            file=sys.stderr,
        )


def _saved_states(folders: list[RunFolder]) -> list[dict | None]:
    """Each folder's checkpoint to continue from, or None each where the runs start at step 0:
    packed seeds continue all or none, and from one step."""
    saved = [folder.has_checkpoint() for folder in folders]
    if any(saved) and not all(saved):
        missing = [str(f.run_dir) for f, has in zip(folders, saved, strict=True) if not has]
        raise files.RunError(
            f"packed seeds continue together, but {', '.join(missing)} has no checkpoint while "
            "the others have: resume each seed alone (escp train --resume DIR/seed-S)"
        )
    states = [folder.saved_state() for folder in folders]
    steps = {None if state is None else state.get("step") for state in states}
    if len(steps) > 1:
        found = ", ".join(f"{f.run_dir} at step {f.saved_step}" for f in folders)
        raise files.RunError(
            f"packed seeds continue together from one step, but their checkpoints differ "
            f"({found}): resume each seed alone (escp train --resume DIR/seed-S)"
        )
    return states


def print_results(results: dict[str, dict[str, object]], run_dir: Path) -> None:
    print(format_table(results))
    print(f"run folder: {run_dir}")
