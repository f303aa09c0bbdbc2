"""`Agent.predict`, Stable-Baselines3's: a gymnasium vector env whose episodes end at different
steps acts as each of its envs would alone, and the state it returns can be passed back."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.wrappers import TimeLimit
from own_settings import its_own

from escp.algos import make_learner
from escp.algos.presets import preset
from escp.envs import get_suite

EPISODE_STEPS = (7, 12, 40)  # each env's episode length: they end at different steps
STEPS = 45
SMALL = {
    "encoder.history": 4,
    "encoder.pre_hidden": 16,
    "encoder.gru_hidden": 16,
    "sac.actor_hidden": (16,),
    "sac.critic_hidden": (16,),
}


def _agent(algo: str):
    config = preset("quick", "gridworld", algo=algo, **its_own(algo, SMALL))
    env = get_suite("gridworld").make("test", changing=True, period=5)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    learner = make_learner(config, obs_dim, act_dim, env.contexts, torch.device("cpu"))
    learner.eval()
    return learner, lambda: learner.agent(obs_dim, env.action_space.low, env.action_space.high)


def _env(steps: int):
    return lambda: TimeLimit(
        get_suite("gridworld").make("test", changing=True, period=5), max_episode_steps=steps
    )


def _alone(new_agent, index: int) -> np.ndarray:
    """The actions env `index` gets when it is driven on its own, reset at each episode's end."""
    env, agent = _env(EPISODE_STEPS[index])(), new_agent()
    obs, _ = env.reset(seed=index)
    actions = []
    for _ in range(STEPS):
        actions.append(agent.act(obs))
        obs, _, terminated, truncated, _ = env.step(actions[-1])
        if terminated or truncated:
            obs, _ = env.reset()
            agent.reset()
    return np.array(actions)


@pytest.mark.parametrize("algo", ["escp", "sac-rnn", "pearl", "sac"])
def test_a_vector_env_with_episodes_ending_apart_acts_as_each_env_alone(algo):
    _, new_agent = _agent(algo)
    envs = gym.vector.SyncVectorEnv(
        [_env(steps) for steps in EPISODE_STEPS],
        autoreset_mode=gym.vector.AutoresetMode.SAME_STEP,  # SB3's VecEnv convention
    )
    agent = new_agent()
    obs, _ = envs.reset(seed=list(range(len(EPISODE_STEPS))))
    state, starts = None, np.ones(len(EPISODE_STEPS), dtype=bool)
    actions, ends = [], 0
    for _ in range(STEPS):
        action, state = agent.predict(obs, state=state, episode_start=starts)
        assert action.dtype == envs.single_action_space.dtype
        actions.append(action)
        obs, _, terminated, truncated, _ = envs.step(action)
        starts = terminated | truncated
        ends += int(starts.any())
    assert ends >= 5  # episodes ended, at different steps
    actions = np.stack(actions, axis=1)  # [E, T, act]
    for index in range(len(EPISODE_STEPS)):
        np.testing.assert_allclose(actions[index], _alone(new_agent, index), atol=1e-5)


def test_the_returned_state_resumes_a_stream_that_another_stream_interrupted():
    _, new_agent = _agent("escp")
    agent = new_agent()
    rng = np.random.default_rng(0)
    stream = [rng.normal(size=(2, agent.obs_dim)) for _ in range(8)]
    other = [rng.normal(size=(2, agent.obs_dim)) for _ in range(3)]
    alone, alone_state = new_agent(), None
    reference = []
    for obs in stream:
        action, alone_state = alone.predict(obs, state=alone_state)
        reference.append(action)
    state = None
    got = []
    for t, obs in enumerate(stream):
        action, state = agent.predict(obs, state=state)
        got.append(action)
        if t == 3:  # the same agent serves another stream in between
            other_state = None
            for obs_other in other:
                _, other_state = agent.predict(obs_other, state=other_state)
    np.testing.assert_allclose(np.array(got), np.array(reference), atol=1e-6)


def test_predict_without_a_state_starts_afresh_as_sb3s_recurrent_policies_do():
    _, new_agent = _agent("escp")
    agent, rng = new_agent(), np.random.default_rng(1)
    first, second = rng.normal(size=(2, 2, agent.obs_dim))
    agent.predict(first)  # a window that holds a transition
    _, carried = agent.predict(second, state=agent.state)
    again, fresh = agent.predict(second)  # state=None: an empty window, as a new agent has
    np.testing.assert_allclose(again, new_agent().predict(second)[0], atol=1e-6)
    assert int(fresh.filled_E.max()) == 0 and int(carried.filled_E.min()) == 1


def test_predict_refuses_observations_starts_and_states_of_the_wrong_shape():
    _, new_agent = _agent("escp")
    agent = new_agent()
    dim = agent.obs_dim
    for wrong in (np.zeros(dim + 1), np.zeros((2, dim + 3)), np.zeros((1, 2, dim))):
        with pytest.raises(ValueError, match=rf"expected \({dim},\) for one env"):
            agent.predict(wrong)
        with pytest.raises(ValueError, match="expected"):
            agent.act(wrong)
    with pytest.raises(ValueError, match="episode_start has 2 entries for 3 env"):
        agent.predict(np.zeros((3, dim)), episode_start=[True, False])
    _, state = agent.predict(np.zeros((3, dim)))
    with pytest.raises(ValueError, match="the state is of 3 env.*observation of 2"):
        agent.predict(np.zeros((2, dim)), state=state)


def test_predict_takes_one_observation_as_act_does():
    _, new_agent = _agent("escp")
    obs = np.zeros(new_agent().obs_dim)
    action, state = new_agent().predict(obs)
    assert action.shape == new_agent().act(obs).shape
    assert state.windows_ETD.shape[0] == 1
