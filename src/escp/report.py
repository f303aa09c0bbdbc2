"""`escp report DIR... --out OUT`: tables and figures from run folders, in report.md and a
self-contained report.html.

It reads run folders only (config.json, metrics.csv, eval.json), of any sweep or none. Runs are
grouped by suite and method, a method being the algorithm plus every setting in which it differs
from its preset (the seed, threads and device aside), so `escp --encoder.history 2` is a method
of its own. Per suite: returns in the three settings as mean ± standard error over seeds and the
IQM with a 95% stratified-bootstrap interval (rliable); in the grid worlds the action-difference
figures and the recovery steps; learning curves; the adaptation curve aligned on changes; the
latent scatter coloured by the true context and a latent trace through a changing episode, for
every method that infers its context (an upper bound, given it, has none).
Whatever is missing (a run without eval.json, a method with one seed) is said in the report.
"""

from __future__ import annotations

import base64
import hashlib
import html
import importlib.util
import json
import os
import re
import shutil
import sys
import tempfile
import warnings
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from escp import run_config, runs
from escp.config import Config
from escp.config_io import flatten, to_dict
from escp.errors import ConfigError
from escp.evaluate import recovery_against
from escp.presets import preset

# the three settings of every evaluation, and their names in tables and figures
SETTING_NAMES = {"stationary": "stationary", "changing": "changing", "ood_changing": "OOD changing"}
SETTINGS = tuple(SETTING_NAMES)
# settings that do not make another method
IGNORED = ("seed", "threads", "device", "track", "track_project")
BOOTSTRAP_REPS = 2000


@dataclass
class Run:
    path: Path
    config: Config
    results: dict[str, Any] | None  # eval.json's results, None when the run has none
    # {setting: [(step, eval/<setting>/return_mean)]}: the evaluations during training
    curves: dict[str, list[tuple[int, float]]] = field(default_factory=dict)
    provenance: dict[str, Any] | None = None  # config.json's: what started the run
    eval_provenance: dict[str, Any] | None = None  # eval.json's: what evaluated it last
    training_seconds: float | None = None  # its processes' wall time summed (runs.py)


def find_runs(paths: list[Path]) -> list[Path]:
    """Each path a run folder or a folder holding run folders (a sweep's output)."""
    found = []
    for path in paths:
        if not path.is_dir():  # e.g. the sweep.json that `runs/grid/*` also names
            raise ConfigError(
                f"{path} is not a folder: give run folders, or a folder of runs such as a "
                "sweep's --out (its folder itself, not a glob over its files)"
            )
        if runs.is_run(path):
            found.append(path)
            continue
        inner = sorted(p for p in path.iterdir() if p.is_dir() and runs.is_run(p))
        if not inner:
            raise ConfigError(f"{path} is neither an escp run nor a folder of runs")
        found += inner
    return found


def load_run(path: Path) -> Run:
    config = run_config.read_config(path)
    results, evaluated = None, None
    eval_path = path / "eval.json"
    if eval_path.is_file():
        try:
            record = json.loads(eval_path.read_text(encoding="utf-8"))
            results, evaluated = record["results"], record.get("provenance")
        except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError):
            results, evaluated = None, None
    curves: dict[str, list[tuple[int, float]]] = {}
    metrics = path / "metrics.csv"
    # promp evaluates at the end of the iteration that crosses a multiple of eval_every: its
    # steps are put back on that multiple, so seeds line up
    every = config.eval_every or 1
    keys = {f"eval/{setting}/return_mean": setting for setting in SETTINGS}
    if metrics.is_file():
        for step, _, key, value in runs.metric_rows(metrics):
            if key in keys:  # the final evaluation stays at the budget, off a multiple or not
                step = config.total_steps if step >= config.total_steps else step // every * every
                curves.setdefault(keys[key], []).append((step, value))
    # only a finished run's time is what it cost (one resumed towards a longer budget keeps
    # its earlier eval.json)
    seconds = runs.finished_training_seconds(path)
    return Run(path, config, results, curves, _provenance(path), evaluated, seconds)


def _provenance(path: Path) -> dict[str, Any] | None:
    """config.json's provenance (what started the run), with its `resumed` list beside it."""
    try:
        data = json.loads((path / "config.json").read_text(encoding="utf-8"))
        started = data.get("provenance")
        if isinstance(started, dict) and data.get("resumed"):
            return {**started, "resumed": data["resumed"]}
        return started
    except (OSError, ValueError, AttributeError):
        return None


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


def method(config: Config) -> str:
    """The algorithm and the settings it reads that differ from its preset, as flags: from
    the paper preset, or from the quick one (`--preset quick` then leads) where that takes
    fewer flags."""
    from escp.algos import ALGOS

    own = flatten(to_dict(config))
    unread = set(IGNORED) | set(ALGOS[config.algo].ignores)
    readings = []
    for name in ("paper", "quick"):
        base = flatten(to_dict(preset(name, config.suite, algo=config.algo)))
        flags = [
            f"--{key.replace('_', '-')} {_flag_value(value)}"
            for key, value in own.items()
            if key not in unread and value != base.get(key)
        ]
        readings.append(flags if name == "paper" else ["--preset quick", *flags])
    return " ".join([config.algo, *min(readings, key=len)])


def _flag_value(value: object) -> str:
    return " ".join(map(str, value)) if isinstance(value, (list, tuple)) else str(value)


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


def _diff(results: dict, setting: str, group: str) -> dict:
    return ((results.get(setting) or {}).get("action_diff") or {}).get(group) or {}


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
            return [v for r in done if (v := _diff(r, setting, grp).get(key)) is not None]

        recovery = _per_seed([_diff(r, "changing", "seen").get("recovery_steps") for r in done])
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


def sees_true_context(group: list[Run]) -> bool:
    """The method is an upper-bound entry (AlgoSpec): given the true context, it infers none."""
    from escp.algos import ALGOS

    return ALGOS[group[0].config.algo].upper_bound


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
    """A run's reward recovery (report's statistic, evaluate.recovery_against) against its own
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


# Okabe & Ito's colour-blind-safe palette, with a line style and a marker of its own for each
# method, so that methods stay apart in print and in grey. Past eight methods the colours come
# round again with hollow markers, so the ninth is told from the first at a glance.
PALETTE = ("#0072B2", "#E69F00", "#009E73", "#D55E00", "#CC79A7", "#56B4E9", "#000000", "#F0E442")
LINES = ("-", "--", "-.", ":")
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*", "<", ">")


def method_style(index: int) -> dict[str, object]:
    """The colour, line style and marker (filled, or hollow in the palette's second round) of
    the index-th method of a figure."""
    colour = PALETTE[index % len(PALETTE)]
    return {
        "color": colour,
        "linestyle": LINES[(index // len(PALETTE) + index) % len(LINES)],
        "marker": MARKERS[index % len(MARKERS)],
        "markerfacecolor": colour if index < len(PALETTE) else "white",
    }


def _steps_label(steps: float, _position=None) -> str:
    """25000 -> 25k, 2400000 -> 2.4M: step counts as a reader says them."""
    if abs(steps) >= 1e6:
        return f"{steps / 1e6:g}M"
    return f"{steps / 1e3:g}k" if abs(steps) >= 1e3 else f"{steps:g}"


def _legend_outside(ax, entries: dict[str, object] | None = None) -> None:
    """The legend right of the axes: it never covers a curve. Of `entries` ({label: handle})
    where given, else of the axes' own curves."""
    handles_labels = (list(entries.values()), list(entries)) if entries is not None else ()
    ax.legend(
        *handles_labels, fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False
    )


def _figure():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _band(ax, x, rows: list[np.ndarray], label: str, style: dict[str, object]) -> None:
    """Mean over seeds with a standard-error band; markers on about ten points of it."""
    stacked = np.array(rows, dtype=float)
    mean = np.nanmean(stacked, axis=0)
    every = max(1, len(mean) // 10)
    label = f"{label} ({len(rows)} seed{'s' if len(rows) > 1 else ''})"
    ax.plot(x, mean, label=label, markevery=every, markersize=4, linewidth=1.3, **style)
    if len(rows) > 1:
        se = np.nanstd(stacked, axis=0, ddof=1) / np.sqrt(len(rows))
        ax.fill_between(x, mean - se, mean + se, alpha=0.2, color=style["color"], linewidth=0)


def _budget_panels(groups: dict[str, list[Run]]) -> list[list[str]]:
    """Methods grouped so that no panel mixes budgets more than 4x apart (ProMP's millions of
    steps beside 25,000 would squash the others into a sliver)."""
    budgets = {name: max(r.config.total_steps for r in group) for name, group in groups.items()}
    panels: list[list[str]] = []
    for name in sorted(budgets, key=budgets.get):
        if panels and budgets[name] <= 4 * budgets[panels[-1][0]]:
            panels[-1].append(name)
        else:
            panels.append([name])
    return panels


def _learning_data(
    groups: dict[str, list[Run]],
) -> dict[str, dict[str, tuple[list[int], list[np.ndarray]]]]:
    """{setting: {method: (the steps every seed evaluated, each seed's returns at them)}}."""
    curves_of: dict[str, dict[str, tuple[list[int], list[np.ndarray]]]] = {}
    for setting in SETTING_NAMES:
        for name, group in groups.items():
            curves = [dict(r.curves[setting]) for r in group if r.curves.get(setting)]
            steps = sorted(set.intersection(*(set(c) for c in curves))) if curves else []
            if steps:
                rows = [np.array([c[s] for s in steps]) for c in curves]
                curves_of.setdefault(setting, {})[name] = (steps, rows)
    return curves_of


def learning_curves(suite: str, groups: dict[str, list[Run]], out: Figures) -> Path | None:
    """The return at each evaluation during training, a row of panels per setting (stationary,
    changing, OOD changing: those the runs evaluated), mean over seeds with a standard-error
    band; methods whose budgets differ more than 4x get columns of their own."""
    curves_of = _learning_data(groups)
    if not curves_of:
        return None
    order = list(groups)
    drawn = {name for by_name in curves_of.values() for name in by_name}
    panels = _budget_panels({n: groups[n] for n in order if n in drawn})
    settings = [s for s in SETTING_NAMES if s in curves_of]
    plt = _figure()
    height = 1.0 + 2.8 * len(settings)
    fig, axes = plt.subplots(
        len(settings),
        len(panels),
        figsize=(7 + 3.5 * (len(panels) - 1), height),
        squeeze=False,
        sharex="col",
    )
    # the title half an inch above the panels (a layout manager gives up on a legend outside
    # with a long method name; the saved figure is cropped to what is drawn)
    fig.subplots_adjust(top=1 - 0.5 / height, hspace=0.12)
    for row, setting in enumerate(settings):
        for ax, names in zip(axes[row], panels, strict=True):
            for name in names:
                if name in curves_of[setting]:
                    steps, rows = curves_of[setting][name]
                    _band(ax, steps, rows, name, method_style(order.index(name)))
            ax.set(ylabel=f"return, {SETTING_NAMES[setting]}")
            ax.xaxis.set_major_formatter(_steps_label)
    for ax in axes[-1]:
        ax.set(xlabel="env steps")
    # One legend of every panel's curves (column by column: a longer budget's methods last),
    # right of the top right panel: inside a panel, ten methods' entries cover some curves
    # wherever they go.
    labelled: dict[str, object] = {}
    for ax in axes.flat:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            labelled.setdefault(label, handle)
    _legend_outside(axes[0, -1], labelled)
    fig.suptitle(
        f"{suite}: learning (mean ± standard error over seeds)", fontsize=10, y=1 - 0.2 / height
    )
    return out.save(fig, plt, f"learning-{suite}")


def _draw_groups(ax, groups: dict[str, list[Run]], curve_of) -> bool:
    """Each method's curves (`curve_of(results)`, per seed) as a mean with a standard-error band
    against the offset; whether any was drawn."""
    drawn = False
    for index, (name, group) in enumerate(groups.items()):
        curves = [curve_of(r.results) for r in group if r.results]
        curves = [np.array(c, dtype=float) for c in curves if c]
        if curves:
            _band(ax, np.arange(len(curves[0])), curves, name, method_style(index))
            drawn = True
    return drawn


def adaptation_figure(suite: str, groups: dict[str, list[Run]], out: Figures) -> Path | None:
    """Action difference on seen tasks: per step when stationary, aligned on changes when
    changing (the paper's Fig. 4)."""
    plt = _figure()
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    _draw_groups(left, groups, lambda r: _diff(r, "stationary", "seen").get("curve"))
    if not _draw_groups(
        right, groups, lambda r: _diff(r, "changing", "seen").get("adaptation_curve")
    ):
        plt.close(fig)
        return None
    left.set(xlabel="episode step", ylabel="action difference (seen tasks)", title="stationary")
    right.set(xlabel="steps after a change", title="changing, aligned on changes")
    for ax in (left, right):
        ax.axhline(0.1, color="grey", linestyle=":", linewidth=1, label="recovery threshold 0.1")
    _legend_outside(right)  # one legend for both panels: the same methods
    fig.suptitle(
        f"{suite}: action difference to the optimal move (mean ± standard error)", fontsize=10
    )
    return out.save(fig, plt, f"adaptation-{suite}")


def reward_figure(suite: str, groups: dict[str, list[Run]], out: Figures) -> Path | None:
    """Reward per step aligned on changes (test tasks, changing setting), mean over seeds."""
    plt = _figure()
    fig, ax = plt.subplots(figsize=(8, 4))
    if not _draw_groups(ax, groups, lambda r: (r.get("changing") or {}).get("reward_curve")):
        plt.close(fig)
        return None
    ax.set(
        xlabel="steps after a change",
        ylabel="reward per step (test tasks)",
        title=f"{suite}: reward after a change (mean ± standard error)",
    )
    _legend_outside(ax)
    return out.save(fig, plt, f"reward-{suite}")


def latent_figure(suite: str, name: str, run: Run, out: Figures) -> Path | None:
    """One run's latents: segment means coloured by the true context (in-distribution dots,
    OOD crosses; a 1-D latent against the true context), and the latent through one changing
    episode beside the true context (on one axis where the latent estimates the context)."""
    from escp.algos import ALGOS

    results = run.results or {}
    inside = (results.get("stationary") or {}).get("latent_points", [])
    inside = inside + (results.get("changing") or {}).get("latent_points", [])
    ood = (results.get("ood_changing") or {}).get("latent_points", [])
    trace = (results.get("changing") or {}).get("latent_trace")
    if not inside or not trace:
        return None
    plt = _figure()
    from matplotlib.colors import Normalize

    # constrained: the colour bar's label and the trace's axis label never overlap
    fig, (scatter, lines) = plt.subplots(1, 2, figsize=(12, 4), layout="constrained")
    colours = [p["context"][0] for p in inside + ood]
    scale = Normalize(min(colours), max(colours))  # one scale for both sets of points
    # osi's latent is its estimate of the context: drawn on the context's own scale, so that
    # a poor estimate looks poor (two autoscaled axes would stretch it to fit); regressing the
    # normalised parameters instead (the authors' target), it has an axis of its own
    same_units = (
        ALGOS[run.config.algo].latent_is_context and run.config.objective.osi_target == "context"
    )
    one_dim = len(inside[0]["latent"]) == 1  # then against the true context, not a flat row
    for points, marker, label in ((inside, "o", "in distribution"), (ood, "x", "OOD")):
        if not points:
            continue
        z = np.array([p["latent"] for p in points])
        colour = np.array([p["context"][0] for p in points])
        y = colour if one_dim else z[:, 1]
        drawn = scatter.scatter(
            z[:, 0], y, c=colour, marker=marker, cmap="viridis", norm=scale, label=label
        )
    if one_dim and same_units:
        low, high = scale.vmin, scale.vmax
        scatter.plot([low, high], [low, high], color="grey", linewidth=0.8, label="z = context")
    fig.colorbar(drawn, ax=scatter, label="true context[0] (±1 bounds training)")
    scatter.set(
        xlabel="z[0]",
        ylabel="true context[0]" if one_dim else "z[1]",
        title=f"{name}, seed {run.config.seed}: task latents",
    )
    scatter.legend(fontsize=7, loc="best")
    latent, context = np.array(trace["latent"]), np.array(trace["context"])
    for d in range(min(latent.shape[1], 3)):
        lines.plot(latent[:, d], label=f"z[{d}]")
    ylabel = "latent, true context[0]" if same_units else "latent"
    lines.set(xlabel="step of a changing episode", ylabel=ylabel, title="latent trace")
    twin = lines if same_units else lines.twinx()
    twin.plot(context[:, 0], color="black", linestyle="--", linewidth=1, label="context[0]")
    handles = lines.get_legend_handles_labels()[0]
    if twin is not lines:
        twin.set_ylabel("true context[0]")
        handles += twin.get_legend_handles_labels()[0]
    # below the axes, on the twin (drawn above its line): it covers no trace
    twin.legend(
        handles=handles,
        fontsize=7,
        loc="upper center",
        bbox_to_anchor=(0.5, -0.16),
        ncol=len(handles),
        frameon=False,
    )
    return out.save(fig, plt, f"latents-{suite}-{file_slug(name)}")


def file_slug(name: str) -> str:
    """A file-name part for a method: its name where that is one already ('sac-rnn'), else the
    name's safe characters with a hash of the whole name, so that two names never share one
    ('escp --sac.target-entropy -3' and '... 3')."""
    slug = re.sub(r"[^A-Za-z0-9.]*[^A-Za-z0-9.-][^A-Za-z0-9.]*", "-", name).strip("-")
    if slug == name and len(slug) <= 60:
        return slug
    return f"{slug[:48]}-{hashlib.sha1(name.encode()).hexdigest()[:8]}"


def recovery_figure(suite: str, groups: dict[str, list[Run]], out: Figures) -> Path | None:
    """Steps after a change until the seen-task action difference stays below 0.1, per seed;
    `never` drawn at the period, hatched."""
    rows = []
    for name, group in groups.items():
        seen = [d for r in group if r.results and (d := _diff(r.results, "changing", "seen"))]
        if seen:
            period = len(seen[0].get("adaptation_curve", []))
            rows.append((name, [d.get("recovery_steps") for d in seen], period))
    if not rows:
        return None
    plt = _figure()
    fig, ax = plt.subplots(figsize=(7, 0.5 * len(rows) + 1.5))
    order = list(groups)
    for i, (name, steps, period) in enumerate(rows):
        colour = method_style(order.index(name))["color"]
        for j, value in enumerate(steps):
            never = value is None
            ax.barh(
                i + (j - (len(steps) - 1) / 2) * 0.25,
                period if never else value,
                height=0.22,
                color="white" if never else colour,
                edgecolor=colour,
                hatch="//" if never else None,
            )
            ax.annotate(
                "never" if never else str(value),
                (period if never else value, i + (j - (len(steps) - 1) / 2) * 0.25),
                xytext=(2, 0),
                textcoords="offset points",
                va="center",
                fontsize=6,
            )
    ax.set_yticks(range(len(rows)), [name for name, _, _ in rows], fontsize=7)
    ax.invert_yaxis()  # the first method on top, as in the tables
    ax.set(
        xlabel="steps after a change until the action difference stays below 0.1",
        ylabel="method (one bar per seed)",
        title=f"{suite}: recovery after a change (hatched: never within the segment)",
    )
    return out.save(fig, plt, f"recovery-{suite}")


FORMATS = ("png", "pdf", "svg")
CAPTIONS = {
    "learning": "Return at each evaluation during training, a row per setting (stationary, "
    "changing, OOD changing); mean over seeds with a standard-error band. Methods whose "
    "budgets differ more than 4x get columns of their own. The last point is the final "
    "evaluation, over every test task (final_eval_envs 0); the ones before it, over the "
    "run's eval_envs envs, start on the first test tasks only, so part of the last step can "
    "be that change of tasks rather than learning.",
    "adaptation": "Action difference to the optimal move on seen tasks: per episode step when "
    "stationary (left), and aligned on the wind changes when changing (right); mean over seeds "
    "with a standard-error band. The dotted line is the 0.1 threshold of the recovery steps.",
    "reward": "Reward per step on the test tasks, aligned on the changes of the changing "
    "setting; mean over seeds with a standard-error band.",
    "recovery": "Steps after a change until the action difference on seen tasks stays below "
    "0.1, one bar per seed; a hatched bar never got there within the segment.",
    "latents": "One seed's run (its title says which). Left: the latent of each task "
    "segment (its mean), coloured by the true "
    "context; dots in distribution, crosses out of distribution. Right: the latent through "
    "one changing episode beside the true context (dashed). The context is the suite's "
    "parameter normalised so that ±1 bounds the training range: the wind over 2 in the grid "
    "worlds, the log-1.5 scale of gravity (or damping) over 3 on MuJoCo.",
}


@dataclass(frozen=True)
class Figures:
    """Where a report's figures go, in which formats (PNG always: the report's pages show it;
    PDF and SVG besides, for papers) and at which resolution."""

    folder: Path
    formats: tuple[str, ...] = ("png",)
    dpi: int = 150

    def save(self, fig, plt, stem: str) -> Path:
        """Write the figure in every format; returns its PNG."""
        for suffix in dict.fromkeys(("png", *self.formats)):
            fig.savefig(self.folder / f"{stem}.{suffix}", dpi=self.dpi, bbox_inches="tight")
        plt.close(fig)
        return self.folder / f"{stem}.png"

    def files(self, png: Path) -> list[Path]:
        """Every file written for the figure whose PNG is `png`."""
        return [png.with_suffix(f".{s}") for s in dict.fromkeys(("png", *self.formats))]


def build(
    paths: list[Path],
    out: Path,
    formats: tuple[str, ...] = ("png",),
    dpi: int = 150,
    labels: dict[str, str] | None = None,
) -> list[Path]:
    """Write OUT/report.md, OUT/report.html and the figures (PNG, and `formats` besides);
    returns the files written. `labels` renames methods (their full name -> a short one). The
    files are made in a scratch folder beside OUT and moved in at the end: a failure on the way
    leaves OUT as it was."""
    bad = [f for f in formats if f not in FORMATS]
    if bad:
        raise ConfigError(f"--format takes {', '.join(FORMATS)}; got {', '.join(bad)}")
    if not 30 <= dpi <= 1200:
        raise ConfigError(f"--dpi must be an integer from 30 to 1200, got {dpi}")
    run_dirs = find_runs(paths)  # every input checked before anything is written
    loaded, damaged = [], []
    for path in run_dirs:  # a damaged run is left out and said so; the others are reported
        problem = run_config.damage(path)
        if problem:
            damaged.append((path, problem))
        else:
            loaded.append(load_run(path))
    if not loaded:
        raise ConfigError(f"no run can be read: {'; '.join(p for _, p in damaged)}")
    for path, problem in damaged:
        print(f"escp report: left out {path}: {problem}", file=sys.stderr)
    labels = labels or {}
    names = {method(r.config) for r in loaded}
    unknown = [name for name in labels if name not in names]
    if unknown:
        known = ", ".join(sorted(names))
        raise ConfigError(f"--label names {unknown[0]!r}, which no run is; the methods: {known}")
    out.parent.mkdir(parents=True, exist_ok=True)
    scratch = Path(tempfile.mkdtemp(prefix=f".{out.name}-", dir=out.parent))
    try:
        figures = Figures(scratch, tuple(formats), dpi)
        written = _write(paths, loaded, figures, labels, out, damaged)
        out.mkdir(exist_ok=True)
        for path in written:
            path.replace(out / path.name)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return [out / path.name for path in written]


def _as_seen_from(folder: Path, path: Path) -> str:
    """`path` relative to `folder`: a report names its runs so, and they stay right when the two
    are moved together; absolute where no relative path joins them (two Windows drives)."""
    try:
        return os.path.relpath(os.path.abspath(path), os.path.abspath(folder))
    except ValueError:
        return os.path.abspath(path)


def _write(
    paths: list[Path],
    loaded: list[Run],
    figures_to: Figures,
    labels,
    final: Path,
    damaged: list[tuple[Path, str]] = (),
) -> list[Path]:
    """The report into figures_to's (scratch) folder; it names the runs as seen from `final`,
    the folder it is moved to. `damaged`: (run, what cannot be read) of the runs left out."""
    out = figures_to.folder
    by_suite: dict[str, dict[str, list[Run]]] = defaultdict(lambda: defaultdict(list))
    for run in loaded:
        if run.results:  # the others are listed under Missing
            name = method(run.config)
            by_suite[run.config.suite][labels.get(name, name)].append(run)
    unfinished = [_as_seen_from(final, r.path) for r in loaded if not r.results]
    notes = [f"- {path}: no eval.json (not finished?); left out" for path in unfinished]
    notes += [f"- {_as_seen_from(final, p)}: damaged ({why}); left out" for p, why in damaged]
    if not has_rliable():
        notes.append('- IQM intervals need rliable (pip install -e ".[report]"); left out')
    md = [
        "# escp report",
        "",
        f"{len(loaded)} runs from {', '.join(_as_seen_from(final, p) for p in paths)}.",
        "",
    ]
    figures: list[Path] = []
    for suite, groups in sorted(by_suite.items()):
        lines, made, missing = _suite_section(suite, groups, figures_to)
        md += lines
        figures += [file for png in made for file in figures_to.files(png)]
        notes += missing
    if labels:
        md += ["## Labels", "", *[f"- `{short}`: `{name}`" for name, short in labels.items()], ""]
    md += ["## Provenance", "", *provenance_lines(loaded), ""]
    if notes:
        md += ["## Missing", "", *notes, ""]
    (out / "report.md").write_text("\n".join(md) + "\n", encoding="utf-8")
    (out / "report.html").write_text(_html(md, out), encoding="utf-8")
    return [out / "report.md", out / "report.html", *figures]


def _suite_section(
    suite: str, groups: dict[str, list[Run]], out: Figures
) -> tuple[list[str], list[Path], list[str]]:
    """One suite's tables and figures: (markdown lines, figures written, missing notes)."""
    md = [f"## {suite}", "", "Returns (mean ± standard error over seeds):", ""]
    md += returns_table(groups)
    notes = []
    if any(_diff(r.results, "changing", "all") for g in groups.values() for r in g):
        md += ["", "Action difference to the optimal move (lower is better):", ""]
        md += adaptation_table(groups)
    else:
        notes.append(f"- {suite}: no per-step action difference (not a grid world)")
    changes = change_table(groups)
    if changes:
        md += [
            "",
            "After a change: steps until the mean reward after the changes to a task stays "
            "within 10% of that task's stationary level, the method's own, and, where an "
            "oracle ran, no more than 10% below the oracle's of the same seed (the same bar "
            "for every method: a method poor on every task is not 'recovered' at once); and "
            "until the latent stays within 10% of its range of the new task's:",
            "",
        ]
        md += changes
    else:
        notes.append(f"- {suite}: no recovery or identification steps (eval.json from before them)")
    cost = cost_table(groups)
    if cost:
        md += [
            "",
            "What each run cost: its training's wall time, every process of it summed where it "
            "was resumed (what a killed process trained after its last checkpoint is not "
            "counted). It depends on the machine and on what ran beside the run; seeds "
            "trained packed in one process each show that process's whole time:",
            "",
            *cost,
        ]
    notes += [
        f"- {suite}, `{name}`: one seed, no standard error or interval"
        for name, group in groups.items()
        if len(group) < 2
    ]
    made = [
        learning_curves(suite, groups, out),
        adaptation_figure(suite, groups, out),
        reward_figure(suite, groups, out),
        recovery_figure(suite, groups, out),
    ]
    # an upper bound's latent is the true context it is given: no inference to draw
    made += [
        latent_figure(suite, name, group[0], out)
        for name, group in groups.items()
        if not sees_true_context(group)
    ]
    figures = [path for path in made if path is not None]
    for path in figures:
        md += ["", f"![{path.stem}]({path.name})", "", f"*{CAPTIONS[path.stem.split('-')[0]]}*"]
    return [*md, ""], figures, notes


def _html(md: list[str], out: Path) -> str:
    """report.md as one HTML file: tables as tables, images inlined as base64."""
    body, table = [], []
    for line in [*md, ""]:
        if line.startswith("|"):
            if set(line.replace("|", "").strip()) <= set("- "):
                continue
            cells = [html.escape(c.strip().strip("`")) for c in line.strip("|").split("|")]
            tag = "th" if not table else "td"
            table.append("<tr>" + "".join(f"<{tag}>{c}</{tag}>" for c in cells) + "</tr>")
            continue
        if table:
            body.append("<table>" + "".join(table) + "</table>")
            table = []
        if line.startswith("!["):
            name = line[line.index("(") + 1 : -1]
            data = base64.b64encode((out / name).read_bytes()).decode()
            body.append(
                f'<p><img src="data:image/png;base64,{data}" alt="{html.escape(name)}"></p>'
            )
        elif line.startswith("*") and line.endswith("*") and len(line) > 2:  # a caption
            body.append(f"<p><em>{html.escape(line[1:-1])}</em></p>")
        elif line.startswith("#"):
            level = len(line) - len(line.lstrip("#"))
            body.append(f"<h{level}>{html.escape(line.lstrip('# '))}</h{level}>")
        elif line:
            body.append(f"<p>{html.escape(line)}</p>")
    style = "body{font-family:sans-serif;max-width:1100px;margin:auto}td,th{padding:2px 8px}"
    head = f"<head><meta charset='utf-8'><style>{style}</style></head>"
    return f"<!doctype html><html>{head}<body>{''.join(body)}</body></html>\n"
