"""The `escp` command line: subcommands over the library's public functions, one module a
group of them (info, train, sweep, records, report), each parsed by argparse with the one-line
errors of parsing.py."""

from __future__ import annotations

import sys

import torch

from escp.cli.info import algos_command, bench_command, demo_command, envs_command, envs_table
from escp.cli.records import eval_command, export_command, status_command
from escp.cli.report import report_command
from escp.cli.sweep import sweep_command
from escp.cli.train import train_command
from escp.errors import ConfigError
from escp.records.provenance import version
from escp.records.safety import WriteFailed

COMMANDS = {
    "envs": (envs_command, "list the task suites"),
    "algos": (algos_command, "list the algorithms"),
    "demo": (demo_command, "roll out a changing env with random actions"),
    "train": (train_command, "train an algorithm into a run folder"),
    "eval": (eval_command, "evaluate a run or an exported policy in the three settings"),
    "status": (status_command, "say what state runs are in (running, dead, ...)"),
    "sweep": (sweep_command, "train suites x algorithms x seeds, locally or on Ray"),
    "report": (report_command, "tables and figures of runs in report.md and report.html"),
    "bench": (bench_command, "measure speed and memory against Stable-Baselines3"),
    "export": (export_command, "write a run's trained policy alone, to act elsewhere"),
}


def _usage() -> str:
    lines = ["usage: escp COMMAND [ARGS]", "", "commands:"]
    lines += [f"  {name:7s} {text}" for name, (_, text) in COMMANDS.items()]
    lines += ["", "escp COMMAND --help: a command's options; escp --version: the version"]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Entry point of `escp`; bad input prints one line and exits with status 2."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(_usage())
        return 0 if argv else 2
    if argv[0] in ("-V", "--version"):
        print(f"escp {version()}")
        return 0
    # One torch thread unless a command's --threads says otherwise: on a small machine, two
    # threads beside any other busy process run many times slower (docs/speed.md, "Threads").
    torch.set_num_threads(1)
    if argv[0] not in COMMANDS:
        names = ", ".join(COMMANDS)
        print(f"escp: error: unknown command {argv[0]!r}; commands: {names}", file=sys.stderr)
        return 2
    try:
        COMMANDS[argv[0]][0](argv[1:])
    except ConfigError as error:
        print(f"escp: error: {error}", file=sys.stderr)
        return 2
    except WriteFailed as error:
        print(f"escp: error: {error}", file=sys.stderr)
        return 1
    except SystemExit as exit_:
        return int(exit_.code or 0) if isinstance(exit_.code, (int, type(None))) else 2
    return 0


__all__ = ["COMMANDS", "envs_table", "main"]
