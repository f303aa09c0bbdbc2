"""The lockstep loop that the evaluation and ProMP's gathering share."""

import numpy as np

from escp.evaluation.rollout import lockstep


class CountingEnv:
    """An episode of `length` steps; the observation counts the steps, the reward is the action."""

    def __init__(self, length: int, log: list):
        self.length, self.t, self.log = length, 0, log

    def step(self, action):
        self.t += 1
        self.log.append((self.length, float(action[0])))
        return (
            np.array([self.t], dtype=np.float32),
            float(action[0]),
            False,
            self.t == self.length,
            {"t": self.t},
        )


def test_every_env_steps_until_its_own_episode_ends_in_index_order():
    log = []
    envs = [CountingEnv(n, log) for n in (2, 3, 1)]
    obs = np.zeros((3, 1), dtype=np.float32)
    chosen = []

    def choose(obs_E):
        chosen.append(obs_E.copy())
        return obs_E + 10.0  # the action reads the observation it was chosen on

    steps = list(lockstep(envs, obs, choose, to_env=lambda a: a * 2))
    assert len(steps) == 3  # the longest episode
    assert [s.active.tolist() for s in steps] == [[1, 1, 1], [1, 1, 0], [0, 1, 0]]
    assert [s.ended.tolist() for s in steps] == [[0, 0, 1], [1, 0, 0], [0, 1, 0]]
    # rewards are the env's actions (`to_env` applied); NaN where an env no longer steps
    np.testing.assert_array_equal(steps[1].rewards, [22.0, 22.0, np.nan])
    assert steps[2].infos == [None, {"t": 3}, None]
    # each step keeps the observations its actions were chosen on; obs ends at the last ones
    np.testing.assert_array_equal(steps[1].obs, [[1], [1], [1]])
    np.testing.assert_array_equal(obs, [[2], [3], [1]])
    assert [length for length, _ in log] == [2, 3, 1, 2, 3, 3]  # index order, ended envs skipped
    assert len(chosen) == 3 and steps[0].actions.tolist() == [[10.0], [10.0], [10.0]]
