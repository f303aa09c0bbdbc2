"""Errors that escp raises for bad input; the CLI prints them without a traceback."""

from __future__ import annotations

from collections.abc import Iterable


class ConfigError(ValueError):
    """A setting, name or value that escp does not accept; the message says what is accepted."""


class TrainingDiverged(RuntimeError):
    """A loss, a latent or an action became NaN or inf; the run stops and keeps its last good
    checkpoint. `losses`: an update's summed losses where they were the cause (one per seed of
    a seed group's stacked update), else None."""

    def __init__(self, message: str, losses: object = None):
        super().__init__(message)
        self.losses = losses


def check_choice(kind: str, value: object, choices: Iterable[object]) -> None:
    """Raise ConfigError unless `value` is one of `choices`, listing them."""
    choices = list(choices)
    if value not in choices:
        listed = ", ".join(str(c) for c in choices)
        raise ConfigError(f"unknown {kind} {value!r}; valid choices: {listed}")


def check_positive(kind: str, value: float) -> None:
    """Raise ConfigError unless `value` is a finite number greater than zero."""
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not number or not 0 < value < float("inf"):
        raise ConfigError(f"{kind} must be a finite number greater than 0, got {value!r}")
