"""Contextual SAC (Algorithm 1): the losses as pure functions and the learner that steps them.

Per update, in order: the algorithm's context model (escp.learner.contexts) gives the contexts
of the batch (for ESCP the encoder reads each window once, z for s and z' for s', and its objective
updates the moving-average latents z_bar, Eq. 5, and gives its loss, Eq. 6); the critic learns
Q(s, a, c) against the target networks (c = z_bar_i for ESCP); the actor learns pi(a | s, z) (the
context model gives z detached unless its algorithm lets policy gradients reach the encoder); the
context steps on its own loss; the temperature follows the target entropy; the targets move by
polyak averaging.

Every loss here is per seed: its batch mean (over the last dimension) of [B] or, for a learner
over a seed group's stacked networks (escp/training/seed_group.py), of [K, B], one loss per
seed, and the backward of their sum gives each seed's parameters the gradient of its own loss alone.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch

from escp.core.config import Config
from escp.core.nets import Actor, Normal, TwinQ
from escp.core.replay import Batch
from escp.errors import TrainingDiverged
from escp.learner.agent import Agent
from escp.learner.contexts import ContextFactory, ContextModel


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


class LearnerParts(NamedTuple):
    """What a learner is built around: its context model, networks, temperature and the
    generator its replay samples with."""

    context: ContextModel
    actor: Actor
    critic: TwinQ
    critic_target: TwinQ
    log_alpha: torch.Tensor
    generator: torch.Generator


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
        """Build a learner: `task_contexts` [M, C]: the true contexts of the training tasks
        (only the oracle reads them; the others take their number). `make_context`: the
        algorithm's context model (its registry entry's, AlgoSpec.context);
        escp.algos.make_learner passes it."""
        sac = config.sac
        torch.manual_seed(config.seed)
        context = make_context(config, obs_dim, act_dim, task_contexts, device)
        actor = Actor(obs_dim, context.policy_dim, act_dim, sac.actor_hidden).to(device)
        critic = TwinQ(obs_dim, context.critic_dim, act_dim, sac.critic_hidden).to(device)
        log_alpha = torch.tensor(math.log(sac.init_alpha), device=device)
        generator = torch.Generator(device=device).manual_seed(config.seed)
        parts = LearnerParts(context, actor, critic, copy.deepcopy(critic), log_alpha, generator)
        self._assemble(config, device, task_contexts, parts, act_dim, torch.randn_like)

    @classmethod
    def from_parts(
        cls,
        config: Config,
        device: torch.device,
        task_contexts: np.ndarray,
        parts: LearnerParts,
        act_dim: int,
        normal: Normal,
    ) -> Learner:
        """A learner over networks built elsewhere (a seed group's stacked ones,
        escp/training/seed_group.py), with fresh optimizers; `normal` draws the update's noise."""
        learner = cls.__new__(cls)
        learner._assemble(config, device, task_contexts, parts, act_dim, normal)
        return learner

    def _assemble(self, config, device, task_contexts, parts: LearnerParts, act_dim, normal):
        sac = config.sac
        self.config, self.device = config, device
        self.task_contexts = np.asarray(task_contexts)
        self.context, self.actor, self.critic = parts.context, parts.actor, parts.critic
        self.critic_target = parts.critic_target.requires_grad_(False)
        self.log_alpha = parts.log_alpha.detach().requires_grad_(sac.autotune_alpha)
        self.max_log_alpha = math.log(sac.max_alpha)
        self.target_entropy = -sac.target_entropy_scale * act_dim
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=sac.actor_lr, fused=True)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=sac.critic_lr, fused=True)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=sac.alpha_lr, fused=True)
        self.generator = parts.generator
        # The update's noise: standard normal draws shaped like its argument (torch's global
        # stream here; a seed group's stacked learner draws each seed's from its own stream).
        self.normal: Normal = normal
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
        total = (q_loss + pi_loss + ctx.loss).detach()
        if not torch.isfinite(total).all():
            raise TrainingDiverged(self._diverged(q_loss, pi_loss, ctx.loss), losses=total)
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
        def value(loss: torch.Tensor) -> float | list[float]:
            return loss.detach().tolist()  # a float, or one per seed of a stacked learner

        return (
            f"a loss became non-finite at update {self.updates} (critic {value(q_loss)}, actor "
            f"{value(pi_loss)}, encoder {value(encoder_loss)}); the run stops and its last "
            "checkpoint is kept"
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
