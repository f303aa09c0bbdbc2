"""The seeds a trainer drives: one (`OneSeed`, a single run's learner as it is) or K seeds of
one configuration trained together on one core (`PackedSeeds`).

A packed group builds each seed's learner exactly as a single run builds it (its seed, its
training tasks), then stacks their networks into one learner (escp/core/packing.py,
`Learner.from_parts`) whose update is the same code over batches [K, B, ...]: every layer one
batched product for all K seeds. The losses are per seed (escp/learner/sac.py), so a seed's
parameters get the gradient of its own loss alone, and Adam, elementwise, is K optimizers in one.
Each seed keeps its own replay generator, its own noise stream (the one its single run would draw
from), its temperature and its z_bar, and acts through its own learner, whose networks are views of
the stacked ones. `state(k)` is a single run's learner state, so a packed seed's checkpoint resumes
as a single run and the other way round.

Both groups have one interface (SeedGroup), the one a trainer's seeds (replay_trainer.SeedRun)
talk to; `Learner` itself knows nothing of seeds. Which entries may pack is the registry's to say
(AlgoSpec.packs, with the one refusal users see).
"""

from __future__ import annotations

import contextlib
from abc import ABC, abstractmethod
from collections.abc import Iterator

import numpy as np
import torch

from escp.core.config import Config
from escp.core.packing import share_seed, stack_modules
from escp.core.replay import ReplayBuffer, stack_batches
from escp.core.rng import global_rng_states, load_global_rng_states
from escp.errors import ConfigError, TrainingDiverged
from escp.learner.agent import Agent
from escp.learner.contexts import ContextFactory
from escp.learner.sac import Learner, LearnerParts, UpdateStats


def seed_slice(tree, index: int):
    """Seed `index`'s part of a packed state: every tensor with a leading K is cut to its row
    (cloned: a saved row must not carry the others' storage); 0-d tensors (Adam's step count,
    which all seeds share) and plain values are kept."""
    if isinstance(tree, dict):
        return {key: seed_slice(value, index) for key, value in tree.items()}
    if isinstance(tree, list):
        return [seed_slice(value, index) for value in tree]
    if isinstance(tree, torch.Tensor) and tree.dim() > 0:
        return tree[index].clone()
    return tree


def stack_states(trees: list):
    """The packed state of K seeds' states (the inverse of `seed_slice`): tensors stacked,
    except the step counts of an optimizer's state, which the seeds share; other values must
    agree."""
    first = trees[0]
    if isinstance(first, dict) and set(first) == {"state", "param_groups"}:  # an optimizer's
        return {
            "state": {
                index: {
                    key: value
                    if key == "step"
                    else torch.stack([t["state"][index][key] for t in trees])
                    for key, value in per_param.items()
                }
                for index, per_param in first["state"].items()
            },
            "param_groups": first["param_groups"],
        }
    if isinstance(first, dict):
        return {key: stack_states([tree[key] for tree in trees]) for key in first}
    if isinstance(first, torch.Tensor):
        return torch.stack(trees)
    if any(tree != first for tree in trees):
        raise ValueError(f"packed seeds disagree on {first!r}")
    return first


def _global_state(device: torch.device) -> torch.Tensor:
    return torch.get_rng_state() if device.type == "cpu" else torch.cuda.get_rng_state(device)


def _set_global_state(device: torch.device, state: torch.Tensor) -> None:
    if device.type == "cpu":
        torch.set_rng_state(state)
    else:
        torch.cuda.set_rng_state(state, device)


class SeedGroup(ABC):
    """The seeds of one trainer, seed by seed where a seed has its own: its agent, its noise
    stream, its state; `learner` is the one whose update trains them all (its `updates`
    count, its `context`'s sizes)."""

    learner: Learner
    device: torch.device

    @abstractmethod
    def update_from(self, replays: list[ReplayBuffer]) -> list[UpdateStats]:
        """One update of every seed from a batch of its own replay: each seed's stats."""

    @abstractmethod
    def agent(self, index: int, obs_dim: int, action_low, action_high) -> Agent:
        """An Agent acting for seed `index`."""

    @abstractmethod
    def stream(self, index: int) -> contextlib.AbstractContextManager:
        """A block (seed `index`'s acting) in which torch's global stream is that seed's."""

    @abstractmethod
    def state(self, index: int) -> dict:
        """Seed `index`'s learner state, exactly a single run's `Learner.state_dict()`."""

    @abstractmethod
    def load_state(self, index: int, state: dict) -> None:
        """Continue seed `index` from a single run's learner state."""

    @abstractmethod
    def rng_states(self, index: int) -> dict[str, torch.Tensor | None]:
        """Seed `index`'s noise streams, as a single run's checkpoint holds torch's."""

    @abstractmethod
    def load_rng_states(self, index: int, state: dict) -> None: ...


class OneSeed(SeedGroup):
    """A single run: its learner as it is, on torch's global streams."""

    def __init__(self, learner: Learner):
        self.learner, self.device = learner, learner.device

    def update_from(self, replays):
        replay, learner = replays[0], self.learner
        batch = replay.sample(learner.config.sac.batch_size, learner.generator)
        return [learner.update(batch, len(replay))]

    def agent(self, index, obs_dim, action_low, action_high):
        return self.learner.agent(obs_dim, action_low, action_high)

    def stream(self, index):
        return contextlib.nullcontext()  # torch's global stream is the seed's

    def state(self, index):
        return self.learner.state_dict()

    def load_state(self, index, state):
        self.learner.load_state_dict(state)

    def rng_states(self, index):
        return global_rng_states(self.device)

    def load_rng_states(self, index, state):
        load_global_rng_states(self.device, state)


class PackedSeeds(SeedGroup):
    """K seeds' learners and their stacked update (the module docstring)."""

    def __init__(
        self,
        configs: list[Config],
        obs_dim: int,
        act_dim: int,
        task_contexts: list[np.ndarray],
        device: torch.device,
        make_context: ContextFactory,
    ):
        """`configs`: one per seed, alike but for the seed; `task_contexts[k]` [M, C]: seed k's
        training tasks (a suite draws them by the seed); `make_context`: as Learner's."""
        seeds = [config.seed for config in configs]
        if len(set(seeds)) != len(seeds):
            raise ConfigError(f"packed seeds must differ, got {seeds}")
        self.configs, self.device = configs, device
        self.members: list[Learner] = []
        self.noise_streams: list[torch.Generator] = []
        for config, contexts in zip(configs, task_contexts, strict=True):
            self.members.append(Learner(config, obs_dim, act_dim, contexts, device, make_context))
            # the stream a single run goes on drawing its noise from after building its
            # networks: torch's global one of the device (the CPU's, or the GPU's)
            stream = torch.Generator(device=device)
            stream.set_state(_global_state(device))
            self.noise_streams.append(stream)
        self.learner = self._stacked(act_dim)
        self.generators = [member.generator for member in self.members]
        self._pending: dict[int, dict] = {}

    def _stacked(self, act_dim: int) -> Learner:
        """One learner over the members' networks stacked; each member's networks become views
        of its seed's part, so that it acts with what the stacked update trains."""
        members, first = self.members, self.members[0]
        context = type(first.context).pack([member.context for member in members])
        if context is None:  # the registry refuses it first (AlgoSpec.packs)
            raise ConfigError(f"{type(first.context).__name__} has no packed form (pack)")
        parts = LearnerParts(
            context,
            stack_modules([member.actor for member in members]),
            stack_modules([member.critic for member in members]),
            stack_modules([member.critic_target for member in members]),
            torch.stack([member.log_alpha.detach() for member in members]),
            first.generator,
        )
        config, contexts = first.config, first.task_contexts
        stacked = Learner.from_parts(config, self.device, contexts, parts, act_dim, self._normal)
        for index, member in enumerate(members):
            for name in ("actor", "critic", "critic_target"):
                share_seed(getattr(member, name), getattr(stacked, name), index)
            for single, packed in zip(member.context.modules(), context.modules(), strict=True):
                share_seed(single, packed, index)
        return stacked

    @property
    def seeds(self) -> int:
        return len(self.members)

    def _normal(self, like: torch.Tensor) -> torch.Tensor:
        """Each seed's noise [K, ...] from its own stream, as its single run would draw it."""
        return torch.stack(
            [
                torch.randn(like.shape[1:], generator=stream, device=like.device, dtype=like.dtype)
                for stream in self.noise_streams
            ]
        )

    @contextlib.contextmanager
    def stream(self, index: int) -> Iterator[None]:
        """Run a block (seed `index`'s acting) on that seed's noise stream as torch's global
        one of the device, which the single run's acting draws from."""
        stream, outer = self.noise_streams[index], _global_state(self.device)
        _set_global_state(self.device, stream.get_state())
        try:
            yield
        finally:
            stream.set_state(_global_state(self.device))
            _set_global_state(self.device, outer)

    def agent(self, index, obs_dim, action_low, action_high):
        """Seed `index`'s own learner's agent (its networks are views of the stacked ones)."""
        return self.members[index].agent(obs_dim, action_low, action_high)

    def update_from(self, replays):
        size = self.configs[0].sac.batch_size
        batch = stack_batches(
            [r.sample(size, g) for r, g in zip(replays, self.generators, strict=True)]
        )
        sizes = torch.tensor([len(replay) for replay in replays], device=self.device)
        try:
            stats = self.learner.update(batch, sizes)
        except TrainingDiverged as error:
            raise TrainingDiverged(self._diverged(error), losses=error.losses) from error
        return [stats.of_seed(index) for index in range(self.seeds)]

    def _diverged(self, error: TrainingDiverged) -> str:
        losses = error.losses
        bad = [
            config.seed
            for k, config in enumerate(self.configs)
            if losses is None or not torch.isfinite(losses[k])
        ]
        return (
            f"a loss became non-finite at update {self.learner.updates} for seed(s) {bad} of "
            "the packed seeds; the run stops and each seed's last checkpoint is kept"
        )

    def state(self, index):
        packed = self.learner.state_dict()
        del packed["generator"]
        state = seed_slice(packed, index)
        state["generator"] = self.generators[index].get_state()
        return state

    def load_state(self, index, state):
        """Take seed `index`'s state; once every seed's has come (a resume restores them one by
        one), the stacked networks continue from them."""
        self._pending[index] = state
        if len(self._pending) == self.seeds:
            self.load_states([self._pending.pop(k) for k in range(self.seeds)])

    def load_states(self, states: list[dict]) -> None:
        """Continue from K single-run learner states (each seed's, in order)."""
        without_generators = [{k: v for k, v in s.items() if k != "generator"} for s in states]
        self.learner.load_networks(stack_states(without_generators))
        for generator, state, config in zip(self.generators, states, self.configs, strict=True):
            self.learner.load_generator(generator, state["generator"], config.seed)

    @property
    def _stream_key(self) -> str:
        """Where a checkpoint holds the device's global stream, which a seed's replaces."""
        return "torch_rng" if self.device.type == "cpu" else "cuda_rng"

    def rng_states(self, index):
        """Torch's streams with seed `index`'s noise stream in place of the device's global
        one (on a GPU the CPU's stays the global one)."""
        return global_rng_states(self.device) | {
            self._stream_key: self.noise_streams[index].get_state()
        }

    def load_rng_states(self, index, state):
        if state.get(self._stream_key) is not None:
            self.noise_streams[index].set_state(state[self._stream_key])
        if self.device.type != "cpu":
            torch.set_rng_state(state["torch_rng"])
