"""The commands over a run's records: `escp eval`, `escp status` and `escp export`."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import torch

from escp.cli.parsing import command_parser
from escp.errors import ConfigError
from escp.records.safety import RunLock


def eval_command(argv: list[str]) -> None:
    """`escp eval RUN|POLICY [--period N] [--envs N] [--seed N] [--threads N] [--paper-ood]
    [--out FILE]`."""
    parser = command_parser(
        "escp eval",
        "Evaluate a run's checkpoint, or a policy written by `escp export`, in the three "
        "settings and print a table. A run's results go to RUN/eval.json (or to --out); a "
        "policy file's are written only to --out.",
    )
    parser.add_argument(
        "path",
        type=Path,
        metavar="RUN|POLICY",
        help="the run folder, or an exported policy file (a study's runs/NAME/policy.pt)",
    )
    parser.add_argument(
        "--period", type=int, metavar="INT", help="steps between changes (the suite's)"
    )
    parser.add_argument(
        "--envs", type=int, metavar="INT", help="environments per setting (every task of the split)"
    )
    parser.add_argument(
        "--seed",
        type=int,
        metavar="INT",
        help="the seed that draws the test tasks and the episodes (the run's); another "
        "evaluates on other tasks, so with a run folder it needs --out (RUN/eval.json keeps the "
        "run's own seed, which the report pairs with the oracle's)",
    )
    parser.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch CPU threads (0: one per core). 1 by default, as for training: beside "
        "another busy process, two threads on 2 cores evaluated 10x slower",
    )
    parser.add_argument(
        "--paper-ood",
        action=argparse.BooleanOptionalAction,
        default=False,
        help="also evaluate on the paper's OOD split (`ood_paper_changing`): tasks from the "
        "whole range 33%% broader than training, most of them inside it, as in Table 1",
    )
    parser.add_argument(
        "--out",
        type=Path,
        metavar="FILE",
        help="a JSON file for the results, eval.json's layout (it must not exist)",
    )
    eval_run(**vars(parser.parse_args(argv)))


def eval_run(
    path: Path,
    period: int | None = None,
    envs: int | None = None,
    seed: int | None = None,
    threads: int = 1,
    paper_ood: bool = False,
    out: Path | None = None,
) -> None:
    """Evaluate a run's checkpoint, or an exported policy, in the three settings; print a table
    and write the results (RUN/eval.json, or `out`)."""
    from escp.evaluation.evaluate import evaluate, format_table
    from escp.records.files import eval_record, finished_training_seconds, write_eval, write_json
    from escp.runs.stored import read_config
    from escp.runs.trained import load_policy_with_config, load_with_step

    is_policy = path.is_file()
    _check_eval_options(is_policy, period, envs, seed, threads, out)
    torch.set_num_threads(threads or os.cpu_count() or 1)
    about = {"period": period, "envs": envs, "paper_ood": paper_ood}
    if seed is not None:
        about["seed"] = seed
    if is_policy:  # nothing of a run to lock or to write into
        agent, config, step = load_policy_with_config(path)
        about["policy"] = str(path)
        seed = config.seed if seed is None else seed
        results = evaluate(agent, config.suite, seed, envs, period, paper_ood)
    else:
        config = read_config(path)
        seed = config.seed if seed is None else seed
        with RunLock(path, "escp eval"):  # no training or other evaluation writes meanwhile
            agent, step = load_with_step(path)
            results = evaluate(agent, config.suite, seed, envs, period, paper_ood)
            # Written whole from this evaluation: an earlier eval.json, damaged or not, is
            # never read; a finished run's training time (from metrics.csv) is written beside it.
            seconds = finished_training_seconds(path)
            if seconds is not None:
                about["wall_seconds"] = seconds
            if out is None:
                write_eval(path, step, results, **about)
    if out is not None:
        write_json(out, eval_record(step, results, **about))
    print(format_table(results))
    if out is not None or not is_policy:
        print(f"written: {out or path / 'eval.json'}")


def _check_eval_options(
    is_policy: bool,
    period: int | None,
    envs: int | None,
    seed: int | None,
    threads: int,
    out: Path | None,
) -> None:
    """`escp eval`'s options, refused before anything is loaded or written."""
    from escp.envs.schedule import check_period

    if period is not None:
        check_period(period)
    if envs is not None and envs < 1:
        raise ConfigError(f"--envs must be an integer >= 1, got {envs}")
    if seed is not None and seed < 0:
        raise ConfigError(f"--seed must be an integer >= 0, got {seed}")
    if threads < 0:
        raise ConfigError(f"--threads must be an integer >= 0, got {threads}")
    if out is not None and out.exists():
        raise ConfigError(f"{out} exists; give a new file for --out (nothing is overwritten)")
    if out is not None and not out.parent.is_dir():
        if any(p.is_file() for p in out.parents):
            above = next(p for p in out.parents if p.is_file())
            raise ConfigError(f"--out {out}: {above} is a file, not a folder")
        raise ConfigError(f"the folder of --out {out} does not exist")
    if not is_policy and seed is not None and out is None:
        raise ConfigError(
            "--seed with a run folder needs --out FILE: the run's eval.json keeps its own seed"
        )


def status_command(argv: list[str]) -> None:
    """`escp status RUN...`."""
    parser = command_parser(
        "escp status",
        'Say what state each run is in, telling a dead "running" run from a live one.',
    )
    parser.add_argument(
        "paths",
        type=Path,
        nargs="*",
        metavar="RUN",
        help="one or more run folders, or folders of runs (a sweep's output)",
    )
    status(parser.parse_args(argv).paths)


def status(paths: list[Path]) -> None:
    """Print the state of each run of `paths` (run folders, or folders of runs)."""
    from escp.records.files import read_status
    from escp.report import find_runs

    if not paths:
        raise ConfigError("escp status needs one or more run folders (or folders of runs)")
    for run_dir in find_runs(list(paths)):
        print(f"{run_dir}: {describe_status(run_dir, read_status(run_dir))}")


def describe_status(run_dir: Path, info: dict) -> str:
    """One line for a run's status (runs.read_status), with how to go on where there is a way."""
    state, step = info.get("state"), info.get("step", 0)
    resume = f"continue with: escp train --resume {run_dir}"
    if state == "running":
        return (
            f"running, checkpoint at step {step} (process {info.get('pid')} on {info.get('host')})"
        )
    if state == "fresh":
        return f"starting, no checkpoint yet (process {info.get('pid')} on {info.get('host')})"
    if state == "dead":
        return (
            f"dead: its status says {info.get('claimed')} at step {step} but no process holds "
            f"the folder (killed without warning); {resume}"
        )
    if state in ("interrupted", "killed"):  # "killed": what older versions wrote for SIGINT
        return f"interrupted by {info.get('signal', 'SIGINT')}, checkpoint at step {step}; {resume}"
    if state == "failed":
        return f"failed at step {step}: {info.get('error')}; after fixing it, {resume}"
    if state == "finished":
        # from metrics.csv: runs of older versions wrote only their last process's time
        from escp.records.files import finished_training_seconds
        from escp.runs.stored import damage

        seconds = finished_training_seconds(run_dir)
        damaged = damage(run_dir)
        if damaged:
            return f"finished at step {step}, but damaged: {damaged}"
        early = f", stopped early by {info['stopped_by']}" if info.get("stopped_by") else ""
        return f"finished at step {step} ({seconds} s of training{early})"
    return f"no readable status.json; {resume}"


def export_command(argv: list[str]) -> None:
    """`escp export RUN --out OUT`."""
    parser = command_parser(
        "escp export",
        "Write a run's trained policy alone (actor and encoder, no replay or optimizer) to OUT, "
        "for `escp.load_policy(OUT)`.",
    )
    parser.add_argument("run_dir", type=Path, metavar="RUN", help="the run folder")
    parser.add_argument(
        "--out",
        type=Path,
        required=True,
        metavar="OUT",
        help="the file to write (it must not exist)",
    )
    args = parser.parse_args(argv)
    export(args.run_dir, args.out)


def export(run_dir: Path, out: Path) -> None:
    """Write the trained policy of `run_dir` alone to `out` and say where."""
    from escp.runs.trained import export_policy

    written = export_policy(run_dir, out)
    print(f"written: {written} ({written.stat().st_size / 1e3:.0f} kB)")
