"""train(config, run_dir): the one place that wires envs, collection, replay, learner, evaluation.

envs -> Collector -> ReplayBuffer -> Learner.update -> evaluate -> eval.json / metrics

A run trains one seed, or several packed in one learner (`seeds`: packed_learner.py), each seed
with its own env, replay, collector and run folder (SeedRun).
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from pathlib import Path
from typing import Any

import torch

from escp import runs
from escp.algos import ALGOS, check_algo, uses_bf16
from escp.collect import Collector, Episode
from escp.config import Config, replace
from escp.envs.suites import get_suite
from escp.errors import ConfigError
from escp.evaluate import evaluate, format_table
from escp.packed_learner import PackedLearner
from escp.promp import PrompLearner, PrompTrainer
from escp.replay import ReplayBuffer
from escp.sac import Learner, UpdateStats
from escp.safety import (
    Interrupted,
    RunLock,
    StopOnSignal,
    WriteFailed,
    quiet_failed_writes_in_threads,
    remove_temporaries,
)
from escp.trainer_base import (
    Checkpointed,
    TrainingLoop,
    eval_scalars,
    resolve_device,
    training_env,
)


def make_learner(config: Config, obs_dim: int, act_dim: int, task_contexts, device: torch.device):
    """The learner of `config.algo`: the SAC learner, or an on-policy entry's own (promp)."""
    if ALGOS[config.algo].on_policy:
        return PrompLearner(config, obs_dim, act_dim, task_contexts, device)
    return Learner(config, obs_dim, act_dim, task_contexts, device)


def make_trainer(config: Config, run_dir: Path, progress: bool = True, seeds=None, run_dirs=None):
    """The trainer of `config.algo`: replay-based (Trainer, of one seed or several packed) or
    an on-policy entry's own (one seed)."""
    if ALGOS[config.algo].on_policy:
        if seeds is not None:
            raise ConfigError(
                f"--algo {config.algo} cannot be packed: it trains on-policy, without the "
                "replay-based learner; run its seeds as separate runs (escp sweep without --pack)"
            )
        return PrompTrainer(config, run_dir, progress)
    return Trainer(config, run_dir, progress, seeds, run_dirs)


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


class SeedRun(Checkpointed):
    """One seed of a Trainer: its training env, replay, collector, evaluation agent, counters,
    run folder and checkpoint (exactly a single run's). The learner is the trainer's, which
    packed seeds share; this seed acts on its own noise stream (Learner.seed_stream)."""

    def __init__(self, config: Config, run_dir: Path, env, learner: Learner, index: int):
        self.config, self.run_dir, self.env = config, Path(run_dir), env
        self.learner, self.index, self.device = learner, index, learner.device
        obs_dim = env.observation_space.shape[0]
        context = learner.context
        self.replay = ReplayBuffer(
            config.replay_capacity,
            obs_dim,
            env.action_space.shape[0],
            context.batch_history,
            self.device,
            episode_samples=context.episode_samples,
            episode_history=context.history,
            memory_dim=context.memory_dim,
        )
        low, high = env.action_space.low, env.action_space.high
        agent = learner.seed_agent(index, obs_dim, low, high)
        self.collector = Collector(env, agent, self.replay, config.seed)
        self.eval_agent = learner.seed_agent(index, obs_dim, low, high)
        self.step = 0
        self.episodes = 0
        self.stats: UpdateStats | None = None  # of the last update, logged with each episode

    def parts(self) -> dict[str, Any]:
        return {
            "learner": _LearnerSeat(self.learner, self.index),
            "replay": self.replay,
            "collector": self.collector,
        }

    def rng_states(self) -> dict[str, torch.Tensor | None]:
        return self.learner.seed_rng_states(self.index)

    def load_rng_states(self, state: dict[str, Any]) -> None:
        self.learner.load_seed_rng_states(self.index, state)

    def collect(self, random_action: bool) -> Episode | None:
        """One env step of this seed; the episode it ended, or None."""
        with self.learner.seed_stream(self.index):
            episode = self.collector.step(random_action=random_action)
        self.step += 1
        return episode

    def evaluate(self, num_envs: int | None) -> dict[str, dict[str, object]]:
        with self.learner.seed_stream(self.index):
            return evaluate(self.eval_agent, self.config.suite, self.config.seed, num_envs)

    def episode_row(self, episode: Episode) -> dict[str, float]:
        """The train/ values of an episode it ended (and of the last update before it)."""
        self.episodes += 1
        values = {"train/episode_return": episode.ret, "train/episode_length": episode.length}
        if self.stats is not None:
            values.update({f"train/{k}": v for k, v in self.stats.as_floats().items()})
        return values


class _LearnerSeat:
    """A seed's learner state inside its checkpoint (the learner's `seed_state`)."""

    def __init__(self, learner: Learner, index: int):
        self.learner, self.index = learner, index

    def state_dict(self) -> dict:
        return self.learner.seed_state(self.index)

    def load_state_dict(self, state: dict) -> None:
        self.learner.load_seed_state(self.index, state)


class Trainer(TrainingLoop):
    """The seeds of one run in memory (one, or several packed in one learner, `seeds`), trained
    in lockstep; `run()` (TrainingLoop's) drives them to total_steps. Each seed is a SeedRun:
    `seats`."""

    def __init__(
        self,
        config: Config,
        run_dir: Path,
        progress: bool = True,
        seeds: tuple[int, ...] | None = None,
        run_dirs: list[Path] | None = None,
    ):
        configs, run_dirs = seed_runs(config, run_dir, seeds, run_dirs)
        self.progress = progress
        if config.threads:
            torch.set_num_threads(config.threads)
        self.device = device = resolve_device(config.device)
        envs = [training_env(c) for c in configs]
        obs_dim = envs[0].observation_space.shape[0]
        act_dim = envs[0].action_space.shape[0]
        if seeds is None:
            self.learner = Learner(config, obs_dim, act_dim, envs[0].contexts, device)
        else:
            contexts = [env.contexts for env in envs]
            self.learner = PackedLearner(configs, obs_dim, act_dim, contexts, device)
        self._seats = [
            SeedRun(c, d, env, self.learner, index)
            for index, (c, d, env) in enumerate(zip(configs, run_dirs, envs, strict=True))
        ]

    @property
    def seats(self) -> list[SeedRun]:
        return self._seats

    # One seed's parts, by the names a single run's callers (tests, the bench) use.
    config = property(lambda self: self.seats[0].config)
    run_dir = property(lambda self: self.seats[0].run_dir)
    env = property(lambda self: self.seats[0].env)
    replay = property(lambda self: self.seats[0].replay)
    collector = property(lambda self: self.seats[0].collector)
    eval_agent = property(lambda self: self.seats[0].eval_agent)
    step = property(lambda self: self.seats[0].step)

    def train_step(self):
        """One env step of every seed and, past learning_starts, their updates: (the episode
        each ended or None, the last update's stats of each or None). `run` is this plus
        metrics, evaluations, checkpoints; `escp bench` times it alone."""
        cfg, stats = self.config, None
        random_action = self.step < cfg.random_steps
        episodes = [seat.collect(random_action) for seat in self.seats]
        if self.step > cfg.learning_starts:
            for _ in range(cfg.updates_per_step):
                stats = self.learner.update_from([seat.replay for seat in self.seats])
        return episodes, stats

    def advance(self) -> list[dict[str, float] | None]:
        """One train_step; per seed, its episode's train/ row when the step ended one."""
        episodes, stats = self.train_step()
        rows = []
        for index, (seat, episode) in enumerate(zip(self.seats, episodes, strict=True)):
            if stats is not None:
                seat.stats = stats[index]
            rows.append(None if episode is None else seat.episode_row(episode))
        return rows

    def ready_to_checkpoint(self, overdue: int) -> bool:
        """At an episode start of every seed, so that a resume continues exactly. Packed seeds
        whose episodes end at different steps (early terminations) may never start one
        together: after one episode's length overdue, they checkpoint where they are (a
        resume then starts a new episode for those inside one, as after a signal)."""
        if all(seat.collector.at_episode_start for seat in self.seats):
            return True
        return len(self.seats) > 1 and overdue >= get_suite(self.config.suite).episode_steps


def train(
    config: Config,
    run_dir: str | Path,
    resume: bool = False,
    progress: bool = True,
    seeds: tuple[int, ...] | None = None,
    run_dirs: list[Path] | None = None,
):
    """Train `config` into `run_dir` (or continue it) and return the final evaluation.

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
        runs.check_run_dir(seed_dir, seed_config, resume)  # before anything is written
    runs.check_tracker(config)
    trainer = make_trainer(config, Path(run_dir), progress, seeds, run_dirs)
    with contextlib.ExitStack() as held:
        for seed_dir in run_dirs:
            held.enter_context(RunLock(seed_dir, "escp train"))
        stop = held.enter_context(StopOnSignal())
        held.enter_context(quiet_failed_writes_in_threads())
        for seed_config, seed_dir in zip(configs, run_dirs, strict=True):
            runs.check_run_dir(seed_dir, seed_config, resume)  # again: no one else writes now
            remove_temporaries(seed_dir)  # of a write that a kill cut off
        continuing = _continuing(run_dirs, resume)
        if continuing:
            states = [runs.load_checkpoint(seed_dir) for seed_dir in run_dirs]
            _check_lockstep(run_dirs, states)
            for seat, state in zip(trainer.seats, states, strict=True):
                seat.restore(state)
        if not ALGOS[config.algo].on_policy:  # promp has no bf16 products to speak of
            say_precision(config, trainer.device)  # once all checks passed: one-line refusals
        try:
            results = _train_locked(trainer, resume, continuing, stop)
        except OSError as error:  # a write of the metrics, the status or eval.json
            what = os.fsdecode(error.filename) if error.filename else run_dir
            raise WriteFailed(f"could not write {what}: {error.strerror or error}") from error
    if seeds is None:
        return results[0]
    return dict(zip(seeds, results, strict=True))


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


def _train_locked(trainer, resume: bool, continuing: bool, stop: StopOnSignal) -> list[dict]:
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
        started = time.time()
        results = trainer.run(loggers, stop)
        elapsed = round(time.time() - started, 1)
        for seat, logger, result in zip(seats, loggers, results, strict=True):
            runs.write_eval(
                seat.run_dir,
                seat.step,
                result,
                wall_seconds=elapsed,
                updates=trainer.learner.updates,
            )
            final = eval_scalars(result)
            logger.log(seat.step, final)  # the final evaluation, in the CSV and TensorBoard
            logger.hparams(seat.config, final)
        for seat, logger in zip(seats, loggers, strict=True):
            logger.close()
            runs.write_status(seat.run_dir, "finished", seat.step, wall_seconds=elapsed)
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
