"""`escp sweep`: the grid suites x algorithms x seeds, one run folder each, on local worker
processes (one torch thread each) or on a Ray cluster (executors.py).

A sweep can be called again over the same folder: finished runs are skipped, killed or failed
ones that left a checkpoint resume from it, and the rest start fresh. One run that raises does
not stop the others; its error is recorded in DIR/sweep.json beside every run's outcome.

With `pack` K, the seeds of each (suite, algo) train K at a time in one worker, their networks
packed (pack.py, escp/training/seed_group.py); each still has its own folder, and goes on alone
where its pack cannot continue together (its seeds' checkpoints at different steps).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from escp.algos import ALGOS, packable
from escp.core.config import Config
from escp.core.config_io import to_dict
from escp.errors import ConfigError
from escp.records import files
from escp.records.safety import Interrupted, StopOnSignal
from escp.runs import executors
from escp.runs.pack import SKIPPED, STOP_MARK, Task, run_state


@dataclass(frozen=True)
class SweepRun:
    """One run of a sweep: its folder name and configuration."""

    name: str
    config: Config


def plan(
    suites: Iterable[str],
    algos: Iterable[str],
    seeds: Iterable[int],
    make_config: Callable[[str, str, int], Config],
) -> list[SweepRun]:
    """Every (suite, algo, seed), named SUITE-ALGO-SEED; `make_config` builds (and so checks)
    each configuration before anything runs. Seed by seed: every method of the first seed
    runs before the second seed's, so a sweep cut short holds whole comparisons. A repeated
    suite, algo or seed is an error: two processes would train into one folder."""
    for kind, values in (("suite", suites), ("algo", algos), ("seed", seeds)):
        values = list(values)
        repeated = sorted({str(v) for v in values if values.count(v) > 1})
        if repeated:
            raise ConfigError(f"--{kind}s names {', '.join(repeated)} more than once")
    return [
        SweepRun(f"{suite}-{algo}-{seed}", make_config(suite, algo, seed))
        for seed in seeds
        for suite in suites
        for algo in algos
    ]


def _all_finished(group: list[SweepRun], out: Path) -> bool:
    """Whether every run of a pack is finished; a folder that cannot be read is left to the
    worker, which records why."""
    try:
        return all(run_state(out / run.name, run.config) == "finished" for run in group)
    except Exception:
        return False


def _tasks(planned: list[SweepRun], pack: int, out: Path) -> tuple[list[Task], list[dict]]:
    """The packs to run, as run_pack's arguments, and the outcomes of those already finished:
    no worker is started for them (run_pack would skip them too)."""
    tasks, skipped = [], []
    for group in packs(planned, pack):
        if _all_finished(group, out):
            skipped += [{"name": run.name, **SKIPPED} for run in group]
        else:
            tasks.append(([r.name for r in group], [to_dict(r.config) for r in group], str(out)))
    return tasks, skipped


def packs(planned: list[SweepRun], size: int) -> list[list[SweepRun]]:
    """The planned runs in groups of up to `size` runs that differ only by their seed, in plan
    order (by each group's first run)."""
    groups: dict[str, list[list[SweepRun]]] = {}
    for run in planned:  # runs alike but for their seed
        alike = json.dumps({**to_dict(run.config), "seed": None}, sort_keys=True)
        chunks = groups.setdefault(alike, [[]])
        if len(chunks[-1]) == size:
            chunks.append([])
        chunks[-1].append(run)
    ordered = [chunk for chunks in groups.values() for chunk in chunks]
    first = {run.name: i for i, run in enumerate(planned)}
    return sorted(ordered, key=lambda chunk: first[chunk[0].name])


def sweep(
    planned: list[SweepRun],
    out: Path,
    *,
    workers: int = 2,
    executor: str = "local",
    address: str | None = None,
    pack: int = 1,
    report: Callable[[dict[str, Any]], None] = lambda outcome: None,
    on_start: Callable[[], None] = lambda: None,
) -> list[dict[str, Any]]:
    """Run every planned run into out/NAME and write out/sweep.json: each run's outcome
    (trained, resumed, skipped, in use by another process, interrupted by a signal, or failed
    with its error), in plan order; `report` hears the skipped ones first, then each as it
    ends. `pack` K: up to K seeds of a (suite, algo) train together
    in one worker (see the module's note). `on_start` is called once every option has been
    checked, before anything is written."""
    if executor not in executors.EXECUTORS:
        raise ConfigError(f"unknown executor {executor!r}; valid: {', '.join(executors.EXECUTORS)}")
    if executor == "ray" and not address:
        raise ConfigError("--executor ray needs --address HOST:PORT of the cluster's head")
    if workers < 1:
        raise ConfigError(f"--workers must be an integer >= 1, got {workers}")
    if pack < 1:
        raise ConfigError(f"--pack must be an integer >= 1, got {pack}")
    if pack > 1:
        refused = [run.config for run in planned if not packable(run.config)]
        if refused:
            raise ConfigError(f"--pack: {ALGOS[refused[0].algo].packing_refusal(refused[0])}")
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out} exists and is not a folder")
    ray = executors.connect_ray(address) if executor == "ray" else None  # before any write
    on_start()
    out.mkdir(parents=True, exist_ok=True)
    (out / STOP_MARK).unlink(missing_ok=True)  # of an earlier sweep that was stopped
    tasks, skipped = _tasks(planned, pack, out)
    for outcome in skipped:
        report(outcome)

    with StopOnSignal() as stop:  # the executors pass a signal on to their runs
        outcomes = executors.run_packs(tasks, workers, report, stop, ray)
    outcomes += skipped
    order = {run.name: i for i, run in enumerate(planned)}
    outcomes.sort(key=lambda outcome: order[outcome["name"]])
    files.write_json(out / "sweep.json", {"runs": outcomes})
    (out / STOP_MARK).unlink(missing_ok=True)
    if stop.signum is not None:
        raise Interrupted(stop.signum)
    return outcomes
