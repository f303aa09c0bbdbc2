"""The encoders and context models entries share: the windowed encoder of `--encoder.*`, the
encoder context over it, and osi's and dm's whole-episode form of both."""

from __future__ import annotations

import numpy as np
import torch

from escp.core.config import Config, WindowEncoderConfig
from escp.core.nets import (
    ContextEncoder,
    WindowEncoder,
    WindowMLPEncoder,
    cpu_bf16_available,
    transition_features,
)
from escp.learner.contexts import ContextModel, EncoderContext
from escp.objectives import EncoderObjective


def uses_bf16(config: Config) -> bool:
    """`--precision bf16` on a CPU that has bf16 matrix units (else the run trains in fp32)."""
    return config.precision == "bf16" and cpu_bf16_available()


def make_window_encoder(
    config: Config, obs_dim: int, act_dim: int, latent_dim: int | None = None, bounded=True
) -> WindowEncoder:
    """The windowed encoder of `--encoder.kind`: the GRU, or the MLP over the whole window."""
    enc = config.encoder
    features = transition_features(obs_dim, act_dim)
    latent_dim = enc.latent_dim if latent_dim is None else latent_dim
    bf16 = uses_bf16(config)
    skip = obs_dim if enc.step_input == "authors" else 0  # (a, s') of each (s, a, s')
    if enc.kind == "mlp":
        hidden = (enc.pre_hidden, enc.gru_hidden)
        return WindowMLPEncoder(features, enc.history, hidden, latent_dim, bounded, bf16, skip)
    return ContextEncoder(features, enc.pre_hidden, enc.gru_hidden, latent_dim, bounded, bf16, skip)


def make_encoder_context(
    config: Config,
    encoder: WindowEncoder,
    objective: EncoderObjective,
    task_contexts: np.ndarray,
    device: torch.device,
    *,
    actor_gradient: bool | None = None,
    critic_reads_task_mean: bool | None = None,
    episode_memory: bool = False,
) -> EncoderContext:
    """Where an entry leaves a choice (None), the run's settings decide it."""
    if actor_gradient is None:
        actor_gradient = not config.sac.stop_policy_gradient
    if critic_reads_task_mean is None:
        critic_reads_task_mean = config.sac.critic_context == "task_mean"
    return EncoderContext(
        config,
        encoder,
        objective,
        len(task_contexts),
        device,
        actor_gradient=actor_gradient,
        critic_reads_task_mean=critic_reads_task_mean,
        episode_memory=episode_memory,
    )


def baseline_encoder(
    config: WindowEncoderConfig,
    obs_dim: int,
    act_dim: int,
    latent_dim: int | None = None,
    bounded=True,
) -> ContextEncoder | WindowMLPEncoder:
    """osi's and dm's encoder: the windowed one, or with `encoder.full_history` (the paper's
    form) the same GRU carried over the whole episode (its settings that exclude the window's are
    refused with the configuration: EpisodeMemory.check_together)."""
    return make_window_encoder(config, obs_dim, act_dim, latent_dim, bounded)


def baseline_context(config, encoder, objective, task_contexts, device) -> ContextModel:
    """osi's and dm's context: the critic reads the sample's latent; over the whole episode
    in the paper's form (`encoder.full_history`)."""
    choices = {"critic_reads_task_mean": False, "episode_memory": config.encoder.full_history}
    return make_encoder_context(config, encoder, objective, task_contexts, device, **choices)


def episode_memory_unpackable(config: Config) -> str:
    """osi's and dm's paper form carries one seed's GRU state over each episode."""
    if config.encoder.full_history:
        return (
            "its GRU carries one seed's state over the episode (--encoder.full-history False, "
            "ESCP's window, packs)"
        )
    return ""
