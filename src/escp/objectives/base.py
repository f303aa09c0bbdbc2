"""What every encoder objective shares: its interface and the moving-average task latents.

An objective trains a context encoder from the latents it gives a replay batch. It is a module so
that the parameters it may own (a dynamics model, a bilinear similarity) are trained by the
encoder's optimizer and saved with it; its loss is computed by a pure function in its own file.
Each objective also returns the moving-average latents z_bar of the training tasks (Eq. 5),
which ESCP's critic reads whether or not the loss uses them.
Shape letters: B batch, M training tasks, Z latent dim.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import NamedTuple

import torch
from torch import nn

from escp.replay import Batch


class ObjectiveOutput(NamedTuple):
    loss: torch.Tensor  # scalar; backward() reaches the encoder (and the objective's parameters)
    stats: dict[str, torch.Tensor]  # logged as train/<name>
    zbar: torch.Tensor  # [M, Z] after this batch, detached
    seen: torch.Tensor  # [M] bool: tasks that have appeared in some batch


class EncoderObjective(nn.Module, ABC):
    """loss(z of a batch) -> ObjectiveOutput; `after_step` runs after each optimizer step."""

    @abstractmethod
    def forward(
        self,
        z_BZ: torch.Tensor,
        batch: Batch,
        zbar_MZ: torch.Tensor,
        seen_M: torch.Tensor,
        replay_size: int,
    ) -> ObjectiveOutput: ...

    def after_step(self, encoder: nn.Module) -> None:
        """Update what the optimizer does not (a momentum copy of `encoder`)."""


def task_means(z_BZ: torch.Tensor, task_id: torch.Tensor, num_tasks: int):
    """Per-task batch means [M, Z] (zero where absent) and counts [M], without a loop."""
    sums = torch.zeros(num_tasks, z_BZ.shape[1], dtype=z_BZ.dtype, device=z_BZ.device)
    sums = sums.index_add(0, task_id, z_BZ)
    counts = torch.bincount(task_id, minlength=num_tasks).to(z_BZ.dtype)
    return sums / counts.clamp(min=1).unsqueeze(1), counts


def moving_average(zbar_MZ, seen_M, means_MZ, counts_M, eta: float):
    """Eq. 5: z_bar_i <- eta sg(z_bar_i) + (1 - eta) mean_i, for tasks in the batch.

    The result keeps the gradient of the (1 - eta) batch part; a task seen for the first time
    starts from its batch mean (else every z_bar would start at 0 and the log-det at its floor).
    """
    present = counts_M > 0
    base = torch.where(seen_M.unsqueeze(1), zbar_MZ, means_MZ.detach())
    updated = eta * base + (1.0 - eta) * means_MZ
    return torch.where(present.unsqueeze(1), updated, zbar_MZ), seen_M | present


def tracked_task_latents(
    z_BZ: torch.Tensor, task_id: torch.Tensor, zbar_MZ, seen_M, eta: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Eq. 5 without gradient: z_bar for a critic, when the loss does not use it."""
    with torch.no_grad():
        means, counts = task_means(z_BZ, task_id, len(zbar_MZ))
        return moving_average(zbar_MZ, seen_M, means, counts, eta)
