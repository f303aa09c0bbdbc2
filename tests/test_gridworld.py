"""The wind grid world: encodings, dynamics, optimal moves against value iteration, splits."""

import itertools

import numpy as np
import pytest

from escp.envs import make
from escp.envs.gridworld import (
    CENTRE,
    MAX_MOVE,
    SIZE,
    GridWorldEnv,
    WindSpace,
    action_to_move,
    cell_reward,
    optimal_move,
)
from escp.errors import ConfigError

MOVES = np.array(list(itertools.product(range(-MAX_MOVE, MAX_MOVE + 1), repeat=2)))
CELLS = np.array(list(itertools.product(range(SIZE), repeat=2)))


def _value_iteration_q(wind, gamma=0.9, sweeps=200):
    """Q [cells, moves] of the deterministic grid under `wind`, by plain value iteration."""
    nxt = np.clip(CELLS[:, None, :] + MOVES[None, :, :] + np.asarray(wind), 0, SIZE - 1)
    reward = 10 - np.abs(nxt - CENTRE).sum(-1)
    index = nxt[..., 0] * SIZE + nxt[..., 1]
    value = np.zeros(len(CELLS))
    for _ in range(sweeps):
        q = reward + gamma * value[index]
        value = q.max(axis=1)
    return q


@pytest.mark.parametrize("wind", list(itertools.product(range(-2, 3), repeat=2)))
def test_optimal_move_equals_value_iteration(wind):
    q = _value_iteration_q(wind)
    for c, cell in enumerate(CELLS):
        best = np.flatnonzero(np.isclose(q[c], q[c].max()))
        assert len(best) == 1, "within |w| <= 2 the optimal move is unique"
        np.testing.assert_array_equal(optimal_move(cell, wind), MOVES[best[0]])


def test_action_bins_truncate_toward_zero():
    actions = np.array([-1.0, -0.76, -0.74, -0.26, -0.24, 0.0, 0.24, 0.26, 0.5, 0.74, 0.76, 1.0])
    assert action_to_move(actions).tolist() == [-3, -3, -2, -1, 0, 0, 0, 1, 2, 2, 3, 3]


def test_step_follows_clip_of_cell_plus_move_plus_wind():
    env = GridWorldEnv(wind=(2, -1))
    env.reset(seed=0)
    env.cell = np.array([9, 1])
    obs, reward, terminated, truncated, info = env.step(np.array([0.5, -0.5]))  # move (2, -2)
    assert env.cell.tolist() == [10, 0]  # clip(9 + 2 + 2) = 10, clip(1 - 2 - 1) = 0
    np.testing.assert_allclose(obs, [1.0, -1.0])
    assert reward == cell_reward(np.array([10, 0])) == 0.0
    assert info["move"].tolist() == [2, -2]
    assert info["optimal_action"].tolist() == [-3, 3]  # clip(5 - 9 - 2), clip(5 - 1 + 1)
    assert not terminated and not truncated


def test_episodes_last_300_steps_and_start_anywhere():
    env = make("gridworld")
    starts = set()
    for seed in range(40):
        obs, info = env.reset(seed=seed)
        starts.add(tuple(obs))
        assert info["context"].shape == (2,)
    assert len(starts) > 20
    for t in range(300):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        assert not terminated
        assert truncated == (t == 299)


def test_context_is_wind_over_two_and_both_components_are_used():
    env = make("gridworld", split="train", seed=0)
    winds = env.tasks
    assert len(winds) == 16 and len({tuple(w) for w in winds}) == 16
    assert np.any(winds[:, 0] != winds[:, 1])  # not only the authors' diagonal
    np.testing.assert_allclose(env.contexts, winds / 2)
    _, info = env.reset(options={"task_id": 3})
    assert env.unwrapped.wind.tolist() == winds[3].tolist()
    np.testing.assert_allclose(info["context"], winds[3] / 2)


def test_ood_winds_have_a_component_of_magnitude_three():
    env = make("gridworld", split="ood", seed=0)
    assert len(env.tasks) == 16
    assert np.all(np.abs(env.tasks).max(axis=1) == 3)
    assert len(WindSpace(env).pool("ood")) == 49 - 25


def test_bad_winds_are_refused():
    with pytest.raises(ConfigError, match="wind must be two integers"):
        GridWorldEnv(wind=(4, 0))
    with pytest.raises(ConfigError, match="only 25 distinct winds"):
        WindSpace(make("gridworld")).sample("train", 26, seed=0)


def test_the_diagonal_world_shares_its_five_winds_between_task_ids_and_trains_on_all():
    train = make("gridworld-diagonal", split="train", seed=0).tasks
    test = make("gridworld-diagonal", split="test", seed=0).tasks
    ood = make("gridworld-diagonal", split="ood", seed=0).tasks
    assert len(train) == len(test) == len(ood) == 16
    for tasks in (train, test, ood):
        assert np.all(tasks[:, 0] == tasks[:, 1])
    diagonal = {(w, w) for w in range(-2, 3)}
    assert {tuple(w) for w in train} == diagonal  # every wind is in training
    assert {tuple(w) for w in test} <= diagonal
    assert {tuple(w) for w in ood} == {(3, 3), (-3, -3)}
    with pytest.raises(ConfigError, match="at least 5 tasks"):
        make("gridworld-diagonal", split="train", num_tasks=4)


def test_the_grid_world_can_train_on_all_25_winds():
    env = make("gridworld", split="train", num_tasks=25)
    assert {tuple(w) for w in env.tasks} == {(x, y) for x in range(-2, 3) for y in range(-2, 3)}
