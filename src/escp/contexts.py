"""What the policy and the critic are given as context, and what trains it.

A context model is the part of an algorithm that differs between ESCP and its bounds; the SAC
update (sac.py) is the same for all of them. Each model answers two questions:
- acting: the policy's context for a batch of envs, from their encoder windows (when it reads
  history) and the true context (only the oracle may use it);
- learning: for a replay batch, the policy's context for s and s', the critic's context, and the
  loss that trains the context (zero when nothing does).

Models: `EncoderContext` (ESCP: a history-truncated GRU, its encoder objective, and the
moving-average latents z_bar for the critic), `TrueContext` (the oracle: `info["context"]` in
place of z and z_bar) and `NoContext` (plain SAC: the state alone).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
import torch

from escp.config import Config
from escp.nets import ContextEncoder, transition_features
from escp.objectives import OBJECTIVES
from escp.objectives.dynamics import DynamicsModel, dynamics_loss
from escp.replay import Batch


@dataclass(frozen=True)
class BatchContext:
    """The contexts of one replay batch and the loss that trains them."""

    policy: torch.Tensor  # [B, C] for s, with gradient where the context is learned
    next_policy: torch.Tensor  # [B, C] for s', no gradient
    critic: torch.Tensor  # [B, Cq] for both s and s' (the transition's task), no gradient
    loss: torch.Tensor  # scalar; backward() reaches the context's parameters
    within: torch.Tensor  # encoder-loss statistics (0 where there is no encoder loss)
    logdet: torch.Tensor
    model_error: torch.Tensor  # the dynamics model's error (0 where there is none)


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
        empty, zero = batch.obs[:, :0], self.zero
        return BatchContext(empty, empty, empty, zero, zero, zero, zero)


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
        context, zero = self.table[batch.task_id], self.zero
        return BatchContext(context, context, context, zero, zero, zero, zero)


class EncoderContext(ContextModel):
    """ESCP: z from the GRU encoder over the last H transitions for the policy, the moving
    average z_bar of the transition's training task for the critic, trained by an encoder
    objective (Eq. 6) or, with none, by whatever loss reaches z."""

    reads_history = True
    latent_noise = True

    def __init__(
        self, config: Config, obs_dim: int, act_dim: int, num_tasks: int, device: torch.device
    ):
        enc = config.encoder
        self.config, self.device = config, device
        self.encoder = ContextEncoder(
            transition_features(obs_dim, act_dim), enc.pre_hidden, enc.gru_hidden, enc.latent_dim
        ).to(device)
        obj = config.objective
        self.dynamics = None
        if obj.dynamics_weight > 0:
            self.dynamics = DynamicsModel(obs_dim, act_dim, enc.latent_dim, obj.dynamics_hidden).to(
                device
            )
        trained = [*self.encoder.parameters()]
        if self.dynamics is not None:  # f learns with the encoder, from the same loss
            trained += self.dynamics.parameters()
        self.optimizer = torch.optim.Adam(trained, lr=enc.lr, fused=True)
        self.policy_dim = self.critic_dim = enc.latent_dim
        self.zbar = torch.zeros(num_tasks, enc.latent_dim, device=device)
        self.seen = torch.zeros(num_tasks, dtype=torch.bool, device=device)
        self.objective = OBJECTIVES[config.objective.variant]
        self.zero = torch.zeros((), device=device)  # the model error without a dynamics term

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
        obj = self.config.objective
        z, next_z = self._latents(batch.windows_BTD)
        loss, stats = self.objective(
            z,
            batch.task_id,
            self.zbar,
            self.seen,
            obj,
            enough_data=replay_size >= obj.min_transitions,
        )
        self.zbar, self.seen = stats.zbar, stats.seen
        model_error = self.zero
        if self.dynamics is not None:
            model_loss, model_error = dynamics_loss(
                self.dynamics, batch.obs, batch.action, batch.next_obs, z
            )
            loss = loss + obj.dynamics_weight * model_loss
        noise = self.config.encoder.latent_std
        return BatchContext(
            policy=z + noise * torch.randn_like(z),
            next_policy=next_z + noise * torch.randn_like(next_z),
            critic=self.zbar[batch.task_id],
            loss=loss,
            within=stats.within,
            logdet=stats.logdet,
            model_error=model_error,
        )

    def zero_grad(self) -> None:
        self.optimizer.zero_grad(set_to_none=True)

    def step(self) -> None:
        self.optimizer.step()

    def modules(self) -> list[torch.nn.Module]:
        return [self.encoder]

    def state_dict(self) -> dict:
        state = {
            "encoder": self.encoder.state_dict(),
            "encoder_opt": self.optimizer.state_dict(),
            "zbar": self.zbar,
            "seen": self.seen,
        }
        if self.dynamics is not None:
            state["dynamics"] = self.dynamics.state_dict()
        return state

    def load_state_dict(self, state: dict) -> None:
        self.encoder.load_state_dict(state["encoder"])
        if self.dynamics is not None:
            self.dynamics.load_state_dict(state["dynamics"])
        self.optimizer.load_state_dict(state["encoder_opt"])
        if state["zbar"].shape != self.zbar.shape:
            raise ValueError(
                f"z_bar has shape {tuple(state['zbar'].shape)}, expected {tuple(self.zbar.shape)}"
            )
        self.zbar, self.seen = state["zbar"].to(self.device), state["seen"].to(self.device)
