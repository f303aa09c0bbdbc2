"""The presets: `paper` (the paper's settings for a suite: its `Suite.paper_settings`) and
`quick` (a smoke run), and an entry's own budget where it trains by other units
(AlgoSpec.budget: promp)."""

from __future__ import annotations

from typing import Any

from escp.algos import ALGOS, check_algo
from escp.config import Config, check_choice, replace
from escp.envs.suites import get_suite

PRESETS = ("paper", "quick")


def preset(name: str, suite: str = "gridworld", **overrides: Any) -> Config:
    """The named preset for a suite: `paper` (the paper's settings) or `quick` (a smoke run)."""
    check_choice("preset", name, PRESETS)
    check_algo(overrides.get("algo", Config.algo))
    spec = get_suite(suite)
    base = replace(Config(suite=suite), **dict(spec.paper_settings))  # the suite's own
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
