"""Packed networks: K seeds' copies of one network, their parameters stacked, so that each layer
is one batched product for all K seeds (a seed group trains them together,
escp/training/seed_group.py).

A packed network's state dict has its single form's names, each value with a leading K; every
layer reads [K, ...] where the single one reads [...]. Shape letters: K seeds, B batch, T steps,
P inputs, H units.
"""

from __future__ import annotations

import copy

import torch
from torch import nn


def packed_linear(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """K linear layers at once: x [K, ..., in], weight [K, out, in], bias [K, out] ->
    [K, ..., out], as one batched product."""
    flat = x.reshape(x.shape[0], -1, x.shape[-1])
    # bmm, then the bias: torch.baddbmm measured much slower on a CPU at these sizes
    out = torch.bmm(flat, weight.transpose(1, 2))  # bf16 under autocast: so is its bias
    out = out + bias.unsqueeze(1).to(out.dtype)
    return out.reshape(*x.shape[:-1], weight.shape[1])


class PackedLinear(nn.Module):
    """K nn.Linear layers of one shape (one per packed seed), their parameters stacked; the
    state-dict names are nn.Linear's, each with a leading K."""

    def __init__(self, weight: torch.Tensor, bias: torch.Tensor, trained: bool = True):
        super().__init__()
        self.weight = nn.Parameter(weight, requires_grad=trained)
        self.bias = nn.Parameter(bias, requires_grad=trained)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return packed_linear(x, self.weight, self.bias)


class PackedGRU(nn.Module):
    """K one-layer, batch-first nn.GRUs of one shape, stacked, with nn.GRU's parameter names
    and call: (inputs [K, B, T, P], h0 [1, K, B, H] or None) -> (outputs [K, B, T, H], h_T
    [1, K, B, H]). Stepped in Python here; training goes through the fused recurrence
    (fused_gru.py), which runs all K in each step's batched product."""

    num_layers, bidirectional, bias, batch_first = 1, False, True, True

    def __init__(self, weights: dict[str, torch.Tensor], trained: bool = True):
        super().__init__()
        for name in ("weight_ih_l0", "weight_hh_l0", "bias_ih_l0", "bias_hh_l0"):
            setattr(self, name, nn.Parameter(weights[name], requires_grad=trained))
        self.hidden_size = self.weight_hh_l0.shape[-1]
        self.input_size = self.weight_ih_l0.shape[-1]

    def forward(self, inputs_KBTP: torch.Tensor, h0: torch.Tensor | None = None):
        packs, batch = inputs_KBTP.shape[:2]
        gi_KBTG = packed_linear(inputs_KBTP, self.weight_ih_l0, self.bias_ih_l0)
        h = inputs_KBTP.new_zeros(packs, batch, self.hidden_size) if h0 is None else h0[0]
        outputs = []
        for t in range(inputs_KBTP.shape[2]):
            gh = torch.bmm(h, self.weight_hh_l0.transpose(1, 2)) + self.bias_hh_l0.unsqueeze(1)
            i_r, i_z, i_n = gi_KBTG[:, :, t].chunk(3, dim=-1)
            h_r, h_z, h_n = gh.chunk(3, dim=-1)
            r, z = torch.sigmoid(i_r + h_r), torch.sigmoid(i_z + h_z)
            n = torch.tanh(i_n + r * h_n)
            h = n + z * (h - n)
            outputs.append(h)
        return torch.stack(outputs, dim=2), h.unsqueeze(0)


def stack_modules(modules: list[nn.Module]) -> nn.Module:
    """One packed network from K networks of the same architecture (one per seed): each
    nn.Linear becomes a PackedLinear, each nn.GRU a PackedGRU, every other parameter and buffer
    is stacked; its state dict has the same names, each value with a leading K."""
    packed = copy.deepcopy(modules[0])
    _stack_into(packed, modules)
    return packed


def _stack_into(target: nn.Module, sources: list[nn.Module]) -> None:
    def stacked(modules: list[nn.Module], name: str) -> torch.Tensor:
        return torch.stack([getattr(module, name).detach() for module in modules])

    for name, child in list(target.named_children()):
        children = [getattr(source, name) for source in sources]
        trained = all(p.requires_grad for p in child.parameters())  # a frozen layer stays so
        if isinstance(child, nn.Linear):
            weight, bias = stacked(children, "weight"), stacked(children, "bias")
            setattr(target, name, PackedLinear(weight, bias, trained))
        elif isinstance(child, nn.GRU):
            if child.num_layers != 1 or child.bidirectional or not child.bias:
                raise ValueError("only a one-layer, one-way GRU with biases can be packed")
            names = ("weight_ih_l0", "weight_hh_l0", "bias_ih_l0", "bias_hh_l0")
            weights = {p: stacked(children, p) for p in names}
            setattr(target, name, PackedGRU(weights, trained))
        else:
            _stack_into(child, children)
    for name, parameter in list(target.named_parameters(recurse=False)):
        trained = parameter.requires_grad
        setattr(target, name, nn.Parameter(stacked(sources, name), requires_grad=trained))
    for name, buffer in list(target.named_buffers(recurse=False)):
        if buffer is not None:
            setattr(target, name, stacked(sources, name))


def share_seed(single: nn.Module, packed: nn.Module, seed_index: int) -> None:
    """Make `single`'s parameters and buffers views of seed `seed_index` of `packed` (built by
    `stack_modules` from modules like it): what training writes into the packed network, the
    single one then reads (it acts and is evaluated for that seed)."""
    packed_tensors = dict(packed.named_parameters()) | dict(packed.named_buffers())
    for name, tensor in [*single.named_parameters(), *single.named_buffers()]:
        tensor.data = packed_tensors[name].data[seed_index]
