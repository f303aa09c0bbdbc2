"""What the policy and the critic are given as context, and what trains it.

A context model is the part of an algorithm that differs between ESCP and its bounds; the SAC
update (sac.py) is the same for all of them. Each model answers two questions:
- acting: the policy's context for a batch of envs, from their encoder windows (when it reads
  history) and the true context (only the oracle may use it);
- learning: for a replay batch, the policy's context for s and s', the critic's context, and the
  loss that trains the context (zero when nothing does).

Models: `EncoderContext` (a history-truncated GRU trained by an encoder objective: ESCP, OSI, DM,
the ablations; the critic reads z_bar or z), `TrueContext` (the oracle: `info["context"]` in
place of z and z_bar) and `NoContext` (plain SAC: the state alone).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
import torch

from escp.config import Config
from escp.nets import ContextEncoder
from escp.objectives import EncoderObjective
from escp.replay import Batch


@dataclass(frozen=True)
class BatchContext:
    """The contexts of one replay batch and the loss that trains them."""

    policy: torch.Tensor  # [B, C] for s; with gradient only where the actor's loss may train it
    next_policy: torch.Tensor  # [B, C] for s', no gradient
    critic: torch.Tensor  # [B, Cq] for both s and s' (the transition's task), no gradient
    loss: torch.Tensor  # scalar; backward() reaches the context's parameters
    stats: dict[str, torch.Tensor]  # what its objective reports (logged as train/<name>)


class ContextModel(ABC):
    """The context of one algorithm: its parameters, optimizer and running statistics."""

    policy_dim: int  # width of the policy's context
    critic_dim: int  # width of the critic's context
    reads_history: bool  # whether acting needs the window of the last H transitions
    latent_noise: bool = False  # whether a stochastic agent perturbs the context (a latent)

    @abstractmethod
    def for_acting(
        self,
        obs_EO: torch.Tensor,
        windows_ETD: torch.Tensor | None,
        true_context: np.ndarray | None,
    ) -> torch.Tensor:
        """The policy's context [E, C] while acting, before any latent noise; `true_context`
        ([C] or [E, C], the env's info["context"]) is read only by the oracle."""

    @abstractmethod
    def for_batch(self, batch: Batch, replay_size: int) -> BatchContext:
        """The contexts of a replay batch; may update running statistics (z_bar)."""

    def zero_grad(self) -> None:  # noqa: B027 (a model without parameters has nothing to do)
        """Clear the gradients of the context's parameters."""

    def step(self) -> None:  # noqa: B027
        """Step the context's optimizer on the gradients of its loss."""

    def modules(self) -> list[torch.nn.Module]:
        """The networks that act (set to eval mode by `escp.load`)."""
        return []

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state: dict) -> None:  # noqa: B027
        pass


class NoContext(ContextModel):
    """Plain SAC: the policy and the critic see the state alone (a zero-width context)."""

    policy_dim = critic_dim = 0
    reads_history = False

    def __init__(self, device: torch.device):
        self.zero = torch.zeros((), device=device)  # the losses and statistics it has not

    def for_acting(self, obs_EO, windows_ETD, true_context):
        return obs_EO[:, :0]

    def for_batch(self, batch, replay_size):
        empty = batch.obs[:, :0]
        return BatchContext(empty, empty, empty, self.zero, {})


class TrueContext(ContextModel):
    """The oracle: the true context of the task in force for both policy and critic.

    In training every episode runs on one task, so the context of a transition is a lookup of
    its task id in the training tasks' contexts [M, C]; while acting it is `info["context"]`
    of the last step, which reports a change one step late (no agent can foresee it).
    """

    reads_history = False

    def __init__(self, task_contexts_MC: torch.Tensor):
        self.table = task_contexts_MC
        self.policy_dim = self.critic_dim = task_contexts_MC.shape[1]
        self.zero = torch.zeros((), device=task_contexts_MC.device)

    def for_acting(self, obs_EO, windows_ETD, true_context):
        if true_context is None:
            raise ValueError(
                "the oracle acts on the true context: call act(obs, context=info['context'])"
            )
        context = torch.tensor(np.asarray(true_context), dtype=torch.float32, device=obs_EO.device)
        return context.reshape(len(obs_EO), -1)

    def for_batch(self, batch, replay_size):
        context = self.table[batch.task_id]
        return BatchContext(context, context, context, self.zero, {})


class EncoderContext(ContextModel):
    """A windowed encoder's latent z for the policy, trained by an encoder objective.

    The entries differ in three choices (algos.py): the objective (ESCP's loss, OSI's regression,
    DM's dynamics model, a contrastive loss, or none), whether the actor's loss reaches z, and
    what the critic is given: the moving-average latent z_bar of the transition's training task
    (ESCP, Eq. 5) or the sample's own z, detached.
    """

    reads_history = True
    latent_noise = True

    def __init__(
        self,
        config: Config,
        encoder: ContextEncoder,
        objective: EncoderObjective,
        num_tasks: int,
        device: torch.device,
        *,
        actor_gradient: bool,
        critic_reads_task_mean: bool,
    ):
        self.config, self.device = config, device
        self.encoder, self.objective = encoder.to(device), objective.to(device)
        self.actor_gradient, self.critic_reads_task_mean = actor_gradient, critic_reads_task_mean
        trained = [*self.encoder.parameters()]
        trained += [p for p in self.objective.parameters() if p.requires_grad]
        self.optimizer = torch.optim.Adam(trained, lr=config.encoder.lr, fused=True)
        self.policy_dim = self.critic_dim = encoder.latent_dim
        self.zbar = torch.zeros(num_tasks, encoder.latent_dim, device=device)
        self.seen = torch.zeros(num_tasks, dtype=torch.bool, device=device)

    def for_acting(self, obs_EO, windows_ETD, true_context):
        return self.encoder.last(windows_ETD)

    def _latents(self, windows_BTD: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """z for s (after H transitions, with gradient) and z' for s' (no gradient needed)."""
        if self.config.encoder.exact_next_latent:
            z = self.encoder.last(windows_BTD[:, :-1])
            with torch.no_grad():
                return z, self.encoder.last(windows_BTD[:, 1:])
        latents_BTZ = self.encoder(windows_BTD)
        return latents_BTZ[:, -2], latents_BTZ[:, -1].detach()

    def for_batch(self, batch, replay_size):
        z, next_z = self._latents(batch.windows_BTD)
        out = self.objective(z, batch, self.zbar, self.seen, replay_size)
        self.zbar, self.seen = out.zbar, out.seen
        noise = self.config.encoder.latent_std
        policy = z + noise * torch.randn_like(z)
        return BatchContext(
            policy=policy if self.actor_gradient else policy.detach(),
            next_policy=next_z + noise * torch.randn_like(next_z),
            critic=self.zbar[batch.task_id] if self.critic_reads_task_mean else z.detach(),
            loss=out.loss,
            stats=out.stats,
        )

    def zero_grad(self) -> None:
        self.optimizer.zero_grad(set_to_none=True)

    def step(self) -> None:
        self.optimizer.step()
        self.objective.after_step(self.encoder)

    def modules(self) -> list[torch.nn.Module]:
        return [self.encoder]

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
        self.objective.load_state_dict(state["objective"])
        self.optimizer.load_state_dict(state["encoder_opt"])
        if state["zbar"].shape != self.zbar.shape:
            raise ValueError(
                f"z_bar has shape {tuple(state['zbar'].shape)}, expected {tuple(self.zbar.shape)}"
            )
        self.zbar, self.seen = state["zbar"].to(self.device), state["seen"].to(self.device)
