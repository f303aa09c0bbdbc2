"""escp-dyn (ours, beyond the paper): ESCP's loss plus dm's dynamics model through z."""

from __future__ import annotations

from dataclasses import dataclass, field

from escp.algos.encoders import make_encoder_context, make_window_encoder
from escp.algos.escp import EscpConfig
from escp.algos.spec import AlgoSpec
from escp.core.config import EscpDynLoss
from escp.learner.contexts import ContextModel
from escp.objectives import EscpObjective, dynamics_model


@dataclass(frozen=True)
class EscpDynConfig(EscpConfig):
    """escp-dyn: ESCP's, with a dynamics model through z in its loss."""

    algo: str = "escp-dyn"
    objective: EscpDynLoss = field(default_factory=EscpDynLoss)


def context_model(config: EscpDynConfig, obs_dim, act_dim, task_contexts, device) -> ContextModel:
    obj = config.objective
    model = dynamics_model(
        obj.dynamics_model, obs_dim, act_dim, config.encoder.latent_dim, obj.dynamics_hidden
    )
    encoder = make_window_encoder(config, obs_dim, act_dim)
    return make_encoder_context(config, encoder, EscpObjective(obj, model), task_contexts, device)


SPEC = AlgoSpec(
    "escp-dyn",
    context_model,
    "ESCP's loss plus dm's dynamics model through z (ours, beyond the paper)",
    EscpDynConfig,
)
