"""Schedules switch exactly on their steps, and info marks each change."""

import numpy as np
import pytest

from escp.envs import Explicit, Periodic, RandomIntervals, Stationary, make
from escp.errors import ConfigError


def _task_trace(env, steps, seed=0):
    _, info = env.reset(seed=seed)
    ids, changed = [info["task_id"]], [info["changed"]]
    for _ in range(steps):
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        ids.append(info["task_id"])
        changed.append(info["changed"])
        assert not terminated and not truncated
    return np.array(ids), np.array(changed)


def test_periodic_switches_every_period_steps_to_another_task():
    env = make("gridworld", split="test", changing=True, period=25)
    ids, changed = _task_trace(env, 299)
    # entry i is what step i-1 reported (entry 0 is reset); step t is governed by task ids[t + 1]
    change_steps = np.flatnonzero(changed) - 1
    assert change_steps.tolist() == [25 * k for k in range(1, 12)]
    assert np.all(ids[1:][change_steps] != ids[1:][change_steps - 1])
    assert len(np.unique(ids)) > 3


def test_periodic_with_repeat_may_keep_the_task_and_then_reports_no_change():
    env = make("gridworld", changing=True, period=1, repeat=True)
    ids, changed = _task_trace(env, 200)
    same = ids[2:] == ids[1:-1]
    assert same.any() and not changed[2:][same].any()
    assert changed[2:][~same].all()


def test_stationary_keeps_one_task_per_episode():
    env = make("gridworld", changing=False)
    ids, changed = _task_trace(env, 299)
    assert len(set(ids)) == 1 and not changed.any()
    first = {int(env.reset(seed=s)[1]["task_id"]) for s in range(30)}
    assert len(first) > 5  # the task is drawn per episode


def test_random_intervals_have_mean_period():
    env = make("halfcheetah-gravity", schedule=RandomIntervals(20.0))
    _, changed = _task_trace(env, 999)
    gaps = np.diff(np.flatnonzero(changed))
    assert 12 < gaps.mean() < 30 and gaps.min() >= 1 and gaps.std() > 5


def test_explicit_schedule_follows_its_list():
    env = make("gridworld", schedule=Explicit(((0, 2), (3, 5), (4, 2), (10, 7))))
    ids, changed = _task_trace(env, 12)
    assert ids[1:].tolist() == [2, 2, 2, 5, 2, 2, 2, 2, 2, 2, 7, 7]
    assert np.flatnonzero(changed).tolist() == [4, 5, 11]


def test_reset_option_picks_the_first_task():
    env = make("gridworld", changing=True)
    for task_id in (0, 7, 15):
        assert env.reset(options={"task_id": task_id})[1]["task_id"] == task_id
    with pytest.raises(ConfigError, match="task_id 16 is out of range"):
        env.reset(options={"task_id": 16})


@pytest.mark.parametrize("period", [0, -5, 2.5])
def test_bad_periods_are_refused(period):
    with pytest.raises(ConfigError, match="period"):
        make("gridworld", changing=True, period=period)
    with pytest.raises(ConfigError, match="period"):
        Periodic(period)


def test_bad_explicit_schedules_are_refused():
    with pytest.raises(ConfigError, match="strictly increase"):
        Explicit(((0, 1), (5, 2), (5, 3)))
    with pytest.raises(ConfigError, match="task indices \\[99\\]"):
        make("gridworld", schedule=Explicit(((0, 99),)))
    with pytest.raises(ConfigError, match="at least 2 tasks"):
        make("gridworld", schedule=Periodic(10), tasks=np.zeros((1, 2)))
    assert make("gridworld", schedule=Stationary(), tasks=np.zeros((1, 2))).num_tasks == 1
