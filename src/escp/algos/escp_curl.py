"""escp-curl (a comparison of ours): ESCP with a contrastive encoder loss in place of its own
(two windows of one task are a positive pair, a momentum key encoder)."""

from __future__ import annotations

from dataclasses import dataclass, field

from escp.algos.encoders import make_encoder_context, make_window_encoder
from escp.algos.escp import EscpConfig
from escp.algos.spec import AlgoSpec
from escp.core.config import ContrastiveLoss
from escp.learner.contexts import ContextModel
from escp.objectives import ContrastiveObjective


@dataclass(frozen=True)
class EscpCurlConfig(EscpConfig):
    """escp-curl: ESCP with a contrastive loss in place of its own."""

    algo: str = "escp-curl"
    objective: ContrastiveLoss = field(default_factory=ContrastiveLoss)


def context_model(config: EscpCurlConfig, obs_dim, act_dim, task_contexts, device) -> ContextModel:
    encoder = make_window_encoder(config, obs_dim, act_dim)
    objective = ContrastiveObjective(
        encoder,
        config.encoder.latent_dim,
        config.objective.contrastive_momentum,
        config.objective.ema,
    )
    return make_encoder_context(config, encoder, objective, task_contexts, device)


SPEC = AlgoSpec(
    "escp-curl",
    context_model,
    "ESCP with a contrastive encoder loss (same task = positive pair)",
    EscpCurlConfig,
    packable=False,
)
