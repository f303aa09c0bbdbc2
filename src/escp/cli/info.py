"""The commands that say what there is and how fast: `escp envs`, `escp algos`, `escp demo`
and `escp bench` (each `X_command(argv)` parses, `X(...)` does the work)."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from escp.cli.parsing import command_parser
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


def envs_command(argv: list[str]) -> None:
    """`escp envs`."""
    command_parser("escp envs", "List the task suites.").parse_args(argv)
    print(envs_table())


def algos_command(argv: list[str]) -> None:
    """`escp algos`."""
    from escp.algos import ALGOS

    command_parser("escp algos", "List the algorithms.").parse_args(argv)
    width = max(len(name) for name in ALGOS)
    for spec in ALGOS.values():
        print(f"{spec.name:{width}s}  {spec.description}")


def demo_command(argv: list[str]) -> None:
    """`escp demo [--suite S] [--split SPLIT] [--steps N] [--period N] [--seed N]`."""
    parser = command_parser(
        "escp demo",
        "Roll out random actions in a changing env and print each change of its context.",
    )
    parser.add_argument(
        "--suite", default="halfcheetah-gravity", help=f"one of {', '.join(SUITES)} (%(default)s)"
    )
    parser.add_argument("--split", default="test", help="train, test, ood or ood-paper (test)")
    parser.add_argument("--steps", type=int, default=300, help="env steps to roll out (300)")
    parser.add_argument(
        "--period", type=int, metavar="INT", help="steps between changes (the suite's)"
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="seed of the tasks, the env and the actions (0)"
    )
    demo(**vars(parser.parse_args(argv)))


def demo(
    suite: str = "halfcheetah-gravity",
    split: str = "test",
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


def bench_command(argv: list[str]) -> None:
    """`escp bench --out FILE [--quick] [--threads N]`."""
    parser = command_parser(
        "escp bench",
        "Measure escp's speed and memory against Stable-Baselines3 in one run (about 5 minutes "
        "on 2 cores; needs the bench extra); print the table and write it as JSON.",
    )
    parser.add_argument("--out", type=Path, required=True, help="the JSON file to write")
    parser.add_argument(
        "--quick",
        action=argparse.BooleanOptionalAction,
        default=False,
        help="a smoke run of a few seconds (the figures mean little)",
    )
    parser.add_argument(
        "--threads", type=int, default=1, help="torch threads of the measuring process (1)"
    )
    bench(**vars(parser.parse_args(argv)))


def bench(out: Path, quick: bool = False, threads: int = 1) -> None:
    """Measure escp's speed and memory against Stable-Baselines3; write the table to `out`."""
    import json

    from escp.bench import QUICK, Budget, run_bench

    if threads < 1:
        raise ConfigError(f"--threads must be an integer >= 1, got {threads}")
    if out.is_dir():
        raise ConfigError(f"{out} is a folder; give the JSON file to write, e.g. {out}/bench.json")
    if not out.parent.is_dir():
        raise ConfigError(f"the folder of {out} does not exist; create it first")
    results = run_bench(QUICK if quick else Budget(), threads)
    out.write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
    print(f"written: {out}")
