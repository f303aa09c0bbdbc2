"""escp (the paper's method): ESCP's encoder over the last H transitions, its loss (Eq. 6:
variance + log-det over the moving-average task means), a policy that sees z and a critic that
sees z_bar."""

from __future__ import annotations

from dataclasses import dataclass, field

from escp.algos.encoders import make_encoder_context, make_window_encoder
from escp.algos.spec import AlgoSpec
from escp.core.config import EscpEncoder, EscpLoss, EscpSAC, WindowEncoderConfig
from escp.learner.contexts import ContextModel
from escp.objectives import EscpObjective


@dataclass(frozen=True)
class EscpConfig(WindowEncoderConfig):
    """escp: ESCP's encoder, its contextual SAC and its loss (Eq. 6)."""

    algo: str = "escp"
    encoder: EscpEncoder = field(default_factory=EscpEncoder)
    sac: EscpSAC = field(default_factory=EscpSAC)
    objective: EscpLoss = field(default_factory=EscpLoss)


def context_model(config: EscpConfig, obs_dim, act_dim, task_contexts, device) -> ContextModel:
    objective = EscpObjective(config.objective)
    encoder = make_window_encoder(config, obs_dim, act_dim)
    return make_encoder_context(config, encoder, objective, task_contexts, device)


SPEC = AlgoSpec(
    "escp",
    context_model,
    "ESCP (the paper's): variance + log-det encoder loss; policy sees z, critic z_bar",
    EscpConfig,
)
