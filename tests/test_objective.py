"""The encoder loss (Eqs. 5-6) and its authors variant, on hand-made numbers."""

import math
from dataclasses import replace

import pytest
import torch

from escp.core.config import EscpLoss
from escp.objectives.escp import (
    escp_authors_loss,
    escp_paper_loss,
    moving_average,
    rbf_logdet,
    task_means,
)

PAPER = EscpLoss(variance_weight=1.0, rbf_alpha=80.0, jitter=1e-3, ema=0.995)
AUTHORS = EscpLoss(variant="authors", consistency_weight=50.0, diversity_weight=0.025, std_gate=0.1)


def test_task_means_match_a_loop():
    z = torch.tensor([[1.0, 2.0], [3.0, 4.0], [10.0, 0.0], [0.0, 0.0]])
    task = torch.tensor([0, 0, 2, 2])
    means, counts = task_means(z, task, num_tasks=4)
    torch.testing.assert_close(means, torch.tensor([[2.0, 3.0], [0, 0], [5.0, 0.0], [0, 0]]))
    assert counts.tolist() == [2, 0, 2, 0]


def test_moving_average_follows_eq5_and_starts_new_tasks_at_their_mean():
    zbar = torch.tensor([[1.0, 1.0], [0.0, 0.0], [7.0, 7.0]])
    seen = torch.tensor([True, False, True])
    means = torch.tensor([[3.0, -1.0], [2.0, 4.0], [0.0, 0.0]])
    counts = torch.tensor([5.0, 2.0, 0.0])
    new, seen_new = moving_average(zbar, seen, means, counts, eta=0.9)
    torch.testing.assert_close(new[0], 0.9 * zbar[0] + 0.1 * means[0])
    torch.testing.assert_close(new[1], means[1])  # first seen: its batch mean
    torch.testing.assert_close(new[2], zbar[2])  # absent: unchanged
    assert seen_new.tolist() == [True, True, True]


def test_identical_latents_score_worse_on_the_logdet_than_separated_ones():
    identical = torch.zeros(8, 2)
    separated = torch.stack(
        [torch.tensor([math.cos(a), math.sin(a)]) for a in torch.arange(8) * 2 * math.pi / 8]
    )
    every = torch.ones(len(identical), dtype=torch.bool)
    low = rbf_logdet(identical, every, 80.0, 1e-3)
    high = rbf_logdet(separated, every, 80.0, 1e-3)
    assert torch.isfinite(low) and low < high
    assert high == pytest.approx(8 * math.log(1.001), abs=1e-3)  # R ~ identity
    assert low == pytest.approx(math.log(8.001) + 7 * math.log(1e-3), rel=1e-4)


def test_paper_loss_prefers_tight_and_separated_tasks():
    task = torch.arange(4).repeat_interleave(16)
    centres = torch.tensor([[-0.5, -0.5], [0.5, -0.5], [-0.5, 0.5], [0.5, 0.5]])
    tight = centres[task] + 0.01 * torch.randn(64, 2)
    spread = centres[task] + 0.3 * torch.randn(64, 2)
    collapsed = 0.01 * torch.randn(64, 2)
    zbar, seen = torch.zeros(4, 2), torch.zeros(4, dtype=torch.bool)
    losses = {
        name: escp_paper_loss(z, task, zbar, seen, PAPER, True)[0]
        for name, z in (("tight", tight), ("spread", spread), ("collapsed", collapsed))
    }
    assert losses["tight"] < losses["spread"] and losses["tight"] < losses["collapsed"]


def test_paper_loss_gradient_reaches_z_through_both_terms():
    task = torch.tensor([0, 0, 1, 1])
    z = torch.tensor([[0.0, 0.0], [0.1, 0.0], [0.05, 0.0], [0.15, 0.0]], requires_grad=True)
    zbar = torch.tensor([[0.05, 0.0], [0.1, 0.0]])
    seen = torch.tensor([True, True])
    loss, stats = escp_paper_loss(z, task, zbar, seen, replace(PAPER, variance_weight=1e-9), True)
    loss.backward()  # log-det alone: gradient through the (1 - eta) batch part of z_bar
    assert z.grad.abs().sum() > 0
    # the log-det pushes the two tasks apart along x
    assert z.grad[:2, 0].sum() > 0 and z.grad[2:, 0].sum() < 0
    assert not stats.zbar.requires_grad


def test_never_nan_when_all_forty_tasks_coincide():
    task = torch.arange(40).repeat(7)[:256]
    z = torch.zeros(256, 2, requires_grad=True)
    loss, stats = escp_paper_loss(
        z, task, torch.zeros(40, 2), torch.zeros(40, dtype=torch.bool), PAPER, True
    )
    loss.backward()
    assert torch.isfinite(loss) and torch.isfinite(z.grad).all() and stats.seen.all()


def test_authors_variant_gates_and_drops_the_logdet_while_spread_is_large():
    task = torch.arange(4).repeat_interleave(8)
    zbar, seen = torch.zeros(4, 2), torch.zeros(4, dtype=torch.bool)
    wide = torch.randn(32, 2, requires_grad=True)
    loss, stats = escp_authors_loss(wide, task, zbar, seen, AUTHORS, enough_data=True)
    assert stats.within >= 0.1
    assert loss.item() == pytest.approx(50 * stats.within.item(), rel=1e-5)  # std term only
    off, _ = escp_authors_loss(wide, task, zbar, seen, AUTHORS, enough_data=False)
    assert off.item() == 0.0
    few = task.clone()
    few[:] = 0  # one task of four in the batch: below half, the loss is off
    gated, _ = escp_authors_loss(wide, few, zbar, seen, AUTHORS, enough_data=True)
    assert gated.item() == 0.0
    narrow = (torch.randn(4, 2)[task] + 0.001 * torch.randn(32, 2)).requires_grad_()
    loss, stats = escp_authors_loss(narrow, task, zbar, seen, AUTHORS, enough_data=True)
    assert stats.within < 0.1
    expected = 50 * stats.within - 0.025 * stats.logdet
    assert loss.item() == pytest.approx(expected.item(), rel=1e-4)
