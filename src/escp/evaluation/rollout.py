"""Envs stepped in lockstep: one batched choice of actions per step for every env still in its
episode, until all of them have ended. The evaluation (evaluate.rollout) and ProMP's gathering
(promp.gather) both run their episodes this way and keep what each needs from the steps. (The
training collector steps one env between updates, so it drives its env itself: collect.py.)
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np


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
