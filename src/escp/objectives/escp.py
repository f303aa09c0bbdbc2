"""The ESCP encoder loss (Luo et al. 2022, Eqs. 5-6) and the authors' released variant.

Shape letters: B batch, M training tasks, Z latent dim. Both losses are pure: they read the
moving-average latents z_bar [M, Z] and return the updated ones in their stats. Packed seeds'
tensors (a leading K) give one loss per seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from escp.core.config import EscpLoss
from escp.objectives.base import (
    EncoderObjective,
    ObjectiveOutput,
    moving_average,
    per_task,
    task_means,
    task_sums,
)
from escp.objectives.dynamics import dynamics_loss


@dataclass(frozen=True)
class EncoderStats:
    """What an encoder loss reports; `zbar`/`seen` are the moving averages after this batch."""

    within: torch.Tensor  # the within-task term (variance, or pooled std for `authors`)
    logdet: torch.Tensor  # log det of the relational matrix
    zbar: torch.Tensor  # [M, Z], detached
    seen: torch.Tensor  # [M] bool: tasks that have appeared in some batch
    tasks_in_batch: torch.Tensor


def rbf_logdet(
    points_NZ: torch.Tensor,
    included_N: torch.Tensor,
    alpha: float,
    jitter: float,
    element_wise: bool = False,
) -> torch.Tensor:
    """log det(R + jitter I) over the included points, R_ij = exp(-alpha ||p_i - p_j||^2) (or
    the per-dim mean of 1-D kernels). An excluded point's row and column are those of the
    identity, and their log(1 + jitter) is taken back out, so the points [(K,) N, Z] need no
    data-dependent selection (packed seeds have seen different tasks). R is positive
    semi-definite, so with the jitter Cholesky succeeds for any finite points; for non-finite
    ones (a diverging run) the result is NaN, which the learner reports as divergence, instead
    of an exception from inside the factorisation."""
    if points_NZ.dim() == 2:  # one seed: its included points alone, as it always computed
        points_NZ, included_N = points_NZ[included_N], included_N[included_N]
    diff = points_NZ.unsqueeze(-3) - points_NZ.unsqueeze(-2)
    if element_wise:
        kernel = torch.exp(-alpha * diff.pow(2)).mean(-1)
    else:
        kernel = torch.exp(-alpha * diff.pow(2).sum(-1))
    size = points_NZ.shape[-2]
    eye = torch.eye(size, dtype=points_NZ.dtype, device=points_NZ.device)
    both = included_N.unsqueeze(-1) & included_N.unsqueeze(-2)
    kernel = torch.where(both, kernel, eye)
    chol, info = torch.linalg.cholesky_ex(kernel + jitter * eye)
    logdet = 2.0 * torch.log(torch.diagonal(chol, dim1=-2, dim2=-1)).sum(-1)
    logdet = logdet - (size - included_N.sum(-1)) * math.log1p(jitter)  # exact when none is out
    return torch.where(info == 0, logdet, torch.full_like(logdet, float("nan")))


def escp_paper_loss(z_BZ, task_id, zbar_MZ, seen_M, cfg: EscpLoss, enough_data: bool):
    """Eq. 6: lambda sum_i E||z_i - sg(z_bar_i)||^2 - log det R({z_bar_i}) over seen tasks."""
    num_tasks = zbar_MZ.shape[-2]
    means, counts = task_means(z_BZ, task_id, num_tasks)
    zbar_new, seen_new = moving_average(zbar_MZ, seen_M, means, counts, cfg.ema)
    target = per_task(zbar_new.detach(), task_id)
    squared = (z_BZ - target).pow(2).sum(-1)
    per_task_mean = task_sums(squared, task_id, num_tasks) / counts.clamp(min=1)
    variance = per_task_mean.sum(-1)
    logdet = rbf_logdet(zbar_new, seen_new, cfg.rbf_alpha, cfg.jitter)
    loss = cfg.variance_weight * variance - logdet
    stats = EncoderStats(
        variance.detach(), logdet.detach(), zbar_new.detach(), seen_new, (counts > 0).sum(-1)
    )
    return loss, stats


def escp_authors_loss(z_BZ, task_id, zbar_MZ, seen_M, cfg: EscpLoss, enough_data: bool):
    """The released code's loss: 50 x pooled std + w_div x (-log det) of an element-wise RBF over
    the batch means (z_bar for tasks absent from the batch), the log-det dropped while the std is
    >= 0.1, all of it off until enough data is stored and half the tasks are in the batch."""
    num_tasks = zbar_MZ.shape[-2]
    means, counts = task_means(z_BZ, task_id, num_tasks)
    present = counts > 0
    zbar_new, seen_new = moving_average(zbar_MZ, seen_M, means.detach(), counts, cfg.ema)
    squared = (z_BZ - per_task(zbar_new, task_id)).pow(2).sum(-1)
    std = torch.sqrt(squared.sum(-1) / z_BZ.shape[-2:].numel() + 1e-12)
    rows = torch.where(present.unsqueeze(-1), means, zbar_new)
    logdet = rbf_logdet(rows, seen_new, cfg.authors_rbf_alpha, cfg.jitter, element_wise=True)
    diversity = torch.where(
        std < cfg.std_gate, -cfg.diversity_weight * logdet, torch.zeros_like(logdet)
    )
    in_batch = present.sum(-1)
    enough = torch.as_tensor(enough_data, dtype=z_BZ.dtype, device=z_BZ.device)  # [K] packed
    gate = enough * (in_batch >= num_tasks // 2).to(z_BZ.dtype)
    loss = gate * (cfg.consistency_weight * std + diversity)
    stats = EncoderStats(std.detach(), logdet.detach(), zbar_new, seen_new, in_batch)
    return loss, stats


ESCP_LOSSES = {"paper": escp_paper_loss, "authors": escp_authors_loss}


class EscpObjective(EncoderObjective):
    """ESCP's encoder loss (`objective.variant`); given a dynamics model (escp-dyn), plus
    `objective.dynamics_weight` times its error through z (objectives/dynamics.py)."""

    def __init__(self, cfg: EscpLoss, dynamics: nn.Module | None = None):
        super().__init__()
        self.cfg = cfg
        self.dynamics = dynamics

    def forward(self, z_BZ, batch, zbar_MZ, seen_M, replay_size):
        enough = replay_size >= self.cfg.min_transitions
        loss, stats = ESCP_LOSSES[self.cfg.variant](
            z_BZ, batch.task_id, zbar_MZ, seen_M, self.cfg, enough
        )
        logged = {"within": stats.within, "logdet": stats.logdet}
        if self.dynamics is not None:
            model_loss, logged["model_error"] = dynamics_loss(
                self.dynamics, batch.obs, batch.action, batch.next_obs, z_BZ
            )
            loss = loss + self.cfg.dynamics_weight * model_loss
        return ObjectiveOutput(loss, logged, stats.zbar, stats.seen)
