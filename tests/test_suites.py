"""Suites: the contract of make, gymnasium registration, check_env, vector envs, the CLI."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import escp
from escp.cli import envs_table, main
from escp.envs import SUITES, Suite, gym_id, make
from escp.errors import ConfigError

SUITE_NAMES = [
    "gridworld",
    "gridworld-diagonal",
    "halfcheetah-gravity",
    "hopper-gravity",
    "walker2d-gravity",
    "ant-gravity",
    "humanoid-gravity",
    "halfcheetah-gravity-damping",
]


def test_the_suites_have_the_paper_defaults():
    assert list(SUITES) == SUITE_NAMES
    assert SUITES["gridworld"].num_train == 16 and SUITES["gridworld"].num_test == 16
    for name in SUITE_NAMES[2:]:
        s = SUITES[name]
        assert (s.num_train, s.num_test, s.num_ood) == (40, 40, 40)
        assert (s.train_limit, s.ood_limit, s.period) == (3.0, 4.0, 100)
        assert s.env_id.endswith("-v5")
    assert SUITES["halfcheetah-gravity-damping"].params == ("gravity", "dof_damping_1_dim")


@pytest.mark.filterwarnings("ignore:.*different from the unwrapped")  # the wrapper is what we check
@pytest.mark.parametrize("name", SUITE_NAMES)
@pytest.mark.parametrize("changing", [False, True])
def test_check_env_passes(name, changing):
    env = make(name, split="test", changing=changing, period=3, seed=0)
    check_env(env, skip_render_check=True)
    _, info = env.reset(seed=1)
    assert set(info) >= {"context", "task_id", "changed"}
    assert info["context"].shape == (env.space.dim,)


def test_reset_context_is_the_first_tasks_and_episodes_are_1000_steps():
    env = make("halfcheetah-gravity", split="ood", changing=True, seed=0)
    _, info = env.reset(seed=0, options={"task_id": 4})
    np.testing.assert_allclose(info["context"], env.tasks[4] / 3.0, rtol=1e-6)
    for t in range(1000):
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        assert not terminated and truncated == (t == 999)
        assert info["changed"] == (t % 100 == 0 and t > 0)


def test_suites_are_registered_with_gymnasium():
    env = gym.make(gym_id("halfcheetah-gravity"), split="test", changing=True, period=5)
    _, info = env.reset(seed=0)
    for _ in range(6):
        _, _, _, _, info = env.step(env.action_space.sample())
    assert info["changed"]  # step 5 switched
    grid = gym.make("escp/GridWorld-v0")
    assert grid.spec.max_episode_steps == 300


@pytest.mark.parametrize("vector_cls", [gym.vector.SyncVectorEnv, gym.vector.AsyncVectorEnv])
def test_works_inside_gymnasium_vector_envs(vector_cls):
    def factory():
        return make("halfcheetah-gravity", split="test", changing=True, period=4, seed=0)

    envs = vector_cls([factory] * 2)
    try:
        _, info = envs.reset(seed=0)
        assert info["context"].shape == (2, 1)
        for _ in range(4):
            _, _, _, _, info = envs.step(envs.action_space.sample())
            assert not info["changed"].any()
        _, _, _, _, info = envs.step(envs.action_space.sample())  # step 4: the first change
        assert info["changed"].all()
        assert info["task_id"].shape == (2,)
    finally:
        envs.close()


def test_unknown_suite_and_split_are_refused_with_choices():
    with pytest.raises(ConfigError, match="unknown suite 'cheetah'.*halfcheetah-gravity"):
        make("cheetah")
    with pytest.raises(ConfigError, match="unknown split 'val'.*train, test, ood"):
        make("gridworld", split="val")


def test_custom_suites_validate_before_building():
    with pytest.raises(ConfigError, match="not a gymnasium MuJoCo env"):
        Suite("cartpole", "CartPole-v1", ("gravity",))
    with pytest.raises(ConfigError, match="unknown parameter"):
        Suite("x", "Hopper-v5", ("mass",))
    with pytest.raises(ConfigError, match="train_limit"):
        Suite("x", "Hopper-v5", ("gravity",), train_limit=0)
    custom = Suite("ant-mass", "Ant-v5", ("body_mass",), num_train=3)
    assert custom.make().tasks.shape == (3, custom.make().space.dim)


def test_escp_envs_lists_the_seven_suites(capsys):
    assert main(["envs"]) == 0
    out = capsys.readouterr().out
    assert out == envs_table() + "\n"
    for name in SUITE_NAMES:
        assert f"\n{name} " in out


def test_cli_prints_bad_input_without_a_traceback(capsys):
    assert main(["demo", "--suite", "nope"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("escp: error: unknown suite 'nope'") and "Traceback" not in err
    assert main(["demo", "--suite", "gridworld", "--period", "0"]) == 2


def test_demo_prints_the_context_changes(capsys):
    assert main(["demo", "--suite", "gridworld", "--steps", "120", "--period", "50"]) == 0
    out = capsys.readouterr().out
    assert "step    0:" in out and "step   50:" in out and "step  100:" in out


def test_package_exposes_envs():
    assert escp.envs.make is make


def _live_dynamics(env):
    base = env.unwrapped
    if hasattr(base, "wind"):
        return base.wind.astype(float).tolist()
    return [float(base.model.opt.gravity[2]), *base.model.dof_damping.tolist()]


@pytest.mark.filterwarnings("ignore:.*different from the unwrapped")
@pytest.mark.parametrize("name", SUITE_NAMES)
def test_an_env_rebuilt_from_its_spec_keeps_its_physics(name):
    env = make(name, split="test", changing=True, period=3, seed=2)
    copies = [gym.make(env.spec), env.spec.make(), gym.make(gym_id(name), **env.spec.kwargs)]
    for copy in copies:
        assert copy.spec.kwargs == env.spec.kwargs
        for e in (env, copy):
            e.reset(seed=0, options={"task_id": 1})
        for _ in range(4):  # through a change, drawn by each env's own schedule generator
            action = env.action_space.sample()
            _, _, _, _, info = env.step(action)
            _, _, _, _, copy_info = copy.step(action)
        assert copy_info["task_id"] == info["task_id"]
        np.testing.assert_array_equal(copy_info["context"], info["context"])
        assert _live_dynamics(copy) == _live_dynamics(env)  # the live model follows the task


@pytest.mark.filterwarnings("ignore:.*different from the unwrapped")
@pytest.mark.filterwarnings("ignore:.*maximum value is infinity")
@pytest.mark.parametrize("name", SUITE_NAMES)
def test_gymnasium_checker_passes_on_the_registered_ids(name):
    env = gym.make(gym_id(name), split="test", changing=True, period=3)
    check_env(env.unwrapped if env.unwrapped is env else env, skip_render_check=True)
    check_env(env.spec.make(), skip_render_check=True)


def test_a_custom_suite_rebuilds_from_its_spec():
    custom = Suite("hopper-mass", "Hopper-v5", ("body_mass",), num_train=3)
    env = custom.make(seed=1)
    copy = gym.make(env.spec)
    np.testing.assert_array_equal(copy.tasks, env.tasks)
    env.reset(options={"task_id": 2})
    copy.reset(options={"task_id": 2})
    np.testing.assert_array_equal(copy.unwrapped.model.body_mass, env.unwrapped.model.body_mass)
