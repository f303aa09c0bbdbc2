"""Acting with a context: the rolling window of the last H transitions, batched.

The same class acts in training collection, in evaluation and for `escp.load`: it keeps, per
env, the last H transitions (s, a, s') it took part in (zeros before the episode's first), and
for a context model that reads history runs the encoder over them from a zero state at every
step, exactly the window the replay builds for the same step.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import torch

from escp.core.nets import Actor, transition_features
from escp.learner.contexts import ContextModel


def to_env_action(action: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """A policy action in [-1, 1] mapped onto the env's bounds."""
    return low + (action.astype(np.float64) + 1.0) * 0.5 * (high - low)


@dataclass(frozen=True)
class AgentState:
    """What an Agent remembers of each env's episode: the window of its last H transitions, how
    many of them belong to the episode, the recurrent memory, and the last observation and
    action (the start of the next transition). `predict` returns it and takes it back."""

    windows_ETD: torch.Tensor | None = None
    filled_E: torch.Tensor | None = None  # transitions of this episode in the window (<= H)
    memory_EM: torch.Tensor | None = None  # recurrent state at the current obs
    prev_obs: torch.Tensor | None = None  # [E, obs]
    prev_action: torch.Tensor | None = None  # [E, act], in [-1, 1]


class Agent:
    """reset(), act(obs, deterministic=True, context=None), SB3's predict and `latent` over a
    batch of envs (or one obs). `context` is the env's `info["context"]`; only the oracle reads
    it."""

    def __init__(
        self,
        context_model: ContextModel,
        actor: Actor,
        *,
        obs_dim: int,
        action_low: np.ndarray,
        action_high: np.ndarray,
        device: torch.device | str = "cpu",
        train_contexts: np.ndarray | None = None,
    ):
        """`train_contexts` [M, C]: the contexts of the tasks it was trained on, which tell
        seen from unseen tasks in evaluation."""
        self.context_model, self.actor = context_model, actor
        self.history, self.obs_dim = context_model.history, obs_dim  # the window it reads
        self.act_dim = len(action_low)
        self.action_dtype = np.asarray(action_low).dtype  # the action space's
        self.low = np.asarray(action_low, dtype=np.float64)
        self.high = np.asarray(action_high, dtype=np.float64)
        self.train_contexts = train_contexts
        self.device = torch.device(device)
        self.features = transition_features(obs_dim, self.act_dim)
        self.state = AgentState()
        self.latent: np.ndarray | None = None  # the last context the policy saw [E, C]
        self.last_action: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the history of every env: the next act starts from empty windows."""
        self.state = AgentState()

    @property
    def windows_ETD(self) -> torch.Tensor | None:
        """The window each env's encoder reads at the current observation."""
        return self.state.windows_ETD

    @property
    def memory(self) -> torch.Tensor | None:
        """The recurrent state [E, M] at the current observation (models with memory)."""
        return self.state.memory_EM

    def adapt(self, make_env, num_envs: int, seed: int) -> None:
        """Before an evaluation's episodes: nothing to do, a context agent adapts within the
        episode from its window (promp's agent takes policy-gradient steps here)."""

    def _observe(self, obs: np.ndarray, starts: np.ndarray | None = None) -> torch.Tensor:
        """Record the transition that led to `obs` in each env's window; `starts` [E] marks
        the envs whose episode begins at `obs` (their history is cleared instead)."""
        self._num_envs(obs)  # a clear error for a wrong shape, not a reshape's
        # A copy, never a view: callers may write the next observation into the same array
        # (evaluation/rollout.py does), which would rewrite the window's s_t into s_{t+1}.
        obs_t = torch.tensor(np.asarray(obs), dtype=torch.float32, device=self.device).reshape(
            -1, self.obs_dim
        )
        if not self.context_model.reads_history:  # sac, oracle: no window to keep
            return obs_t
        state, envs = self.state, len(obs_t)
        if state.windows_ETD is None or len(state.windows_ETD) != envs:
            windows = torch.zeros(envs, self.history, self.features, device=self.device)
            filled = torch.zeros(envs, dtype=torch.long, device=self.device)
            memory = torch.zeros(envs, self.context_model.memory_dim, device=self.device)
        else:  # the transition that led to obs enters the window; the oldest leaves it
            step = torch.cat([state.prev_obs, state.prev_action, obs_t], dim=1)
            windows = torch.cat([state.windows_ETD[:, 1:], step.unsqueeze(1)], dim=1)
            filled = (state.filled_E + 1).clamp(max=self.history)
            with torch.no_grad():  # acting state, never trained through
                memory = self.context_model.advance_memory(state.memory_EM, step)
            if starts is not None and starts.any():  # new tensors: a returned state stays valid
                new = torch.as_tensor(starts, dtype=torch.bool, device=self.device)
                windows = torch.where(new[:, None, None], 0.0, windows)
                filled = torch.where(new, 0, filled)
                memory = torch.where(new[:, None], 0.0, memory)
        self.state = AgentState(windows, filled, memory, obs_t, state.prev_action)
        return obs_t

    def _remember(self, action_n: torch.Tensor) -> np.ndarray:
        self.state = replace(self.state, prev_action=action_n)
        self.last_action = action_n.cpu().numpy()  # [E, act] in [-1, 1]: what the replay stores
        return to_env_action(self.last_action, self.low, self.high)

    def predict(
        self,
        observation: np.ndarray,
        state: AgentState | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, AgentState]:
        """Stable-Baselines3's `predict` (as its recurrent policies define it): the actions for
        `observation` ([obs_dim] or [E, obs_dim]) in the action space's dtype, and the state to
        pass back with the next call.

        `state`: what the previous call returned; None starts every env afresh, with an empty
        window (SB3's zero state), so pass the state back at each step, as with SB3's
        RecurrentPPO. `episode_start` [E] (SB3's, a vector env's `dones` of the step before)
        marks the envs whose episode begins at this observation: their history is cleared, the
        others' goes on. `deterministic` defaults to True here (SB3's to False): evaluation's
        actions."""
        envs = self._num_envs(observation)
        starts = None
        if episode_start is not None:
            starts = np.asarray(episode_start, dtype=bool).reshape(-1)
            if len(starts) != envs:
                raise ValueError(
                    f"episode_start has {len(starts)} entries for {envs} env(s): one per env"
                )
        if state is not None and state.prev_obs is not None and len(state.prev_obs) != envs:
            raise ValueError(
                f"the state is of {len(state.prev_obs)} env(s) and the observation of {envs}: "
                "pass state=None to start the envs afresh"
            )
        self.state = AgentState() if state is None else state
        action = self.act(observation, deterministic, starts=starts)
        return action.astype(self.action_dtype), self.state

    def _num_envs(self, obs: np.ndarray) -> int:
        """How many envs `obs` is of ([obs_dim]: one; [E, obs_dim]: E); ValueError otherwise."""
        shape = np.shape(obs)
        if len(shape) not in (1, 2) or shape[-1] != self.obs_dim:
            raise ValueError(
                f"an observation of shape {shape}: expected ({self.obs_dim},) for one env or "
                f"(num_envs, {self.obs_dim})"
            )
        return 1 if len(shape) == 1 else shape[0]

    @torch.no_grad()
    def act(
        self,
        obs: np.ndarray,
        deterministic: bool = True,
        context: np.ndarray | None = None,
        starts: np.ndarray | None = None,
    ) -> np.ndarray:
        """The env action for `obs` ([obs_dim] or [E, obs_dim]); records the transition that led
        to it. Deterministic: the context's mean and tanh(mean); else both are sampled.
        `context` ([C] or [E, C]): the true context, for the oracle. `starts` [E]: the envs
        whose episode begins at `obs` (see `predict`)."""
        single = np.ndim(obs) == 1
        obs_t = self._observe(obs, starts)
        state = self.state
        z = self.context_model.for_acting(
            obs_t,
            state.windows_ETD,
            context,
            filled=state.filled_E,
            sample=not deterministic,
            memory=state.memory_EM,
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
