"""Envs stepped in lockstep: one batched choice of actions per step for every env still in its
episode, until all of them have ended. The evaluation (`rollout` below) and ProMP's gathering
(promp.gather) both run their episodes this way and keep what each needs from the steps. (The
training collector steps one env between updates, so it drives its env itself: collect.py.)
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from escp.learner.agent import Agent


@dataclass(frozen=True)
class LockstepStep:
    """One step of every env: E envs, A action dimensions."""

    obs: np.ndarray  # [E, ...] what the actions were chosen on
    actions: np.ndarray  # [E, A] as chosen (before `to_env`)
    active: np.ndarray  # [E] the envs that stepped (the others' episodes had ended)
    rewards: np.ndarray  # [E] NaN where an env did not step
    infos: list[dict[str, Any] | None]  # [E] each stepped env's info, None for the others
    ended: np.ndarray  # [E] the envs whose episode this step ended


def lockstep(
    envs: Sequence[Any],
    obs: np.ndarray,
    choose: Callable[[np.ndarray], np.ndarray],
    to_env: Callable[[np.ndarray], np.ndarray] | None = None,
) -> Iterator[LockstepStep]:
    """Yield each step of one episode in every env, all stepping together, from their first
    observations `obs` [E, ...] (updated in place with each step's next observations):
    `choose(obs)` gives the actions [E, A] of all envs at once, `to_env` maps one env's action
    to what its `step` takes. Envs step in index order. A caller that changes what `choose`
    reads (a context known from the last info) does so from the yielded step."""
    active = np.ones(len(envs), dtype=bool)
    while active.any():
        actions = choose(obs)
        step = LockstepStep(
            obs=obs.copy(),
            actions=actions,
            active=active.copy(),
            rewards=np.full(len(envs), np.nan),
            infos=[None] * len(envs),
            ended=np.zeros(len(envs), dtype=bool),
        )
        for i in np.flatnonzero(active):
            action = actions[i] if to_env is None else to_env(actions[i])
            next_obs, reward, terminated, truncated, info = envs[i].step(action)
            step.rewards[i], step.infos[i] = reward, info
            obs[i] = next_obs
            if terminated or truncated:
                active[i] = False
                step.ended[i] = True
        yield step


def rollout(
    make_env: Callable[[int], object], num_envs: int, agent: Agent, seed: int
) -> dict[str, np.ndarray]:
    """Run one episode in each of `num_envs` envs (env i starts on task i mod n).

    Returns per-env returns [E]; per-step rewards, change flags, true contexts of the task in
    force, its task id and (grid world) action differences [E, T] (NaN after an env's episode
    ended). The agent is given the context of the last step's info (only the oracle reads it),
    so it learns of a change one step after the change took effect, like everyone else.
    """
    envs = [make_env(i) for i in range(num_envs)]
    starts = [
        env.reset(seed=seed + i, options={"task_id": i % env.num_tasks})
        for i, env in enumerate(envs)
    ]
    obs = np.stack([first_obs for first_obs, _ in starts])
    known_context = np.stack([info["context"] for _, info in starts])
    known_task = np.array([info["task_id"] for _, info in starts])
    agent.reset()
    rewards, changes, diffs, latents, contexts, task_ids = [], [], [], [], [], []

    def choose(obs_E):
        actions = agent.act(obs_E, deterministic=True, context=known_context)
        latents.append(agent.latent.copy())
        return actions

    for step in lockstep(envs, obs, choose):
        step_change = np.zeros(num_envs, dtype=bool)
        step_diff = np.full(num_envs, np.nan)
        for i in np.flatnonzero(step.active):
            info = step.infos[i]
            step_change[i] = info["changed"]
            if "optimal_action" in info:
                step_diff[i] = np.abs(info["move"] - info["optimal_action"]).sum() / 3.0
            known_context[i] = info["context"]
            known_task[i] = info["task_id"]
        rewards.append(step.rewards)
        changes.append(step_change)
        diffs.append(step_diff)
        contexts.append(known_context.copy())  # the task that governed this step
        task_ids.append(known_task.copy())
    for env in envs:
        env.close()
    rewards_ET = np.stack(rewards, axis=1)
    return {
        "returns": np.nansum(rewards_ET, axis=1),
        "rewards": rewards_ET,
        "changed": np.stack(changes, axis=1),
        "action_diff": np.stack(diffs, axis=1),
        "latents": np.stack(latents, axis=1),
        "contexts": np.stack(contexts, axis=1),
        "task_ids": np.stack(task_ids, axis=1),
        "active": ~np.isnan(rewards_ET),
    }
