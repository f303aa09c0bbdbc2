"""oracle (the upper bound): SAC given the true context in place of z and z_bar."""

from __future__ import annotations

import numpy as np
import torch

from escp.algos.spec import AlgoSpec
from escp.core.config import OffPolicyConfig
from escp.learner.contexts import ContextModel, TrueContext


def context_model(config: OffPolicyConfig, obs_dim, act_dim, task_contexts, device) -> ContextModel:
    return TrueContext(torch.tensor(np.array(task_contexts), dtype=torch.float32, device=device))


SPEC = AlgoSpec(
    "oracle",
    context_model,
    "SAC given the true context in place of z and z_bar: the upper bound",
    upper_bound=True,
)
