"""The `escp` command line: subcommands over the library's public functions."""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import re
import sys
import typing
from pathlib import Path
from typing import Annotated

import numpy as np
import torch
import tyro

from escp.envs.suites import SUITES, Suite
from escp.errors import ConfigError
from escp.provenance import version
from escp.safety import Interrupted, RunLock, WriteFailed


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


def algos() -> None:
    """List the algorithms."""
    from escp.algos import ALGOS

    width = max(len(name) for name in ALGOS)
    for spec in ALGOS.values():
        print(f"{spec.name:{width}s}  {spec.description}")


def demo(
    suite: Annotated[str, tyro.conf.arg(help=f"one of {', '.join(SUITES)}")] = (
        "halfcheetah-gravity"
    ),
    split: Annotated[str, tyro.conf.arg(help="train, test, ood or ood-paper")] = "test",
    steps: Annotated[int, tyro.conf.arg(help="env steps to roll out")] = 300,
    period: Annotated[
        int | None,
        tyro.conf.arg(
            metavar="INT", help="steps between changes", help_behavior_hint="(the suite's)"
        ),
    ] = None,
    seed: Annotated[int, tyro.conf.arg(help="seed of the tasks, the env and the actions")] = 0,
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


def eval_run(
    path: Annotated[Path, tyro.conf.arg(metavar="RUN|POLICY")],
    /,
    period: Annotated[
        int | None, tyro.conf.arg(metavar="INT", help_behavior_hint="(the suite's)")
    ] = None,
    envs: Annotated[
        int | None, tyro.conf.arg(metavar="INT", help_behavior_hint="(every task of the split)")
    ] = None,
    seed: Annotated[
        int | None, tyro.conf.arg(metavar="INT", help_behavior_hint="(the run's)")
    ] = None,
    threads: int = 1,
    paper_ood: bool = False,
    out: Annotated[Path | None, tyro.conf.arg(metavar="FILE")] = None,
) -> None:
    """Evaluate a run's checkpoint, or a policy written by `escp export`, in the three settings
    and print a table. A run's results go to RUN/eval.json (or to --out); a policy file's are
    written only to --out.

    Args:
        path: the run folder, or an exported policy file (a study's runs/NAME/policy.pt).
        period: steps between changes.
        envs: environments per setting.
        seed: the seed that draws the test tasks and the episodes; another than the run's
            evaluates on other tasks, so with a run folder it needs --out (RUN/eval.json keeps
            the run's own seed, which the report pairs with the oracle's).
        paper_ood: also evaluate on the paper's OOD split (`ood_paper_changing`): tasks from
            the whole range 33% broader than training, most of them inside it, as in Table 1.
        threads: torch CPU threads (0: one per core). 1 by default, as for training: beside
            another busy process, two threads on 2 cores evaluated 10x slower.
        out: a JSON file for the results, eval.json's layout (it must not exist).
    """
    from escp.evaluate import evaluate, format_table
    from escp.run_config import read_config
    from escp.runs import eval_record, finished_training_seconds, write_eval, write_json
    from escp.trained import load_policy_with_config, load_with_step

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


def status(
    paths: Annotated[
        tuple[Path, ...], tyro.conf.arg(metavar="RUN...", help_behavior_hint="(required)")
    ],
    /,
) -> None:
    """Say what state each run is in, telling a dead "running" run from a live one.

    Args:
        paths: one or more run folders, or folders of runs (a sweep's output).
    """
    from escp.report import find_runs
    from escp.runs import read_status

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
        from escp.run_config import damage
        from escp.runs import finished_training_seconds

        seconds = finished_training_seconds(run_dir)
        damaged = damage(run_dir)
        if damaged:
            return f"finished at step {step}, but damaged: {damaged}"
        early = f", stopped early by {info['stopped_by']}" if info.get("stopped_by") else ""
        return f"finished at step {step} ({seconds} s of training{early})"
    return f"no readable status.json; {resume}"


def bench(
    *,
    out: Path,
    quick: bool = False,
    threads: int = 1,
) -> None:
    """Measure escp's speed and memory against Stable-Baselines3 in one run (about 5 minutes on
    2 cores; needs the bench extra); print the table and write it as JSON.

    Args:
        out: the JSON file to write.
        quick: a smoke run of a few seconds (the figures mean little).
        threads: torch threads of the measuring process.
    """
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


TRAIN_HELP = """usage: escp train --suite SUITE [--algo escp] [--seed N] [--total-steps N] --out DIR
                  [--preset paper|quick] [--checkpoint-every N] [--device auto|cpu|cuda]
                  [--<any setting> VALUE ...]
       escp train --resume DIR [--total-steps N] [--device ...]
       escp train --config RUN/config.json --out DIR [--<any setting> VALUE ...]
       escp train --suite SUITE --seeds 0 1 2 --out DIR [...]

Train into DIR (config.json, metrics.csv, tb/, checkpoint.pt, status.json, eval.json). Every
setting of `escp.config.Config` is a flag (nested ones as --sac.gamma, --objective.variant, ...);
the preset gives their defaults. `escp train --suite gridworld --help-settings` lists them.
`--config` starts a new run from another run's config.json (a re-run, a new seed), the flags on
top.
`--seeds` trains those seeds together in one process, their networks packed (one batched product
per layer for all of them), each into DIR/seed-S (a single run's folder: evaluate, export or
resume it alone); `--resume DIR` continues them together.
"""


class OneLineErrors(argparse.ArgumentParser):
    """argparse whose errors are one line (main prints it as `escp: error: ...`), not its usage
    block and a message of its own."""

    def error(self, message: str):  # type: ignore[override]
        raise ConfigError(f"{self.prog}: {message} (see `{self.prog} --help`)")


def _check_same(known: argparse.Namespace, base, flag: str, hint: str) -> None:
    """--suite / --algo given beside --resume or --config must be the stored run's."""
    for name in ("suite", "algo"):
        asked, own = getattr(known, name), getattr(base, name)
        if asked is not None and asked != own:
            raise ConfigError(f"{flag}: the run's {name} is {own!r}, not {asked!r}{hint}")


def _train_base(known: argparse.Namespace):
    """The configuration the flags apply over: the run's own (resume), another run's
    (--config) or the preset's."""
    from escp import presets as cfg
    from escp.run_config import read_config, read_config_file

    if known.resume is not None and known.config is not None:
        raise ConfigError("--resume DIR continues DIR with its own settings; drop --config")
    if known.resume is not None:
        if known.out is not None and known.out != known.resume:
            raise ConfigError("--resume DIR continues DIR; do not pass a different --out")
        seeds = packed_seeds(known.resume)
        if seeds and known.seeds is not None and tuple(sorted(known.seeds)) != seeds:
            raise ConfigError(
                f"--resume {known.resume} continues its seeds {list(seeds)}; drop --seeds"
            )
        known.seeds = seeds or known.seeds
        base = read_config(known.resume / f"seed-{seeds[0]}" if seeds else known.resume)
        _check_same(known, base, "--resume", "")
        return base, known.resume
    needs_out = known.out is None and not known.help_settings
    if known.config is not None:  # another run's settings, to run them again
        base = read_config_file(known.config)
        _check_same(known, base, "--config", " (change other settings by their flags)")
        if needs_out:
            raise ConfigError("escp train --config FILE needs --out DIR")
        return base, known.out
    if known.suite is None or needs_out:
        raise ConfigError(
            "escp train needs --suite SUITE and --out DIR (or --resume DIR, or --config FILE)"
        )
    # The preset knows the algorithm: promp, on-policy, has its own budget.
    algo = {} if known.algo is None else {"algo": known.algo}
    return cfg.preset(known.preset, known.suite, **algo), known.out


def _check_misspelt(rest: list[str], own_flags: list[str]) -> None:
    """ConfigError for a flag that is neither the command's own nor a setting but close to one
    of its own (`--suit`): said as that, before a missing --suite is."""
    import difflib

    from escp.config import setting_types

    settings = {"--" + name.replace("_", "-") for name in setting_types()}
    for word in rest:
        flag = word.split("=", 1)[0].replace("_", "-")
        if not flag.startswith("--") or flag in settings:
            continue
        close = difflib.get_close_matches(flag, own_flags, n=1, cutoff=0.75)
        if close:
            raise ConfigError(f"unknown flag {flag}: did you mean {close[0]}?")


def packed_seeds(run_dir: Path) -> tuple[int, ...]:
    """The seeds of a packed run's folder (DIR/seed-S run folders, no run of its own), or ()."""
    from escp.runs import is_run

    if is_run(run_dir) or not run_dir.is_dir():
        return ()
    found = []
    for child in run_dir.glob("seed-*"):
        tail = child.name.removeprefix("seed-")
        if tail.lstrip("-").isdigit() and is_run(child):
            found.append(int(tail))
    return tuple(sorted(found))


def _settings(base) -> dict[str, tuple[str, object]]:
    """Every setting as flag name -> (dotted config name, current value)."""
    from escp.config_io import flatten, to_dict

    flat = flatten(to_dict(base))
    return {"--" + name.replace("_", "-"): (name, value) for name, value in flat.items()}


def _convert(flag: str, kind: str, values: list[str]) -> object:
    """One flag's value(s) as the setting's declared type (config.SETTING_TYPES), or
    ConfigError naming what is accepted (ranges are the config's own checks)."""
    from escp.config import SETTING_TYPES

    setting = SETTING_TYPES[kind]
    if not setting.many and len(values) != 1:
        raise ConfigError(f"{flag} takes one value, got {len(values)}: {values}")
    try:
        return setting.parse(values if setting.many else values[0])
    except ValueError:
        shown = values if setting.many else repr(values[0])
        takes = setting.takes.format(flag=flag)
        raise ConfigError(f"{flag} takes {takes}, got {shown}") from None


def _apply_flags(base, rest: list[str]):
    """The configuration `base` with the `--setting value ...` flags applied; every problem
    (unknown flag, missing or ill-typed value, a value out of range) is one ConfigError."""
    from escp.algos import check_settings
    from escp.config import replace, setting_types

    known, types = _settings(base), setting_types()
    changes: dict[str, object] = {}
    i = 0
    while i < len(rest):
        flag, i = rest[i], i + 1
        values: list[str] = []
        if "=" in flag:
            flag, first = flag.split("=", 1)
            values = [first]
        flag = flag.replace("_", "-")
        if flag not in known:
            raise ConfigError(
                f"unknown setting {rest[i - 1]!r}; `escp train --suite SUITE --out DIR "
                f"--help-settings` lists them"
            )
        while i < len(rest) and not rest[i].startswith("--"):
            values.append(rest[i])
            i += 1
        if not values:
            raise ConfigError(f"{flag} needs a value")
        name = known[flag][0]
        changes[name] = _convert(flag, types[name], values)
    config = replace(base, **changes) if changes else base
    check_settings(config.algo, list(changes))
    return config


def settings_help(base) -> str:
    """Every setting `base.algo` reads, as its flag with the value it has here and its doc;
    the ones the algorithm refuses are left out."""
    import textwrap

    from escp.algos import ALGOS
    from escp.config import setting_docs, setting_types

    ignored, docs, types = ALGOS[base.algo].ignores, setting_docs(), setting_types()
    lines = [
        f"settings of --algo {base.algo} on --suite {base.suite} (the values this command "
        "would use; each flag takes a VALUE, lists of widths several, switches True|False):"
    ]
    for name, (dotted, value) in _settings(base).items():
        if dotted in ignored:
            continue
        shown = " ".join(map(str, value)) if isinstance(value, tuple) else value
        lines.append(f"  {name} {shown}  ({types[dotted]})")
        lines += textwrap.wrap(
            docs.get(dotted, ""), 92, initial_indent=" " * 6, subsequent_indent=" " * 6
        )
    return "\n".join(lines)


def _parse_train(argv: list[str]):
    """Two phases: the preset (or resumed run) first, then every setting as a flag over it.
    Returns (config, run_dir, resume), or None when only help was asked for."""

    # no abbreviations: `--seed 3` (a setting) must not be read as `--seeds 3`
    first = OneLineErrors(prog="escp train", add_help=False, allow_abbrev=False)
    first.add_argument("--suite")
    first.add_argument("--seeds", nargs="+")
    first.add_argument("--algo")
    first.add_argument("--preset", default="paper")
    first.add_argument("--out", type=Path)
    first.add_argument("--resume", type=Path)
    first.add_argument("--config", type=Path)
    first.add_argument("-h", "--help", action="store_true")
    first.add_argument("--help-settings", action="store_true")
    known, rest = first.parse_known_args(argv)
    if known.help:
        print(TRAIN_HELP)
        return None
    if known.seeds is not None:
        known.seeds = tuple(_convert("--seeds", "int", [seed]) for seed in known.seeds)
    _check_misspelt(rest, [a for action in first._actions for a in action.option_strings])
    base, run_dir = _train_base(known)
    if known.help_settings:
        print(settings_help(base))
        return None
    config = _apply_flags(base, rest)
    if known.seeds is not None and any(f.split("=")[0] == "--seed" for f in rest):
        raise ConfigError("--seeds gives each packed run its seed; drop --seed")
    return config, run_dir, known.resume is not None, known.seeds


def train_command(argv: list[str]) -> None:
    """`escp train`: parse, train, print the evaluation table and the run folder."""
    from escp.sac import TrainingDiverged
    from escp.train import print_results, train

    request = _parse_train(argv)
    if request is None:
        return
    config, run_dir, resume, seeds = request
    try:
        results = train(config, run_dir, resume=resume, seeds=seeds)
    except TrainingDiverged as error:  # its message says what is kept; a resume would retrace it
        print(f"escp: error: {error}", file=sys.stderr)
        raise SystemExit(1) from None
    except WriteFailed as error:
        print(f"escp: error: {error}", file=sys.stderr)
        print(_what_is_left(run_dir, seeds), file=sys.stderr)
        raise SystemExit(1) from None
    except Interrupted as stop:
        print(f"\ninterrupted by {stop.name}; {_what_is_left(run_dir, seeds)}", file=sys.stderr)
        raise SystemExit(stop.exit_code) from None
    except KeyboardInterrupt:  # before training started: nothing was written yet
        print(f"\ninterrupted; continue with: escp train --resume {run_dir}", file=sys.stderr)
        raise SystemExit(130) from None
    if seeds is None:
        print_results(results, run_dir)
        return
    for seed, seed_results in results.items():
        print(f"seed {seed}:")
        print_results(seed_results, run_dir / f"seed-{seed}")


def _what_is_left(run_dir: Path, seeds: tuple[int, ...] | None = None) -> str:
    """After a failed or stopped run: what the folder still holds and how to go on from it."""
    from escp.runs import has_checkpoint, is_run

    if seeds is not None:  # packed: they continue together
        saved = [has_checkpoint(run_dir / f"seed-{seed}") for seed in seeds]
        resume = f"escp train --resume {run_dir}"
        if all(saved):
            return f"every seed's last checkpoint is intact; continue with: {resume}"
        if not any(saved):
            return f"no seed has a checkpoint yet; {resume} starts them again"
        return (
            f"only some seeds have a checkpoint; resume each alone: escp train --resume "
            f"{run_dir}/seed-S"
        )
    if not run_dir.is_dir():
        return f"{run_dir} is gone; nothing of the run is left"
    if not os.access(run_dir, os.W_OK):
        return f"{run_dir} cannot be written to; give this user write access and run it again"
    if has_checkpoint(run_dir):
        return f"the last checkpoint is intact; continue with: escp train --resume {run_dir}"
    if is_run(run_dir):
        return f"no checkpoint was written yet; escp train --resume {run_dir} starts it again"
    return "nothing of the run was written"


SWEEP_HELP = """usage: escp sweep --suites SUITE ... --algos ALGO ... --seeds N ... --out DIR
                  [--workers 2] [--pack 1] [--executor local|ray] [--address HOST:PORT]
                  [--preset paper|quick] [--<any setting> VALUE ...]

Train every (suite, algo, seed) into DIR/SUITE-ALGO-SEED, `--workers` runs at a time (one torch
thread each), or on the Ray cluster at --address. Calling it again skips finished runs and
resumes killed ones; a run that fails is recorded in DIR/sweep.json and the others go on. The
settings apply to every run (each algorithm must take them). `--pack K` trains up to K seeds of
each (suite, algo) together in one worker, their networks packed (escp train --seeds); each
keeps its own folder.
"""


def sweep_command(argv: list[str]) -> None:
    """`escp sweep`: plan every run (checking every configuration first), then run them."""
    from escp import presets as cfg
    from escp.sweep import plan, sweep

    # no abbreviations: `--seed 3` (a setting) must not be read as `--seeds 3`
    parser = OneLineErrors(prog="escp sweep", add_help=False, allow_abbrev=False)
    parser.add_argument("--suites", nargs="+")
    parser.add_argument("--algos", nargs="+")
    parser.add_argument("--seeds", nargs="+")
    parser.add_argument("--out", type=Path)
    parser.add_argument("--workers", default="2")
    parser.add_argument("--pack", default="1")
    parser.add_argument("--executor", default="local")
    parser.add_argument("--address")
    parser.add_argument("--preset", default="paper")
    parser.add_argument("-h", "--help", action="store_true")
    known, rest = parser.parse_known_args(argv)
    if known.help:
        print(SWEEP_HELP)
        return
    missing = [name for name in ("suites", "algos", "seeds", "out") if not getattr(known, name)]
    if missing:
        raise ConfigError(f"escp sweep needs --{', --'.join(missing)} (see `escp sweep --help`)")
    seeds = [_convert("--seeds", "int", [seed]) for seed in known.seeds]
    workers = _convert("--workers", "int", [known.workers])
    pack = _convert("--pack", "int", [known.pack])

    def make_config(suite: str, algo: str, seed: int):
        return _apply_flags(cfg.preset(known.preset, suite, algo=algo, seed=seed), rest)

    planned = plan(known.suites, known.algos, seeds, make_config)

    def report(outcome: dict) -> None:
        detail = outcome.get("error") or outcome.get("detail") or ""
        wall = f" in {outcome['wall_seconds']:.0f} s" if "wall_seconds" in outcome else ""
        print(f"{outcome['name']}: {outcome['outcome']}{wall} {detail}".rstrip(), flush=True)

    try:
        outcomes = sweep(
            planned,
            known.out,
            workers=workers,
            executor=known.executor,
            address=known.address,
            pack=pack,
            report=report,
            on_start=lambda: print(f"{len(planned)} runs into {known.out}", flush=True),
        )
    except Interrupted as stop:
        print(
            f"interrupted by {stop.name}: the running runs checkpointed, the others did not "
            f"start; the same command again continues ({known.out / 'sweep.json'})",
            file=sys.stderr,
        )
        raise SystemExit(stop.exit_code) from None
    failed = [o["name"] for o in outcomes if o["outcome"] == "failed"]
    summary = f"; failed: {', '.join(failed)}" if failed else ""
    print(f"written: {known.out / 'sweep.json'}{summary}")
    if failed:
        raise SystemExit(1)


def report_command(argv: list[str]) -> None:
    """`escp report DIR... --out OUT`."""
    from escp.report import build

    parser = OneLineErrors(
        prog="escp report",
        description="Tables and figures of run folders (or folders of runs, such as a "
        "sweep's) in OUT/report.md and a self-contained OUT/report.html.",
    )
    parser.add_argument("dirs", nargs="+", type=Path, help="run folders or folders of runs")
    parser.add_argument("--out", type=Path, required=True, help="the folder to write")
    parser.add_argument(
        "--format",
        nargs="+",
        default=["png"],
        metavar="FMT",
        help="figure formats besides PNG: pdf, svg (vector, for papers)",
    )
    parser.add_argument("--dpi", type=int, default=150, help="resolution of PNG figures")
    parser.add_argument(
        "--label",
        action="append",
        default=[],
        metavar="METHOD=SHORT",
        help="name a method (its full name as the report shows it) by a short label",
    )
    args = parser.parse_args(argv)
    if args.out.exists() and not args.out.is_dir():
        raise ConfigError(f"--out {args.out} exists and is not a folder")
    labels = {}
    for item in args.label:
        name, sep, short = item.rpartition("=")
        if not sep or not name.strip() or not short.strip():
            raise ConfigError(f"--label takes METHOD=SHORT, got {item!r}")
        labels[name.strip()] = short.strip()
    written = build(args.dirs, args.out, tuple(args.format), args.dpi, labels)
    print(f"written: {', '.join(str(p) for p in written[:2])} and {len(written) - 2} figures")


def export(
    run_dir: Annotated[Path, tyro.conf.arg(metavar="RUN")],
    /,
    out: Annotated[Path, tyro.conf.arg(metavar="OUT")],
) -> None:
    """Write a run's trained policy alone (actor and encoder, no replay or optimizer) to OUT,
    for `escp.load_policy(OUT)`.

    Args:
        run_dir: the run folder.
        out: the file to write (it must not exist).
    """
    from escp.trained import export_policy

    written = export_policy(run_dir, out)
    print(f"written: {written} ({written.stat().st_size / 1e3:.0f} kB)")


def _tyro_command(function):
    """A subcommand parsed by tyro, whose error panels become one ConfigError line."""

    def run(argv: list[str]) -> None:
        prog = f"escp {function.__name__.replace('_run', '')}"
        captured = io.StringIO()
        try:
            with contextlib.redirect_stderr(captured), contextlib.redirect_stdout(captured):
                parsed = _parse_with_tyro(function, argv, prog)
        except SystemExit as exit_:
            if exit_.code in (0, None):  # --help
                print(captured.getvalue(), end="")
                raise
            raise ConfigError(_first_panel_line(captured.getvalue(), prog)) from None
        function(*parsed[0], **parsed[1])

    return run


def _parse_with_tyro(function, argv: list[str], prog: str):
    """(args, kwargs) of `function` from argv, without calling it (errors raise SystemExit)."""
    import inspect

    signature = inspect.signature(function)
    bound: dict[str, object] = {}

    def record(*args, **kwargs):
        bound["call"] = signature.bind(*args, **kwargs)

    record.__signature__ = signature  # type: ignore[attr-defined]
    record.__annotations__ = typing.get_type_hints(function, include_extras=True)
    record.__doc__ = function.__doc__
    record.__name__ = function.__name__
    tyro.cli(record, args=argv, prog=prog)
    call = bound["call"]
    return call.args, call.kwargs


def _first_panel_line(text: str, prog: str) -> str:
    """The message of tyro's error panel on one line: for a value that does not parse, the flag,
    the value and what it accepts ("--envs got 'abc'; expected INT or None"); else the first
    line after the panel's title and rule."""
    lines = [line.strip().strip("│╭╮╰╯").strip() for line in text.splitlines()]
    flat = " ".join(lines)
    bad = re.search(r"Error parsing (--[\w.-]+): (.*?)(?: -{3,}| Got errors|$)", flat)
    accepted = bad and re.search(rf"Argument helptext: {re.escape(bad[1])} (\S+)", flat)
    if bad and accepted:
        value = re.search(r" from \[(.*?)\]\.?\s*$", bad[2])
        said = f"got {value[1]}" if value else bad[2].strip().rstrip(".")
        return f"{bad[1]} {said}; expected {_accepted(accepted[1])} (see `{prog} --help`)"
    lines = [line for line in lines if line]
    body = [line for line in lines[1:] if not set(line) <= set("-─ ")]
    if body:
        message = f"{body[0]} {body[1]}" if body[0].endswith(":") and len(body) > 1 else body[0]
        return f"{message} (see `{prog} --help`)"
    return f"{lines[0] if lines else 'invalid arguments'} (see `{prog} --help`)"


def _accepted(metavar: str) -> str:
    """tyro's metavar in words: "{None}|INT" -> "INT or None", "{a,b}" -> "one of a, b"."""
    parts = [part.strip("{}") for part in metavar.split("|")]
    words = [f"one of {part.replace(',', ', ')}" if "," in part else part for part in parts]
    words.sort(key=lambda word: word == "None")  # None last
    return " or ".join(words)


COMMANDS = {
    "envs": (_tyro_command(envs), "list the task suites"),
    "algos": (_tyro_command(algos), "list the algorithms"),
    "demo": (_tyro_command(demo), "roll out a changing env with random actions"),
    "train": (train_command, "train an algorithm into a run folder"),
    "eval": (_tyro_command(eval_run), "evaluate a run or an exported policy in the three settings"),
    "status": (_tyro_command(status), "say what state runs are in (running, dead, ...)"),
    "sweep": (sweep_command, "train suites x algorithms x seeds, locally or on Ray"),
    "report": (report_command, "tables and figures of runs in report.md and report.html"),
    "bench": (_tyro_command(bench), "measure speed and memory against Stable-Baselines3"),
    "export": (_tyro_command(export), "write a run's trained policy alone, to act elsewhere"),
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


if __name__ == "__main__":
    sys.exit(main())
