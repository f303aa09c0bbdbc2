"""PEARL's context (Rakelly et al. 2019): a posterior over z from a set of transitions.

Each transition gives a Gaussian factor N(mu_n, var_n); the posterior is their product with the
unit prior N(0, I), which does not depend on the order of the transitions and narrows as more
arrive. The encoder learns through the critic's loss and a KL term to the prior. Pure functions;
the context model that owns the factor network is `escp.learner.contexts.PearlContext`.
Shape letters: B batch, K transitions of a context, Z latent dim.
"""

from __future__ import annotations

import torch


def gaussian_posterior(
    mu_BKZ: torch.Tensor,
    var_BKZ: torch.Tensor,
    mask_BK: torch.Tensor,
    scale_B: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """(mean, var) [B, Z] of N(0, I) x prod_k N(mu_k, var_k) over the factors where `mask`.

    `scale_B` multiplies the factors' natural parameters: K transitions drawn from n stand for
    all n with scale n / K (an unbiased estimate of the sums the exact posterior needs)."""
    weight = mask_BK.unsqueeze(-1).to(mu_BKZ.dtype) / var_BKZ
    if scale_B is not None:
        weight = weight * scale_B[:, None, None]
    precision = 1.0 + weight.sum(1)
    return (weight * mu_BKZ).sum(1) / precision, 1.0 / precision


def add_factor(mean_BZ, var_BZ, mu_BZ, factor_var_BZ) -> tuple[torch.Tensor, torch.Tensor]:
    """The posterior after one more transition's factor: (mean, var) [B, Z]."""
    precision = 1.0 / var_BZ + 1.0 / factor_var_BZ
    return (mean_BZ / var_BZ + mu_BZ / factor_var_BZ) / precision, 1.0 / precision


def kl_to_unit_gaussian(mean_BZ: torch.Tensor, var_BZ: torch.Tensor) -> torch.Tensor:
    """Mean over the batch of KL(N(mean, var) || N(0, I)), summed over the latent's components."""
    return 0.5 * (var_BZ + mean_BZ.pow(2) - 1.0 - var_BZ.log()).sum(-1).mean()
