"""What every encoder objective shares: its interface and the moving-average task latents.

An objective trains a context encoder from the latents it gives a replay batch. It is a module so
that the parameters it may own (a dynamics model, a bilinear similarity) are trained by the
encoder's optimizer and saved with it; its loss is computed by a pure function in its own file.
Each objective also returns the moving-average latents z_bar of the training tasks (Eq. 5),
which ESCP's critic reads whether or not the loss uses them.
Shape letters: B batch, M training tasks, Z latent dim. Every function here also reads packed
seeds' tensors (a leading K: z [K, B, Z], task ids [K, B], z_bar [K, M, Z]), each seed's on its
own.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import NamedTuple

import torch
from torch import nn

from escp.core.replay import Batch


class ObjectiveOutput(NamedTuple):
    loss: torch.Tensor  # scalar; backward() reaches the encoder (and the objective's parameters)
    stats: dict[str, torch.Tensor]  # logged as train/<name>
    zbar: torch.Tensor  # [M, Z] after this batch, detached
    seen: torch.Tensor  # [M] bool: tasks that have appeared in some batch


class EncoderObjective(nn.Module, ABC):
    """loss(z of a batch) -> ObjectiveOutput; `after_step` runs after each optimizer step.

    `packable`: whether its loss reads packed seeds' tensors (a leading K) seed by seed, so that
    stacked copies of it (escp/core/packing.py) train K seeds together."""

    packable = True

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


def per_task(table_MC: torch.Tensor, task_id_B: torch.Tensor) -> torch.Tensor:
    """Row task_id[b] of the table [M, C] for each b: [B, C] (packed: [K, M, C] by [K, B])."""
    return torch.take_along_dim(table_MC, task_id_B.long().unsqueeze(-1), dim=-2)


def _flat_task_ids(task_id: torch.Tensor, num_tasks: int) -> torch.Tensor:
    """Task ids [(K,) B] as rows of a [(K x) M] table: seed k's task i is row k M + i."""
    packs = task_id.shape[0] if task_id.dim() == 2 else 1
    offsets = torch.arange(packs, device=task_id.device) * num_tasks
    return (task_id.long().reshape(packs, -1) + offsets.unsqueeze(1)).reshape(-1)


def task_sums(values_BZ: torch.Tensor, task_id: torch.Tensor, num_tasks: int) -> torch.Tensor:
    """Per-task sums [(K,) M, ...] of values [(K,) B, ...], without a loop."""
    lead, rows = task_id.shape[:-1], _flat_task_ids(task_id, num_tasks)
    flat = values_BZ.reshape(rows.numel(), *values_BZ.shape[task_id.dim() :])
    sums = flat.new_zeros(lead.numel() * num_tasks, *flat.shape[1:]).index_add(0, rows, flat)
    return sums.reshape(*lead, num_tasks, *flat.shape[1:])


def task_means(z_BZ: torch.Tensor, task_id: torch.Tensor, num_tasks: int):
    """Per-task batch means [M, Z] (zero where absent) and counts [M], without a loop."""
    sums = task_sums(z_BZ, task_id, num_tasks)
    counts = torch.bincount(
        _flat_task_ids(task_id, num_tasks), minlength=task_id.shape[:-1].numel() * num_tasks
    )
    counts = counts.reshape(*task_id.shape[:-1], num_tasks).to(z_BZ.dtype)
    return sums / counts.clamp(min=1).unsqueeze(-1), counts


def moving_average(zbar_MZ, seen_M, means_MZ, counts_M, eta: float):
    """Eq. 5: z_bar_i <- eta sg(z_bar_i) + (1 - eta) mean_i, for tasks in the batch.

    The result keeps the gradient of the (1 - eta) batch part; a task seen for the first time
    starts from its batch mean (else every z_bar would start at 0 and the log-det at its floor).
    """
    present = counts_M > 0
    base = torch.where(seen_M.unsqueeze(-1), zbar_MZ, means_MZ.detach())
    updated = eta * base + (1.0 - eta) * means_MZ
    return torch.where(present.unsqueeze(-1), updated, zbar_MZ), seen_M | present


def tracked_task_latents(
    z_BZ: torch.Tensor, task_id: torch.Tensor, zbar_MZ, seen_M, eta: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Eq. 5 without gradient: z_bar for a critic, when the loss does not use it."""
    with torch.no_grad():
        means, counts = task_means(z_BZ, task_id, zbar_MZ.shape[-2])
        return moving_average(zbar_MZ, seen_M, means, counts, eta)
