"""A dynamics term for the encoder: z must let a model predict the next state, linearly in z.

ESCP's loss separates the training tasks but gives their latents no order, so an unseen task can
land near an unrelated code. Predicting s' - s through z ties the latent to what the task does
to the dynamics (the idea of DM / CaDM baselines). The model is affine in z for each (s, a),
f(s, a, z) = h(s, a) + M(s, a) z: an MLP that took z as one more input could decode any
injective code, ordered or not (measured: it left the grid world's codes scrambled), while an
affine map makes z a linear coordinate of the dynamics wherever the task acts linearly (a wind
adds to the move; gravity adds to the acceleration). z at s_t reads transitions before t only: a
prediction, never a copy.
"""

from __future__ import annotations

import torch
from torch import nn

from escp.nets import mlp


class DynamicsModel(nn.Module):
    """f(s, a, z) = h(s, a) + M(s, a) z -> predicted s' - s; M is [obs, Z] per (s, a)."""

    def __init__(self, obs_dim: int, act_dim: int, latent_dim: int, hidden: tuple[int, ...]):
        super().__init__()
        self.obs_dim, self.latent_dim = obs_dim, latent_dim
        self.net = mlp(obs_dim + act_dim, hidden, obs_dim * (1 + latent_dim))

    def forward(self, obs, action, z) -> torch.Tensor:
        out = self.net(torch.cat([obs, action], dim=-1))
        base, slope = out[:, : self.obs_dim], out[:, self.obs_dim :]
        slope_BOZ = slope.reshape(-1, self.obs_dim, self.latent_dim)
        return base + (slope_BOZ @ z.unsqueeze(-1)).squeeze(-1)


def dynamics_loss(
    model: DynamicsModel, obs: torch.Tensor, action: torch.Tensor, next_obs, z: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean squared error of the predicted displacement [B, obs]: (loss, loss detached)."""
    error = model(obs, action, z) - (next_obs - obs)
    loss = error.pow(2).sum(-1).mean()
    return loss, loss.detach()
