"""train(config, run_dir): the one place that wires envs, collection, replay, learner, evaluation.

envs -> Collector -> ReplayBuffer -> Learner.update -> evaluate -> eval.json / metrics
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from pathlib import Path
from typing import Any

import torch
from tqdm import tqdm

from escp import runs
from escp.algos import ALGOS, uses_bf16
from escp.collect import Collector
from escp.config import Config
from escp.evaluate import evaluate, format_table
from escp.promp import PrompLearner, PrompTrainer
from escp.replay import ReplayBuffer
from escp.sac import Learner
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
    eval_scalars,
    resolve_device,
    training_env,
)


def make_learner(config: Config, obs_dim: int, act_dim: int, task_contexts, device: torch.device):
    """The learner of `config.algo`: the SAC learner, or an on-policy entry's own (promp)."""
    if ALGOS[config.algo].on_policy:
        return PrompLearner(config, obs_dim, act_dim, task_contexts, device)
    return Learner(config, obs_dim, act_dim, task_contexts, device)


def make_trainer(config: Config, run_dir: Path, progress: bool = True):
    """The trainer of `config.algo`: replay-based (Trainer) or an on-policy entry's own."""
    if ALGOS[config.algo].on_policy:
        return PrompTrainer(config, run_dir, progress)
    return Trainer(config, run_dir, progress)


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


class Trainer(Checkpointed):
    """The state of one run in memory; `run()` drives it to total_steps."""

    def __init__(self, config: Config, run_dir: Path, progress: bool = True):
        self.config, self.run_dir, self.progress = config, Path(run_dir), progress
        if config.threads:
            torch.set_num_threads(config.threads)
        self.device = resolve_device(config.device)
        say_precision(config, self.device)
        self.env = training_env(config)
        obs_dim = self.env.observation_space.shape[0]
        act_dim = self.env.action_space.shape[0]
        self.obs_dim = obs_dim
        self.learner = Learner(config, obs_dim, act_dim, self.env.contexts, self.device)
        context = self.learner.context
        self.replay = ReplayBuffer(
            config.replay_capacity,
            obs_dim,
            act_dim,
            context.batch_history,
            self.device,
            episode_samples=context.episode_samples,
            episode_history=context.history,
            memory_dim=context.memory_dim,
        )
        low, high = self.env.action_space.low, self.env.action_space.high
        self.collector = Collector(
            self.env,
            self.learner.agent(obs_dim, low, high),
            self.replay,
            config.seed,
        )
        self.eval_agent = self.learner.agent(obs_dim, low, high)
        self.step = 0
        self.episodes = 0

    def parts(self) -> dict[str, Any]:
        return {"learner": self.learner, "replay": self.replay, "collector": self.collector}

    def evaluate(self, num_envs: int | None) -> dict[str, dict[str, object]]:
        return evaluate(self.eval_agent, self.config.suite, self.config.seed, num_envs)

    def train_step(self):
        """One env step and, past learning_starts, its updates: (the episode it ended or None,
        the last update's stats or None). `run` is this plus metrics, evaluations, checkpoints;
        `escp bench` times it alone."""
        cfg, stats = self.config, None
        episode = self.collector.step(random_action=self.step < cfg.random_steps)
        self.step += 1
        if self.step > cfg.learning_starts:
            for _ in range(cfg.updates_per_step):
                stats = self.learner.update(
                    self.replay.sample(cfg.sac.batch_size, self.learner.generator),
                    len(self.replay),
                )
        return episode, stats

    def run(self, logger: runs.MetricsLogger, stop: StopOnSignal) -> dict[str, dict[str, object]]:
        cfg = self.config
        bar = tqdm(
            total=cfg.total_steps,
            initial=self.step,
            unit="step",
            dynamic_ncols=True,
            disable=not self.progress,
            smoothing=0.05,
        )
        try:
            next_checkpoint = (
                (self.step // cfg.checkpoint_every + 1) * cfg.checkpoint_every
                if cfg.checkpoint_every
                else None
            )
            stats, started, start_step = None, time.time(), self.step
            while self.step < cfg.total_steps:
                self.stop_if_asked(stop)
                episode, update_stats = self.train_step()
                if update_stats is not None:
                    stats = update_stats
                if episode is not None:  # train/ metrics once per episode: rare enough to sync
                    self.episodes += 1
                    rate = (self.step - start_step) / max(time.time() - started, 1e-9)
                    values = {
                        "train/episode_return": episode.ret,
                        "train/episode_length": episode.length,
                        "time/steps_per_second": rate,
                        "time/updates": self.learner.updates,
                    }
                    if stats is not None:
                        values.update({f"train/{k}": v for k, v in stats.as_floats().items()})
                    logger.log(self.step, values)
                    bar.set_postfix(ret=f"{episode.ret:.1f}", refresh=False)
                if (
                    cfg.eval_every
                    and self.step % cfg.eval_every == 0
                    and self.step < cfg.total_steps
                ):
                    results = self.evaluate(cfg.eval_envs)
                    logger.log(self.step, eval_scalars(results))
                if (
                    next_checkpoint is not None
                    and self.step >= next_checkpoint
                    and self.collector.at_episode_start
                ):
                    self.save()  # at an episode boundary, so a resumed run continues exactly
                    runs.write_status(self.run_dir, "running", self.step)
                    next_checkpoint = (self.step // cfg.checkpoint_every + 1) * cfg.checkpoint_every
                bar.update(1)
        finally:
            bar.close()  # its line ends before any message that follows
        return self.final_evaluation(stop)


def train(
    config: Config, run_dir: str | Path, resume: bool = False, progress: bool = True
) -> dict[str, dict[str, object]]:
    """Train `config` into `run_dir` (or continue it) and return the final evaluation.

    It holds the folder's lock throughout (safety.RunLock: a second writer is refused); SIGINT
    and SIGTERM checkpoint at the next step and raise safety.Interrupted; a write that fails
    raises safety.WriteFailed, leaving the last good checkpoint as it was."""
    run_dir = Path(run_dir)
    runs.check_run_dir(run_dir, config, resume)  # before anything is written
    runs.check_tracker(config)
    trainer = make_trainer(config, run_dir, progress)
    with RunLock(run_dir, "escp train"), StopOnSignal() as stop, quiet_failed_writes_in_threads():
        runs.check_run_dir(run_dir, config, resume)  # again, now that no one else writes
        remove_temporaries(run_dir)  # of a write that a kill cut off
        continuing = resume and runs.has_checkpoint(run_dir)  # else fresh: start from step 0
        if continuing:
            trainer.restore(runs.load_checkpoint(run_dir))
        try:
            return _train_locked(trainer, run_dir, resume, continuing, stop)
        except OSError as error:  # a write of the metrics, the status or eval.json
            what = os.fsdecode(error.filename) if error.filename else run_dir
            raise WriteFailed(f"could not write {what}: {error.strerror or error}") from error


def _train_locked(trainer, run_dir: Path, resume: bool, continuing: bool, stop: StopOnSignal):
    logger = None
    try:
        runs.write_config(run_dir, trainer.config)  # only once the checkpoint fits
        logger = runs.MetricsLogger(
            run_dir,
            resume_step=trainer.step if resume else None,
            tracker=runs.tracker(run_dir, trainer.config),
        )
        runs.write_status(run_dir, "running" if continuing else "fresh", trainer.step)
        started = time.time()
        results = trainer.run(logger, stop)
        elapsed = time.time() - started
        runs.write_eval(
            run_dir,
            trainer.step,
            results,
            wall_seconds=round(elapsed, 1),
            updates=trainer.learner.updates,
        )
        final = eval_scalars(results)
        logger.log(trainer.step, final)  # the final evaluation, in the CSV and TensorBoard
        logger.hparams(trainer.config, final)
        logger.close()
        logger = None
        runs.write_status(run_dir, "finished", trainer.step, wall_seconds=round(elapsed, 1))
        return results
    except KeyboardInterrupt as error:  # a signal (Interrupted), or Ray's cancel of a task
        remove_temporaries(run_dir)  # a write that it cut off
        name = error.name if isinstance(error, Interrupted) else "SIGINT"
        runs.write_status(run_dir, "interrupted", trainer.saved_step or 0, signal=name)
        raise
    except BaseException as error:
        remove_temporaries(run_dir)
        with contextlib.suppress(OSError):  # on a full disk even the status may not fit
            runs.write_status(run_dir, "failed", trainer.step, error=_one_line(error))
        raise
    finally:
        if logger is not None:
            with contextlib.suppress(OSError):
                logger.close()


def _one_line(error: BaseException) -> str:
    text = str(error).strip().splitlines()
    return f"{type(error).__name__}: {text[0]}" if text else repr(error)


def print_results(results: dict[str, dict[str, object]], run_dir: Path) -> None:
    print(format_table(results))
    print(f"run folder: {run_dir}")
