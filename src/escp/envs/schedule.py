"""When the task changes within an episode, and to which task.

Steps are counted from reset: step t is the t-th call of `step` (t = 0, 1, ...). A change at step k
makes the new task govern the transition of step k, so the observation returned by step k is the
first one it shapes. A schedule answers two questions, both with the env's own generator:
`start` (the first task and the step of the first change) and `switch` (at a change: the new
task and the step of the next change). The wrapper only compares the step counter with the
next change step, so a schedule costs nothing on the steps between changes.
"""

from __future__ import annotations

import itertools
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from escp.errors import ConfigError, check_positive

Never = None  # the next change step of a schedule that will not change again


def draw_task(rng: np.random.Generator, num_tasks: int, current: int | None, repeat: bool) -> int:
    """A task index drawn uniformly; without `repeat`, never the current task."""
    if repeat or current is None:
        return int(rng.integers(num_tasks))
    other = int(rng.integers(num_tasks - 1))
    return other + (other >= current)


class Schedule(ABC):
    """A rule for the task in force at each step of an episode."""

    def validate(self, num_tasks: int) -> None:  # noqa: B027 (optional hook: most accept any)
        """Raise ConfigError if the schedule cannot run over `num_tasks` tasks."""

    def start(self, rng: np.random.Generator, num_tasks: int) -> tuple[int, int | None]:
        """The first task and the step of the first change."""
        return draw_task(rng, num_tasks, None, True), self._next_change(rng, 0)

    @abstractmethod
    def switch(
        self, step: int, current: int, rng: np.random.Generator, num_tasks: int
    ) -> tuple[int, int | None]:
        """At a change at `step`: the new task and the step of the next change."""

    def _next_change(self, rng: np.random.Generator, step: int) -> int | None:
        return Never


@dataclass(frozen=True)
class Stationary(Schedule):
    """One task per episode, drawn uniformly at reset."""

    def switch(self, step, current, rng, num_tasks):
        return current, Never


@dataclass(frozen=True)
class Periodic(Schedule):
    """A new task every `period` steps (at steps period, 2 period, ...)."""

    period: int = 100
    repeat: bool = False  # may a change draw the task already in force?

    def __post_init__(self):
        check_period(self.period)

    def validate(self, num_tasks: int) -> None:
        _check_can_change(num_tasks, self.repeat)

    def _next_change(self, rng, step):
        return step + self.period

    def switch(self, step, current, rng, num_tasks):
        return draw_task(rng, num_tasks, current, self.repeat), self._next_change(rng, step)


@dataclass(frozen=True)
class RandomIntervals(Schedule):
    """Changes after geometric intervals with mean `period` steps."""

    period: float = 100.0
    repeat: bool = False

    def __post_init__(self):
        check_positive("period", self.period)
        if self.period < 1:
            raise ConfigError(f"period must be at least 1 step, got {self.period}")

    def validate(self, num_tasks: int) -> None:
        _check_can_change(num_tasks, self.repeat)

    def _next_change(self, rng, step):
        return step + int(rng.geometric(1.0 / self.period))

    def switch(self, step, current, rng, num_tasks):
        return draw_task(rng, num_tasks, current, self.repeat), self._next_change(rng, step)


@dataclass(frozen=True)
class Explicit(Schedule):
    """Given changes as (step, task index) pairs; an entry at step 0 fixes the first task."""

    changes: tuple[tuple[int, int], ...]

    def __post_init__(self):
        steps = [step for step, _ in self.changes]
        if any(not isinstance(s, (int, np.integer)) or s < 0 for s in steps):
            raise ConfigError(f"explicit change steps must be integers >= 0, got {steps}")
        if any(b <= a for a, b in itertools.pairwise(steps)):
            raise ConfigError(f"explicit change steps must strictly increase, got {steps}")

    def validate(self, num_tasks: int) -> None:
        bad = [task for _, task in self.changes if not 0 <= task < num_tasks]
        if bad:
            raise ConfigError(
                f"explicit schedule names task indices {bad}; valid: 0..{num_tasks - 1}"
            )

    def _after(self, step: int) -> int | None:
        later = [s for s, _ in self.changes if s > step]
        return later[0] if later else Never

    def start(self, rng, num_tasks):
        if self.changes and self.changes[0][0] == 0:
            return int(self.changes[0][1]), self._after(0)
        return draw_task(rng, num_tasks, None, True), self._after(0)

    def switch(self, step, current, rng, num_tasks):
        task = dict(self.changes)[step]
        return int(task), self._after(step)


def check_period(period: int) -> None:
    if isinstance(period, bool) or not isinstance(period, (int, np.integer)) or period <= 0:
        raise ConfigError(f"period must be a whole number of steps greater than 0, got {period!r}")


def _check_can_change(num_tasks: int, repeat: bool) -> None:
    if num_tasks < 2 and not repeat:
        raise ConfigError("a changing schedule without repeats needs at least 2 tasks, got 1")
