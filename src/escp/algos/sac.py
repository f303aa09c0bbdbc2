"""sac (the lower bound): SAC on the state alone, no context."""

from __future__ import annotations

from escp.algos.spec import AlgoSpec
from escp.core.config import OffPolicyConfig
from escp.learner.contexts import ContextModel, NoContext


def context_model(config: OffPolicyConfig, obs_dim, act_dim, task_contexts, device) -> ContextModel:
    return NoContext(device)


SPEC = AlgoSpec("sac", context_model, "SAC on the state alone: the lower bound")
