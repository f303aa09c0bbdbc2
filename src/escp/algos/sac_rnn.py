"""sac-rnn (the paper's baseline): SAC whose actor and critic each read the whole episode
through a GRU of their own, trained by the SAC losses alone."""

from __future__ import annotations

from dataclasses import dataclass, field

from escp.algos.spec import AlgoSpec
from escp.core.config import EpisodeMemory, LatentSize, OffPolicyConfig, TransitionGRU
from escp.core.nets import RecurrentEncoder, transition_features
from escp.learner.contexts import ContextModel, RecurrentContext


@dataclass(frozen=True)
class SacRnnEncoder(EpisodeMemory, LatentSize, TransitionGRU):
    """sac-rnn's two GRUs (the actor's and the critic's), each over the whole episode."""


@dataclass(frozen=True)
class SacRnnConfig(OffPolicyConfig):
    """sac-rnn: SAC whose actor and critic each read the episode through a GRU of their own."""

    algo: str = "sac-rnn"
    encoder: SacRnnEncoder = field(default_factory=SacRnnEncoder)


def context_model(config: SacRnnConfig, obs_dim, act_dim, task_contexts, device) -> ContextModel:
    enc = config.encoder
    features = transition_features(obs_dim, act_dim)
    actor, critic = (
        RecurrentEncoder(features, enc.pre_hidden, enc.gru_hidden, enc.latent_dim) for _ in "ac"
    )
    return RecurrentContext(config, actor, critic, device)


SPEC = AlgoSpec(
    "sac-rnn",
    context_model,
    "SAC-RNN: actor and critic each read the episode through their own GRU",
    SacRnnConfig,
    packable=False,
)
