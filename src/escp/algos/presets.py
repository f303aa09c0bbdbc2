"""The presets, every value of them in this file: `paper` (the paper's settings for a suite, by
the family its `Suite.preset` names) and `quick` (a smoke run), over each entry's own settings
type; and an entry's own budget where it trains by other units (AlgoSpec.budget: promp).

A preset is typed data: `Values(section, name=value, ...)` sets those settings in every run
whose settings have that section (escp/core/config.py), so one line serves every entry that shares
the section and the others are left as they are. Every other setting keeps its one default.
"""

from __future__ import annotations

from typing import Any

from escp.algos import ALGOS, check_algo
from escp.core.config import (
    Config,
    EscpLoss,
    OffPolicyConfig,
    SACSettings,
    TransitionGRU,
    Values,
    check_choice,
    replace,
)
from escp.envs.suites import get_suite

PRESETS = ("paper", "quick")


def _grid(variance_weight: float) -> tuple[Values, ...]:
    """The grid worlds' paper preset. Measured (docs/escp.md, "Presets"): with an auto-tuned
    temperature the grid world does not learn in 40k steps; a small fixed one and a short
    horizon reach near-optimal moves. H = 8 adapted faster than 16 (docs/escp.md; the paper
    gives no grid-world H). The authors' 1e5-transition gate (authors variant) would exceed the
    whole budget, so it starts with the updates."""
    return (
        Values(Config, total_steps=25_000),
        Values(OffPolicyConfig, replay_capacity=300_000),
        Values(TransitionGRU, history=8),
        Values(SACSettings, gamma=0.5, init_alpha=0.01, autotune_alpha=False),
        Values(EscpLoss, variance_weight=variance_weight, min_transitions=1_000),
    )


# The `paper` preset of each family (Suite.preset).
PAPER: dict[str, tuple[Values, ...]] = {
    "defaults": (),
    # lambda = 0.1 on `gridworld` lowered the settled error on seen winds from 0.185 to 0.117
    # and on unseen ones from 0.403 to 0.301 (3 seeds each, docs/escp.md): the variance term
    # holds z near the lagging z_bar and so resists what the log-det asks. In the diagonal
    # world, where task ids share a wind, it did worse (0.071 -> 0.157): there the variance
    # term is what keeps the ids of one wind together, so it keeps lambda = 1.
    "gridworld": _grid(variance_weight=0.1),
    "gridworld-diagonal": _grid(variance_weight=1.0),
    # The authors' settings: 4000 random steps, updates once 20000 transitions are stored.
    "mujoco": (
        Values(
            Config,
            total_steps=2_400_000,
            eval_every=50_000,
            eval_envs=10,
            checkpoint_every=50_000,
        ),
        Values(OffPolicyConfig, random_steps=4_000, learning_starts=20_000),
    ),
}

# A smoke run: a few thousand steps of small batches, the authors' encoder gate lowered to fit.
QUICK = (
    Values(Config, total_steps=2_000, eval_every=0, eval_envs=4, checkpoint_every=1_000),
    Values(OffPolicyConfig, random_steps=500, learning_starts=500),
    Values(SACSettings, batch_size=64),
    Values(EscpLoss, min_transitions=500),
)


def preset(name: str, suite: str = "gridworld", **overrides: Any) -> Config:
    """The named preset for a suite, of the algorithm's settings type (`algo=`, escp by
    default): `paper` (the paper's settings) or `quick` (a smoke run); `overrides` by name,
    dotted for a section's ('sac.gamma')."""
    check_choice("preset", name, PRESETS)
    algo = overrides.get("algo", Config.algo)
    check_algo(algo)
    spec = get_suite(suite)
    check_choice(f"preset family of suite {suite!r}:", spec.preset, PAPER)
    base = ALGOS[algo].config(suite=suite)
    for values in PAPER[spec.preset]:
        base = values.apply(base)
    own_budget = ALGOS[algo].budget
    if own_budget is not None:  # an entry that trains by other units (promp: on-policy)
        base = own_budget(base, name, spec)
    elif name == "quick":
        for values in QUICK:
            base = values.apply(base)
    return replace(base, **overrides) if overrides else base
