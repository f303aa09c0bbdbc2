"""Seeds packed in one learner: K seeds of one configuration trained together, on one core.

Each seed's networks are built exactly as a single run builds them (its seed, its training
tasks), then stacked into one packed network (packing.py), so that every layer of the update is
one batched product for all K seeds. The losses are per seed (sac.py), so a seed's parameters
get the gradient of its own loss alone, and Adam, elementwise, is K optimizers in one. Each seed
keeps its own replay generator, its own noise stream (the one its single run would draw from),
its temperature and its z_bar. `seed_state(k)` is a single run's learner state, so a packed
seed's checkpoint resumes as a single run and the other way round.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import numpy as np
import torch

from escp.agent import Agent
from escp.config import Config
from escp.contexts import ContextFactory
from escp.errors import ConfigError
from escp.packing import share_seed, stack_modules
from escp.replay import ReplayBuffer, stack_batches
from escp.rng import global_rng_states
from escp.sac import Learner, UpdateStats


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


def _refusal(algo: str) -> str:
    return (
        f"--algo {algo} cannot be packed: its context model trains one seed at a time; run its "
        "seeds as separate runs (escp sweep without --pack)"
    )


def _shared_step(steps: list[torch.Tensor]) -> torch.Tensor:
    """Adam's step count, which packed seeds share: they must agree."""
    if any(not torch.equal(step, steps[0]) for step in steps):
        raise ValueError(f"packed seeds' optimizers are at different steps: {steps}")
    return steps[0]


class PackedLearner(Learner):
    """K seeds' learners as one: `update` is Learner's, over batches [K, B, ...] (replay's
    `stack_batches`); `agent(k, ...)` acts for seed k alone, with views of its networks."""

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
        training tasks (a suite draws them by the seed); `make_context`: as Learner's. A context
        model that cannot be packed is refused once built (ContextModel.pack); the registry
        refuses such an entry before (AlgoSpec.make_trainer)."""
        seeds = [config.seed for config in configs]
        if len(set(seeds)) != len(seeds):
            raise ConfigError(f"packed seeds must differ, got {seeds}")
        self.config, self.device, self.configs = configs[0], device, configs
        self.task_contexts = np.asarray(task_contexts[0])
        self._seeds, self.noise_streams = [], []
        for config, contexts in zip(configs, task_contexts, strict=False):
            self._seeds.append(Learner(config, obs_dim, act_dim, contexts, device, make_context))
            # the stream a single run goes on drawing its noise from after building its
            # networks: torch's global one of the device (the CPU's, or the GPU's)
            stream = torch.Generator(device=device)
            stream.set_state(_global_state(device))
            self.noise_streams.append(stream)
        first = self._seeds[0]
        self.context = type(first.context).pack([seed.context for seed in self._seeds])
        if self.context is None:
            raise ConfigError(_refusal(self.config.algo))
        self.actor = stack_modules([seed.actor for seed in self._seeds])
        self.critic = stack_modules([seed.critic for seed in self._seeds])
        self.critic_target = stack_modules([seed.critic_target for seed in self._seeds])
        self.critic_target.requires_grad_(False)
        sac = self.config.sac
        self.log_alpha = torch.stack([seed.log_alpha.detach() for seed in self._seeds])
        self.log_alpha.requires_grad_(sac.autotune_alpha)
        self.max_log_alpha, self.target_entropy = first.max_log_alpha, first.target_entropy
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=sac.actor_lr, fused=True)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=sac.critic_lr, fused=True)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=sac.alpha_lr, fused=True)
        self.generators = [seed.generator for seed in self._seeds]
        self.generator = self.generators[0]
        self.updates = 0
        self._pending: dict[int, dict] = {}
        self._critic_params = list(self.critic.parameters())
        self._target_params = list(self.critic_target.parameters())
        for index, seed in enumerate(self._seeds):  # each seed acts with views of its networks
            share_seed(seed.actor, self.actor, index)
            for single, packed in zip(seed.context.modules(), self.context.modules(), strict=False):
                share_seed(single, packed, index)
            seed.critic = seed.critic_target = seed.actor_opt = seed.critic_opt = None

    @property
    def seeds(self) -> int:
        return len(self._seeds)

    def normal(self, like: torch.Tensor) -> torch.Tensor:
        """Each seed's noise [K, ...] from its own stream, as its single run would draw it."""
        return torch.stack(
            [
                torch.randn(like.shape[1:], generator=stream, device=like.device, dtype=like.dtype)
                for stream in self.noise_streams
            ]
        )

    @contextlib.contextmanager
    def seed_stream(self, index: int) -> Iterator[None]:
        """Run a block (seed `index`'s acting) on that seed's noise stream as torch's global
        one of the device, which the single run's acting draws from."""
        stream, outer = self.noise_streams[index], _global_state(self.device)
        _set_global_state(self.device, stream.get_state())
        try:
            yield
        finally:
            stream.set_state(_global_state(self.device))
            _set_global_state(self.device, outer)

    def seed_agent(self, index: int, obs_dim: int, action_low, action_high) -> Agent:
        """An Agent acting for seed `index` alone (its networks are views of the packed ones)."""
        return self._seeds[index].agent(obs_dim, action_low, action_high)

    def agent(self, obs_dim: int, action_low, action_high) -> Agent:
        raise TypeError("a packed learner acts seed by seed: seed_agent(k, ...)")

    def update_from(self, replays: list[ReplayBuffer]) -> list[UpdateStats]:
        """One update of every seed from a batch of its own replay: each seed's stats."""
        size = self.config.sac.batch_size
        batch = stack_batches(
            [r.sample(size, g) for r, g in zip(replays, self.generators, strict=True)]
        )
        sizes = torch.tensor([len(replay) for replay in replays], device=self.device)
        stats = self.update(batch, sizes)
        return [stats.of_seed(index) for index in range(self.seeds)]

    def eval(self) -> None:
        for seed in self._seeds:
            seed.eval()

    def _diverged(self, q_loss, pi_loss, encoder_loss) -> str:
        total = q_loss + pi_loss + encoder_loss
        bad = [self.configs[k].seed for k in range(self.seeds) if not torch.isfinite(total[k])]
        return (
            f"a loss became non-finite at update {self.updates} for seed(s) {bad} of the packed "
            "seeds; the run stops and each seed's last checkpoint is kept"
        )

    def seed_state(self, index: int) -> dict:
        """Seed `index`'s learner state, exactly a single run's `Learner.state_dict()`."""
        packed = Learner.state_dict(self)
        del packed["generator"]
        state = seed_slice(packed, index)
        state["generator"] = self.generators[index].get_state()
        return state

    def load_seed_state(self, index: int, state: dict) -> None:
        """Take seed `index`'s single-run learner state; once every seed's has come (a resume
        restores them one by one), the packed networks continue from them."""
        self._pending[index] = state
        if len(self._pending) == self.seeds:
            self.load_seed_states([self._pending.pop(k) for k in range(self.seeds)])

    def load_seed_states(self, states: list[dict]) -> None:
        """Continue from K single-run learner states (each seed's, in order)."""
        without_generators = [{k: v for k, v in s.items() if k != "generator"} for s in states]
        self.load_networks(stack_states(without_generators))
        for generator, state, config in zip(self.generators, states, self.configs, strict=True):
            self.load_generator(generator, state["generator"], config.seed)

    @property
    def _stream_key(self) -> str:
        """Where a checkpoint holds the device's global stream, which a seed's replaces."""
        return "torch_rng" if self.device.type == "cpu" else "cuda_rng"

    def seed_rng_states(self, index: int) -> dict[str, torch.Tensor | None]:
        """Seed `index`'s streams as a single run's checkpoint holds torch's: its noise stream
        in place of the device's global one (on a GPU the CPU's stays the global one)."""
        return global_rng_states(self.device) | {
            self._stream_key: self.noise_streams[index].get_state()
        }

    def load_seed_rng_states(self, index: int, state: dict) -> None:
        if state.get(self._stream_key) is not None:
            self.noise_streams[index].set_state(state[self._stream_key])
        if self.device.type != "cpu":
            torch.set_rng_state(state["torch_rng"])

    def state_dict(self) -> dict:
        raise TypeError("a packed learner's state is per seed: seed_state(k)")

    def load_state_dict(self, state: dict) -> None:
        raise TypeError("a packed learner's state is per seed: load_seed_states(states)")
