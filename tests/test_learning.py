"""Learning within a CI budget, in tests that fail for a policy that ignores the wind.

On the grid world a policy that heads for the centre without the wind already scores about 2200
(the lower bound `sac` scores 0.5 action difference), so returns prove little: these tests read
the action difference to the optimal move on the winds the agent was trained on.
"""

import pytest

import escp
from escp.algos.presets import preset

pytestmark = pytest.mark.heavy  # each trains for minutes (tests/conftest.py runs them first)

RANDOM_POLICY_RETURN = 451  # mean of 30 episodes of uniform random actions on the test winds


def _train(tmp_path, algo, steps, preset_name="quick", **overrides):
    config = preset(preset_name, "gridworld", algo=algo, total_steps=steps, seed=0, **overrides)
    return escp.train(config, tmp_path / algo, progress=False)


BLIND = 0.45  # every wind-blind run measured scored more (sac: 0.486-0.598, 3000 to 25,000 steps)


def _seen_settled(results) -> float:
    """The changing setting's action difference on seen winds, once settled after a change."""
    return results["changing"]["action_diff"]["seen"]["settled"]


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
    assert _seen_settled(oracle) < 0.2
    assert _seen_settled(blind) > BLIND  # no wind-blind policy gets near the optimal moves


@pytest.mark.parametrize("algo", ["osi", "dm"])
def test_osi_and_dm_beat_a_wind_blind_policy_after_a_change(tmp_path, algo):
    # Measured (seeds 0, 1, 2; 8000 steps, batch 128, one thread each): osi 0.112, 0.419,
    # 0.031; dm 0.219, 0.275, 0.099; ESCP's window form, what these were measured with.
    window = {"encoder.full_history": False, "sac.target_latent": "reused"}
    if algo == "osi":
        window["objective.osi_target"] = "context"
    results = _train(tmp_path, algo, 8_000, **{"sac.batch_size": 128, **window})
    assert _seen_settled(results) < BLIND


def test_escp_dyn_beats_a_wind_blind_policy_after_a_change(tmp_path):
    # The grid world's paper preset, seeds 0, 1, 2, one thread each: at 6000 steps 0.075, 0.261,
    # 0.200 (2026-12-22, beside the HalfCheetah study); at 10,000 0.071, 0.156, 0.063
    # (docs/escp.md, "The decision").
    results = _train(tmp_path, "escp-dyn", 6_000, "paper", eval_every=0)
    assert _seen_settled(results) < BLIND
