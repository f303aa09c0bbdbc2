"""MuJoCo parameter spaces: sampling by split, applying mid-episode, contexts, bad input."""

import re

import gymnasium as gym
import mujoco
import numpy as np
import pytest
import torch

from escp.envs import Explicit, MujocoParams, NonstationaryEnv, Stationary, make
from escp.envs.params import PARAMETERS
from escp.errors import ConfigError


def _env(params, tasks, schedule, env_id="HalfCheetah-v5"):
    base = gym.make(env_id)
    space = MujocoParams(base, params)
    return NonstationaryEnv(base, space, np.asarray(tasks, dtype=float), schedule, seed=3)


def _rollout(env, steps, seed=11):
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=5)
    observations = [obs]
    for _ in range(steps):
        obs, *_ = env.step(rng.uniform(-1, 1, env.action_space.shape))
        observations.append(obs)
    return np.array(observations)


@pytest.mark.parametrize("param", ["gravity", "dof_damping", "body_mass"])
def test_change_at_step_k_shapes_the_trajectory_from_step_k_plus_1(param):
    k = 7
    base = gym.make("HalfCheetah-v5")
    dim = MujocoParams(base, (param,)).dim
    tasks = [np.zeros(dim), np.full(dim, 2.0)]
    changed = _rollout(_env((param,), tasks, Explicit(((0, 0), (k, 1)))), 15)
    unchanged = _rollout(_env((param,), tasks, Explicit(((0, 0),))), 15)
    # observations[i] is what step i returned (i = 0 is reset); step k+1 is the (k+1)-th call.
    np.testing.assert_array_equal(changed[: k + 1], unchanged[: k + 1])
    assert not np.allclose(changed[k + 1], unchanged[k + 1])


def test_apply_writes_multipliers_of_the_defaults():
    base = gym.make("HalfCheetah-v5")
    model = base.unwrapped.model
    default_damping = model.dof_damping.copy()
    space = MujocoParams(base, ("gravity", "dof_damping_1_dim"))
    assert space.dim == 2 and space.names == ("gravity", "dof_damping_1_dim")
    space.apply(np.array([1.0, -2.0]))
    np.testing.assert_allclose(model.opt.gravity, [0, 0, -9.81 * 1.5])
    np.testing.assert_allclose(model.dof_damping, default_damping * 1.5**-2)
    space.apply(np.array([0.0, 0.0]))  # multipliers apply to the defaults, never compound
    np.testing.assert_allclose(model.opt.gravity, [0, 0, -9.81])
    np.testing.assert_allclose(model.dof_damping, default_damping)


def test_per_row_parameters_skip_rows_that_are_zero_by_default():
    base = gym.make("HalfCheetah-v5")
    model = base.unwrapped.model
    space = MujocoParams(base, ("dof_damping",))
    assert space.dim == int(np.count_nonzero(model.dof_damping)) == 6
    assert space.names[0] == "dof_damping[bthigh]"
    assert MujocoParams(base, ("body_mass",)).dim == model.nbody - 1  # the world has no mass


def test_mass_change_updates_derived_constants_without_touching_the_state():
    base = gym.make("HalfCheetah-v5")
    model, data = base.unwrapped.model, base.unwrapped.data
    base.reset(seed=0)
    for _ in range(5):
        base.step(base.action_space.sample())
    state = (data.qpos.copy(), data.qvel.copy(), data.time)
    invweight = model.dof_invweight0.copy()
    space = MujocoParams(base, ("body_mass",))
    space.apply(np.full(space.dim, 2.0))
    assert model.body_subtreemass[0] == pytest.approx(model.body_mass.sum())
    assert not np.allclose(model.dof_invweight0, invweight)  # heavier bodies: smaller inv. weight
    np.testing.assert_array_equal(data.qpos, state[0])
    np.testing.assert_array_equal(data.qvel, state[1])
    assert data.time == state[2]


def test_splits_lie_in_their_ranges_and_are_reproducible():
    base = gym.make("HalfCheetah-v5")
    space = MujocoParams(base, ("gravity", "dof_damping_1_dim"), train_limit=3.0, ood_limit=4.0)
    train, test, ood = (space.sample(s, 200, seed=0) for s in ("train", "test", "ood"))
    for tasks in (train, test):
        assert tasks.shape == (200, 2) and np.abs(tasks).max() <= 3.0
        assert np.abs(space.context(tasks)).max() <= 1.0
    assert np.abs(ood).max() <= 4.0
    assert np.all(np.abs(ood).max(axis=1) > 3.0)  # every OOD task lies outside the training box
    assert np.all(np.abs(space.context(ood)).max(axis=1) > 1.0)
    np.testing.assert_array_equal(train, space.sample("train", 200, seed=0))
    assert not np.allclose(train, test)
    assert not np.allclose(train, space.sample("train", 200, seed=1))


def test_same_seed_gives_same_tasks_and_trajectories():
    def run(seed):
        env = make("halfcheetah-gravity", split="test", changing=True, period=10, seed=seed)
        env.action_space.seed(0)
        obs, info = env.reset()
        trace = [obs.copy()]
        ids = [info["task_id"]]
        for _ in range(35):
            obs, _, _, _, info = env.step(env.action_space.sample())
            trace.append(obs.copy())
            ids.append(info["task_id"])
        return env.tasks, np.array(trace), ids

    tasks_a, trace_a, ids_a = run(0)
    tasks_b, trace_b, ids_b = run(0)
    np.testing.assert_array_equal(tasks_a, tasks_b)
    np.testing.assert_array_equal(trace_a, trace_b)
    assert ids_a == ids_b
    tasks_c, _, _ = run(1)
    assert not np.allclose(tasks_a, tasks_c)


def test_blow_up_ends_the_episode_as_truncated_without_a_fake_transition(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo writes MUJOCO_LOG.TXT into the working directory
    env = _env(("gravity",), [[80.0]], Stationary())  # gravity x 1.5**80: certain blow-up
    obs, _ = env.reset(seed=0)
    for _ in range(20):
        next_obs, reward, terminated, truncated, info = env.step(np.zeros(6))
        if info.get("sim_unstable"):
            break
        obs = next_obs
    assert info["sim_unstable"] and truncated and not terminated
    assert reward == 0.0 and env.unstable_count == 1 == info["sim_unstable_count"]
    np.testing.assert_array_equal(next_obs, obs)  # the last real observation, not MuJoCo's reset
    assert np.isfinite(next_obs).all()


def test_a_non_finite_action_is_refused_and_a_huge_one_is_a_blow_up(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    env = _env(("gravity",), [[0.0]], Stationary())
    env.reset(seed=0)
    for bad in (np.full(6, np.nan), np.array([np.inf, 0, 0, 0, 0, 0])):
        with pytest.raises(ValueError, match="action must be finite numbers"):
            env.step(bad)
    with pytest.raises(ValueError, match="action must be inside the action space"):
        env.step(np.full(6, 1e30))  # MuJoCo clamps it; the reward would be -6e59
    for shape in [(5,), (1, 6), (6, 1), ()]:
        with pytest.raises(
            ValueError, match=rf"action must have shape \(6,\).*got shape {re.escape(str(shape))}"
        ):
            env.step(np.zeros(shape))
    with pytest.raises(ValueError, match="action must be inside the action space"):
        env.step(np.full(6, 1.0 + 1e-3))  # just outside the bounds
    _, reward, _, _, info = env.step(np.ones(6))  # the bounds themselves are fine
    assert np.isfinite(reward) and not info.get("sim_unstable")
    for same in ([0.5] * 6, torch.full((6,), 0.5)):  # a list or a CPU tensor is an array
        _, reward, _, _, _ = env.step(same)
        assert np.isfinite(reward)


def test_any_simulator_warning_is_a_blow_up(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    env = _env(("gravity",), [[0.0]], Stationary())
    obs, _ = env.reset(seed=0)
    env.unwrapped.data.warning[mujoco.mjtWarning.mjWARN_CONTACTFULL].number = 1
    next_obs, reward, _, truncated, info = env.step(np.zeros(6))
    assert info["sim_unstable"] and truncated and reward == 0.0
    np.testing.assert_array_equal(next_obs, obs)


def test_unknown_parameter_is_refused_with_the_valid_names():
    base = gym.make("HalfCheetah-v5")
    with pytest.raises(ConfigError, match="unknown parameter 'wind'.*gravity"):
        MujocoParams(base, ("wind",))
    with pytest.raises(ConfigError, match="at least one parameter"):
        MujocoParams(base, ())


@pytest.mark.parametrize(("train", "ood"), [(0.0, 4.0), (-1.0, 4.0), (3.0, 3.0), (3.0, 0.0)])
def test_bad_limits_are_refused(train, ood):
    with pytest.raises(ConfigError, match="limit"):
        MujocoParams(gym.make("HalfCheetah-v5"), ("gravity",), train, ood)


def test_env_without_a_mujoco_model_is_refused():
    with pytest.raises(ConfigError, match="CartPole-v1.*no MuJoCo model"):
        MujocoParams(gym.make("CartPole-v1"), ("gravity",))


def test_every_declared_parameter_builds_on_halfcheetah():
    base = gym.make("HalfCheetah-v5")
    for name in PARAMETERS:
        space = MujocoParams(base, (name,))
        space.apply(space.sample("train", 1, seed=0)[0])
        assert len(space.names) == space.dim >= 1
    assert isinstance(base.unwrapped.model, mujoco.MjModel)


def test_the_papers_ood_split_draws_the_whole_broader_range_most_of_it_inside():
    base = gym.make("HalfCheetah-v5")
    space = MujocoParams(base, ("gravity",), train_limit=3.0, ood_limit=4.0)
    paper = space.sample("ood-paper", 4000, seed=0)
    assert np.abs(paper).max() <= 4.0 and np.abs(paper).max() > 3.9
    inside = np.mean(np.abs(paper[:, 0]) <= 3.0)
    assert 0.72 < inside < 0.78  # U(-4, 4) against U(-3, 3): three in four
    np.testing.assert_array_equal(paper, space.sample("ood-paper", 4000, seed=0))
    # a split of its own: the other splits draw what they drew before it existed
    first_ood = space.sample("ood", 3, seed=0)
    np.testing.assert_allclose(first_ood, space.sample("ood", 3, seed=0))
    assert not np.allclose(paper[:3], first_ood)
