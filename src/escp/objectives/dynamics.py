"""Dynamics terms: z must let a model predict the next state.

Two uses. The `dm` baseline (CaDM / EPI style) trains its encoder by this loss alone, with an MLP
f(s, a, z) -> s' - s. `escp-dyn` adds it to ESCP's loss (weight `objective.dynamics_weight`),
with the same MLP by default or, with `objective.dynamics_model affine`, a model affine in z,
f(s, a, z) = h(s, a) + M(s, a) z. ESCP's loss separates the training tasks but gives their
latents no order; predicting the dynamics ties z to what the task does. Measured on the grid
world (docs/algorithms/escp-dyn.md): the affine model at weight 1 did not order the codes within
25,000 steps, the MLP at weight 10 did. z at s_t reads transitions before t only: a prediction,
never a copy.
"""

from __future__ import annotations

import torch
from torch import nn

from escp.core.nets import mlp
from escp.objectives.base import EncoderObjective, ObjectiveOutput, tracked_task_latents


class AffineDynamics(nn.Module):
    """f(s, a, z) = h(s, a) + M(s, a) z -> predicted s' - s; M is [obs, Z] per (s, a)."""

    def __init__(self, obs_dim: int, act_dim: int, latent_dim: int, hidden: tuple[int, ...]):
        super().__init__()
        self.obs_dim, self.latent_dim = obs_dim, latent_dim
        self.net = mlp(obs_dim + act_dim, hidden, obs_dim * (1 + latent_dim))

    def forward(self, obs, action, z) -> torch.Tensor:
        out = self.net(torch.cat([obs, action], dim=-1))
        base, slope = out[..., : self.obs_dim], out[..., self.obs_dim :]
        slope_BOZ = slope.unflatten(-1, (self.obs_dim, self.latent_dim))
        return base + (slope_BOZ @ z.unsqueeze(-1)).squeeze(-1)


class MlpDynamics(nn.Module):
    """f(s, a, z) -> predicted s' - s, an MLP over [s, a, z] (CaDM's forward model)."""

    def __init__(self, obs_dim: int, act_dim: int, latent_dim: int, hidden: tuple[int, ...]):
        super().__init__()
        self.net = mlp(obs_dim + act_dim + latent_dim, hidden, obs_dim)

    def forward(self, obs, action, z) -> torch.Tensor:
        return self.net(torch.cat([obs, action, z], dim=-1))


def dynamics_loss(
    model: nn.Module, obs: torch.Tensor, action: torch.Tensor, next_obs, z: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean squared error of the predicted displacement [B, obs]: (loss, loss detached)."""
    error = model(obs, action, z) - (next_obs - obs)
    loss = error.pow(2).sum(-1).mean(-1)
    return loss, loss.detach()


class DynamicsObjective(EncoderObjective):
    """The `dm` baseline: the encoder and an MLP model learn to predict s' - s from (s, a, z)."""

    def __init__(self, obs_dim, act_dim, latent_dim, hidden: tuple[int, ...], ema: float):
        super().__init__()
        self.model = MlpDynamics(obs_dim, act_dim, latent_dim, hidden)
        self.ema = ema

    def forward(self, z_BZ, batch, zbar_MZ, seen_M, replay_size):
        loss, error = dynamics_loss(self.model, batch.obs, batch.action, batch.next_obs, z_BZ)
        zbar, seen = tracked_task_latents(z_BZ, batch.task_id, zbar_MZ, seen_M, self.ema)
        return ObjectiveOutput(loss, {"model_error": error}, zbar, seen)


def dynamics_model(kind: str, obs_dim: int, act_dim: int, latent_dim: int, hidden) -> nn.Module:
    """The model of `objective.dynamics_model`: mlp or affine."""
    model = AffineDynamics if kind == "affine" else MlpDynamics
    return model(obs_dim, act_dim, latent_dim, hidden)
