"""OSI (Yu et al. 2017): the encoder regresses the true context of the transition's task.

The target is a table of the training tasks, chosen by the entry (escp/algos/osi.py,
`objective.osi_target`): each varying parameter min-max normalised to [0, 1] over the training
range, as the authors' code (the paper's form), or `info["context"]` (u / L, [-1, 1] over the
training range: ESCP's window form). It is read by the batch's task ids: the supervised signal
that only this baseline is allowed to see.
"""

from __future__ import annotations

import torch

from escp.objectives.base import (
    EncoderObjective,
    ObjectiveOutput,
    per_task,
    tracked_task_latents,
)


def context_regression_loss(
    predicted_BC: torch.Tensor, true_BC: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean over the batch of the squared error summed over components: (loss, loss detached)."""
    loss = (predicted_BC - true_BC).pow(2).sum(-1).mean(-1)
    return loss, loss.detach()


class ContextRegression(EncoderObjective):
    """MSE between the encoder's output and the true context of the transition's task."""

    def __init__(self, task_contexts_MC: torch.Tensor, ema: float):
        super().__init__()
        self.register_buffer("targets", task_contexts_MC, persistent=False)
        self.ema = ema

    def forward(self, z_BZ, batch, zbar_MZ, seen_M, replay_size):
        loss, error = context_regression_loss(z_BZ, per_task(self.targets, batch.task_id))
        zbar, seen = tracked_task_latents(z_BZ, batch.task_id, zbar_MZ, seen_M, self.ema)
        return ObjectiveOutput(loss, {"context_error": error}, zbar, seen)
