"""The replay-based trainer of every SAC entry: envs -> Collector -> ReplayBuffer ->
Learner.update -> evaluate, one env step at a time (TrainingLoop runs it to total_steps).

A run trains one seed, or several packed in one learner (`seeds`: packed_learner.py), each seed
with its own env, replay, collector and run folder (SeedRun).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from escp.collect import Collector, Episode
from escp.config import Config
from escp.contexts import ContextFactory
from escp.envs.suites import get_suite
from escp.evaluate import evaluate
from escp.packed_learner import PackedLearner
from escp.replay import ReplayBuffer
from escp.sac import Learner, UpdateStats
from escp.trainer_base import (
    Checkpointed,
    TrainingLoop,
    resolve_device,
    seed_runs,
    training_env,
)


class SeedRun(Checkpointed):
    """One seed of a ReplayTrainer: its training env, replay, collector, evaluation agent, counters,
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


class ReplayTrainer(TrainingLoop):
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
        *,
        make_context: ContextFactory,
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
            self.learner = Learner(config, obs_dim, act_dim, envs[0].contexts, device, make_context)
        else:
            contexts = [env.contexts for env in envs]
            self.learner = PackedLearner(configs, obs_dim, act_dim, contexts, device, make_context)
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
