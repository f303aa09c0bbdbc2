"""ESCP learns the grid world within a CI budget, and its latents separate the winds."""

import escp
from escp.config import preset

RANDOM_POLICY_RETURN = 451  # mean of 30 episodes of uniform random actions on the test winds


def test_escp_learns_the_grid_world_and_separates_the_winds(tmp_path):
    config = preset("quick", "gridworld", total_steps=3_000, seed=0)
    results = escp.train(config, tmp_path / "run", progress=False)
    stationary, changing = results["stationary"], results["changing"]
    assert stationary["return_mean"] > 4 * RANDOM_POLICY_RETURN
    assert changing["return_mean"] > 4 * RANDOM_POLICY_RETURN
    assert stationary["latent_between"] > 2 * stationary["latent_within"]
