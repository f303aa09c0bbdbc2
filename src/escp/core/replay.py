"""Replay of whole trajectories with task ids; samples windows of the last H+1 transitions.

Transitions are stored in one ring of `capacity` rows, in the order one collector produced them,
so an episode's transitions are contiguous. A window for transition i holds transitions
i-H .. i; rows from another episode (before its start, or overwritten) are zero, which is the
empty history the agent saw while acting (its window also starts as zeros).
Shape letters: B batch, T = H+1 window steps, D = 2 obs + act transition features.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch


class Batch(NamedTuple):
    """A sampled batch: windows_BTD [B, H+1, D] ends with the sampled transition."""

    windows_BTD: torch.Tensor
    obs: torch.Tensor
    action: torch.Tensor
    reward: torch.Tensor
    next_obs: torch.Tensor
    terminated: torch.Tensor
    task_id: torch.Tensor
    # What a context model asks of the replay beyond the window (ContextModel.episode_samples,
    # .memory_dim), else None. Episode samples (pearl's): K transitions drawn from those before
    # each sampled one in its episode [B, K, D], which of them exist [B, K], and how many there
    # were to draw from [B].
    context_BKD: torch.Tensor | None = None
    context_mask_BK: torch.Tensor | None = None
    context_count_B: torch.Tensor | None = None
    # A stored recurrent state (sac-rnn's): which window rows are this episode's [B, T], and
    # the state stored with the window's first row (zeros where it is not this episode's) [B, M]
    window_valid_BT: torch.Tensor | None = None
    memory_start_BM: torch.Tensor | None = None


def stack_batches(batches: list[Batch]) -> Batch:
    """K seeds' batches as one packed batch: each field [K, ...] (escp/training/seed_group.py)."""
    return Batch(
        *(
            None if fields[0] is None else torch.stack(fields)
            for fields in zip(*batches, strict=False)
        )
    )


class ReplayBuffer:
    """A float32 ring of transitions with their task, episode and step-in-episode."""

    def __init__(
        self,
        capacity: int,
        obs_dim: int,
        act_dim: int,
        history: int,
        device: torch.device | str = "cpu",
        *,
        episode_samples: int = 0,
        episode_history: int = 0,
        memory_dim: int = 0,
    ):
        """`episode_samples` > 0: each batch also draws that many of the transitions before each
        sampled one in its episode (the last `episode_history` of them; 0: all). `memory_dim`
        > 0: each transition also stores the acting recurrent state it was chosen with."""
        self.capacity, self.history = capacity, history
        self.episode_samples, self.episode_history = episode_samples, episode_history
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.device = torch.device(device)
        zeros = lambda *shape, dtype=torch.float32: torch.zeros(  # noqa: E731
            shape, dtype=dtype, device=self.device
        )
        # One transition row [s, a, s'] is exactly the encoder's input: windows gather rows.
        self.transitions = zeros(capacity, 2 * obs_dim + act_dim)
        self.reward = zeros(capacity)
        self.terminated = zeros(capacity)
        # int32 ids: 12 bytes a row fewer than int64 (a 1M replay fits in 200 MB)
        self.task_id = zeros(capacity, dtype=torch.int32)
        self.episode = torch.full((capacity,), -1, dtype=torch.int32, device=self.device)
        self.step = zeros(capacity, dtype=torch.int32)  # position in its episode
        self.memory = zeros(capacity, memory_dim) if memory_dim else None
        self.size = 0
        self.cursor = 0
        self.episodes = 0  # episodes begun; ids of the stored rows
        self._next_step = 0
        self._offsets = torch.arange(-history, 1, device=self.device)  # [T]

    def __len__(self) -> int:
        return self.size

    def add(
        self,
        obs: np.ndarray,
        action: np.ndarray,
        reward: float,
        next_obs: np.ndarray,
        terminated: bool,
        task_id: int,
        first: bool,
        memory: np.ndarray | torch.Tensor | None = None,
    ) -> None:
        """Store one transition; `first` marks the first transition of an episode; `memory` is
        the recurrent state the action was chosen with (replays built with `memory_dim`)."""
        if first:
            self.episodes += 1
            self._next_step = 0
        row = self.cursor
        self.transitions[row] = torch.as_tensor(
            np.concatenate([obs, action, next_obs]), dtype=torch.float32
        )
        self.reward[row] = float(reward)
        self.terminated[row] = float(terminated)
        self.task_id[row] = int(task_id)
        self.episode[row] = self.episodes - 1
        self.step[row] = self._next_step
        if self.memory is not None:
            self.memory[row] = torch.as_tensor(memory, dtype=torch.float32)
        self._next_step += 1
        self.cursor = (self.cursor + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def window_rows(self, index: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Rows [B, T] of the windows ending at `index` [B], and their validity mask [B, T]."""
        rows = (index[:, None] + self._offsets) % self.capacity
        # A row belongs to the window only if it is this episode's step k before: rows of other
        # episodes, unwritten rows and rows that wrapped around the ring all fail the test.
        same_episode = self.episode[rows] == self.episode[index][:, None]
        right_step = self.step[rows] == self.step[index][:, None] + self._offsets
        return rows, same_episode & right_step

    def windows(self, index: torch.Tensor) -> torch.Tensor:
        """The encoder windows [B, T, D] ending with transitions `index` [B]."""
        return self._gather(*self.window_rows(index))

    def _gather(self, rows: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """Transition rows [B, T, D], zero where not valid (the empty history)."""
        return self.transitions[rows] * valid.unsqueeze(-1)

    def episode_context(self, index: torch.Tensor, generator: torch.Generator):
        """K rows drawn uniformly, with replacement, from the transitions before `index` [B] in
        its episode: (rows [B, K, D] zeroed where missing, mask [B, K], how many there were [B])."""
        before = self.step[index]  # transitions of its episode before it
        if self.episode_history:
            before = before.clamp(max=self.episode_history)
        draw = torch.rand(
            (len(index), self.episode_samples), generator=generator, device=self.device
        )
        back = 1 + (draw * before[:, None]).long()  # 1 .. before
        rows = (index[:, None] - back) % self.capacity
        valid = (before[:, None] > 0) & (self.episode[rows] == self.episode[index][:, None])
        valid &= self.step[rows] == self.step[index][:, None] - back  # not overwritten
        return self.transitions[rows] * valid.unsqueeze(-1), valid, before.to(torch.float32)

    def sample(self, batch_size: int, generator: torch.Generator) -> Batch:
        """B transitions uniformly from those stored, each with its window (and its episode's
        drawn context when configured)."""
        index = torch.randint(self.size, (batch_size,), generator=generator, device=self.device)
        return self.batch(index, generator)

    def batch(self, index: torch.Tensor, generator: torch.Generator) -> Batch:
        """The transitions at rows `index` [B], with their windows (and drawn contexts)."""
        row = self.transitions[index]
        o, a = self.obs_dim, self.act_dim
        context = self.episode_context(index, generator) if self.episode_samples else (None,) * 3
        rows, valid = self.window_rows(index)
        memory = None
        if self.memory is not None:
            memory = self.memory[rows[:, 0]] * valid[:, :1]
        return Batch(
            windows_BTD=self._gather(rows, valid),
            obs=row[:, :o],
            action=row[:, o : o + a],
            reward=self.reward[index],
            next_obs=row[:, o + a :],
            terminated=self.terminated[index],
            task_id=self.task_id[index].long(),  # an index into per-task tables
            context_BKD=context[0],
            context_mask_BK=context[1],
            context_count_B=context[2],
            window_valid_BT=valid,
            memory_start_BM=memory,
        )

    def _rows(self) -> dict[str, torch.Tensor]:
        """The per-row tensors, by their checkpoint names."""
        names = ("transitions", "reward", "terminated", "task_id", "episode", "step")
        rows = {name: getattr(self, name) for name in names}
        return rows | ({"memory": self.memory} if self.memory is not None else {})

    def state_dict(self) -> dict:
        # Only the rows written: until the ring is full they are the first `size`, so a
        # checkpoint of a 25,000-step run holds 25,000 rows, not the million of its capacity.
        # A slice is cloned (a passing copy of the written rows), since torch.save writes a
        # view's whole storage.
        full = self.size == self.capacity
        rows = {k: v if full else v[: self.size].clone() for k, v in self._rows().items()}
        return rows | {
            "size": self.size,
            "cursor": self.cursor,
            "episodes": self.episodes,
            "next_step": self._next_step,
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore a checkpoint: its first `size` rows (or, as written before 2026-12-25, every
        row of the capacity); the rows after them are unwritten."""
        size, cursor = int(state["size"]), int(state["cursor"])
        # a ring not yet full has written rows 0 .. size-1 and goes on at `size`
        if not (0 <= size <= self.capacity and 0 <= cursor < self.capacity) or (
            size < self.capacity and cursor != size
        ):
            raise ValueError(
                f"replay of {size} rows with its cursor at {cursor} does not fit a buffer of "
                f"{self.capacity} rows"
            )
        for name, target in self._rows().items():
            stored = state[name]
            rows = stored.shape[0] if stored.dim() else -1
            if rows not in (size, self.capacity) or stored.shape[1:] != target.shape[1:]:
                raise ValueError(
                    f"replay field {name} has shape {tuple(stored.shape)} for {size} stored "
                    f"rows, expected {(size, *target.shape[1:])} or {tuple(target.shape)}"
                )
            target[:rows].copy_(stored)
            target[rows:] = -1 if name == "episode" else 0  # as a new buffer's
        self.size, self.cursor = size, cursor
        self.episodes, self._next_step = int(state["episodes"]), int(state["next_step"])
