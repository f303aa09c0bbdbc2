"""What every trainer shares, below the trainers themselves (replay_trainer.py's one and
escp/algos/promp.py's on-policy one): the device, the training env, the checkpoint of a run's state,
the one training loop (its units of work, what follows each, the user's hooks on its events
(callbacks.py), and safe stops)."""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Protocol

import torch
from tqdm import tqdm

from escp.core.config import Config, replace
from escp.core.config_io import to_dict
from escp.core.rng import global_rng_states, load_global_rng_states
from escp.envs.nonstationary import NonstationaryEnv
from escp.envs.suites import get_suite
from escp.errors import ConfigError
from escp.records import files
from escp.records.safety import StopOnSignal
from escp.training.callbacks import Callback


class Record(Protocol):
    """What the loop writes into a run's record while it trains (escp/runs/folder.py's
    `RunFolder` is the one; the loop sits below it and knows it by this alone)."""

    def log(self, step: int, values: dict[str, float]) -> None: ...

    def checkpoint(self) -> None: ...

    def checkpoint_unless_saved(self) -> None: ...


def resolve_device(name: str) -> torch.device:
    """`auto` is cuda when a GPU is present, else cpu; `cuda` without one is an error."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise files.RunError("device cuda was asked for but no CUDA GPU is available; use cpu")
    return torch.device(name)


def training_env(config: Config) -> NonstationaryEnv:
    """The stationary env over the run's training tasks."""
    return get_suite(config.suite).make(
        "train", changing=False, seed=config.seed, num_tasks=config.train_tasks or None
    )


def seed_runs(
    config: Config,
    run_dir: Path,
    seeds: tuple[int, ...] | None,
    run_dirs: list[Path] | None = None,
) -> tuple[list[Config], list[Path]]:
    """The (config, folder) of each run: `run_dir` itself, or with `seeds` run_dir/seed-S for
    each seed S (or `run_dirs`, one per seed: a sweep names its own)."""
    if seeds is None:
        return [config], [Path(run_dir)]
    if not seeds or len(set(seeds)) != len(seeds):
        raise ConfigError(f"--seeds needs one or more different seeds, got {list(seeds)}")
    if run_dirs is None:
        run_dirs = [Path(run_dir) / f"seed-{seed}" for seed in seeds]
    elif len(run_dirs) != len(seeds):
        raise ConfigError(f"{len(seeds)} packed seeds need as many run folders, got {run_dirs}")
    return [replace(config, seed=seed) for seed in seeds], [Path(d) for d in run_dirs]


class Checkpointed(ABC):
    """What every trainer's checkpoint holds: the config (which tells a checkpoint of another run
    apart: run_config.check_checkpoint_config, which train() asks before `restore`), the
    counters, the RNG states, and each of its `parts()` by its state_dict."""

    config: Config
    run_dir: Path
    device: torch.device
    step: int
    episodes: int

    @abstractmethod
    def parts(self) -> dict[str, Any]:
        """The objects with state_dict/load_state_dict that a checkpoint holds, by name."""

    @abstractmethod
    def evaluate(self, num_envs: int | None) -> dict[str, dict[str, object]]:
        """The run's evaluation (escp.evaluation.evaluate), `num_envs` envs (None: every task)."""

    def checkpoint_state(self) -> dict[str, Any]:
        state = {
            "config": to_dict(self.config),
            "step": self.step,
            "episodes": self.episodes,
            **self.rng_states(),
        }
        state.update({name: part.state_dict() for name, part in self.parts().items()})
        return state

    def restore(self, state: dict[str, Any]) -> None:
        try:
            for name, part in self.parts().items():
                part.load_state_dict(state[name])
            self.load_rng_states(state)
            self.step, self.episodes = int(state["step"]), int(state["episodes"])
        except (KeyError, ValueError, RuntimeError, TypeError) as error:
            raise files.RunError(
                f"the checkpoint in {self.run_dir} does not fit this run's configuration: {error}"
            ) from error

    def rng_states(self) -> dict[str, torch.Tensor | None]:
        """The torch streams this run draws its noise from, as a checkpoint holds them:
        `torch_rng` (the CPU's) and `cuda_rng` (a GPU run's; else None). Torch's own here."""
        return global_rng_states(self.device)

    def load_rng_states(self, state: dict[str, Any]) -> None:
        load_global_rng_states(self.device, state)


class TrainingLoop(ABC):
    """The loop every trainer runs to total_steps: a unit of work at a time (`advance`: an env
    step and its updates, or a meta-iteration), then what follows from it, the same for all:
    the train/ rows it gives, evaluations and checkpoints when their schedules are crossed (a
    checkpoint once `ready_to_checkpoint`), the progress bar, and a safe stop before each unit.
    A trainer writes one run or several (`seats`: packed seeds), all at the same step."""

    config: Config
    learner: Any
    progress: bool
    device: torch.device
    step: int  # the env step every seat has reached (they advance together)
    stopped_by: str | None = None  # the callback that ended training early, if one did
    folders: list[Record]  # the seats' records, one each, while `run` runs

    @property
    @abstractmethod
    def seats(self) -> list[Checkpointed]:
        """The runs it writes, each with its folder, counters and checkpoint."""

    @abstractmethod
    def advance(self) -> list[dict[str, float] | None]:
        """One unit of work; per seat, the train/ values to log at its step (or None)."""

    def ready_to_checkpoint(self, overdue: int) -> bool:
        """Whether to checkpoint now, `overdue` steps after it was due: where a checkpoint
        resumes exactly (a replay trainer: at episode starts)."""
        return True

    def _step(self) -> int:
        return self.seats[0].step  # every seat's: they advance together

    def stop_if_asked(self, stop: StopOnSignal) -> None:
        """The safe point before each unit of work: after a signal, every run checkpoints here
        (inside an episode if need be: a resume then starts a new one; nothing before the first
        step) and stops."""
        if stop.signum is not None:
            for folder in self.folders:
                folder.checkpoint_unless_saved()
            stop.check_point()

    def run(
        self,
        folders: Sequence[Record],
        stop: StopOnSignal,
        callbacks: Sequence[Callback] = (),
    ) -> list[dict]:
        """Train to total_steps, or until a callback ends it; each run's final evaluation, in
        the order of `seats`, whose records `folders` (runs/folder.py's RunFolder, opened: one per
        seat) write. After each unit of work the loop does its own work (each seat's train/
        rows, the progress bar, the periodic evaluation, the checkpoint once due and ready),
        then the user's `callbacks` run (callbacks.py), in their order."""
        cfg, self.folders, self._hooks = self.config, list(folders), list(callbacks)
        self.stopped_by = None
        started, start_step = time.time(), self._step()
        next_checkpoint = _next_multiple(start_step, cfg.checkpoint_every)
        bar = tqdm(
            total=cfg.total_steps,
            initial=min(start_step, cfg.total_steps),
            unit="step",
            dynamic_ncols=True,
            disable=not self.progress,
            smoothing=0.05,
        )
        results: list[dict] = []
        try:
            for hook in self._hooks:
                hook.on_start(self)
            while self._step() < cfg.total_steps and self.stopped_by is None:
                self.stop_if_asked(stop)
                before = self._step()
                rows = self.advance()
                step = self._step()
                self._log(rows, (step - start_step) / max(time.time() - started, 1e-9))
                if rows[0] is not None:
                    bar.set_postfix(ret=f"{rows[0]['train/episode_return']:.1f}", refresh=False)
                bar.update(min(step, cfg.total_steps) - min(before, cfg.total_steps))
                if _crossed(before, step, cfg.eval_every) and step < cfg.total_steps:
                    self._evaluate()  # not at the budget: the final evaluation is below
                due = next_checkpoint is not None and step >= next_checkpoint
                if due and self.ready_to_checkpoint(step - next_checkpoint):
                    self.checkpoint()
                    next_checkpoint = _next_multiple(step, cfg.checkpoint_every)
                    for hook in self._hooks:
                        hook.on_checkpoint(self)
                self._tell("on_step", before, rows)
            bar.close()
            results = self.final_evaluation(stop)
            return results
        finally:
            bar.close()  # its line ends before any message that follows
            for hook in self._hooks:
                hook.on_end(self, results)

    def _log(self, rows: list[dict[str, float] | None], steps_per_second: float) -> None:
        """Each seat's train/ row of this unit of work, with the loop's speed."""
        timing = {"time/steps_per_second": steps_per_second, "time/updates": self.learner.updates}
        for seat, row, folder in zip(self.seats, rows, self.folders, strict=True):
            if row is not None:
                folder.log(seat.step, {**row, **timing})

    def _evaluate(self) -> None:
        """Every seat evaluated over `eval_envs` envs a setting, logged as eval/ rows, then told
        to every hook."""
        results = [seat.evaluate(self.config.eval_envs) for seat in self.seats]
        for seat, result, folder in zip(self.seats, results, self.folders, strict=True):
            folder.log(seat.step, files.eval_scalars(result))
        self._tell("on_evaluation", results)

    def _tell(self, event: str, *args: Any) -> None:
        """Every hook's `event`; the first hook to return True ends training (its name is
        recorded as what stopped it)."""
        for hook in self._hooks:
            if getattr(hook, event)(self, *args) and self.stopped_by is None:
                self.stopped_by = type(hook).__name__

    def checkpoint(self) -> None:
        """Every run's checkpoint (and its status) at the current step."""
        for folder in self.folders:
            folder.checkpoint()

    def final_evaluation(self, stop: StopOnSignal) -> list[dict]:
        """Every run checkpoints the end of training, then each is evaluated; a signal during
        the evaluations stops at once (the resume evaluates again), one after them lets the
        runs finish their records."""
        self.checkpoint()
        stop.at_once = True
        stop.check_point()
        results = [seat.evaluate(self.config.final_eval_envs or None) for seat in self.seats]
        stop.at_once = False
        return results


def _next_multiple(step: int, every: int) -> int | None:
    """The first multiple of `every` after `step` (None: `every` is 0, never)."""
    return (step // every + 1) * every if every else None


def _crossed(before: int, after: int, every: int) -> bool:
    """Whether a multiple of `every` (0: never) lies in (before, after]."""
    return bool(every) and after // every > before // every
