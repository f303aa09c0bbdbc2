"""The context encoder's GRU from a zero state, trained through a compiled recurrence.

`final_state(gru, inputs)` is `gru(inputs)[1][0]` with the same parameters (a checkpoint does
not know which ran). Where autograd records it on a CPU in float32, the input products of all
steps are one big product (in bf16 when `bf16=True`: the part of the encoder's arithmetic that
AMX tiles speed up) and the recurrence runs in gru_kernel.cpp, compiled on first use with the
machine's C++ compiler into torch's extension cache (about a minute, once). Without a compiler
or elsewhere (CUDA, no gradient, float64) it is `nn.GRU` itself, and `kernel_unavailable()`
says why.

Shape letters: B batch, T time steps, P inputs, H units.
"""

from __future__ import annotations

import functools
import hashlib
import sys
import warnings
from pathlib import Path
from types import ModuleType

import torch
from torch import nn
from torch.nn import functional as F

from escp.core.packing import PackedGRU, packed_linear

SOURCE = Path(__file__).with_name("gru_kernel.cpp")


FLAGS = [
    "-O3",
    "-march=native",
    "-mprefer-vector-width=512",
    "-fopenmp-simd",
    "-fno-trapping-math",  # lets the gate loops vectorise (gru_kernel.cpp: vexp)
]
# one build per source, flags and torch: checkouts of other versions would otherwise rebuild the
# same cache entry back and forth, each process that switches compiling inside its training
NAME = (
    "escp_gru_kernel_"
    + hashlib.sha256(
        SOURCE.read_bytes() + " ".join([*FLAGS, torch.__version__]).encode()
    ).hexdigest()[:10]
)


@functools.cache
def _build() -> tuple[ModuleType | None, str]:
    """The compiled kernel, or None and the reason it could not be built."""
    try:
        from torch.utils.cpp_extension import (
            _get_build_directory,
            _import_module_from_library,
            load,
        )

        folder = Path(_get_build_directory(NAME, verbose=False))
        built = folder / f"{NAME}.so"
        # A finished build of this source, these flags and this torch, whichever checkout or
        # environment made it, is loaded as it is: torch's load() asks ninja first (a second or
        # two in every process), and rebuilds for any other path to the same headers (each new
        # clone's .venv). Its lock file stands while a build is under way.
        if built.exists() and not (folder / "lock").exists():
            try:
                return _import_module_from_library(NAME, str(folder), True), ""
            except ImportError:  # a damaged file: build it again
                pass
        else:
            print(
                "escp: building the fused GRU kernel for this machine (once, about a minute)",
                file=sys.stderr,
                flush=True,
            )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            module = load(
                name=NAME,
                sources=[str(SOURCE)],
                extra_cflags=FLAGS,
                verbose=False,
            )
        return module, ""
    except Exception as error:  # no compiler, no headers, a failed build: fall back, say why
        return None, f"{type(error).__name__}: {str(error).strip().splitlines()[-1:]}"


@functools.cache
def kernel() -> ModuleType | None:
    """The compiled recurrence (built on first call), or None where it cannot be built: said
    once per process."""
    module, reason = _build()
    if module is None:
        warnings.warn(
            f"escp: the fused GRU kernel could not be built ({reason}); the encoder trains "
            "with torch.nn.GRU, the same numbers more slowly",
            RuntimeWarning,
            stacklevel=2,
        )
    return module


def kernel_unavailable() -> str:
    """Why the kernel cannot be used here ('' when it can)."""
    return _build()[1]


class _Recurrence(torch.autograd.Function):
    """h_T from the input gates gi [T, B, 3H] and the hidden weights; the state starts at 0,
    or at `start_BH` (a constant: no gradient reaches it)."""

    @staticmethod
    def forward(ctx, gi_TBG, w_hh, b_hh, start_BH=None):
        if start_BH is None:
            last, *saved = kernel().forward(gi_TBG, w_hh, b_hh)
        else:
            last, *saved = kernel().forward_from(gi_TBG, w_hh, b_hh, start_BH.detach())
        ctx.save_for_backward(w_hh, *saved)
        ctx.bf16_gates = gi_TBG.dtype == torch.bfloat16
        return last

    @staticmethod
    def backward(ctx, grad_last):
        w_hh, *saved = ctx.saved_tensors
        return (*kernel().backward(grad_last, w_hh, *saved, ctx.bf16_gates), None)


def uses_kernel(gru: nn.Module, inputs: torch.Tensor) -> bool:
    """Whether these inputs train through the compiled recurrence: on a CPU, in float32, where
    autograd records, for a one-layer, one-way GRU with biases; and where it could be built."""
    return (
        torch.is_grad_enabled()
        and inputs.device.type == "cpu"
        and inputs.dtype == torch.float32
        and gru.num_layers == 1
        and not gru.bidirectional
        and gru.bias
        and kernel() is not None
    )


# An update gate of sigmoid(HOLD) = 1.0 in float32 keeps a step's state as it was: what a
# window row before the transition's episode must do (final_state_from)
HOLD = 1e4


def final_state_time_major(
    gru: nn.Module,
    inputs_TBP: torch.Tensor,
    bf16: bool,
    start_BH: torch.Tensor | None = None,
    hold_TB: torch.Tensor | None = None,
) -> torch.Tensor:
    """The state [B, H] after all T steps of time-major inputs (float32 or, under `bf16`,
    bfloat16) from a zero state, or from `start_BH` (no gradient to it), through the compiled
    recurrence; the steps marked in `hold_TB` leave the state as it was (their update gate
    saturated at 1, so that no gradient passes through them either). A PackedGRU
    (packing.py) reads [K, T, B, P] and returns [K, B, H]."""
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
        if isinstance(gru, PackedGRU):
            gi_TBG = packed_linear(inputs_TBP, gru.weight_ih_l0, gru.bias_ih_l0)
        else:
            gi_TBG = F.linear(inputs_TBP, gru.weight_ih_l0, gru.bias_ih_l0)
    if hold_TB is not None:
        r, z, n = gi_TBG.chunk(3, dim=-1)
        z = torch.where(hold_TB.unsqueeze(-1), torch.full_like(z, HOLD), z)
        gi_TBG = torch.cat([r, z, n], dim=-1)
    # bf16 gates are read as they are: the kernel converts while it reads, not in a pass of its own
    return _Recurrence.apply(gi_TBG, gru.weight_hh_l0, gru.bias_hh_l0, start_BH)


def final_state(gru: nn.GRU, inputs_BTP: torch.Tensor, bf16: bool = False) -> torch.Tensor:
    """The state [B, H] after all T steps from a zero state: `gru(inputs)[1][0]` (batch-first
    inputs), trained through the compiled recurrence where `uses_kernel` says so."""
    if not gru.batch_first or not uses_kernel(gru, inputs_BTP):
        return gru(inputs_BTP)[1][0]
    return final_state_time_major(gru, inputs_BTP.transpose(0, 1).contiguous(), bf16)
