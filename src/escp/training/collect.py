"""Training rollouts: one env, one step at a time, into the replay.

Each episode runs on a training task drawn uniformly by the env (a stationary schedule). The
first `random_steps` actions are uniform; blow-up steps of the simulator are dropped.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from escp.core.replay import ReplayBuffer
from escp.envs.nonstationary import NonstationaryEnv
from escp.errors import TrainingDiverged
from escp.learner.agent import Agent


@dataclass(frozen=True)
class Episode:
    """A finished training episode."""

    ret: float
    length: int
    task_id: int


class Collector:
    """Steps the training env with the agent and stores what it sees."""

    def __init__(self, env: NonstationaryEnv, agent: Agent, replay: ReplayBuffer, seed: int):
        self.env, self.agent, self.replay = env, agent, replay
        self.rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(11,)))
        self.obs: np.ndarray | None = None
        self.task_id = 0
        self.first = True
        self.ret, self.length = 0.0, 0
        self.dropped = 0  # blow-up steps not stored

    @property
    def at_episode_start(self) -> bool:
        return self.obs is None

    def step(self, random_action: bool) -> Episode | None:
        """One env step; returns the episode if this step ended it."""
        if self.obs is None:
            self.obs, info = self.env.reset()
            self.task_id, self.first = int(info["task_id"]), True
            self.ret, self.length = 0.0, 0
            self.agent.reset()
        if random_action:
            action = self.agent.act_randomly(self.obs, self.rng)
        else:  # the task is fixed within a training episode: its context is the env's
            context = self.env.contexts[self.task_id]
            action = self.agent.act(self.obs, deterministic=False, context=context)
        try:
            next_obs, reward, terminated, truncated, info = self.env.step(action)
        except ValueError:  # the wrapper refuses non-finite actions: weights gone non-finite
            if np.isfinite(action).all():
                raise
            raise TrainingDiverged(
                f"the policy produced a non-finite action {action.tolist()}; the run stops and "
                f"its last checkpoint is kept"
            ) from None
        if info.get("sim_unstable"):
            self.dropped += 1
        else:
            self.replay.add(
                self.obs,
                self.agent.last_action[0],
                reward,
                next_obs,
                terminated,
                self.task_id,
                self.first,
                memory=None if self.agent.memory is None else self.agent.memory[0],
            )
            self.ret += float(reward)
            self.first = False  # a dropped first step leaves the next stored one first
        self.length += 1
        self.obs = next_obs
        if terminated or truncated:
            self.obs = None
            return Episode(self.ret, self.length, self.task_id)
        return None

    def state_dict(self) -> dict:
        """RNG states of the collector and its env; valid at an episode start."""
        return {
            "rng": json.dumps(self.rng.bit_generator.state),
            "env": self.env.rng_state(),
            "dropped": self.dropped,
        }

    def load_state_dict(self, state: dict) -> None:
        self.rng.bit_generator.state = json.loads(state["rng"])
        self.env.set_rng_state(state["env"])
        self.dropped = int(state["dropped"])
        self.obs = None
