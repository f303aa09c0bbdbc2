"""Contextual SAC (Algorithm 1): the losses as pure functions and the learner that steps them.

Per update, in order: the encoder reads each window once (z for s and z' for s'); the encoder
objective updates the moving-average latents z_bar (Eq. 5) and gives its loss (Eq. 6); the
critic learns Q(s, a, z_bar_i) against the target networks; the actor learns pi(a | s, z) (z
detached unless the algorithm lets policy gradients reach the encoder); the encoder steps on its
own loss; the temperature follows the target entropy; the targets move by polyak averaging.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import torch

from escp.agent import Agent
from escp.config import Config
from escp.nets import Actor, ContextEncoder, TwinQ, transition_features
from escp.objectives import OBJECTIVES
from escp.replay import Batch


class TrainingDiverged(RuntimeError):
    """A loss became NaN or inf; the run stops and keeps its last good checkpoint."""


@dataclass(frozen=True)
class UpdateStats:
    """Tensors of one update; read them (`.item()`) only when logging."""

    critic_loss: torch.Tensor
    actor_loss: torch.Tensor
    encoder_loss: torch.Tensor
    alpha: torch.Tensor
    entropy: torch.Tensor
    q_mean: torch.Tensor
    within: torch.Tensor
    logdet: torch.Tensor

    def as_floats(self) -> dict[str, float]:
        return {name: float(value) for name, value in self.__dict__.items()}


def critic_loss(critic: TwinQ, batch: Batch, context, target_q: torch.Tensor):
    """Twin-Q regression to a fixed target: (loss, mean Q)."""
    q1, q2 = critic(batch.obs, context, batch.action)
    loss = (q1 - target_q).pow(2).mean() + (q2 - target_q).pow(2).mean()
    return loss, q1.detach().mean()


def td_target(
    actor: Actor, critic_target: TwinQ, batch: Batch, next_z, context, alpha, gamma: float
) -> torch.Tensor:
    """r + gamma (1 - terminated) (min Q'(s', a', c) - alpha log pi(a' | s', z')); truncation
    bootstraps, only `terminated` cuts the return."""
    with torch.no_grad():
        next_action, next_logp = actor.sample(batch.next_obs, next_z)
        q1, q2 = critic_target(batch.next_obs, context, next_action)
        soft_value = torch.min(q1, q2) - alpha * next_logp
        return batch.reward + gamma * (1.0 - batch.terminated) * soft_value


def actor_loss(actor: Actor, critic: TwinQ, obs, z, context, alpha):
    """E[alpha log pi(a | s, z) - min Q(s, a, c)]: (loss, log-probs)."""
    action, logp = actor.sample(obs, z)
    q1, q2 = critic(obs, context, action)
    return (alpha * logp - torch.min(q1, q2)).mean(), logp.detach()


def alpha_loss(log_alpha: torch.Tensor, logp: torch.Tensor, target_entropy: float):
    """Temperature loss of SAC's automatic entropy tuning."""
    return -(log_alpha * (logp + target_entropy)).mean()


class Learner:
    """Owns the networks, their optimizers, the target critic, z_bar and the sampling generator."""

    def __init__(
        self, config: Config, obs_dim: int, act_dim: int, num_tasks: int, device: torch.device
    ):
        self.config, self.device = config, device
        enc, sac = config.encoder, config.sac
        torch.manual_seed(config.seed)
        self.encoder = ContextEncoder(
            transition_features(obs_dim, act_dim), enc.pre_hidden, enc.gru_hidden, enc.latent_dim
        ).to(device)
        self.actor = Actor(obs_dim, enc.latent_dim, act_dim, sac.actor_hidden).to(device)
        self.critic = TwinQ(obs_dim, enc.latent_dim, act_dim, sac.critic_hidden).to(device)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.log_alpha = torch.tensor(
            math.log(sac.init_alpha), device=device, requires_grad=sac.autotune_alpha
        )
        self.max_log_alpha = math.log(sac.max_alpha)
        self.target_entropy = -sac.target_entropy_scale * act_dim
        self.encoder_opt = torch.optim.Adam(self.encoder.parameters(), lr=enc.lr, fused=True)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=sac.actor_lr, fused=True)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=sac.critic_lr, fused=True)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=sac.alpha_lr, fused=True)
        self.zbar = torch.zeros(num_tasks, enc.latent_dim, device=device)
        self.seen = torch.zeros(num_tasks, dtype=torch.bool, device=device)
        self.generator = torch.Generator(device=device).manual_seed(config.seed)
        self.objective = OBJECTIVES[config.objective.variant]
        self.updates = 0
        self._critic_params = list(self.critic.parameters())
        self._target_params = list(self.critic_target.parameters())

    def agent(self, obs_dim: int, action_low, action_high, *, stochastic: bool) -> Agent:
        """An Agent acting with these networks (latent noise only when stochastic)."""
        std = self.config.encoder.latent_std if stochastic else 0.0
        return Agent(
            self.encoder,
            self.actor,
            history=self.config.encoder.history,
            obs_dim=obs_dim,
            action_low=action_low,
            action_high=action_high,
            latent_std=std,
            device=self.device,
        )

    def _latents(self, windows_BTD: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """z for s (after H transitions, with gradient) and z' for s' (no gradient needed)."""
        if self.config.encoder.exact_next_latent:
            z = self.encoder.last(windows_BTD[:, :-1])
            with torch.no_grad():
                return z, self.encoder.last(windows_BTD[:, 1:])
        latents_BTZ = self.encoder(windows_BTD)
        return latents_BTZ[:, -2], latents_BTZ[:, -1].detach()

    def update(self, batch: Batch, replay_size: int) -> UpdateStats:
        """One gradient update of every part from one batch."""
        cfg, sac = self.config, self.config.sac
        alpha = self.log_alpha.detach().exp()
        z, next_z = self._latents(batch.windows_BTD)
        obj = cfg.objective
        encoder_loss, enc_stats = self.objective(
            z,
            batch.task_id,
            self.zbar,
            self.seen,
            obj,
            enough_data=replay_size >= obj.min_transitions,
        )
        self.zbar, self.seen = enc_stats.zbar, enc_stats.seen
        context = self.zbar[batch.task_id]  # the critic's context: its task's z_bar, no gradient

        noise = cfg.encoder.latent_std
        next_z_policy = next_z.detach() + noise * torch.randn_like(next_z)
        target_q = td_target(
            self.actor, self.critic_target, batch, next_z_policy, context, alpha, sac.gamma
        )
        q_loss, q_mean = critic_loss(self.critic, batch, context, target_q)
        self.critic_opt.zero_grad(set_to_none=True)
        q_loss.backward()
        self.critic_opt.step()

        z_policy = z.detach() if sac.stop_policy_gradient else z
        z_policy = z_policy + noise * torch.randn_like(z_policy)
        self.critic.requires_grad_(False)  # the actor's loss only moves the actor (and encoder)
        pi_loss, logp = actor_loss(self.actor, self.critic, batch.obs, z_policy, context, alpha)
        self.critic.requires_grad_(True)
        self.actor_opt.zero_grad(set_to_none=True)
        self.encoder_opt.zero_grad(set_to_none=True)
        (pi_loss + encoder_loss).backward()
        self.actor_opt.step()
        self.encoder_opt.step()

        if sac.autotune_alpha:
            self.alpha_opt.zero_grad(set_to_none=True)
            alpha_loss(self.log_alpha, logp, self.target_entropy).backward()
            self.alpha_opt.step()
            with torch.no_grad():
                self.log_alpha.clamp_(max=self.max_log_alpha)
        with torch.no_grad():
            torch._foreach_lerp_(self._target_params, self._critic_params, sac.tau)
        self.updates += 1
        if not torch.isfinite(q_loss + pi_loss + encoder_loss):
            raise TrainingDiverged(
                f"a loss became non-finite at update {self.updates} (critic {float(q_loss)}, "
                f"actor {float(pi_loss)}, encoder {float(encoder_loss)}); the run stops and its "
                f"last checkpoint is kept"
            )
        return UpdateStats(
            q_loss.detach(),
            pi_loss.detach(),
            encoder_loss.detach(),
            alpha,
            -logp.mean(),
            q_mean,
            enc_stats.within,
            enc_stats.logdet,
        )

    def state_dict(self) -> dict:
        """Everything the learner needs to continue: networks, optimizers, alpha, z_bar, RNG."""
        return {
            "encoder": self.encoder.state_dict(),
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "log_alpha": self.log_alpha.detach().clone(),
            "encoder_opt": self.encoder_opt.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "alpha_opt": self.alpha_opt.state_dict(),
            "zbar": self.zbar,
            "seen": self.seen,
            "generator": self.generator.get_state(),
            "updates": self.updates,
        }

    def load_state_dict(self, state: dict) -> None:
        for name in (
            "encoder",
            "actor",
            "critic",
            "critic_target",
            "encoder_opt",
            "actor_opt",
            "critic_opt",
            "alpha_opt",
        ):
            getattr(self, name).load_state_dict(state[name])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        if state["zbar"].shape != self.zbar.shape:
            raise ValueError(
                f"z_bar has shape {tuple(state['zbar'].shape)}, expected {tuple(self.zbar.shape)}"
            )
        self.zbar, self.seen = state["zbar"].to(self.device), state["seen"].to(self.device)
        if state["generator"].numel() == self.generator.get_state().numel():
            self.generator.set_state(state["generator"])
        else:  # resumed on another device type: its generator has another state layout
            self.generator.manual_seed(self.config.seed + self.updates)
        self.updates = int(state["updates"])
