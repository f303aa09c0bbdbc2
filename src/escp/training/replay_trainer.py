"""The replay-based trainer of every SAC entry: envs -> Collector -> ReplayBuffer ->
Learner.update -> evaluate, one env step at a time (TrainingLoop runs it to total_steps).

A run trains one seed, or several packed in one learner (`seeds`: seed_group.py), each seed
with its own env, replay, collector and checkpoint (SeedRun).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from escp.core.config import Config
from escp.core.replay import ReplayBuffer
from escp.envs.suites import get_suite
from escp.evaluation.evaluate import evaluate
from escp.learner.contexts import ContextFactory
from escp.learner.sac import Learner, UpdateStats
from escp.training.collect import Collector, Episode
from escp.training.loop import (
    Checkpointed,
    TrainingLoop,
    resolve_device,
    seed_runs,
    training_env,
)
from escp.training.seed_group import OneSeed, PackedSeeds, SeedGroup


class SeedRun(Checkpointed):
    """One seed of a ReplayTrainer: its training env, replay, collector, evaluation agent,
    counters and checkpoint (exactly a single run's). Its learning is its seed group's (the
    trainer's, seed_group.py), where it acts on its own noise stream (SeedGroup.stream)."""

    def __init__(self, config: Config, run_dir: Path, env, group: SeedGroup, index: int):
        self.config, self.run_dir, self.env = config, Path(run_dir), env
        self.group, self.index, self.device = group, index, group.device
        obs_dim = env.observation_space.shape[0]
        context = group.learner.context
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
        agent = group.agent(index, obs_dim, low, high)
        self.collector = Collector(env, agent, self.replay, config.seed)
        self.eval_agent = group.agent(index, obs_dim, low, high)
        self.step = 0
        self.episodes = 0
        self.stats: UpdateStats | None = None  # of the last update, logged with each episode

    def parts(self) -> dict[str, Any]:
        return {
            "learner": _LearnerSeat(self.group, self.index),
            "replay": self.replay,
            "collector": self.collector,
        }

    def rng_states(self) -> dict[str, torch.Tensor | None]:
        return self.group.rng_states(self.index)

    def load_rng_states(self, state: dict[str, Any]) -> None:
        self.group.load_rng_states(self.index, state)

    def collect(self, random_action: bool) -> Episode | None:
        """One env step of this seed; the episode it ended, or None."""
        with self.group.stream(self.index):
            episode = self.collector.step(random_action=random_action)
        self.step += 1
        return episode

    def evaluate(self, num_envs: int | None) -> dict[str, dict[str, object]]:
        with self.group.stream(self.index):
            return evaluate(self.eval_agent, self.config.suite, self.config.seed, num_envs)

    def episode_row(self, episode: Episode) -> dict[str, float]:
        """The train/ values of an episode it ended (and of the last update before it)."""
        self.episodes += 1
        values = {"train/episode_return": episode.ret, "train/episode_length": episode.length}
        if self.stats is not None:
            values.update({f"train/{k}": v for k, v in self.stats.as_floats().items()})
        return values


class _LearnerSeat:
    """A seed's learner state inside its checkpoint (its group's `state`)."""

    def __init__(self, group: SeedGroup, index: int):
        self.group, self.index = group, index

    def state_dict(self) -> dict:
        return self.group.state(self.index)

    def load_state_dict(self, state: dict) -> None:
        self.group.load_state(self.index, state)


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
            learner = Learner(config, obs_dim, act_dim, envs[0].contexts, device, make_context)
            self.group: SeedGroup = OneSeed(learner)
        else:
            contexts = [env.contexts for env in envs]
            self.group = PackedSeeds(configs, obs_dim, act_dim, contexts, device, make_context)
        self.learner = self.group.learner  # the one whose update trains every seed
        self._seats = [
            SeedRun(c, d, env, self.group, index)
            for index, (c, d, env) in enumerate(zip(configs, run_dirs, envs, strict=True))
        ]

    @property
    def seats(self) -> list[SeedRun]:
        return self._seats

    # what every seed shares (the seeds differ only in `seed`), and the step they are all at
    config = property(lambda self: self.seats[0].config)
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
                stats = self.group.update_from([seat.replay for seat in self.seats])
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
