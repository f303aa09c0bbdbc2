"""Learning within a CI budget, in tests that fail for a policy that ignores the wind.

On the grid world a policy that heads for the centre without the wind already scores about 2200
(the lower bound `sac` scores 0.5 action difference), so returns prove little: these tests read
the action difference to the optimal move on the winds the agent was trained on.
"""

import escp
from escp.config import preset

RANDOM_POLICY_RETURN = 451  # mean of 30 episodes of uniform random actions on the test winds


def _train(tmp_path, algo, steps, **overrides):
    config = preset("quick", "gridworld", algo=algo, total_steps=steps, seed=0, **overrides)
    return escp.train(config, tmp_path / algo, progress=False)


def test_escp_learns_the_grid_world_and_separates_the_winds(tmp_path):
    results = _train(tmp_path, "escp", 3_000)
    stationary, changing = results["stationary"], results["changing"]
    assert stationary["return_mean"] > 4 * RANDOM_POLICY_RETURN
    assert changing["return_mean"] > 4 * RANDOM_POLICY_RETURN
    # a context that ignores the wind would put every task at the same latent
    assert stationary["latent_between"] > 2 * stationary["latent_within"]


def test_the_sac_core_uses_the_context_it_is_given_and_cannot_do_without_it(tmp_path):
    # Measured (seeds 0, 1, 2; 3000 steps, batch 128, one thread each): oracle 0.067, 0.140,
    # 0.048; sac 0.530, 0.548, 0.598.
    oracle = _train(tmp_path, "oracle", 3_000, **{"sac.batch_size": 128})
    blind = _train(tmp_path, "sac", 3_000, **{"sac.batch_size": 128})
    oracle_error = oracle["changing"]["action_diff"]["seen"]["settled"]
    blind_error = blind["changing"]["action_diff"]["seen"]["settled"]
    assert oracle_error < 0.2
    assert blind_error > 0.4  # no wind-blind policy gets near the optimal moves
