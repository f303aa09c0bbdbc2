"""The report's tables, each as markdown lines over groups of runs ({method: [Run]}): returns,
the grid worlds' action differences, the steps after a change, the cost, and the provenance of
the code that trained and evaluated them."""

from __future__ import annotations

import importlib.util
import warnings
from collections import defaultdict
from typing import Any

import numpy as np

from escp.evaluation.metrics import recovery_against
from escp.report.loading import (
    SETTING_NAMES,
    SETTINGS,
    Run,
    action_diff,
    latent_points,
    regression_target,
    sees_true_context,
)

BOOTSTRAP_REPS = 2000


def provenance_lines(loaded: list[Run]) -> list[str]:
    """The code the runs were started with, and (where it differs from the code that last
    trained each run) the code that evaluated them: each distinct (escp, commit, torch,
    gymnasium, MuJoCo) and how many runs it started or evaluated; runs from before provenance
    was recorded counted."""
    lines = _code_lines([run.provenance for run in loaded], "trained")
    resumed = [  # resumes by other code than the run was started with
        entry
        for run in loaded
        for entry in (run.provenance or {}).get("resumed") or []
        if isinstance(entry, dict) and _code(entry) != _code(run.provenance)
    ]
    if resumed:
        lines += _code_lines(resumed, "resumed with other code")
    done = [run for run in loaded if run.results is not None]
    evaluated = [_code(run.eval_provenance) for run in done]
    if evaluated != [_code(_last_training(run.provenance)) for run in done]:
        lines += _code_lines([run.eval_provenance for run in done], "evaluated (eval.json)")
    return lines + _cpu_lines(loaded)


def _cpu_lines(loaded: list[Run]) -> list[str]:
    """The CPUs (and kernel-choosing variables) that trained the runs: each distinct one and how
    many runs it trained, at their start or a resume; nothing for runs that did not record it."""
    keys = []
    for run in loaded:
        processes = [run.provenance or {}, *((run.provenance or {}).get("resumed") or [])]
        keys += {_cpu(info) for info in processes if isinstance(info, dict) and info.get("cpu")}
    return _counted_lines(keys, "trained on")


def _cpu(info: dict[str, Any]) -> str:
    cpu = info["cpu"]
    said = [f"torch {cpu.get('torch_capability')}"]
    # said either way: where the units are, the default --precision bf16 trains in bf16
    units = cpu.get("bf16_matrix_units")
    if units is not None:
        said.append("bf16 units" if units else "no bf16 units")
    said += [f"{name}={value}" for name, value in sorted((cpu.get("environment") or {}).items())]
    return f"{cpu.get('model')} ({'; '.join(said)})"


def _last_training(info: dict[str, Any] | None) -> dict[str, Any] | None:
    """The provenance of the last process that trained a run: its last resume's, else its
    start's."""
    resumed = (info or {}).get("resumed") or []
    return resumed[-1] if resumed and isinstance(resumed[-1], dict) else info


def _code(info: dict[str, Any] | None) -> str:
    """What identifies the code: escp's version and source, and the packages it ran on."""
    if not info:
        return "not recorded (a run from before escp recorded it)"
    versions, source = info.get("versions") or {}, info.get("source") or {}
    commit = source.get("commit")
    where = f"commit {commit[:12]}" if commit else "no git checkout"
    if source.get("uncommitted_changes"):
        where += " with uncommitted changes"
    packages = ", ".join(f"{n} {versions.get(n)}" for n in ("torch", "gymnasium", "mujoco"))
    return f"escp {versions.get('escp')} ({where}); {packages}"


def _code_lines(infos: list[dict[str, Any] | None], what: str) -> list[str]:
    return _counted_lines([_code(info) for info in infos], what)


def _counted_lines(keys: list[str], what: str) -> list[str]:
    """One line per distinct key, with how many runs have it."""
    counts: dict[str, int] = defaultdict(int)
    for key in keys:
        counts[key] += 1
    return [f"- {what}: {key}: {n} run{'s' if n > 1 else ''}" for key, n in sorted(counts.items())]


def _mean_se(values: list[float], digits: int) -> str:
    if not values:
        return "-"
    mean = float(np.mean(values))
    if len(values) == 1:
        return f"{mean:.{digits}f}"
    se = float(np.std(values, ddof=1) / np.sqrt(len(values)))
    return f"{mean:.{digits}f} ± {se:.{digits}f}"


def has_rliable() -> bool:
    """Whether the report extra's rliable is installed (only the IQM intervals need it)."""
    return importlib.util.find_spec("rliable") is not None


def iqm_interval(values: list[float]) -> str:
    """IQM over seeds with its 95% stratified-bootstrap interval (rliable; '-' without it)."""
    if len(values) < 2 or not has_rliable():
        return "-"
    from rliable import library as rly
    from rliable import metrics

    scores = {"m": np.asarray(values, dtype=float)[:, None]}  # [seeds, 1 task]
    with warnings.catch_warnings():
        # rliable hands arch the RandomState as `random_state`, which arch deprecates with a
        # warning on every interval; arch still draws from it, so the interval is the same
        warnings.filterwarnings("ignore", "random_state is deprecated", FutureWarning)
        point, interval = rly.get_interval_estimates(
            scores,
            lambda x: np.array([metrics.aggregate_iqm(x)]),
            reps=BOOTSTRAP_REPS,
            random_state=np.random.RandomState(0),  # the same report from the same runs
        )
    low, high = interval["m"][:, 0]
    return f"{point['m'][0]:.0f} [{low:.0f}, {high:.0f}]"


PAPER_OOD = "ood_paper_changing"  # `escp eval --paper-ood`: Table 1's OOD split


def returns_table(groups: dict[str, list[Run]]) -> list[str]:
    runs_results = [r.results for group in groups.values() for r in group if r.results]
    settings = [*SETTINGS, *([PAPER_OOD] if any(PAPER_OOD in r for r in runs_results) else [])]
    paper = " OOD changing (paper's split) |" if PAPER_OOD in settings else ""
    names = " | ".join(SETTING_NAMES.values())
    lines = [
        f"| method | seeds | {names} |{paper} IQM changing [95% CI] |",
        "| --- " * (len(settings) + 3) + "|",
    ]
    for name, group in groups.items():
        done = [r.results for r in group if r.results]
        cells = [_mean_se([r[s]["return_mean"] for r in done if s in r], 1) for s in settings]
        changing = [r["changing"]["return_mean"] for r in done]
        lines.append(
            f"| `{name}` | {len(done)} | " + " | ".join(cells) + f" | {iqm_interval(changing)} |"
        )
    return lines


def estimate_errors(run: Run, setting: str) -> np.ndarray | None:
    """How far a regression latent (osi's) settles from its target in one setting, segment by
    segment: the distance of each task segment's mean latent (from the encoder's window on:
    eval.json's latent points, in their order) from the segment's target, in % of the span of
    the stationary tasks' targets, one row a segment, one column a component that varies. None
    where the run has no such latent, no points there, or no stationary target that varies."""
    points, reference = latent_points(run, setting), latent_points(run, "stationary")
    target = regression_target(run, [p["context"] for p in points]) if points else None
    if target is None or not reference:
        return None
    span = np.ptp(regression_target(run, [p["context"] for p in reference]), axis=0)
    varies = span > 0  # a component the stationary tasks hold fixed has no scale to judge by
    if not varies.any():
        return None
    return 100 * np.abs(np.array([p["latent"] for p in points]) - target)[:, varies] / span[varies]


def estimate_error(run: Run, setting: str) -> float | None:
    """estimate_errors averaged over the segments and the components that vary."""
    errors = estimate_errors(run, setting)
    return None if errors is None else float(errors.mean())


def estimate_table(groups: dict[str, list[Run]]) -> list[str]:
    """Each regression latent's settled error per setting (estimate_error), mean ± standard
    error over the seeds that have it: whether it tracks a change (changing against
    stationary); [] where no method has one. Seeds: the runs with a stationary error (every
    other setting's needs it); a setting's cell over fewer says how many."""
    every = (*SETTINGS, PAPER_OOD)
    errors = {}
    for name, group in groups.items():
        by_setting = {
            s: [e for r in group if (e := estimate_error(r, s)) is not None] for s in every
        }
        if by_setting["stationary"]:
            errors[name] = by_setting
    settings = [s for s in every if any(e[s] for e in errors.values())]
    names = " | ".join(SETTING_NAMES.get(s, "OOD changing (paper's split)") for s in settings)
    lines = [f"| method | seeds | {names} |", "| --- " * (len(settings) + 2) + "|"]
    for name, by_setting in errors.items():
        seeds = len(by_setting["stationary"])

        def cell(values: list[float], seeds: int = seeds) -> str:
            fewer = f" ({len(values)} of {seeds} seeds)" if values and len(values) < seeds else ""
            return _mean_se(values, 1) + fewer

        cells = " | ".join(cell(by_setting[s]) for s in settings)
        lines.append(f"| `{name}` | {seeds} | {cells} |")
    return lines if errors else []


def _duration(seconds: float) -> str:
    return f"{seconds / 60:.1f} min" if seconds < 3600 else f"{seconds / 3600:.2f} h"


def cost_table(groups: dict[str, list[Run]]) -> list[str]:
    """Each method's training wall time per finished run: its processes summed over resumes,
    mean and per seed."""
    lines = ["| method | runs | budget (env steps) | wall time a run, mean | per seed |"]
    lines.append("| --- " * 5 + "|")
    for name, group in groups.items():
        timed = [r for r in group if r.training_seconds]  # the finished ones
        if not timed:
            continue
        seconds = [r.training_seconds for r in timed]
        budgets = sorted({r.config.total_steps for r in timed})
        lines.append(
            f"| `{name}` | {len(timed)} | {', '.join(f'{b:,}' for b in budgets)} | "
            f"{_duration(sum(seconds) / len(seconds))} | {', '.join(map(_duration, seconds))} |"
        )
    return lines if len(lines) > 2 else []


def adaptation_table(groups: dict[str, list[Run]]) -> list[str]:
    lines = [
        "| method | seeds | stationary seen | changing seen settled | seen at +10 "
        "| seen recovery (per seed) | unseen settled |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, group in groups.items():
        done = [r.results for r in group if r.results]

        def values(setting, grp, key, done=done):
            return [v for r in done if (v := action_diff(r, setting, grp).get(key)) is not None]

        seen = [action_diff(r, "changing", "seen") for r in done]
        recovery = _per_seed([d.get("recovery_steps") for d in seen])
        lines.append(
            f"| `{name}` | {len(done)} | {_mean_se(values('stationary', 'seen', 'settled'), 3)} | "
            f"{_mean_se(values('changing', 'seen', 'settled'), 3)} | "
            f"{_mean_se(values('changing', 'seen', 'at_10'), 3)} | {recovery} | "
            f"{_mean_se(values('changing', 'unseen', 'settled'), 3)} |"
        )
    return lines


def _per_seed(values: list[object]) -> str:
    """Per seed: the steps, "never", or "-" where the seed's run cannot say."""
    return ", ".join("never" if v is None else str(v) for v in values) or "-"


def reference_levels(groups: dict[str, list[Run]]) -> dict[int, dict[str, float]]:
    """Per seed, the oracle's stationary reward on each test task (an upper-bound entry's:
    AlgoSpec; the first such method's runs): the level a method's reward should come back to
    after a change, the same for every method. By seed, because the test tasks are drawn from
    the run's seed: task k of seed 0 is not task k of seed 1. Empty where no such run stored
    them."""
    for group in groups.values():
        if not sees_true_context(group):
            continue
        levels = {
            run.config.seed: {
                task: level
                for task, level in (
                    (((run.results or {}).get("stationary") or {}).get("task_rewards")) or {}
                ).items()
                if level is not None
            }
            for run in group
        }
        if any(levels.values()):
            return levels
    return {}


def _recovery_cells(run: Run, reference: dict[int, dict[str, float]]) -> tuple[object, object]:
    """A run's reward recovery (report's statistic, metrics.recovery_against) against its own
    stationary level and against the oracle's of its seed (a bar: a reward above it counts as
    recovered); "-" where it cannot be measured."""
    results = run.results or {}
    changing = results.get("changing") or {}
    if "reward_by_new_task" not in changing:
        return "-", "-"
    own = (results.get("stationary") or {}).get("task_rewards") or {}
    oracle = reference.get(run.config.seed)
    return (
        recovery_against(changing, own),
        recovery_against(changing, oracle, one_sided=True) if oracle else "-",
    )


def change_table(groups: dict[str, list[Run]]) -> list[str]:
    """Steps after a change until the mean reward after the changes to a task is back near
    that task's stationary level: the method's own, and (where an oracle ran) the oracle's of
    the same seed; until the latent is near the new task's (test tasks, changing setting), per
    seed."""
    reference = reference_levels(groups)
    versus = " vs the oracle's level (per seed) |" if reference else ""
    lines = [
        "| method | seeds | reward recovery, own level (per seed) |"
        f"{versus} latent identification (per seed) |",
        "| --- " * (4 + bool(reference)) + "|",
    ]
    for name, group in groups.items():
        cells = [_recovery_cells(run, reference) for run in group]
        changing = [(r.results or {}).get("changing") or {} for r in group]
        ids = [
            c.get("identification_steps") if "identification_curve" in c else "-" for c in changing
        ]
        if any(own != "-" for own, _ in cells) or any(i != "-" for i in ids):
            fixed = f" {_per_seed([oracle for _, oracle in cells])} |" if reference else ""
            lines.append(
                f"| `{name}` | {len(group)} | {_per_seed([own for own, _ in cells])} |{fixed} "
                f"{_per_seed(ids)} |"
            )
    return lines if len(lines) > 2 else []
