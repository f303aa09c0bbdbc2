"""What the policy and the critic are given as context, and what trains it.

A context model is the part of an algorithm that differs between ESCP and its bounds; the SAC
update (sac.py) is the same for all of them. Each model answers two questions:
- acting: the policy's context for a batch of envs, from their encoder windows (when it reads
  history) and the true context (only the oracle may use it);
- learning: for a replay batch, the policy's context for s and s', the critic's context, and the
  loss that trains the context (zero when nothing does).

Models: `EncoderContext` (a history-truncated GRU trained by an encoder objective: ESCP, OSI, DM,
the ablations; the critic reads z_bar or z), `PearlContext` (a posterior over the episode's
transitions, trained through the critic), `RecurrentContext` (SAC-RNN: an actor's and a critic's
GRU, trained by the RL losses), `TrueContext` (the oracle: `info["context"]` in
place of z and z_bar) and `NoContext` (plain SAC: the state alone).
"""

from __future__ import annotations

import copy
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from escp.core.config import Config
from escp.core.nets import GaussianFactors, Normal, WindowEncoder, transition_features
from escp.core.packing import stack_modules
from escp.core.replay import Batch
from escp.objectives import EncoderObjective
from escp.objectives.base import per_task
from escp.objectives.pearl import add_factor, gaussian_posterior, kl_to_unit_gaussian


@dataclass(frozen=True)
class BatchContext:
    """The contexts of one replay batch and the loss that trains them."""

    policy: torch.Tensor  # [B, C] for s; with gradient only where the actor's loss may train it
    next_policy: torch.Tensor  # [B, C] for s', no gradient
    critic: torch.Tensor  # [B, Cq] for s; with gradient only where the critic's loss trains it
    next_critic: torch.Tensor  # [B, Cq] for s' in the TD target, no gradient
    loss: torch.Tensor  # scalar; backward() reaches the context's parameters
    stats: dict[str, torch.Tensor]  # what its objective reports (logged as train/<name>)


class ContextModel(ABC):
    """The context of one algorithm: its parameters, optimizer and running statistics."""

    policy_dim: int  # width of the policy's context
    critic_dim: int  # width of the critic's context
    history: int = 0  # transitions of the window acting keeps (0: none)
    episode_samples: int = 0  # transitions the replay draws from each episode so far (pearl)
    memory_dim: int = 0  # width of a recurrent state carried over the episode (sac-rnn)
    optimizer: torch.optim.Optimizer | None = None  # of the context's parameters, if it has any

    @property
    def reads_history(self) -> bool:
        """Whether acting needs the window of the last transitions."""
        return self.history > 0

    @property
    def batch_history(self) -> int:
        """Transitions before each sampled one in the replay's windows (the acting window's)."""
        return self.history

    @abstractmethod
    def for_acting(
        self,
        obs_EO: torch.Tensor,
        windows_ETD: torch.Tensor | None,
        true_context: np.ndarray | None,
        *,
        filled: torch.Tensor | None,
        sample: bool,
        memory: torch.Tensor | None,
    ) -> torch.Tensor:
        """The policy's context [E, C] while acting: its mean, or a sample when `sample`.
        Env e's window `windows_ETD[e]` ends with the last `filled[e]` transitions of its
        episode (zeros before);
        `memory` [E, M] is the recurrent state after them (models with `memory_dim`);
        `true_context` ([C] or [E, C], the env's info["context"]) is read only by the oracle."""

    def advance_memory(self, memory_EM: torch.Tensor, transition_ED: torch.Tensor) -> torch.Tensor:
        """The recurrent state after one more transition (models with `memory_dim` > 0)."""
        return memory_EM

    @abstractmethod
    def for_batch(
        self, batch: Batch, replay_size: int, normal: Normal = torch.randn_like
    ) -> BatchContext:
        """The contexts of a replay batch, their noise drawn by `normal`; may update running
        statistics (z_bar)."""

    def zero_grad(self) -> None:
        """Clear the gradients of the context's parameters."""
        if self.optimizer is not None:
            self.optimizer.zero_grad(set_to_none=True)

    def step(self) -> None:
        """Step the context's optimizer on the gradients that reached it."""
        if self.optimizer is not None:
            self.optimizer.step()

    def modules(self) -> list[torch.nn.Module]:
        """The networks that act (set to eval mode by `escp.load`)."""
        return []

    @classmethod
    def pack(cls, models: list[ContextModel]) -> ContextModel | None:
        """One context model for K seeds' (escp/training/seed_group.py): their networks
        stacked, their statistics per seed. None where this model cannot be packed."""
        return None

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state: dict) -> None:  # noqa: B027
        pass


def _recent(steps: int, filled_E: torch.Tensor) -> torch.Tensor:
    """[E, T] True on each env's last `filled[e]` of T window rows: its episode's."""
    return torch.arange(steps, device=filled_E.device) >= steps - filled_E.unsqueeze(1)


# An entry's context model, built per run: (config, obs_dim, act_dim, the training tasks'
# contexts [M, C], device) -> its ContextModel (escp.algos holds one per entry)
ContextFactory = Callable[[Config, int, int, np.ndarray, torch.device], ContextModel]


class NoContext(ContextModel):
    """Plain SAC: the policy and the critic see the state alone (a zero-width context)."""

    policy_dim = critic_dim = 0

    def __init__(self, device: torch.device):
        self.zero = torch.zeros((), device=device)  # the losses and statistics it has not

    def for_acting(self, obs_EO, windows_ETD, true_context, *, filled, sample, memory):
        return obs_EO[:, :0]

    def for_batch(self, batch, replay_size, normal=torch.randn_like):
        empty = batch.obs[..., :0]
        return BatchContext(empty, empty, empty, empty, self.zero, {})

    @classmethod
    def pack(cls, models):
        return models[0]  # it holds nothing of a seed's


class TrueContext(ContextModel):
    """The oracle: the true context of the task in force for both policy and critic.

    In training every episode runs on one task, so the context of a transition is a lookup of
    its task id in the training tasks' contexts [M, C]; while acting it is `info["context"]`
    of the last step, which reports a change one step late (no agent can foresee it).
    """

    def __init__(self, task_contexts_MC: torch.Tensor):
        self.table = task_contexts_MC
        self.policy_dim = self.critic_dim = task_contexts_MC.shape[-1]
        self.zero = torch.zeros((), device=task_contexts_MC.device)

    def for_acting(self, obs_EO, windows_ETD, true_context, *, filled, sample, memory):
        if true_context is None:
            raise ValueError(
                "the oracle acts on the true context: call act(obs, context=info['context'])"
            )
        context = torch.tensor(np.asarray(true_context), dtype=torch.float32, device=obs_EO.device)
        return context.reshape(len(obs_EO), -1)

    def for_batch(self, batch, replay_size, normal=torch.randn_like):
        context = per_task(self.table, batch.task_id)
        return BatchContext(context, context, context, context, self.zero, {})

    @classmethod
    def pack(cls, models):
        return cls(torch.stack([model.table for model in models]))  # a seed's training tasks


def window_latents(
    encoder: WindowEncoder, windows_BTD: torch.Tensor, exact_next: bool
) -> tuple[torch.Tensor, torch.Tensor]:
    """z for s (after the window's first H transitions, with gradient) and z' for s' (without):
    the encoder's own pair (the GRU: H steps, then one more without gradient; the MLP: its two
    windows of H), or with `exact_next` a second, gradient-free pass over exactly the last H
    (as acting reads them)."""
    if exact_next:
        z = encoder.last(windows_BTD[..., :-1, :])
        with torch.no_grad():
            return z, encoder.last(windows_BTD[..., 1:, :])
    return encoder.pair(windows_BTD)


class EncoderContext(ContextModel):
    """A windowed encoder's latent z for the policy, trained by an encoder objective.

    The entries differ in four choices (escp/algos/): the objective (ESCP's loss, OSI's regression,
    DM's dynamics model, a contrastive loss, or none), whether the actor's loss reaches z, what
    the critic is given (the moving-average latent z_bar of the transition's training task, as
    ESCP's Eq. 5, or the sample's own z, detached), and what the encoder reads: the last H
    transitions from a zero state (ESCP's truncated history), or with `episode_memory` the
    whole episode (the paper's OSI and DM): acting carries the GRU's state over the episode and
    the replay stores it with each transition; an update starts from the state stored with its
    window's first row and back-propagates through the window.
    """

    def __init__(
        self,
        config: Config,
        encoder: WindowEncoder,
        objective: EncoderObjective,
        num_tasks: int,
        device: torch.device,
        *,
        actor_gradient: bool,
        critic_reads_task_mean: bool,
        episode_memory: bool = False,
    ):
        self.config, self.device = config, device
        self.episode_memory = episode_memory
        self.encoder, self.objective = encoder.to(device), objective.to(device)
        self.actor_gradient, self.critic_reads_task_mean = actor_gradient, critic_reads_task_mean
        self.reuse_latent_in_target = config.sac.target_latent == "reused"
        trained = [*self.encoder.parameters()]
        trained += [p for p in self.objective.parameters() if p.requires_grad]
        self.optimizer = torch.optim.Adam(trained, lr=config.encoder.lr, fused=True)
        self.policy_dim = self.critic_dim = encoder.latent_dim
        self.history = config.encoder.history
        self.memory_dim = encoder.state_dim if episode_memory else 0
        self.zbar = torch.zeros(num_tasks, encoder.latent_dim, device=device)
        self.seen = torch.zeros(num_tasks, dtype=torch.bool, device=device)

    def advance_memory(self, memory_EM, transition_ED):
        if not self.episode_memory:
            return memory_EM
        return self.encoder.step(transition_ED, memory_EM)

    def for_acting(self, obs_EO, windows_ETD, true_context, *, filled, sample, memory):
        # with episode memory: the state after every transition of the episode so far
        z = self.encoder.latent(memory) if self.episode_memory else self.encoder.last(windows_ETD)
        return z + self.config.encoder.latent_std * torch.randn_like(z) if sample else z

    def _latents(self, windows_BTD: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return window_latents(self.encoder, windows_BTD, self.config.encoder.exact_next_latent)

    def for_batch(self, batch, replay_size, normal=torch.randn_like):
        if self.episode_memory:
            start = batch.memory_start_BM
            z, next_z = self.encoder.pair_from(batch.windows_BTD, batch.window_valid_BT, start)
        else:
            z, next_z = self._latents(batch.windows_BTD)
        out = self.objective(z, batch, self.zbar, self.seen, replay_size)
        self.zbar, self.seen = out.zbar, out.seen
        noise = self.config.encoder.latent_std
        policy = z + noise * normal(z)
        if self.critic_reads_task_mean:  # the transition's task: the same at s'
            critic = next_critic = per_task(self.zbar, batch.task_id)
        else:  # the sample's own latent: at s', that of the window ending there
            critic = z.detach()
            next_critic = critic if self.reuse_latent_in_target else next_z
        return BatchContext(
            policy=policy if self.actor_gradient else policy.detach(),
            next_policy=next_z + noise * normal(next_z),
            critic=critic,
            next_critic=next_critic,
            loss=out.loss,
            stats=out.stats,
        )

    def step(self) -> None:
        super().step()
        self.objective.after_step(self.encoder)

    def modules(self) -> list[torch.nn.Module]:
        return [self.encoder]

    @classmethod
    def pack(cls, models):
        first = models[0]
        if not first.objective.packable or first.episode_memory:  # its GRU runs one seed's
            return None
        packed = cls(
            first.config,
            stack_modules([model.encoder for model in models]),
            stack_modules([model.objective for model in models]),
            first.zbar.shape[0],
            first.device,
            actor_gradient=first.actor_gradient,
            critic_reads_task_mean=first.critic_reads_task_mean,
        )
        packed.zbar = torch.stack([model.zbar for model in models])
        packed.seen = torch.stack([model.seen for model in models])
        return packed

    def state_dict(self) -> dict:
        return {
            "encoder": self.encoder.state_dict(),
            "encoder_opt": self.optimizer.state_dict(),
            "objective": self.objective.state_dict(),
            "zbar": self.zbar,
            "seen": self.seen,
        }

    def load_state_dict(self, state: dict) -> None:
        self.encoder.load_state_dict(state["encoder"])
        if "objective" in state:
            self.objective.load_state_dict(state["objective"])
        else:  # a checkpoint from before objectives were modules: only ESCP's dynamics model
            legacy = state.get("dynamics", {})
            self.objective.load_state_dict({f"dynamics.{k}": v for k, v in legacy.items()})
        self.optimizer.load_state_dict(state["encoder_opt"])
        if state["zbar"].shape != self.zbar.shape:
            raise ValueError(
                f"z_bar has shape {tuple(state['zbar'].shape)}, expected {tuple(self.zbar.shape)}"
            )
        self.zbar, self.seen = state["zbar"].to(self.device), state["seen"].to(self.device)


class PearlContext(ContextModel):
    """PEARL: z sampled from a Gaussian posterior over the episode's transitions so far.

    Acting, the posterior reads every transition of the episode in the window (the last
    `encoder.set_history`, or all of them); in training, the replay draws `encoder.set_samples`
    of the transitions that preceded each sampled one in its episode, and their factors stand for
    all of them (objectives/pearl.py). The critic is given the sample z with its gradient, which
    with the KL term trains the factor network; the actor is given z detached.
    """

    batch_history = 0  # training reads transitions drawn from the episode, not a window

    def __init__(
        self, config: Config, obs_dim: int, act_dim: int, episode_steps: int, device: torch.device
    ):
        enc = config.encoder
        self.config, self.device = config, device
        self.factors = GaussianFactors(
            transition_features(obs_dim, act_dim), enc.set_hidden, enc.latent_dim
        ).to(device)
        self.optimizer = torch.optim.Adam(self.factors.parameters(), lr=enc.lr, fused=True)
        self.policy_dim = self.critic_dim = enc.latent_dim
        self.history = enc.set_history or episode_steps
        self.episode_samples = enc.set_samples

    def posterior(self, windows_ETD: torch.Tensor, filled_E: torch.Tensor):
        """(mean, var) [E, Z] from the last `filled[e]` transitions of each env's window."""
        mu, var = self.factors(windows_ETD)
        return gaussian_posterior(mu, var, _recent(windows_ETD.shape[1], filled_E))

    def for_acting(self, obs_EO, windows_ETD, true_context, *, filled, sample, memory):
        mean, var = self.posterior(windows_ETD, filled)
        return mean + var.sqrt() * torch.randn_like(mean) if sample else mean

    def for_batch(self, batch, replay_size, normal=torch.randn_like):
        mu, var = self.factors(batch.context_BKD)
        mask, count = batch.context_mask_BK, batch.context_count_B
        drawn = mask.sum(1).clamp(min=1)
        mean, post_var = gaussian_posterior(mu, var, mask, count / drawn)
        z = mean + post_var.sqrt() * normal(mean)
        with torch.no_grad():  # at s' the sampled transition joins (and, at the cap, the oldest
            # leaves) the context: the drawn factors stand for one fewer old transition
            kept = torch.minimum(count + 1, torch.full_like(count, self.history)) - 1
            old_mean, old_var = gaussian_posterior(mu, var, mask, kept / drawn)
            transition = torch.cat([batch.obs, batch.action, batch.next_obs], dim=-1)
            next_mean, next_var = add_factor(old_mean, old_var, *self.factors(transition))
            next_z = next_mean + next_var.sqrt() * normal(next_mean)
        kl = kl_to_unit_gaussian(mean, post_var)
        return BatchContext(
            policy=z.detach(),
            next_policy=next_z,
            critic=z,
            next_critic=next_z,
            loss=self.config.objective.kl_weight * kl,
            stats={"kl": kl.detach(), "posterior_std": post_var.sqrt().mean().detach()},
        )

    def modules(self) -> list[torch.nn.Module]:
        return [self.factors]

    def state_dict(self) -> dict:
        return {"encoder": self.factors.state_dict(), "encoder_opt": self.optimizer.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.factors.load_state_dict(state["encoder"])
        self.optimizer.load_state_dict(state["encoder_opt"])


class RecurrentContext(ContextModel):
    """SAC-RNN: the actor and the critic each read the history through a GRU encoder of their
    own, trained by their own RL loss alone (no encoder loss); the TD target reads a polyak copy
    of the critic's encoder, as it reads the target critic.

    With `encoder.full_history` the acting state runs over the whole episode and is stored with
    each transition; an update starts from the state stored with its window's first row and
    back-propagates through the last H transitions (R2D2's stored state: it was computed by the
    encoders as they were when the transition was collected). Without it, both read only the
    last H transitions, from a zero state.
    """

    def __init__(self, config: Config, actor_encoder, critic_encoder, device: torch.device):
        self.config, self.device = config, device
        self.actor_encoder = actor_encoder.to(device)
        self.critic_encoder = critic_encoder.to(device)
        self.critic_encoder_target = copy.deepcopy(self.critic_encoder).requires_grad_(False)
        params = [*self.actor_encoder.parameters(), *self.critic_encoder.parameters()]
        self.optimizer = torch.optim.Adam(params, lr=config.encoder.lr, fused=True)
        self.policy_dim = self.critic_dim = actor_encoder.latent_dim
        self.history = config.encoder.history
        self.full_history = config.encoder.full_history
        self.split = actor_encoder.state_dim  # memory = [actor's state, critic's state]
        self.memory_dim = self.split + critic_encoder.state_dim if self.full_history else 0
        self.zero = torch.zeros((), device=device)

    def advance_memory(self, memory_EM, transition_ED):
        if not self.full_history:
            return memory_EM
        actor, critic = memory_EM[:, : self.split], memory_EM[:, self.split :]
        return torch.cat(
            [
                self.actor_encoder.step(transition_ED, actor),
                self.critic_encoder.step(transition_ED, critic),
            ],
            dim=1,
        )

    def for_acting(self, obs_EO, windows_ETD, true_context, *, filled, sample, memory):
        if self.full_history:
            state = memory[:, : self.split]
        else:  # the last `filled` transitions of each window, from a zero state
            start = torch.zeros(len(obs_EO), self.split, device=self.device)
            valid = _recent(self.history, filled)
            state = self.actor_encoder.run(windows_ETD, valid, start)[:, -1]
        z = self.actor_encoder.latent(state)
        return z + self.config.encoder.latent_std * torch.randn_like(z) if sample else z

    def _starts(self, batch) -> tuple[torch.Tensor, torch.Tensor]:
        if self.full_history:
            memory = batch.memory_start_BM
            return memory[:, : self.split], memory[:, self.split :]
        zeros = batch.obs.new_zeros(len(batch.obs), self.split)
        return zeros, batch.obs.new_zeros(len(batch.obs), self.critic_encoder.state_dim)

    def for_batch(self, batch, replay_size, normal=torch.randn_like):
        windows, valid = batch.windows_BTD, batch.window_valid_BT
        actor_start, critic_start = self._starts(batch)
        actor_states = self.actor_encoder.run(windows, valid, actor_start)  # [B, H+1, S]
        z = self.actor_encoder.latent(actor_states[:, -2])
        next_z = self.actor_encoder.latent(actor_states[:, -1]).detach()
        critic = self.critic_encoder.latent(
            self.critic_encoder.run(windows[:, :-1], valid[:, :-1], critic_start)[:, -1]
        )
        with torch.no_grad():
            target = self.critic_encoder_target
            next_critic = target.latent(target.run(windows, valid, critic_start)[:, -1])
        noise = self.config.encoder.latent_std
        return BatchContext(
            policy=z + noise * normal(z),
            next_policy=next_z + noise * normal(next_z),
            critic=critic,
            next_critic=next_critic,
            loss=self.zero,
            stats={},
        )

    def step(self) -> None:
        super().step()
        with torch.no_grad():
            torch._foreach_lerp_(
                list(self.critic_encoder_target.parameters()),
                list(self.critic_encoder.parameters()),
                self.config.sac.tau,
            )

    def modules(self) -> list[torch.nn.Module]:
        return [self.actor_encoder, self.critic_encoder]

    def state_dict(self) -> dict:
        return {
            "encoder": self.actor_encoder.state_dict(),
            "critic_encoder": self.critic_encoder.state_dict(),
            "critic_encoder_target": self.critic_encoder_target.state_dict(),
            "encoder_opt": self.optimizer.state_dict(),
        }

    def load_state_dict(self, state: dict) -> None:
        self.actor_encoder.load_state_dict(state["encoder"])
        self.critic_encoder.load_state_dict(state["critic_encoder"])
        self.critic_encoder_target.load_state_dict(state["critic_encoder_target"])
        self.optimizer.load_state_dict(state["encoder_opt"])
