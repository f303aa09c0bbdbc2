"""escp-no-ce (an ablation): ESCP without its encoder loss; the policy gradient trains the
encoder, and the moving averages the critic reads are still kept."""

from __future__ import annotations

from dataclasses import dataclass, field

from escp.algos.encoders import make_encoder_context, make_window_encoder
from escp.algos.spec import AlgoSpec
from escp.core.config import (
    CriticContext,
    EscpEncoder,
    MovingAverage,
    SACSettings,
    TargetLatent,
    WindowEncoderConfig,
)
from escp.learner.contexts import ContextModel
from escp.objectives import NoObjective


@dataclass(frozen=True)
class NoLossSAC(CriticContext, TargetLatent, SACSettings):
    """escp-no-ce's SAC: the policy gradient reaches z (it is what trains the encoder)."""


@dataclass(frozen=True)
class EscpNoCeConfig(WindowEncoderConfig):
    """escp-no-ce: ESCP without its encoder loss; the moving averages are still kept."""

    algo: str = "escp-no-ce"
    encoder: EscpEncoder = field(default_factory=EscpEncoder)
    sac: NoLossSAC = field(default_factory=NoLossSAC)
    objective: MovingAverage = field(default_factory=MovingAverage)


def context_model(config: EscpNoCeConfig, obs_dim, act_dim, task_contexts, device) -> ContextModel:
    encoder = make_window_encoder(config, obs_dim, act_dim)
    objective = NoObjective(config.objective.ema)  # the actor's loss trains the encoder
    return make_encoder_context(
        config, encoder, objective, task_contexts, device, actor_gradient=True
    )


SPEC = AlgoSpec(
    "escp-no-ce",
    context_model,
    "ESCP without its encoder loss: the policy gradient trains the encoder",
    EscpNoCeConfig,
)
