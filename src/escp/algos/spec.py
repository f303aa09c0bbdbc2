"""What a registry entry is: `AlgoSpec`, an algorithm's name, its settings type, how its
context model is built (or its own learner and trainer) and how it may train."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from escp.core.config import Config, OffPolicyConfig, WindowEncoderConfig, setting_types
from escp.envs.suites import Suite
from escp.errors import ConfigError
from escp.learner.contexts import ContextFactory
from escp.learner.sac import Learner
from escp.training.loop import TrainingLoop
from escp.training.replay_trainer import ReplayTrainer


@dataclass(frozen=True)
class AlgoSpec:
    """One algorithm: its context model, a line for listings, its settings type (a dataclass
    deriving from `Config`: the settings it has are the ones it reads, and a flag for any other
    is refused, never a silent no-op), and how it trains: its learner and trainer, by default
    the SAC learner over its context model and the replay-based trainer.

    An on-policy entry (promp) has no context model: it brings its own learner and trainer
    and shares the envs, the evaluation and the run folders."""

    name: str
    context: ContextFactory | None
    description: str
    settings: type[Config] = OffPolicyConfig
    on_policy: bool = False
    packable: bool = True  # its seeds can train packed in one learner (ContextModel.pack)
    # where packing depends on its settings: (config) -> why it cannot be packed, or ''
    unpackable_because: Callable[[Config], str] | None = None
    # it sees the true context: its stationary reward per task is the level every method's
    # reward recovery is also measured against (report.reference_levels)
    upper_bound: bool = False
    # what its latent estimates where it is a regression (osi): (config, true contexts [..., C])
    # -> the target [..., Z], drawn by the report on the latent's own axis, so that a poor
    # estimate looks poor; a latent of its own (None) gets an axis apart from the context
    latent_target: Callable[[Config, np.ndarray], np.ndarray] | None = None
    # (preset base, preset name, suite) -> its own budget, where it trains by other units
    budget: Callable[[Config, str, Suite], Config] | None = None
    # An entry without a context model brings its own learner and trainer, both (promp's):
    # (config, obs_dim, act_dim, training tasks' contexts [M, C], device) -> its learner, with
    # agent(obs_dim, low, high), eval(), state_dict() and load_state_dict();
    # (config, run_dir, progress) -> its trainer, one seed a run.
    learner: Callable[[Config, int, int, np.ndarray, torch.device], Any] | None = None
    trainer: Callable[[Config, Path, bool], TrainingLoop] | None = None

    @property
    def window_encoder(self) -> bool:
        """It reads a window through the encoder of `--encoder.*`: what `--precision` reaches."""
        return issubclass(self.settings, WindowEncoderConfig)

    @property
    def reads(self) -> tuple[str, ...]:
        """Every setting it has (dotted names): its settings type's."""
        return tuple(setting_types(self.settings))

    def config(self, **values: Any) -> Config:
        """Its settings type with `values` (top-level ones; `replace` for dotted names)."""
        return self.settings(**{"algo": self.name, **values})

    def __post_init__(self) -> None:
        own = (self.learner is not None, self.trainer is not None)
        if own != (self.context is None,) * 2:
            raise ValueError(
                f"{self.name}: an entry names a context model (for the shared SAC learner and "
                "the replay trainer) or its own learner and trainer, both; not a mix"
            )
        if not (isinstance(self.settings, type) and issubclass(self.settings, Config)):
            raise ValueError(f"{self.name}: settings must be a dataclass deriving from Config")
        if issubclass(self.settings, OffPolicyConfig) == (self.context is None):
            raise ValueError(
                f"{self.name}: an entry over the SAC learner has settings deriving from "
                "OffPolicyConfig; one with its own learner and trainer, from Config"
            )

    @property
    def sac_based(self) -> bool:
        """It trains the shared SAC learner over its context model: what packing, bf16
        products and `escp export` work on."""
        return self.context is not None

    @property
    def can_pack(self) -> bool:
        """Its seeds can train packed in one learner (packing is the SAC learner's)."""
        return self.sac_based and self.packable

    def make_learner(
        self, config: Config, obs_dim: int, act_dim: int, task_contexts, device: torch.device
    ) -> Any:
        """Its learner: to train with, or to load a run's checkpoint into (escp.runs.trained)."""
        if self.learner is not None:
            return self.learner(config, obs_dim, act_dim, task_contexts, device)
        return Learner(config, obs_dim, act_dim, task_contexts, device, self.context)

    def make_trainer(
        self,
        config: Config,
        run_dir: Path,
        progress: bool = True,
        seeds: tuple[int, ...] | None = None,
        run_dirs: list[Path] | None = None,
    ) -> TrainingLoop:
        """Its trainer of one run, or of `seeds` packed in one learner (each into run_dir/
        seed-S, or into `run_dirs`); ConfigError, before anything is built, where it cannot
        be packed."""
        if seeds is not None and not self.packs(config):
            raise ConfigError(self.packing_refusal(config))
        if self.trainer is not None:
            return self.trainer(config, run_dir, progress)
        return ReplayTrainer(config, run_dir, progress, seeds, run_dirs, make_context=self.context)

    def packs(self, config: Config) -> bool:
        """Whether seeds of `config` can train packed in one learner."""
        return self.can_pack and not (self.unpackable_because and self.unpackable_because(config))

    def packing_refusal(self, config: Config) -> str:
        if self.on_policy:
            why = "it trains on-policy, without the replay-based learner"
        elif not self.sac_based:
            why = "it trains with a learner of its own, not the shared SAC learner"
        elif self.unpackable_because and self.unpackable_because(config):
            why = self.unpackable_because(config)
        else:
            why = "its context model trains one seed at a time"
        return (
            f"--algo {self.name} cannot be packed: {why}; run its seeds as separate runs "
            "(escp sweep without --pack)"
        )
