"""dm (the paper's baseline): a GRU's z and a model f(s, a, z) predict s' - s, over the whole
episode in the paper's form (`--encoder.full-history False`: ESCP's window); the policy and the
critic see z."""

from __future__ import annotations

from dataclasses import dataclass, field

from escp.algos.encoders import baseline_context, baseline_encoder, episode_memory_unpackable
from escp.algos.spec import AlgoSpec
from escp.core.config import (
    DmObjective,
    EncoderSAC,
    EpisodeMemory,
    EscpEncoder,
    WindowEncoderConfig,
)
from escp.learner.contexts import ContextModel
from escp.objectives import DynamicsObjective


@dataclass(frozen=True)
class DmEncoder(EpisodeMemory, EscpEncoder):
    """dm's encoder: ESCP's, over the whole episode in the paper's form."""


@dataclass(frozen=True)
class DmConfig(WindowEncoderConfig):
    """dm: a GRU's z and a model f(s, a, z) predict s' - s; the policy and the critic see z."""

    algo: str = "dm"
    encoder: DmEncoder = field(default_factory=DmEncoder)
    sac: EncoderSAC = field(default_factory=EncoderSAC)
    objective: DmObjective = field(default_factory=DmObjective)


def context_model(config: DmConfig, obs_dim, act_dim, task_contexts, device) -> ContextModel:
    obj = config.objective
    encoder = baseline_encoder(config, obs_dim, act_dim)
    objective = DynamicsObjective(
        obs_dim, act_dim, config.encoder.latent_dim, obj.dynamics_hidden, obj.ema
    )
    return baseline_context(config, encoder, objective, task_contexts, device)


SPEC = AlgoSpec(
    "dm",
    context_model,
    "DM (the paper's: a GRU over the whole episode; --encoder.full-history False: ESCP's "
    "window) and a model f(s, a, z) predict s' - s; policy and critic see z",
    DmConfig,
    unpackable_because=episode_memory_unpackable,
)
