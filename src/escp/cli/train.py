"""`escp train`: a new run, a resume, a re-run of a stored config, or packed seeds."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from escp.cli.parsing import OneLineErrors
from escp.cli.settings import apply_flags, check_misspelt, convert, settings_help
from escp.errors import ConfigError
from escp.records.safety import Interrupted, WriteFailed

TRAIN_HELP = """usage: escp train --suite SUITE [--algo escp] [--seed N] [--total-steps N] --out DIR
                  [--preset paper|quick] [--checkpoint-every N] [--device auto|cpu|cuda]
                  [--<any setting> VALUE ...]
       escp train --resume DIR [--total-steps N] [--device ...]
       escp train --config RUN/config.json --out DIR [--<any setting> VALUE ...]
       escp train --suite SUITE --seeds 0 1 2 --out DIR [...]

Train into DIR (config.json, metrics.csv, tb/, checkpoint.pt, status.json, eval.json). Every
setting of the algorithm's settings type is a flag (nested ones as --sac.gamma, ...); the preset
gives their defaults. `escp train --suite gridworld --help-settings` lists them.
`--config` starts a new run from another run's config.json (a re-run, a new seed), the flags on
top.
`--seeds` trains those seeds together in one process, their networks packed (one batched product
per layer for all of them), each into DIR/seed-S (a single run's folder: evaluate, export or
resume it alone); `--resume DIR` continues them together.
"""


def _check_same(known: argparse.Namespace, base, flag: str, hint: str) -> None:
    """--suite / --algo given beside --resume or --config must be the stored run's."""
    for name in ("suite", "algo"):
        asked, own = getattr(known, name), getattr(base, name)
        if asked is not None and asked != own:
            raise ConfigError(f"{flag}: the run's {name} is {own!r}, not {asked!r}{hint}")


def _train_base(known: argparse.Namespace):
    """The configuration the flags apply over: the run's own (resume), another run's
    (--config) or the preset's."""
    from escp.algos import presets as cfg
    from escp.runs.stored import read_config, read_config_file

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


def packed_seeds(run_dir: Path) -> tuple[int, ...]:
    """The seeds of a packed run's folder (DIR/seed-S run folders, no run of its own), or ()."""
    from escp.records.files import is_run

    if is_run(run_dir) or not run_dir.is_dir():
        return ()
    found = []
    for child in run_dir.glob("seed-*"):
        tail = child.name.removeprefix("seed-")
        if tail.lstrip("-").isdigit() and is_run(child):
            found.append(int(tail))
    return tuple(sorted(found))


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
        known.seeds = tuple(convert("--seeds", "int", [seed]) for seed in known.seeds)
    check_misspelt(rest, [a for action in first._actions for a in action.option_strings])
    base, run_dir = _train_base(known)
    if known.help_settings:
        print(settings_help(base))
        return None
    config = apply_flags(base, rest)
    if known.seeds is not None and any(f.split("=")[0] == "--seed" for f in rest):
        raise ConfigError("--seeds gives each packed run its seed; drop --seed")
    return config, run_dir, known.resume is not None, known.seeds


def train_command(argv: list[str]) -> None:
    """`escp train`: parse, train, print the evaluation table and the run folder."""
    from escp.learner.sac import TrainingDiverged
    from escp.runs.train import print_results, train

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
    from escp.records.files import has_checkpoint, is_run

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
