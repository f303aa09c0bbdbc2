"""What every trainer shares, below the trainers themselves (train.py's replay-based one and
promp.py's on-policy one): the device, the training env, the checkpoint of a run's state, the
safe stopping points and the scalars of an evaluation."""

from __future__ import annotations

from abc import ABC, abstractmethod
from pathlib import Path
from typing import Any

import torch

from escp import runs
from escp.config import Config, to_dict
from escp.envs.nonstationary import NonstationaryEnv
from escp.envs.suites import get_suite
from escp.safety import StopOnSignal


def resolve_device(name: str) -> torch.device:
    """`auto` is cuda when a GPU is present, else cpu; `cuda` without one is an error."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise runs.RunError("device cuda was asked for but no CUDA GPU is available; use cpu")
    return torch.device(name)


def training_env(config: Config) -> NonstationaryEnv:
    """The stationary env over the run's training tasks."""
    return get_suite(config.suite).make(
        "train", changing=False, seed=config.seed, num_tasks=config.train_tasks or None
    )


class Checkpointed(ABC):
    """What every trainer's checkpoint holds: the config (which tells a checkpoint of another run
    apart), the counters, the RNG states, and each of its `parts()` by its state_dict."""

    config: Config
    run_dir: Path
    device: torch.device
    step: int
    episodes: int
    saved_step: int | None = None  # the step of the last checkpoint on disk, when known

    @abstractmethod
    def parts(self) -> dict[str, Any]:
        """The objects with state_dict/load_state_dict that a checkpoint holds, by name."""

    def checkpoint_state(self) -> dict[str, Any]:
        state = {
            "config": to_dict(self.config),
            "step": self.step,
            "episodes": self.episodes,
            "torch_rng": self.rng_state(),
            "cuda_rng": torch.cuda.get_rng_state() if self.device.type == "cuda" else None,
        }
        state.update({name: part.state_dict() for name, part in self.parts().items()})
        return state

    def restore(self, state: dict[str, Any]) -> None:
        runs.check_checkpoint_config(self.run_dir, state, self.config)
        try:
            for name, part in self.parts().items():
                part.load_state_dict(state[name])
            self.load_rng_state(state["torch_rng"])
            if self.device.type == "cuda" and state.get("cuda_rng") is not None:
                torch.cuda.set_rng_state(state["cuda_rng"])
            self.step, self.episodes = int(state["step"]), int(state["episodes"])
            self.saved_step = self.step
        except (KeyError, ValueError, RuntimeError, TypeError) as error:
            raise runs.RunError(
                f"the checkpoint in {self.run_dir} does not fit this run's configuration: {error}"
            ) from error

    def rng_state(self) -> torch.Tensor:
        """The state of the torch stream this run draws its noise from (torch's own)."""
        return torch.get_rng_state()

    def load_rng_state(self, state: torch.Tensor) -> None:
        torch.set_rng_state(state)

    @property
    def seats(self) -> list[Checkpointed]:
        """The runs this trainer writes, each with its folder (one; a packed trainer's are
        its seeds)."""
        return [self]

    def save(self) -> None:
        runs.save_checkpoint(self.run_dir, self.checkpoint_state())
        self.saved_step = self.step

    def save_unless_saved(self) -> None:
        """Checkpoint the current step unless it is on disk (nothing before the first step)."""
        if self.saved_step != self.step and self.step > 0:
            self.save()

    def stop_if_asked(self, stop: StopOnSignal) -> None:
        """The safe point before each unit of work: after a signal, checkpoint here (inside an
        episode if need be: a resume then starts a new one) and stop."""
        if stop.signum is not None:
            self.save_unless_saved()
            stop.check_point()

    def final_evaluation(self, stop: StopOnSignal) -> dict[str, dict[str, object]]:
        """Checkpoint the end of training, then evaluate; a signal during the evaluation stops
        at once (the resume evaluates again), one after it lets the run finish its records."""
        self.save()
        stop.at_once = True
        stop.check_point()
        results = self.evaluate(self.config.final_eval_envs or None)
        stop.at_once = False
        return results


def eval_scalars(results: dict[str, object], prefix: str = "eval") -> dict[str, float]:
    """The numbers of an evaluation (nested dicts flattened to a/b/c keys; curves left out)."""
    scalars: dict[str, float] = {}
    for key, value in results.items():
        if isinstance(value, dict):
            scalars.update(eval_scalars(value, f"{prefix}/{key}"))
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            scalars[f"{prefix}/{key}"] = float(value)
    return scalars
