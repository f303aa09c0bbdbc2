"""A dynamics term for the encoder: z must let a model f(s, a, z) predict the next state.

ESCP's loss separates the training tasks but gives their latents no order, so an unseen task can
land near an unrelated code. Predicting s' - s from (s, a, z) through z ties the latent to what
the task does to the dynamics (the idea of DM / CaDM baselines), so tasks with similar dynamics
get similar latents. z at s_t reads transitions before t only: a prediction, never a copy.
"""

from __future__ import annotations

import torch
from torch import nn

from escp.nets import mlp


class DynamicsModel(nn.Module):
    """f(s, a, z) -> predicted s' - s."""

    def __init__(self, obs_dim: int, act_dim: int, latent_dim: int, hidden: tuple[int, ...]):
        super().__init__()
        self.net = mlp(obs_dim + act_dim + latent_dim, hidden, obs_dim)

    def forward(self, obs, action, z) -> torch.Tensor:
        return self.net(torch.cat([obs, action, z], dim=-1))


def dynamics_loss(
    model: DynamicsModel, obs: torch.Tensor, action: torch.Tensor, next_obs, z: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean squared error of the predicted displacement [B, obs]: (loss, loss detached)."""
    error = model(obs, action, z) - (next_obs - obs)
    loss = error.pow(2).sum(-1).mean()
    return loss, loss.detach()
