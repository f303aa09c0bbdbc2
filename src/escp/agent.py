"""Acting with a context: the rolling window of the last H transitions, batched.

The same class acts in training collection, in evaluation and for `escp.load`: it keeps, per
env, the last H transitions (s, a, s') it took part in (zeros before the episode's first), and
for a context model that reads history runs the encoder over them from a zero state at every
step, exactly the window the replay builds for the same step.
"""

from __future__ import annotations

import numpy as np
import torch

from escp.contexts import ContextModel
from escp.nets import Actor, transition_features


def to_env_action(action: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """A policy action in [-1, 1] mapped onto the env's bounds."""
    return low + (action.astype(np.float64) + 1.0) * 0.5 * (high - low)


class Agent:
    """reset(), act(obs, deterministic=True, context=None) and `latent` over a batch of envs (or
    one obs). `context` is the env's `info["context"]`; only the oracle reads it."""

    def __init__(
        self,
        context_model: ContextModel,
        actor: Actor,
        *,
        history: int,
        obs_dim: int,
        action_low: np.ndarray,
        action_high: np.ndarray,
        device: torch.device | str = "cpu",
        train_contexts: np.ndarray | None = None,
    ):
        """`train_contexts` [M, C]: the contexts of the tasks it was trained on, which tell
        seen from unseen tasks in evaluation."""
        self.context_model, self.actor = context_model, actor
        self.history, self.obs_dim = history, obs_dim
        self.act_dim = len(action_low)
        self.low = np.asarray(action_low, dtype=np.float64)
        self.high = np.asarray(action_high, dtype=np.float64)
        self.train_contexts = train_contexts
        self.device = torch.device(device)
        self.features = transition_features(obs_dim, self.act_dim)
        self.windows_ETD: torch.Tensor | None = None
        self.filled = 0  # transitions of this episode in the window (at most `history`)
        self.memory: torch.Tensor | None = None  # [E, M] recurrent state at the current obs
        self._prev_obs: torch.Tensor | None = None  # [E, obs]
        self._prev_action: torch.Tensor | None = None  # [E, act], in [-1, 1]
        self.latent: np.ndarray | None = None  # the last context the policy saw [E, C]
        self.last_action: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the history: the next act starts from an empty window (a new episode)."""
        self.windows_ETD, self._prev_obs, self._prev_action = None, None, None
        self.filled, self.memory = 0, None

    def adapt(self, make_env, num_envs: int, seed: int) -> None:
        """Before an evaluation's episodes: nothing to do, a context agent adapts within the
        episode from its window (promp's agent takes policy-gradient steps here)."""

    def _observe(self, obs: np.ndarray) -> torch.Tensor:
        # A copy, never a view: callers may write the next observation into the same array
        # (evaluate.rollout does), which would rewrite the window's s_t into s_{t+1}.
        obs_t = torch.tensor(np.asarray(obs), dtype=torch.float32, device=self.device).reshape(
            -1, self.obs_dim
        )
        if not self.context_model.reads_history:  # sac, oracle: no window to keep
            return obs_t
        if self.windows_ETD is None or len(self.windows_ETD) != len(obs_t):
            self.windows_ETD = torch.zeros(
                len(obs_t), self.history, self.features, device=self.device
            )
            self.filled = 0
            memory_dim = self.context_model.memory_dim
            self.memory = torch.zeros(len(obs_t), memory_dim, device=self.device)
        else:  # the transition that led to obs enters the window; the oldest leaves it
            step = torch.cat([self._prev_obs, self._prev_action, obs_t], dim=1)
            self.windows_ETD = torch.cat([self.windows_ETD[:, 1:], step.unsqueeze(1)], dim=1)
            self.filled = min(self.filled + 1, self.history)
            with torch.no_grad():  # acting state, never trained through
                self.memory = self.context_model.advance_memory(self.memory, step)
        self._prev_obs = obs_t
        return obs_t

    def _remember(self, action_n: torch.Tensor) -> np.ndarray:
        self._prev_action = action_n
        self.last_action = action_n.cpu().numpy()  # [E, act] in [-1, 1]: what the replay stores
        return to_env_action(self.last_action, self.low, self.high)

    @torch.no_grad()
    def act(
        self, obs: np.ndarray, deterministic: bool = True, context: np.ndarray | None = None
    ) -> np.ndarray:
        """The env action for `obs` ([obs_dim] or [E, obs_dim]); records the transition that led
        to it. Deterministic: the context's mean and tanh(mean); else both are sampled.
        `context` ([C] or [E, C]): the true context, for the oracle."""
        single = np.ndim(obs) == 1
        obs_t = self._observe(obs)
        z = self.context_model.for_acting(
            obs_t,
            self.windows_ETD,
            context,
            filled=self.filled,
            sample=not deterministic,
            memory=self.memory,
        )
        self.latent = z.cpu().numpy()
        if deterministic:
            action = self.actor.mode(obs_t, z)
        else:
            action, _ = self.actor.sample(obs_t, z)
        scaled = self._remember(action)
        if single:
            self.latent = self.latent[0]
            return scaled[0]
        return scaled

    def act_randomly(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """A uniform random action (warm-up), recorded like a policy action."""
        obs_t = self._observe(obs)
        action = torch.as_tensor(
            rng.uniform(-1.0, 1.0, (len(obs_t), self.act_dim)),
            dtype=torch.float32,
            device=self.device,
        )
        scaled = self._remember(action)
        return scaled[0] if np.ndim(obs) == 1 else scaled
