"""The wrapper that makes any env of a task space non-stationary, mid-episode if asked.

On reset and every step, `info` carries `context` (the true context vector of the task in
force), `task_id` (its index in the task list) and `changed` (True on the step at which a new
task took effect). Agents must not read them unless their method allows it (OSI's target,
evaluation metrics). An action that is not finite or lies outside the action space is a
ValueError (MuJoCo would clamp it silently while gymnasium's reward uses the raw value: 1e30
costs -6e59). Any MuJoCo warning during a step (a blow-up, full buffers, a bad control) ends the
episode as truncated with `info["sim_unstable"] = True` and reward 0; the transition is not real
and collectors drop it.
"""

from __future__ import annotations

import json
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium.envs.registration import EnvSpec

from escp.envs.params import TaskSpace
from escp.envs.schedule import Schedule, Stationary
from escp.errors import ConfigError

_SCHEDULE_STREAM = 7  # spawn key that separates the schedule's draws from the simulator's


def _schedule_rng(seed: int | None) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(_SCHEDULE_STREAM,)))


class NonstationaryEnv(gym.Wrapper):
    """Runs `env` under the tasks of `space`, switching between them as `schedule` says.

    Args:
        env: the env whose dynamics `space` changes (its live model for MuJoCo).
        space: the task space bound to `env`.
        tasks: the task list [n, space.dim] this env draws from.
        schedule: when and to what the task changes; `Stationary()` by default.
        seed: seeds the first reset when it is called without a seed, so that a fresh env is
            reproducible. `reset(options={"task_id": i})` starts an episode on task i.
        spec: how to build this env again from plain arguments (`Suite.make` gives the suite's
            gymnasium id and its arguments). The task space is bound to this env's live model,
            so the wrapper never records it: without a spec, `env.spec` is None.
    """

    def __init__(
        self,
        env: gym.Env,
        space: TaskSpace,
        tasks: np.ndarray,
        schedule: Schedule | None = None,
        seed: int | None = None,
        spec: EnvSpec | None = None,
    ):
        gym.Wrapper.__init__(self, env)
        self._rebuild_spec = spec
        self.space = space
        self.tasks = space.check_tasks(tasks)
        self.schedule = schedule if schedule is not None else Stationary()
        if not isinstance(self.schedule, Schedule):
            raise ConfigError(
                f"schedule must be an escp Schedule, got {type(self.schedule).__name__}"
            )
        self.schedule.validate(len(self.tasks))
        self.contexts = space.context(self.tasks).astype(np.float32)
        self.contexts.flags.writeable = False
        self._context_rows = list(self.contexts)
        data = getattr(env.unwrapped, "data", None)
        # A live view of the simulator's warning counters (mj_resetData zeroes them in place).
        self._warning_counts = data.warning.number if isinstance(data, mujoco.MjData) else None
        space_of_actions = env.action_space
        if not isinstance(space_of_actions, gym.spaces.Box):
            raise ConfigError(f"the env needs a Box action space, got {space_of_actions}")
        low, high = (
            space_of_actions.low.astype(np.float64),
            space_of_actions.high.astype(np.float64),
        )
        self._action_shape = space_of_actions.shape  # the property walks the wrapper chain
        slack = 1e-6  # float rounding of a scaled tanh action
        # Python floats: for a handful of numbers, a loop beats numpy's per-call dispatch.
        self._action_bounds = list(
            zip((low - slack).tolist(), (high + slack).tolist(), strict=True)
        )
        self._pending_seed = seed
        self._rng = _schedule_rng(seed)
        self._step = 0
        self._next_change: int | None = None
        self.task_id = 0
        self.unstable_count = 0  # simulator blow-ups over this env's lifetime

    @property
    def spec(self) -> EnvSpec | None:
        """The spec that `gym.make(env.spec)` rebuilds this env from: a fresh model, a task space
        bound to it, and the same tasks (None for a wrapper built by hand)."""
        return self._rebuild_spec

    @property
    def num_tasks(self) -> int:
        return len(self.tasks)

    @property
    def context(self) -> np.ndarray:
        """The context vector of the task in force."""
        # a copy: users keep what info hands them (check_env: infos share nothing)
        return self._context_rows[self.task_id].copy()

    def _set_task(self, task_id: int) -> None:
        self.task_id = task_id
        self.space.apply(self.tasks[task_id])

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is None and self._pending_seed is not None:
            seed = self._pending_seed
        self._pending_seed = None
        if seed is not None:
            self._rng = _schedule_rng(seed)
        task_id, self._next_change = self.schedule.start(self._rng, self.num_tasks)
        if options and "task_id" in options:
            task_id = int(options["task_id"])
            if not 0 <= task_id < self.num_tasks:
                raise ConfigError(
                    f"task_id {task_id} is out of range; valid: 0..{self.num_tasks - 1}"
                )
        self._set_task(task_id)  # before the inner reset, so its forward pass sees the new model
        self._step = 0
        inner_options = {k: v for k, v in options.items() if k != "task_id"} if options else None
        obs, info = self.env.reset(seed=seed, options=inner_options)
        self._last_obs = obs
        info.update(context=self.context, task_id=self.task_id, changed=False)
        return obs, info

    def rng_state(self) -> str:
        """The generators of the schedule and the inner env, as JSON (for checkpoints)."""
        inner = self.env.unwrapped.np_random.bit_generator.state
        return json.dumps({"schedule": self._rng.bit_generator.state, "env": inner})

    def set_rng_state(self, state: str) -> None:
        """Continue from `rng_state()`: the next reset without a seed draws what it would have."""
        states = json.loads(state)
        self._rng.bit_generator.state = states["schedule"]
        generator = np.random.Generator(np.random.PCG64())
        generator.bit_generator.state = states["env"]
        self.env.unwrapped.np_random = generator
        self._pending_seed = None

    def step(self, action):
        # The hot path (about 2.5 us here against some 35 us of HalfCheetah's physics): between
        # changes, the action's bounds, one comparison and a few dict writes.
        action = np.asarray(action)  # a list or a CPU tensor steps the inner env as an array
        if action.shape != self._action_shape or not all(
            low <= value <= high
            for value, (low, high) in zip(action.ravel().tolist(), self._action_bounds, strict=True)
        ):  # NaN fails too
            self._refuse(action)
        changed = False
        if self._step == self._next_change:
            task_id, self._next_change = self.schedule.switch(
                self._step, self.task_id, self._rng, self.num_tasks
            )
            # a change is one of the dynamics: ids that share a context (the diagonal world's
            # winds) switch without one
            changed = not np.array_equal(self.contexts[task_id], self.contexts[self.task_id])
            self._set_task(task_id)
        self._step += 1
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self._warning_counts is not None and np.count_nonzero(self._warning_counts):
            # Any simulator warning (bad state, bad control such as 1e30, full buffers) means
            # the step is not a real transition. mj_resetData (every env reset) clears the
            # counters, so a count is this episode's.
            obs, reward, truncated = self._blow_up(info)
        self._last_obs = obs
        info["context"] = self._context_rows[self.task_id].copy()
        info["task_id"] = self.task_id
        info["changed"] = changed
        return obs, reward, terminated, truncated, info

    def _refuse(self, action) -> None:
        values = np.asarray(action, dtype=np.float64)
        if values.shape != self.action_space.shape:
            raise ValueError(
                f"action must have shape {self.action_space.shape} ({self.action_space}), "
                f"got shape {values.shape}"
            )
        problem = "finite numbers" if not np.isfinite(values).all() else "inside the action space"
        raise ValueError(
            f"action must be {problem} {self.action_space}, got {values.tolist()} (MuJoCo "
            f"would clamp it, but the reward would be computed from the raw value)"
        )

    def _blow_up(self, info: dict) -> tuple[Any, float, bool]:
        # MuJoCo resets the state itself when it blows up; what it returns is not a transition.
        self.unstable_count += 1
        info["sim_unstable"] = True
        info["sim_unstable_count"] = self.unstable_count
        return self._last_obs, 0.0, True
