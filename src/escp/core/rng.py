"""The state of torch's random streams as a run's checkpoint holds it: `torch_rng` (the CPU's)
and `cuda_rng` (a GPU run's, else None). A seed group keeps a stream per seed in the same
format (escp/training/seed_group.py), so that each seed's checkpoint is a single run's."""

from __future__ import annotations

from typing import Any

import torch


def global_rng_states(device: torch.device) -> dict[str, torch.Tensor | None]:
    """Torch's global streams as a checkpoint holds them (`cuda_rng` only on a GPU)."""
    cuda = torch.cuda.get_rng_state() if device.type == "cuda" else None
    return {"torch_rng": torch.get_rng_state(), "cuda_rng": cuda}


def load_global_rng_states(device: torch.device, state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch_rng"])
    if device.type == "cuda" and state.get("cuda_rng") is not None:
        torch.cuda.set_rng_state(state["cuda_rng"])
