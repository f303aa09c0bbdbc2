"""The `escp` command line: subcommands over the library's public functions."""

from __future__ import annotations

import sys
from typing import Annotated

import numpy as np
import tyro

from escp.envs.suites import SUITES, Suite
from escp.errors import ConfigError


def _range_text(suite: Suite) -> str:
    if suite.is_gridworld:
        return f"|w|<={suite.train_limit:g} / OOD |w|={suite.ood_limit:g}"
    lo, hi = 1.5**-suite.train_limit, 1.5**suite.train_limit
    return f"x1.5^U(±{suite.train_limit:g}) = x[{lo:.3g}, {hi:.3g}] / OOD ±{suite.ood_limit:g}"


def envs_table() -> str:
    """The table that `escp envs` prints: one row per suite."""
    header = ("suite", "base task", "parameters", "train/test/ood", "range (ID / OOD)", "period")
    rows = [header] + [
        (
            s.name,
            s.env_id,
            ",".join(s.params),
            f"{s.num_train}/{s.num_test}/{s.num_ood}",
            _range_text(s),
            str(s.period),
        )
        for s in SUITES.values()
    ]
    widths = [max(len(row[i]) for row in rows) for i in range(len(header))]
    lines = [
        "  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip()
        for row in rows
    ]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def envs() -> None:
    """List the task suites."""
    print(envs_table())


def demo(
    suite: str = "halfcheetah-gravity",
    split: Annotated[str, tyro.conf.arg(help="train, test or ood")] = "test",
    steps: int = 300,
    period: int | None = None,
    seed: int = 0,
) -> None:
    """Roll out random actions in a changing env and print each change of its context."""
    from escp.envs.suites import get_suite

    if steps <= 0:
        raise ConfigError(f"steps must be greater than 0, got {steps}")
    chosen = get_suite(suite)
    env = chosen.make(split, changing=True, period=period, seed=seed)
    env.action_space.seed(seed)
    _, info = env.reset()
    print(
        f"{suite} ({split} split, {env.num_tasks} tasks, change every "
        f"{period or chosen.period} steps, random actions)"
    )
    segment_return, start = 0.0, 0

    def report(step: int, task_id: int) -> None:
        context = np.array2string(env.contexts[task_id], precision=3)
        print(
            f"  step {step:4d}: task {task_id:2d}  context {context}  "
            f"({env.space.describe(env.tasks[task_id])})"
        )

    report(0, info["task_id"])
    for t in range(steps):
        _, reward, terminated, truncated, info = env.step(env.action_space.sample())
        if info["changed"]:
            print(f"             return of steps {start}-{t - 1}: {segment_return:.1f}")
            segment_return, start = 0.0, t
            report(t, info["task_id"])
        segment_return += float(reward)
        if terminated or truncated:
            print(f"  episode ended at step {t + 1}")
            break
    print(f"             return of steps {start}-{t}: {segment_return:.1f}")
    env.close()


COMMANDS = {"envs": envs, "demo": demo}


def main(argv: list[str] | None = None) -> int:
    """Entry point of `escp`; bad input prints one line and exits with status 2."""
    try:
        tyro.extras.subcommand_cli_from_dict(COMMANDS, prog="escp", args=argv)
    except ConfigError as error:
        print(f"escp: error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
