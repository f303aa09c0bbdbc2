"""Networks: MLP, the history-truncated context encoder, the squashed-Gaussian actor, twin Q.

Shape letters: B batch, T time steps of a window, D transition features, Z latent dim. Each also
runs packed (packing.py: K seeds' copies stacked), reading and returning [K, ...] for [...].
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
from torch import nn
from torch.nn import functional as F

from escp.core import fused_gru

LOG_STD_MIN, LOG_STD_MAX = -7.0, 2.0  # the authors' clamp


def cpu_bf16_available() -> bool:
    """Whether this CPU multiplies bfloat16 matrices natively (AVX512-BF16 or AMX), where
    `--precision bf16` pays; elsewhere bf16 would be emulated, slower than float32."""
    return torch.backends.mkldnn.is_available() and torch.ops.mkldnn._is_mkldnn_bf16_supported()


Normal = Callable[[torch.Tensor], torch.Tensor]  # x -> standard normal noise shaped like x


def mlp(inputs: int, hidden: tuple[int, ...], outputs: int) -> nn.Sequential:
    """Linear layers with LeakyReLU between them (the authors' activation)."""
    layers: list[nn.Module] = []
    width = inputs
    for size in hidden:
        layers += [nn.Linear(width, size), nn.LeakyReLU()]
        width = size
    layers.append(nn.Linear(width, outputs))
    return nn.Sequential(*layers)


def transition_features(obs_dim: int, act_dim: int) -> int:
    """Features of one encoder input: the transition (s, a, s')."""
    return 2 * obs_dim + act_dim


class DropLeading(nn.Module):
    """The features after the first `count` of each row: (a, s') of a transition (s, a, s'),
    which is the authors' encoder step (s_k, a_{k-1}) read off our windows."""

    def __init__(self, count: int):
        super().__init__()
        self.count = count

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x[..., self.count :]


def _input_layer(features: int, skip: int, width: int) -> nn.Sequential:
    """Linear -> LeakyReLU over each row's features, the first `skip` of them dropped."""
    layers = [nn.Linear(features - skip, width), nn.LeakyReLU()]
    return nn.Sequential(*([DropLeading(skip)] if skip else []), *layers)


class ContextEncoder(nn.Module):
    """z from transitions: Linear -> LeakyReLU -> GRU (zero initial state) -> Linear -> tanh.

    `bounded=False` drops the tanh, for a latent that predicts a quantity (OSI's context, which
    leaves [-1, 1] out of distribution)."""

    def __init__(
        self,
        features: int,
        pre_hidden: int,
        gru_hidden: int,
        latent_dim: int,
        bounded: bool = True,
        bf16: bool = False,
        skip: int = 0,
    ):
        """`bf16`: the products over all steps of a window (the input layer and the GRU's input
        gates) in bfloat16 while training; the recurrence and everything else in float32.
        `skip`: each row's first features not read (`encoder.step_input` authors: the s of
        each (s, a, s'))."""
        super().__init__()
        self.latent_dim, self.bounded, self.bf16 = latent_dim, bounded, bf16
        self.pre = _input_layer(features, skip, pre_hidden)
        self.gru = nn.GRU(pre_hidden, gru_hidden, batch_first=True)
        self.head = nn.Linear(gru_hidden, latent_dim)

    def _latent(self, hidden: torch.Tensor) -> torch.Tensor:
        out = self.head(hidden)
        return torch.tanh(out) if self.bounded else out

    def forward(self, windows_BTD: torch.Tensor) -> torch.Tensor:
        """Latents after each step of the windows: [B, T, Z] from [B, T, D]."""
        return self._latent(self.gru(self.pre(windows_BTD))[0])

    def _final_state(self, windows_BTD: torch.Tensor) -> torch.Tensor:
        """The GRU's state after the whole window [B, H], from a zero state; trained through
        the fused recurrence (fused_gru.py), time-major so that no step is a strided copy."""
        if not fused_gru.uses_kernel(self.gru, windows_BTD):
            return self.gru(self.pre(windows_BTD))[1][0]
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=self.bf16):
            inputs_TBP = self.pre(windows_BTD.transpose(-3, -2).contiguous())  # [(K,) T, B, P]
        return fused_gru.final_state_time_major(self.gru, inputs_TBP, self.bf16)

    def last(self, windows_BTD: torch.Tensor) -> torch.Tensor:
        """The latent after the whole window: [B, Z]."""
        return self._latent(self._final_state(windows_BTD))

    def pair(self, windows_BTD: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The latent after all but the last step (with gradient) and after all (without):
        one pass, its last step outside autograd, whose backward would carry only zeros."""
        state_BH = self._final_state(windows_BTD[..., :-1, :])
        with torch.no_grad():
            _, next_1BH = self.gru(self.pre(windows_BTD[..., -1:, :]), state_BH.unsqueeze(0))
            next_z = self._latent(next_1BH[0])
        return self._latent(state_BH), next_z

    # The same network over a whole episode (osi's and dm's paper form, `encoder.full_history`):
    # acting carries its state from step to step; an update starts from the state stored with
    # a window's first row and back-propagates through the window (R2D2's stored state).

    @property
    def state_dim(self) -> int:
        return self.gru.hidden_size

    def step(self, transition_BD: torch.Tensor, state_BH: torch.Tensor) -> torch.Tensor:
        """The state after one more transition."""
        return self.gru(self.pre(transition_BD).unsqueeze(-2), state_BH.unsqueeze(0))[1][0]

    def latent(self, state_BH: torch.Tensor) -> torch.Tensor:
        """z of a state."""
        return self._latent(state_BH)

    def pair_from(
        self, windows_BTD: torch.Tensor, valid_BT: torch.Tensor, start_BH: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """`pair` from the state `start` before the window's first row, over its valid rows
        only (those of the transition's episode, a suffix of the window): the latent after all
        but the last (with gradient) and after all (without). Through the compiled recurrence
        the rows before the episode hold the state (zero there: the stored state of such a
        window is the episode's start); through nn.GRU the valid rows are moved to the front
        so that one batched pass reads them, the states after them left unread."""
        if fused_gru.uses_kernel(self.gru, windows_BTD):
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=self.bf16):
                inputs_TBP = self.pre(windows_BTD[..., :-1, :].transpose(-3, -2).contiguous())
            hold_TB = ~valid_BT[..., :-1].transpose(-2, -1)
            state_BH = fused_gru.final_state_time_major(
                self.gru, inputs_TBP, self.bf16, start_BH, hold_TB
            )
            with torch.no_grad():
                next_BH = self.step(windows_BTD[..., -1, :], state_BH)
                next_z = self._latent(next_BH)
            return self._latent(state_BH), next_z
        steps = windows_BTD.shape[-2]
        count_B = valid_BT.sum(-1)  # >= 1: the sampled transition is its episode's
        shift_B = steps - count_B
        rows_BT = torch.arange(steps, device=windows_BTD.device) + shift_B[:, None]
        rows_BT = rows_BT.clamp(max=steps - 1)
        front = windows_BTD.gather(-2, rows_BT.unsqueeze(-1).expand_as(windows_BTD))
        outputs_BTH = self.gru(self.pre(front), start_BH.unsqueeze(0))[0]
        states_BTH = torch.cat([start_BH.unsqueeze(-2), outputs_BTH], dim=-2)  # after 0..T rows
        pick = (count_B - 1).view(-1, 1, 1).expand(-1, 1, states_BTH.shape[-1])
        z = self._latent(states_BTH.gather(-2, pick).squeeze(-2))
        with torch.no_grad():
            next_z = self._latent(states_BTH.gather(-2, pick + 1).squeeze(-2))
        return z, next_z


class WindowMLPEncoder(nn.Module):
    """The fast encoder: an MLP over the flattened window of the last H transitions ->
    Linear -> tanh. It reads exactly what the GRU reads (Eq. 7's principle: the last H
    transitions and nothing older) without stepping through them one by one."""

    def __init__(
        self,
        features: int,
        history: int,
        hidden: tuple[int, ...],
        latent_dim: int,
        bounded: bool = True,
        bf16: bool = False,
        skip: int = 0,
    ):
        """`bf16`: the MLP's products in bfloat16 while training (its output in float32).
        `skip`: each row's first features not read (the authors' step input)."""
        super().__init__()
        self.history, self.latent_dim, self.bounded, self.bf16 = history, latent_dim, bounded, bf16
        self.skip = skip
        self.net = mlp(history * (features - skip), hidden, latent_dim)

    def last(self, windows_BTD: torch.Tensor) -> torch.Tensor:
        """The latent of a window of exactly H transitions: [B, Z]."""
        low = self.bf16 and torch.is_grad_enabled() and windows_BTD.device.type == "cpu"
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=low):
            out = self.net(windows_BTD[..., self.skip :].flatten(-2))
        out = out.float()
        return torch.tanh(out) if self.bounded else out

    def pair(self, windows_BTD: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The latents of the first H and the last H of H+1 transitions, the second without
        gradient: a latent needs a whole window, so these are two passes."""
        with torch.no_grad():
            next_z = self.last(windows_BTD[..., 1:, :])
        return self.last(windows_BTD[..., :-1, :]), next_z


WindowEncoder = ContextEncoder | WindowMLPEncoder  # what reads the last H transitions to a z


class Actor(nn.Module):
    """pi(a | s, z): a tanh-squashed Gaussian with state-dependent std."""

    def __init__(self, obs_dim: int, latent_dim: int, act_dim: int, hidden: tuple[int, ...]):
        super().__init__()
        self.net = mlp(obs_dim + latent_dim, hidden, 2 * act_dim)

    def forward(self, obs: torch.Tensor, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, log_std = self.net(torch.cat([obs, z], dim=-1)).chunk(2, dim=-1)
        return mean, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)

    def sample(
        self, obs: torch.Tensor, z: torch.Tensor, normal: Normal = torch.randn_like
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised action in [-1, 1] and its log-probability [B], its noise from
        `normal` (a seed group's stacked learner draws each seed's from that seed's stream)."""
        mean, log_std = self(obs, z)
        std = log_std.exp()
        pre_tanh = mean + std * normal(mean)
        gaussian = -0.5 * (((pre_tanh - mean) / std) ** 2) - log_std - 0.5 * math.log(2 * math.pi)
        # log |d tanh(u) / du| = 2 (log 2 - u - softplus(-2u)), stable for large |u|
        squash = 2.0 * (math.log(2.0) - pre_tanh - F.softplus(-2.0 * pre_tanh))
        return torch.tanh(pre_tanh), (gaussian - squash).sum(-1)

    def mode(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """The deterministic action tanh(mean)."""
        return torch.tanh(self(obs, z)[0])


class TwinQ(nn.Module):
    """Two Q(s, a, c) networks; c is the context the critic is given."""

    def __init__(self, obs_dim: int, context_dim: int, act_dim: int, hidden: tuple[int, ...]):
        super().__init__()
        inputs = obs_dim + context_dim + act_dim
        self.q1, self.q2 = mlp(inputs, hidden, 1), mlp(inputs, hidden, 1)

    def forward(self, obs, context, action) -> tuple[torch.Tensor, torch.Tensor]:
        x = torch.cat([obs, context, action], dim=-1)
        return self.q1(x).squeeze(-1), self.q2(x).squeeze(-1)


class GaussianFactors(nn.Module):
    """PEARL's per-transition encoder: one transition -> a Gaussian factor N(mu, var) [.., Z]."""

    def __init__(self, features: int, hidden: tuple[int, ...], latent_dim: int):
        super().__init__()
        self.latent_dim = latent_dim
        self.net = mlp(features, hidden, 2 * latent_dim)

    def forward(self, transitions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mu, raw = self.net(transitions).chunk(2, dim=-1)
        return mu, F.softplus(raw).clamp(min=1e-7)  # PEARL's variance floor


class RecurrentEncoder(nn.Module):
    """SAC-RNN's encoder: Linear -> LeakyReLU -> GRU cell -> Linear -> tanh, stepped one
    transition at a time so that acting can carry its state over a whole episode."""

    def __init__(self, features: int, pre_hidden: int, gru_hidden: int, latent_dim: int):
        super().__init__()
        self.latent_dim, self.state_dim = latent_dim, gru_hidden
        self.pre = nn.Sequential(nn.Linear(features, pre_hidden), nn.LeakyReLU())
        self.cell = nn.GRUCell(pre_hidden, gru_hidden)
        self.head = nn.Linear(gru_hidden, latent_dim)

    def step(self, transition_BD: torch.Tensor, state_BH: torch.Tensor) -> torch.Tensor:
        """The state after one more transition."""
        return self.cell(self.pre(transition_BD), state_BH)

    def latent(self, state_BH: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.head(state_BH))

    def run(
        self, windows_BTD: torch.Tensor, valid_BT: torch.Tensor, state_BH: torch.Tensor
    ) -> torch.Tensor:
        """States after each step [B, T, H] from `state_BH`; invalid rows (before the episode
        began) leave the state as it was."""
        states = []
        for t in range(windows_BTD.shape[1]):
            stepped = self.step(windows_BTD[:, t], state_BH)
            state_BH = torch.where(valid_BT[:, t, None], stepped, state_BH)
            states.append(state_BH)
        return torch.stack(states, dim=1)
