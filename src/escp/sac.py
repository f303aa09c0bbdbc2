"""Contextual SAC (Algorithm 1): the losses as pure functions and the learner that steps them.

Per update, in order: the algorithm's context model (escp.contexts) gives the contexts of the
batch (for ESCP the encoder reads each window once, z for s and z' for s', and its objective
updates the moving-average latents z_bar, Eq. 5, and gives its loss, Eq. 6); the critic learns
Q(s, a, c) against the target networks (c = z_bar_i for ESCP); the actor learns pi(a | s, z) (the
context model gives z detached unless its algorithm lets policy gradients reach the encoder); the
context steps on its own loss; the temperature follows the target entropy; the targets move by
polyak averaging.

Every loss here is per seed: its batch mean (over the last dimension) of [B] or, for a packed
learner (packed_learner.py), of [K, B], one loss per seed, and the backward of their sum gives
each seed's parameters the gradient of its own loss alone.
"""

from __future__ import annotations

import contextlib
import copy
import math
from dataclasses import dataclass

import numpy as np
import torch

from escp.agent import Agent
from escp.config import Config
from escp.contexts import ContextFactory
from escp.errors import TrainingDiverged
from escp.nets import Actor, Normal, TwinQ
from escp.replay import Batch, ReplayBuffer
from escp.rng import global_rng_states, load_global_rng_states


@dataclass(frozen=True)
class UpdateStats:
    """Tensors of one update; read them (`.item()`) only when logging."""

    critic_loss: torch.Tensor
    actor_loss: torch.Tensor
    encoder_loss: torch.Tensor
    alpha: torch.Tensor
    entropy: torch.Tensor
    q_mean: torch.Tensor
    context: dict[str, torch.Tensor]  # what the context's objective reports (within, logdet, ...)

    def as_floats(self) -> dict[str, float]:
        values = {name: float(v) for name, v in self.__dict__.items() if name != "context"}
        return values | {name: float(v) for name, v in self.context.items()}

    def of_seed(self, index: int) -> UpdateStats:
        """A packed update's stats ([K] each) for seed `index` alone."""

        def pick(value: torch.Tensor) -> torch.Tensor:
            return value[index] if value.dim() else value  # a zero every seed shares

        values = {name: pick(v) for name, v in self.__dict__.items() if name != "context"}
        return UpdateStats(**values, context={name: pick(v) for name, v in self.context.items()})


def critic_loss(critic: TwinQ, batch: Batch, context, target_q: torch.Tensor):
    """Twin-Q regression to a fixed target: (loss, mean Q)."""
    q1, q2 = critic(batch.obs, context, batch.action)
    loss = (q1 - target_q).pow(2).mean(-1) + (q2 - target_q).pow(2).mean(-1)
    return loss, q1.detach().mean(-1)


def td_target(
    actor: Actor,
    critic_target: TwinQ,
    batch: Batch,
    next_z,
    context,
    alpha,
    gamma: float,
    normal: Normal = torch.randn_like,
) -> torch.Tensor:
    """r + gamma (1 - terminated) (min Q'(s', a', c) - alpha log pi(a' | s', z')); truncation
    bootstraps, only `terminated` cuts the return. `alpha` [1] (or [K, 1] packed)."""
    with torch.no_grad():
        next_action, next_logp = actor.sample(batch.next_obs, next_z, normal)
        q1, q2 = critic_target(batch.next_obs, context, next_action)
        soft_value = torch.min(q1, q2) - alpha * next_logp
        return batch.reward + gamma * (1.0 - batch.terminated) * soft_value


def actor_loss(actor: Actor, critic: TwinQ, obs, z, context, alpha, normal=torch.randn_like):
    """E[alpha log pi(a | s, z) - min Q(s, a, c)]: (loss, log-probs)."""
    action, logp = actor.sample(obs, z, normal)
    q1, q2 = critic(obs, context, action)
    return (alpha * logp - torch.min(q1, q2)).mean(-1), logp.detach()


def alpha_loss(log_alpha: torch.Tensor, logp: torch.Tensor, target_entropy: float):
    """Temperature loss of SAC's automatic entropy tuning; `log_alpha` [] (or [K] packed)."""
    return -(log_alpha.unsqueeze(-1) * (logp + target_entropy)).mean(-1)


class Learner:
    """Owns the actor, the critics, their optimizers, the temperature, the algorithm's context
    model and the sampling generator."""

    def __init__(
        self,
        config: Config,
        obs_dim: int,
        act_dim: int,
        task_contexts: np.ndarray,
        device: torch.device,
        make_context: ContextFactory,
    ):
        """`task_contexts` [M, C]: the true contexts of the training tasks (only the oracle
        reads them; the others take their number). `make_context`: the algorithm's context
        model (its registry entry's, AlgoSpec.context); escp.algos.make_learner passes it."""
        self.config, self.device = config, device
        self.task_contexts = np.asarray(task_contexts)
        sac = config.sac
        torch.manual_seed(config.seed)
        self.context = make_context(config, obs_dim, act_dim, task_contexts, device)
        self.actor = Actor(obs_dim, self.context.policy_dim, act_dim, sac.actor_hidden).to(device)
        self.critic = TwinQ(obs_dim, self.context.critic_dim, act_dim, sac.critic_hidden).to(device)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.log_alpha = torch.tensor(
            math.log(sac.init_alpha), device=device, requires_grad=sac.autotune_alpha
        )
        self.max_log_alpha = math.log(sac.max_alpha)
        self.target_entropy = -sac.target_entropy_scale * act_dim
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=sac.actor_lr, fused=True)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=sac.critic_lr, fused=True)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=sac.alpha_lr, fused=True)
        self.generator = torch.Generator(device=device).manual_seed(config.seed)
        self.updates = 0
        self._critic_params = list(self.critic.parameters())
        self._target_params = list(self.critic_target.parameters())

    def eval(self) -> None:
        """Switch every network to evaluation mode (for a loaded, acting-only learner)."""
        for module in (self.actor, *self.context.modules()):
            module.eval()

    def agent(self, obs_dim: int, action_low, action_high) -> Agent:
        """An Agent acting with these networks (and their context model)."""
        return Agent(
            self.context,
            self.actor,
            obs_dim=obs_dim,
            action_low=action_low,
            action_high=action_high,
            device=self.device,
            train_contexts=self.task_contexts,
        )

    # A trainer drives one learner for all its seeds (one here; packed_learner.py: several),
    # seed by seed where a seed has its own: its agent, its noise stream, its state.

    def seed_agent(self, index: int, obs_dim: int, action_low, action_high) -> Agent:
        """The agent of seed `index` (this learner's one seed: 0)."""
        return self.agent(obs_dim, action_low, action_high)

    def seed_stream(self, index: int) -> contextlib.AbstractContextManager:
        """A block in which torch's global stream is seed `index`'s (here it always is)."""
        return contextlib.nullcontext()

    def seed_state(self, index: int) -> dict:
        return self.state_dict()

    def load_seed_state(self, index: int, state: dict) -> None:
        self.load_state_dict(state)

    def seed_rng_states(self, index: int) -> dict[str, torch.Tensor | None]:
        """The noise streams of seed `index`, as a checkpoint holds them (torch's global)."""
        return global_rng_states(self.device)

    def load_seed_rng_states(self, index: int, state: dict) -> None:
        load_global_rng_states(self.device, state)

    def update_from(self, replays: list[ReplayBuffer]) -> list[UpdateStats]:
        """One update from a batch of each seed's replay: each seed's stats."""
        replay = replays[0]
        return [self.update(replay.sample(self.config.sac.batch_size, self.generator), len(replay))]

    def normal(self, like: torch.Tensor) -> torch.Tensor:
        """The update's noise: standard normal draws shaped like `like`, from torch's global
        stream (a packed learner draws each seed's from that seed's own)."""
        return torch.randn_like(like)

    def update(self, batch: Batch, replay_size: int) -> UpdateStats:
        """One gradient update of every part from one batch."""
        sac = self.config.sac
        alpha = self.log_alpha.detach().exp().unsqueeze(-1)  # [1], or [K, 1] packed
        ctx = self.context.for_batch(batch, replay_size, self.normal)
        self.context.zero_grad()  # the context's gradients gather over the critic's and actor's

        target_q = td_target(
            self.actor,
            self.critic_target,
            batch,
            ctx.next_policy,
            ctx.next_critic,
            alpha,
            sac.gamma,
            self.normal,
        )
        q_loss, q_mean = critic_loss(self.critic, batch, ctx.critic, target_q)
        self.critic_opt.zero_grad(set_to_none=True)
        # A critic context with gradient (pearl) shares its graph with the context's own loss.
        q_loss.sum().backward(retain_graph=ctx.critic.requires_grad)
        self.critic_opt.step()

        critic_context = ctx.critic.detach()  # the actor's loss never trains the critic's input
        self.critic.requires_grad_(False)  # the actor's loss only moves the actor (and encoder)
        pi_loss, logp = actor_loss(
            self.actor, self.critic, batch.obs, ctx.policy, critic_context, alpha, self.normal
        )
        self.critic.requires_grad_(True)
        self.actor_opt.zero_grad(set_to_none=True)
        (pi_loss + ctx.loss).sum().backward()
        self.actor_opt.step()
        self.context.step()

        if sac.autotune_alpha:
            self.alpha_opt.zero_grad(set_to_none=True)
            alpha_loss(self.log_alpha, logp, self.target_entropy).sum().backward()
            self.alpha_opt.step()
            with torch.no_grad():
                self.log_alpha.clamp_(max=self.max_log_alpha)
        with torch.no_grad():
            torch._foreach_lerp_(self._target_params, self._critic_params, sac.tau)
        self.updates += 1
        if not torch.isfinite(q_loss + pi_loss + ctx.loss).all():
            raise TrainingDiverged(self._diverged(q_loss, pi_loss, ctx.loss))
        return UpdateStats(
            q_loss.detach(),
            pi_loss.detach(),
            ctx.loss.detach(),
            alpha.squeeze(-1),
            -logp.mean(-1),
            q_mean,
            ctx.stats,
        )

    def _diverged(self, q_loss, pi_loss, encoder_loss) -> str:
        return (
            f"a loss became non-finite at update {self.updates} (critic "
            f"{float(q_loss.detach())}, actor {float(pi_loss.detach())}, encoder "
            f"{float(encoder_loss.detach())}); the run stops and its last checkpoint is kept"
        )

    def state_dict(self) -> dict:
        """Everything the learner needs to continue: networks, optimizers, alpha, the context
        model's state (encoder, z_bar, ...), RNG."""
        return {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "log_alpha": self.log_alpha.detach().clone(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "alpha_opt": self.alpha_opt.state_dict(),
            "generator": self.generator.get_state(),
            "updates": self.updates,
            **self.context.state_dict(),
        }

    def load_state_dict(self, state: dict) -> None:
        self.load_networks(state)
        self.load_generator(self.generator, state["generator"], self.config.seed)

    def load_networks(self, state: dict) -> None:
        """Everything of `state_dict()` but the sampling generator."""
        for name in ("actor", "critic", "critic_target", "actor_opt", "critic_opt", "alpha_opt"):
            getattr(self, name).load_state_dict(state[name])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        self.context.load_state_dict(state)
        self.updates = int(state["updates"])

    def load_generator(self, generator: torch.Generator, saved: torch.Tensor, seed: int) -> None:
        if saved.numel() == generator.get_state().numel():
            generator.set_state(saved)
        else:  # resumed on another device type: its generator has another state layout
            generator.manual_seed(seed + self.updates)
