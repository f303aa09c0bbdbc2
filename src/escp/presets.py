"""The presets: `paper` (the paper's settings for a suite) and `quick` (a smoke run), and an
entry's own budget where it trains by other units (AlgoSpec.budget: promp)."""

from __future__ import annotations

from typing import Any

from escp.algos import ALGOS, check_algo
from escp.config import (
    Config,
    EncoderConfig,
    ObjectiveConfig,
    SACConfig,
    check_choice,
    replace,
)
from escp.envs.suites import get_suite

PRESETS = ("paper", "quick")


def preset(name: str, suite: str = "gridworld", **overrides: Any) -> Config:
    """The named preset for a suite: `paper` (the paper's settings) or `quick` (a smoke run)."""
    check_choice("preset", name, PRESETS)
    check_algo(overrides.get("algo", Config.algo))
    spec = get_suite(suite)
    if spec.is_gridworld:
        # Measured (DESIGN.md): with an auto-tuned temperature the grid world does not learn in
        # 40k steps; a small fixed one and a short horizon reach near-optimal moves. H = 8
        # adapted faster than 16 (docs/escp.md; the paper gives no grid-world H). On `gridworld`
        # lambda = 0.1 lowered the settled error on seen winds from 0.185 to 0.117 and on unseen
        # ones from 0.403 to 0.301 (3 seeds each, docs/escp.md): the variance term holds z near
        # the lagging z_bar and so resists what the log-det asks. In the diagonal world, where
        # task ids share a wind, it did worse (0.071 -> 0.157): there the variance term is what
        # keeps the ids of one wind together, so it keeps lambda = 1. The authors' 1e5-transition
        # gate (authors variant) would exceed the whole budget, so it starts with the updates.
        base = Config(
            suite=suite,
            total_steps=25_000,
            encoder=EncoderConfig(history=8),
            sac=SACConfig(gamma=0.5, init_alpha=0.01, autotune_alpha=False),
            objective=ObjectiveConfig(
                variance_weight=0.1 if suite == "gridworld" else 1.0,
                min_transitions=1_000,
            ),
            replay_capacity=300_000,
        )
    else:
        # The authors' settings: 4000 random steps, updates once 20000 transitions are stored.
        base = Config(
            suite=suite,
            total_steps=2_400_000,
            random_steps=4_000,
            learning_starts=20_000,
            eval_every=50_000,
            eval_envs=10,
            checkpoint_every=50_000,
        )
    own_budget = ALGOS[overrides.get("algo", base.algo)].budget
    if own_budget is not None:  # an entry that trains by other units (promp: on-policy)
        base = own_budget(base, name, spec)
    elif name == "quick":
        base = replace(
            base,
            total_steps=2_000,
            random_steps=500,
            learning_starts=500,
            eval_every=0,
            eval_envs=4,
            checkpoint_every=1_000,
            **{"sac.batch_size": 64, "objective.min_transitions": 500},
        )
    return replace(base, **overrides) if overrides else base
