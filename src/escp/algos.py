"""Algorithms as registry entries over the one contextual-SAC core.

An entry says what the policy and the critic are given as context and what trains it (a context
model, escp.contexts); the SAC update is shared. Baselines add entries here; they never copy
the training loop.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from escp.config import Config
from escp.contexts import ContextModel, EncoderContext, NoContext, TrueContext

# (config, obs_dim, act_dim, training tasks' contexts [M, C], device) -> the context model
ContextFactory = Callable[[Config, int, int, np.ndarray, torch.device], ContextModel]


@dataclass(frozen=True)
class AlgoSpec:
    """One algorithm: its context model and a line for listings."""

    name: str
    context: ContextFactory
    description: str


def _encoder(config, obs_dim, act_dim, task_contexts, device) -> ContextModel:
    return EncoderContext(config, obs_dim, act_dim, len(task_contexts), device)


def _true(config, obs_dim, act_dim, task_contexts, device) -> ContextModel:
    return TrueContext(torch.tensor(np.array(task_contexts), dtype=torch.float32, device=device))


def _none(config, obs_dim, act_dim, task_contexts, device) -> ContextModel:
    return NoContext(device)


ALGOS: dict[str, AlgoSpec] = {
    spec.name: spec
    for spec in (
        AlgoSpec(
            "escp",
            _encoder,
            "ESCP: variance + log-det encoder loss; policy sees z, critic z_bar",
        ),
        AlgoSpec("sac", _none, "SAC on the state alone: the lower bound"),
        AlgoSpec(
            "oracle",
            _true,
            "SAC given the true context in place of z and z_bar: the upper bound",
        ),
    )
}
