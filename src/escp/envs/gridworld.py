"""The paper's wind grid world (Luo et al. 2022, Fig. 3), with all 25 winds.

11x11 cells; the reward of the cell reached is 10 minus its Manhattan distance to the centre;
each episode starts in a uniformly random cell. The authors' encodings are kept so that results
compare with theirs: observation ((x - 5) / 5, (y - 5) / 5), action Box(-1, 1, (2,)) mapped per
axis to the move clip(trunc(4a), -3, 3), context (x_w, y_w) / 2. Next cell =
clip(cell + move + wind, 0, 10) per axis. Unlike the authors' code, the wind's y component is
used (their `set_task` read (w[0], w[0]): only the 5 diagonal winds ever occurred).
"""

from __future__ import annotations

import itertools
from typing import ClassVar

import gymnasium as gym
import numpy as np

from escp.envs.params import TaskSpace, check_limits, split_rng
from escp.errors import ConfigError

SIZE = 11
CENTRE = 5
MAX_MOVE = 3
EPISODE_STEPS = 300
WIND_LIMIT = 2  # training and test winds: both components in {-2..2}
OOD_WIND_LIMIT = 3  # OOD winds: at least one component of magnitude 3


def _clip(x: np.ndarray, low: int, high: int) -> np.ndarray:
    """np.clip's values; np.clip costs ~25 us on a 2-vector, three times a step (a third of the
    grid world's step time, measured)."""
    return np.minimum(np.maximum(x, low), high)


def action_to_move(action: np.ndarray) -> np.ndarray:
    """Per axis clip(trunc(4a), -3, 3): the authors' uneven bins (0 covers (-0.25, 0.25))."""
    return _clip(np.trunc(4.0 * np.asarray(action, dtype=np.float64)), -MAX_MOVE, MAX_MOVE).astype(
        np.int64
    )


def optimal_move(cell: np.ndarray, wind: np.ndarray) -> np.ndarray:
    """The move that lands closest to the centre. Greedy is optimal: the reward depends only on
    the distance after the move, per axis, and a move of 3 always outweighs a wind of up to 3."""
    return _clip(CENTRE - np.asarray(cell) - np.asarray(wind), -MAX_MOVE, MAX_MOVE).astype(np.int64)


def cell_reward(cell: np.ndarray) -> float:
    """10 minus the Manhattan distance of `cell` to the centre."""
    return float(10 - np.abs(np.asarray(cell) - CENTRE).sum())


class GridWorldEnv(gym.Env):
    """The grid world; `set_wind` changes the dynamics from the next step on.

    info: `move` (the move the action became) and `optimal_action` (the optimal move from the
    cell before the step under the wind in force), both integer 2-vectors.
    """

    metadata: ClassVar[dict] = {"render_modes": ["ansi"]}

    def __init__(self, wind: tuple[int, int] = (0, 0), render_mode: str | None = None):
        self.observation_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.render_mode = render_mode
        self.wind = np.zeros(2, dtype=np.int64)
        self.set_wind(wind)
        self.cell = np.full(2, CENTRE, dtype=np.int64)

    def set_wind(self, wind) -> None:
        wind = np.asarray(wind)
        if (
            wind.shape != (2,)
            or not np.all(wind == np.round(wind))
            or np.abs(wind).max() > MAX_MOVE
        ):
            raise ConfigError(f"wind must be two integers in [-{MAX_MOVE}, {MAX_MOVE}], got {wind}")
        self.wind = wind.astype(np.int64)

    def _obs(self) -> np.ndarray:
        return ((self.cell - CENTRE) / CENTRE).astype(np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.cell = self.np_random.integers(0, SIZE, size=2)
        return self._obs(), {}

    def step(self, action):
        move = action_to_move(action)
        best = optimal_move(self.cell, self.wind)
        self.cell = _clip(self.cell + move + self.wind, 0, SIZE - 1)
        info = {"move": move, "optimal_action": best}
        return self._obs(), cell_reward(self.cell), False, False, info

    def render(self):
        rows = []
        for y in range(SIZE - 1, -1, -1):
            rows.append("".join("A" if (x, y) == tuple(self.cell) else "." for x in range(SIZE)))
        return "\n".join(rows) + f"\nwind {tuple(int(w) for w in self.wind)}"


def _winds(limit: int) -> np.ndarray:
    return np.array(list(itertools.product(range(-limit, limit + 1), repeat=2)), dtype=np.float64)


class WindSpace(TaskSpace):
    """The grid world's tasks: integer winds. Train and test each draw distinct winds from the 25
    with |w| <= 2 (independently, so they may overlap); OOD draws distinct winds with at least one
    component of magnitude 3.

    `diagonal`: the authors' world, winds (w, w) only (their `set_task` read the first component
    twice). Its 5 in-range winds are shared by many task ids, as in their code: each split draws
    its ids with replacement after taking every wind of its pool once, so every test wind is a
    training wind; OOD holds (3, 3) and (-3, -3)."""

    names = ("wind_x", "wind_y")

    def __init__(
        self,
        env: gym.Env,
        train_limit: float = WIND_LIMIT,
        ood_limit: float = OOD_WIND_LIMIT,
        diagonal: bool = False,
    ):
        check_limits(train_limit, ood_limit)
        base = env.unwrapped
        if not isinstance(base, GridWorldEnv):
            raise ConfigError(f"wind tasks need the escp grid world, got {type(base).__name__}")
        if int(ood_limit) != ood_limit or int(train_limit) != train_limit or ood_limit > MAX_MOVE:
            raise ConfigError(
                f"grid-world wind limits must be integers with ood_limit <= {MAX_MOVE}, "
                f"got {train_limit}, {ood_limit}"
            )
        self._env = base
        self.train_limit, self.ood_limit = int(train_limit), int(ood_limit)
        self.diagonal = diagonal

    def pool(self, split: str) -> np.ndarray:
        """All winds a split may draw from."""
        if split == "ood-paper":  # the whole broader range, inside included
            pool = _winds(self.ood_limit)
        elif split != "ood":
            pool = _winds(self.train_limit)
        else:
            broad = _winds(self.ood_limit)
            pool = broad[np.abs(broad).max(axis=1) > self.train_limit]
        return pool[pool[:, 0] == pool[:, 1]] if self.diagonal else pool

    def sample(self, split: str, n: int, seed: int) -> np.ndarray:
        rng = split_rng(seed, split)
        pool = self.pool(split)
        if self.diagonal:
            if n < len(pool):
                raise ConfigError(
                    f"the diagonal world's {split} split needs at least {len(pool)} tasks (one "
                    f"per wind), {n} requested"
                )
            index = np.concatenate(
                [np.arange(len(pool)), rng.integers(len(pool), size=n - len(pool))]
            )
            return pool[rng.permutation(index)]
        if n > len(pool):
            raise ConfigError(
                f"the {split} split has only {len(pool)} distinct winds, {n} requested"
            )
        return pool[rng.choice(len(pool), size=n, replace=False)]

    def context(self, tasks: np.ndarray) -> np.ndarray:
        return np.asarray(tasks, dtype=np.float64) / WIND_LIMIT

    def normalised_parameters(self, contexts: np.ndarray) -> np.ndarray:
        wind = np.asarray(contexts, dtype=np.float64) * WIND_LIMIT
        return (wind + self.train_limit) / (2 * self.train_limit)

    def apply(self, task: np.ndarray) -> None:
        self._env.set_wind(np.asarray(task).astype(np.int64))

    def describe(self, task: np.ndarray) -> str:
        return f"wind ({int(task[0])}, {int(task[1])})"
