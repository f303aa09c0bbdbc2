"""osi (the paper's baseline): a GRU regresses the task's parameters, over the whole episode in
the paper's form (`--encoder.full-history False`: ESCP's window); the policy and the critic see
the estimate."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from escp.algos.encoders import baseline_context, baseline_encoder, episode_memory_unpackable
from escp.algos.spec import AlgoSpec
from escp.core.config import (
    EncoderSAC,
    EpisodeMemory,
    OsiObjective,
    TransitionGRU,
    WindowEncoderConfig,
    WindowReading,
)
from escp.envs.suites import get_suite
from escp.learner.contexts import ContextModel
from escp.objectives import ContextRegression


@dataclass(frozen=True)
class OsiEncoder(EpisodeMemory, WindowReading, TransitionGRU):
    """osi's encoder: ESCP's, whose latent is the size of the context it regresses, over the
    whole episode in the paper's form."""


@dataclass(frozen=True)
class OsiConfig(WindowEncoderConfig):
    """osi: a GRU regresses the task's parameters; the policy and the critic see the estimate."""

    algo: str = "osi"
    encoder: OsiEncoder = field(default_factory=OsiEncoder)
    sac: EncoderSAC = field(default_factory=EncoderSAC)
    objective: OsiObjective = field(default_factory=OsiObjective)


def regression_target(config: OsiConfig, contexts: np.ndarray) -> np.ndarray:
    """What the encoder regresses at these true contexts [..., C]: the parameters min-max
    normalised over the training range (the authors'), or the context itself."""
    if config.objective.osi_target == "authors":
        return get_suite(config.suite).normalised_parameters(np.asarray(contexts))
    return np.asarray(contexts, dtype=np.float64)


def context_model(config: OsiConfig, obs_dim, act_dim, task_contexts, device) -> ContextModel:
    targets = torch.tensor(regression_target(config, task_contexts), dtype=torch.float32)
    bounded = config.objective.osi_target == "authors"  # [0, 1], through the encoder's tanh
    encoder = baseline_encoder(config, obs_dim, act_dim, targets.shape[1], bounded=bounded)
    objective = ContextRegression(targets, config.objective.ema)
    return baseline_context(config, encoder, objective, task_contexts, device)


SPEC = AlgoSpec(
    "osi",
    context_model,
    "OSI (the paper's: a GRU over the whole episode regresses the normalised parameters; "
    "--encoder.full-history False: ESCP's window); policy and critic see the prediction",
    OsiConfig,
    latent_target=regression_target,
    unpackable_because=episode_memory_unpackable,
)
