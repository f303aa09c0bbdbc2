"""A CURL-style contrastive encoder loss (Laskin et al. 2020), the paper's second ablation.

Windows of the same training task are positive pairs, all others negatives. Queries are the
online encoder's latents; keys come from a momentum copy of the encoder (no gradient); the
similarity is bilinear, q^T W k, with W learned. Each query has every same-task key in the batch
as a positive (its own window's key among them), so the loss is the multi-positive InfoNCE.
"""

from __future__ import annotations

import copy

import torch
from torch import nn

from escp.core.nets import WindowEncoder
from escp.objectives.base import EncoderObjective, ObjectiveOutput, tracked_task_latents


def contrastive_loss(
    query_BZ: torch.Tensor, key_BZ: torch.Tensor, similarity_ZZ: torch.Tensor, task_id
) -> tuple[torch.Tensor, torch.Tensor]:
    """-mean_i mean_{j same task} log softmax_j(q_i W k_j): (loss, the share of queries whose
    most similar key is of their own task)."""
    logits_BB = query_BZ @ similarity_ZZ @ key_BZ.T
    logits_BB = logits_BB - logits_BB.max(dim=1, keepdim=True).values.detach()
    log_prob = logits_BB - torch.logsumexp(logits_BB, dim=1, keepdim=True)
    positive = (task_id.unsqueeze(0) == task_id.unsqueeze(1)).to(log_prob.dtype)
    loss = -((positive * log_prob).sum(1) / positive.sum(1)).mean()
    best = logits_BB.argmax(dim=1)
    accuracy = (task_id[best] == task_id).to(log_prob.dtype).mean()
    return loss, accuracy.detach()


class ContrastiveObjective(EncoderObjective):
    """Owns W and the momentum key encoder; the online encoder is the context's."""

    packable = False  # its loss is written for one seed's batch

    def __init__(self, encoder: WindowEncoder, latent_dim: int, momentum: float, ema: float):
        super().__init__()
        self.similarity = nn.Parameter(torch.rand(latent_dim, latent_dim))  # CURL's init
        self.key_encoder = copy.deepcopy(encoder).requires_grad_(False)
        self.momentum, self.ema = momentum, ema

    def forward(self, z_BZ, batch, zbar_MZ, seen_M, replay_size):
        with torch.no_grad():  # the key of z for s reads the same H transitions
            key_BZ = self.key_encoder.last(batch.windows_BTD[:, :-1])
        loss, accuracy = contrastive_loss(z_BZ, key_BZ, self.similarity, batch.task_id)
        zbar, seen = tracked_task_latents(z_BZ, batch.task_id, zbar_MZ, seen_M, self.ema)
        return ObjectiveOutput(loss, {"contrastive_accuracy": accuracy}, zbar, seen)

    def after_step(self, encoder: nn.Module) -> None:
        """key <- (1 - m) key + m online."""
        with torch.no_grad():
            torch._foreach_lerp_(
                list(self.key_encoder.parameters()), list(encoder.parameters()), self.momentum
            )
