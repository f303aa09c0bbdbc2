"""`escp sweep`: suites x algorithms x seeds, locally or on Ray."""

from __future__ import annotations

import sys
from pathlib import Path

from escp.cli.parsing import OneLineErrors
from escp.cli.settings import apply_flags, convert
from escp.errors import ConfigError
from escp.records.safety import Interrupted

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
    from escp.algos import presets as cfg
    from escp.runs.sweep import plan, sweep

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
    seeds = [convert("--seeds", "int", [seed]) for seed in known.seeds]
    workers = convert("--workers", "int", [known.workers])
    pack = convert("--pack", "int", [known.pack])

    def make_config(suite: str, algo: str, seed: int):
        return apply_flags(cfg.preset(known.preset, suite, algo=algo, seed=seed), rest)

    planned = plan(known.suites, known.algos, seeds, make_config)

    heard: list[dict] = []

    def report(outcome: dict) -> None:
        heard.append(outcome)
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
        stopped = sum(o["outcome"] == "interrupted" for o in heard)
        waiting = sum(o["outcome"] == "not started" for o in heard)
        print(
            f"interrupted by {stop.name}: {stopped} running run(s) stopped at their last "
            f"checkpoint, {waiting} not started; the same command again continues "
            f"({known.out / 'sweep.json'})",
            file=sys.stderr,
        )
        raise SystemExit(stop.exit_code) from None
    failed = [o["name"] for o in outcomes if o["outcome"] == "failed"]
    summary = f"; failed: {', '.join(failed)}" if failed else ""
    print(f"written: {known.out / 'sweep.json'}{summary}")
    if failed:
        raise SystemExit(1)
