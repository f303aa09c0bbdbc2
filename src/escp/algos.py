"""Algorithms as registry entries over the one contextual-SAC core.

An entry says which encoder objective trains the context encoder, what the critic is given as
context, and whether policy gradients may reach the encoder. Baselines add entries here; they
never copy the training loop.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class AlgoSpec:
    """How one algorithm routes data and gradients through the shared core."""

    name: str
    objective: str | None  # key of escp.objectives.OBJECTIVES family; None: RL loss only
    critic_context: str  # "task_mean": the moving-average latent of the transition's task
    description: str


ALGOS: dict[str, AlgoSpec] = {
    spec.name: spec
    for spec in (
        AlgoSpec(
            "escp",
            objective="escp",
            critic_context="task_mean",
            description="ESCP: variance + log-det encoder loss; policy sees z, critic z_bar",
        ),
    )
}
