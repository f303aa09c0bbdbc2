"""Named task suites with the paper's defaults, `make`, and their gymnasium registration."""

from __future__ import annotations

import contextlib
import warnings
from dataclasses import dataclass

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium.envs.mujoco import MujocoEnv
from gymnasium.envs.registration import EnvSpec, load_env_creator

from escp.envs.gridworld import EPISODE_STEPS, GridWorldEnv, WindSpace
from escp.envs.nonstationary import NonstationaryEnv
from escp.envs.params import SPLITS, MujocoParams, TaskSpace, check_limits, check_params
from escp.envs.schedule import Periodic, Schedule, Stationary, check_period
from escp.errors import ConfigError, check_choice

GRIDWORLD_ID = "escp/GridWorld-v0"


@dataclass(frozen=True)
class Suite:
    """A base task, what varies in it, and the paper's task counts, ranges and change period."""

    name: str
    env_id: str  # a gymnasium id: a MuJoCo v5 task, or the escp grid world
    params: tuple[str, ...]  # MuJoCo parameter names; ("wind",) or ("wind_diagonal",) for grids
    num_train: int = 40
    num_test: int = 40
    num_ood: int = 40
    train_limit: float = 3.0  # L: u ~ U(-L, L) for train and test tasks
    ood_limit: float = 4.0  # OOD tasks: |u| <= L_ood with at least one component |u| > L
    period: int = 100  # steps between changes in a changing env
    description: str = ""
    # the family of its `paper` preset in escp/algos/presets.py (PAPER): "mujoco" (the authors'
    # MuJoCo budget), "gridworld", "gridworld-diagonal", or "defaults" (every setting's own);
    # `escp train --suite S --help-settings` shows what it gives
    preset: str = "defaults"

    def __post_init__(self):
        check_limits(self.train_limit, self.ood_limit)
        check_period(self.period)
        if not self.is_gridworld:
            check_params(self.params)
            creator = load_env_creator(gym.spec(self.env_id).entry_point)
            if not (isinstance(creator, type) and issubclass(creator, MujocoEnv)):
                raise ConfigError(
                    f"env {self.env_id!r} is not a gymnasium MuJoCo env; physical "
                    f"parameters can vary only in MuJoCo envs such as HalfCheetah-v5"
                )

    @property
    def is_gridworld(self) -> bool:
        return self.env_id == GRIDWORLD_ID

    @property
    def episode_steps(self) -> int:
        """The base task's time limit: the longest history one episode can give."""
        return int(gym.spec(self.env_id).max_episode_steps)

    def num_tasks(self, split: str) -> int:
        check_choice("split", split, SPLITS)
        counts = {"train": self.num_train, "test": self.num_test, "ood": self.num_ood}
        return counts.get(split, self.num_ood)  # ood-paper: as many as ood

    def normalised_parameters(self, contexts: np.ndarray) -> np.ndarray:
        """Each varying parameter's value at these contexts [..., C], min-max normalised over
        the training range to [0, 1] linearly in the value, as the authors' code gives OSI its
        target (TaskSpace.normalised_parameters): the wind for the grid worlds, a default times
        1.5**u for MuJoCo (for gravity, whose tasks with u < 0 then crowd into 23% of the
        range)."""
        env = gym.make(self.env_id)
        try:
            return self.space(env).normalised_parameters(contexts)
        finally:
            env.close()

    def space(self, env: gym.Env) -> TaskSpace:
        """The task space of this suite bound to a built base env."""
        if self.is_gridworld:
            diagonal = self.params == ("wind_diagonal",)
            return WindSpace(env, self.train_limit, self.ood_limit, diagonal=diagonal)
        return MujocoParams(env, self.params, self.train_limit, self.ood_limit)

    def make(
        self,
        split: str = "train",
        changing: bool = False,
        period: int | None = None,
        seed: int = 0,
        *,
        schedule: Schedule | None = None,
        repeat: bool = False,
        tasks: np.ndarray | None = None,
        num_tasks: int | None = None,
        **env_kwargs,
    ) -> NonstationaryEnv:
        """Build the env of one split.

        The task list is fixed by (suite, split, seed, num_tasks). `changing` switches every
        `period` steps (the suite's by default); `repeat` lets a change draw the task in force;
        `schedule` replaces both (e.g. `RandomIntervals`, `Explicit`); `tasks` replaces the
        split's list; `num_tasks` replaces the split's number of tasks.
        """
        check_choice("split", split, SPLITS)
        period = self.period if period is None else period
        check_period(period)
        if schedule is None:
            schedule_in_force = Periodic(period, repeat) if changing else Stationary()
        else:
            schedule_in_force = schedule
        rebuild = self._spec(
            split=split,
            changing=changing,
            period=period,
            seed=seed,
            schedule=schedule,
            repeat=repeat,
            tasks=None if tasks is None else np.asarray(tasks).tolist(),
            num_tasks=num_tasks,
            **env_kwargs,
        )
        with quiet_model_compile():
            base = gym.make(self.env_id, **env_kwargs)
        space = self.space(base)
        if num_tasks is None:
            num_tasks = self.num_tasks(split)
        elif not isinstance(num_tasks, int) or num_tasks < 1:
            raise ConfigError(f"num_tasks must be an integer >= 1, got {num_tasks!r}")
        task_list = space.sample(split, num_tasks, seed) if tasks is None else tasks
        return NonstationaryEnv(base, space, task_list, schedule_in_force, seed=seed, spec=rebuild)

    def _spec(self, **kwargs) -> EnvSpec:
        """The gymnasium spec that builds this env again: its plain arguments only (a suite not
        in SUITES travels as the frozen Suite itself)."""
        registered = SUITES.get(self.name) == self
        suite: str | Suite = self.name if registered else self
        return EnvSpec(
            id=gym_id(self.name),
            entry_point=_make_registered,
            kwargs={"suite": suite, **kwargs},
            disable_env_checker=True,
            order_enforce=False,
        )

    def tasks(self, split: str, seed: int = 0, num_tasks: int | None = None) -> np.ndarray:
        """The task list [n, dim] of a split, as `make` would use it."""
        env = self.make(split, seed=seed, num_tasks=num_tasks)
        try:
            return env.tasks
        finally:
            env.close()


# gymnasium's HalfCheetah XML uses a compiler attribute MuJoCo 3.3+ deprecates; MuJoCo prints it
# (and appends it to MUJOCO_LOG.TXT in the working directory) at every build of the env.
_KNOWN_COMPILE_WARNINGS = ("compiler attribute 'settotalmass' is deprecated",)


@contextlib.contextmanager
def quiet_model_compile():
    """Swallow MuJoCo's known deprecation notice while an env compiles; re-raise others as
    Python warnings. MuJoCo's handler is restored after, so simulation warnings still print."""
    previous = mujoco.get_mju_user_warning()

    def handle(message: str) -> None:
        if not message.startswith(_KNOWN_COMPILE_WARNINGS):
            warnings.warn(f"MuJoCo: {message}", RuntimeWarning, stacklevel=2)

    mujoco.set_mju_user_warning(handle)
    try:
        yield
    finally:
        mujoco.set_mju_user_warning(previous)


def _grid(name: str, winds: str, description: str) -> Suite:
    """A grid-world suite with the paper's 16 tasks per split, |w| <= 2 and OOD |w| = 3."""
    return Suite(
        name,
        GRIDWORLD_ID,
        (winds,),
        num_train=16,
        num_test=16,
        num_ood=16,
        train_limit=2,
        ood_limit=3,
        description=description,
        preset=name,
    )


def _mujoco(name: str, env_id: str, params: tuple[str, ...], what: str) -> Suite:
    return Suite(
        name,
        env_id,
        params,
        description=f"{env_id} with {what} varying",
        preset="mujoco",
    )


SUITES: dict[str, Suite] = {
    s.name: s
    for s in (
        _grid("gridworld", "wind", "11x11 grid world with a wind in {-2..2}^2"),
        _grid(
            "gridworld-diagonal",
            "wind_diagonal",
            "the authors' grid world: winds (w, w), w in -2..2, all in training",
        ),
        _mujoco("halfcheetah-gravity", "HalfCheetah-v5", ("gravity",), "gravity"),
        _mujoco("hopper-gravity", "Hopper-v5", ("gravity",), "gravity"),
        _mujoco("walker2d-gravity", "Walker2d-v5", ("gravity",), "gravity"),
        _mujoco("ant-gravity", "Ant-v5", ("gravity",), "gravity"),
        _mujoco("humanoid-gravity", "Humanoid-v5", ("gravity",), "gravity"),
        _mujoco(
            "halfcheetah-gravity-damping",
            "HalfCheetah-v5",
            ("gravity", "dof_damping_1_dim"),
            "gravity and joint damping",
        ),
    )
}


def get_suite(name: str) -> Suite:
    """The suite called `name`, or ConfigError listing the valid names."""
    check_choice("suite", name, SUITES)
    return SUITES[name]


def make(
    suite: str,
    split: str = "train",
    changing: bool = False,
    period: int | None = None,
    seed: int = 0,
    **kwargs,
) -> NonstationaryEnv:
    """Build a suite's env: `escp.envs.make("halfcheetah-gravity", split="test", changing=True)`.

    See `Suite.make` for the keyword arguments.
    """
    return get_suite(suite).make(split, changing, period, seed, **kwargs)


def gym_id(suite: str) -> str:
    """The gymnasium id under which a suite is registered."""
    return f"escp/{suite}-v0"


def _make_registered(suite: str | Suite, **kwargs) -> NonstationaryEnv:
    chosen = suite if isinstance(suite, Suite) else get_suite(suite)
    return chosen.make(**kwargs)


def register_all() -> None:
    """Register the grid world and every suite with gymnasium (idempotent)."""
    if GRIDWORLD_ID not in gym.registry:
        gym.register(GRIDWORLD_ID, entry_point=GridWorldEnv, max_episode_steps=EPISODE_STEPS)
    for name in SUITES:
        if gym_id(name) not in gym.registry:
            # The inner env already carries its time limit; gymnasium adds no second one.
            gym.register(
                gym_id(name),
                entry_point=_make_registered,
                kwargs={"suite": name},
                disable_env_checker=True,
            )
