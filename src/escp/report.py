"""`escp report DIR... --out OUT`: tables and figures from run folders, in report.md and a
self-contained report.html.

It reads run folders only (config.json, metrics.csv, eval.json), of any sweep or none. Runs are
grouped by suite and method, a method being the algorithm plus every setting in which it differs
from its preset (the seed, threads and device aside), so `escp --encoder.history 2` is a method
of its own. Per suite: returns in the three settings as mean ± standard error over seeds and the
IQM with a 95% stratified-bootstrap interval (rliable); in the grid worlds the action-difference
figures and the recovery steps; learning curves; the adaptation curve aligned on changes; the
latent scatter coloured by the true context and a latent trace through a changing episode.
Whatever is missing (a run without eval.json, a method with one seed) is said in the report.
"""

from __future__ import annotations

import base64
import csv
import hashlib
import html
import importlib.util
import json
import re
import shutil
import tempfile
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from escp import runs
from escp.config import Config, flatten, preset, to_dict
from escp.errors import ConfigError

SETTINGS = ("stationary", "changing", "ood_changing")
IGNORED = ("seed", "threads", "device")  # settings that do not make another method
BOOTSTRAP_REPS = 2000


@dataclass
class Run:
    path: Path
    config: Config
    results: dict[str, Any] | None  # eval.json's results, None when the run has none
    curve: list[tuple[int, float]] = field(default_factory=list)  # eval/changing/return_mean


def find_runs(paths: list[Path]) -> list[Path]:
    """Each path a run folder or a folder holding run folders (a sweep's output)."""
    found = []
    for path in paths:
        if not path.is_dir():
            raise ConfigError(f"{path} is not a folder")
        if runs.is_run(path):
            found.append(path)
            continue
        inner = sorted(p for p in path.iterdir() if p.is_dir() and runs.is_run(p))
        if not inner:
            raise ConfigError(f"{path} is neither an escp run nor a folder of runs")
        found += inner
    return found


def load_run(path: Path) -> Run:
    config = runs.read_config(path)
    results = None
    eval_path = path / "eval.json"
    if eval_path.is_file():
        try:
            results = json.loads(eval_path.read_text(encoding="utf-8"))["results"]
        except (json.JSONDecodeError, UnicodeDecodeError, KeyError):
            results = None
    curve = []
    metrics = path / "metrics.csv"
    # promp evaluates at the end of the iteration that crosses a multiple of eval_every: its
    # steps are put back on that multiple, so seeds line up
    every = config.eval_every or 1
    if metrics.is_file():
        with metrics.open(encoding="utf-8", newline="") as handle:
            for row in csv.reader(handle):
                if len(row) == 4 and row[2] == "eval/changing/return_mean":
                    step = min(int(row[0]), config.total_steps)
                    curve.append((step // every * every, float(row[3])))
    return Run(path, config, results, curve)


def method(config: Config) -> str:
    """The algorithm and the settings it reads that differ from its preset, as flags."""
    from escp.algos import ALGOS

    base = flatten(to_dict(preset("paper", config.suite, algo=config.algo)))
    own = flatten(to_dict(config))
    unread = set(IGNORED) | set(ALGOS[config.algo].ignores)
    flags = [
        f"--{name.replace('_', '-')} {_flag_value(value)}"
        for name, value in own.items()
        if name not in unread and value != base.get(name)
    ]
    return " ".join([config.algo, *flags])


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
    point, interval = rly.get_interval_estimates(
        scores, lambda x: np.array([metrics.aggregate_iqm(x)]), reps=BOOTSTRAP_REPS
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
    lines = [
        f"| method | seeds | stationary | changing | OOD changing |{paper} IQM changing [95% CI] |",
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


def _per_seed(values: list[int | None]) -> str:
    return ", ".join("never" if v is None else str(v) for v in values) or "-"


def change_table(groups: dict[str, list[Run]]) -> list[str]:
    """Steps after a change until the reward is back near the new task's, and until the latent
    is near the new task's (test tasks, changing setting), per seed."""
    lines = [
        "| method | seeds | reward recovery (per seed) | latent identification (per seed) |",
        "| --- | --- | --- | --- |",
    ]
    for name, group in groups.items():
        changing = [r.results.get("changing") or {} for r in group]
        rewards = [c.get("reward_recovery_steps") for c in changing if "reward_curve" in c]
        ids = [c.get("identification_steps") for c in changing if "identification_curve" in c]
        if rewards or ids:
            lines.append(f"| `{name}` | {len(group)} | {_per_seed(rewards)} | {_per_seed(ids)} |")
    return lines if len(lines) > 2 else []


def _figure():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _band(ax, x, rows: list[np.ndarray], label: str) -> None:
    """Mean over seeds with a standard-error band."""
    stacked = np.array(rows, dtype=float)
    mean = np.nanmean(stacked, axis=0)
    (line,) = ax.plot(x, mean, label=label)
    if len(rows) > 1:
        se = np.nanstd(stacked, axis=0, ddof=1) / np.sqrt(len(rows))
        ax.fill_between(x, mean - se, mean + se, alpha=0.25, color=line.get_color())


def learning_curves(suite: str, groups: dict[str, list[Run]], out: Path) -> Path | None:
    plt = _figure()
    fig, ax = plt.subplots(figsize=(7, 4))
    drawn = False
    for name, group in groups.items():
        curves = [dict(r.curve) for r in group if r.curve]
        if not curves:
            continue
        steps = sorted(set.intersection(*(set(c) for c in curves)))
        if not steps:
            continue
        _band(ax, steps, [np.array([c[s] for s in steps]) for c in curves], name)
        drawn = True
    if not drawn:
        plt.close(fig)
        return None
    ax.set(xlabel="env steps", ylabel="return, changing setting", title=f"{suite}: learning")
    ax.legend(fontsize=7)
    return _save(fig, plt, out / f"learning-{suite}.png")


def _draw_groups(ax, groups: dict[str, list[Run]], curve_of) -> bool:
    """Each method's curves (`curve_of(results)`, per seed) as a mean with a standard-error band
    against the offset; whether any was drawn."""
    drawn = False
    for name, group in groups.items():
        curves = [curve_of(r.results) for r in group if r.results]
        curves = [np.array(c, dtype=float) for c in curves if c]
        if curves:
            _band(ax, np.arange(len(curves[0])), curves, name)
            drawn = True
    return drawn


def adaptation_figure(suite: str, groups: dict[str, list[Run]], out: Path) -> Path | None:
    """Action difference on seen tasks: per step when stationary, aligned on changes when
    changing (the paper's Fig. 4)."""
    plt = _figure()
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    _draw_groups(left, groups, lambda r: _diff(r, "stationary", "seen").get("curve"))
    if not _draw_groups(
        right, groups, lambda r: _diff(r, "changing", "seen").get("adaptation_curve")
    ):
        plt.close(fig)
        return None
    left.set(xlabel="episode step", ylabel="action difference (seen tasks)", title="stationary")
    right.set(xlabel="steps after a change", title="changing, aligned on changes")
    right.axhline(0.1, color="grey", linestyle=":", linewidth=1)
    right.legend(fontsize=7)
    return _save(fig, plt, out / f"adaptation-{suite}.png")


def reward_figure(suite: str, groups: dict[str, list[Run]], out: Path) -> Path | None:
    """Reward per step aligned on changes (test tasks, changing setting), mean over seeds."""
    plt = _figure()
    fig, ax = plt.subplots(figsize=(7, 4))
    if not _draw_groups(ax, groups, lambda r: (r.get("changing") or {}).get("reward_curve")):
        plt.close(fig)
        return None
    ax.set(
        xlabel="steps after a change", ylabel="reward per step", title=f"{suite}: after a change"
    )
    ax.legend(fontsize=7)
    return _save(fig, plt, out / f"reward-{suite}.png")


def latent_figure(suite: str, name: str, run: Run, out: Path) -> Path | None:
    """One run's latents: segment means coloured by the true context (in-distribution dots,
    OOD crosses), and the latent through one changing episode beside the true context."""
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
    for points, marker, label in ((inside, "o", "in distribution"), (ood, "x", "OOD")):
        if not points:
            continue
        z = np.array([p["latent"] for p in points])
        colour = np.array([p["context"][0] for p in points])
        y = z[:, 1] if z.shape[1] > 1 else np.zeros(len(z))
        drawn = scatter.scatter(
            z[:, 0], y, c=colour, marker=marker, cmap="viridis", norm=scale, label=label
        )
    fig.colorbar(drawn, ax=scatter, label="true context, first component")
    scatter.set(xlabel="z[0]", ylabel="z[1]", title=f"{name}: task latents")
    scatter.legend(fontsize=7)
    latent, context = np.array(trace["latent"]), np.array(trace["context"])
    for d in range(min(latent.shape[1], 3)):
        lines.plot(latent[:, d], label=f"z[{d}]")
    twin = lines.twinx()
    twin.plot(context[:, 0], color="black", linestyle="--", linewidth=1, label="context[0]")
    lines.set(xlabel="step of a changing episode", ylabel="latent", title="latent trace")
    twin.set_ylabel("true context, first component")
    handles = lines.get_legend_handles_labels()[0] + twin.get_legend_handles_labels()[0]
    twin.legend(handles=handles, fontsize=7, loc="best")  # on the twin: drawn above its line
    return _save(fig, plt, out / f"latents-{suite}-{file_slug(name)}.png")


def file_slug(name: str) -> str:
    """A file-name part for a method: its name where that is one already ('sac-rnn'), else the
    name's safe characters with a hash of the whole name, so that two names never share one
    ('escp --sac.target-entropy -3' and '... 3')."""
    slug = re.sub(r"[^A-Za-z0-9.]*[^A-Za-z0-9.-][^A-Za-z0-9.]*", "-", name).strip("-")
    if slug == name and len(slug) <= 60:
        return slug
    return f"{slug[:48]}-{hashlib.sha1(name.encode()).hexdigest()[:8]}"


def recovery_figure(suite: str, groups: dict[str, list[Run]], out: Path) -> Path | None:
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
    for i, (_, steps, period) in enumerate(rows):
        for j, value in enumerate(steps):
            never = value is None
            ax.barh(
                i + (j - (len(steps) - 1) / 2) * 0.25,
                period if never else value,
                height=0.22,
                color="lightgrey" if never else "tab:blue",
                hatch="//" if never else None,
            )
    ax.set_yticks(range(len(rows)), [name for name, _, _ in rows], fontsize=7)
    ax.set(xlabel="recovery steps (hatched: never within the segment)", title=f"{suite}")
    return _save(fig, plt, out / f"recovery-{suite}.png")


def _save(fig, plt, path: Path) -> Path:
    fig.savefig(path, dpi=110, bbox_inches="tight")  # room for long method names
    plt.close(fig)
    return path


def build(paths: list[Path], out: Path) -> list[Path]:
    """Write OUT/report.md, OUT/report.html and the figures; returns the files written. They
    are made in a scratch folder beside OUT and moved in at the end: a failure on the way
    leaves OUT as it was."""
    run_dirs = find_runs(paths)  # every input checked before anything is written
    loaded = [load_run(p) for p in run_dirs]
    out.parent.mkdir(parents=True, exist_ok=True)
    scratch = Path(tempfile.mkdtemp(prefix=f".{out.name}-", dir=out.parent))
    try:
        written = _write(paths, loaded, scratch)
        out.mkdir(exist_ok=True)
        for path in written:
            path.replace(out / path.name)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return [out / path.name for path in written]


def _write(paths: list[Path], loaded: list[Run], out: Path) -> list[Path]:
    by_suite: dict[str, dict[str, list[Run]]] = defaultdict(lambda: defaultdict(list))
    for run in loaded:
        if run.results:  # the others are listed under Missing
            by_suite[run.config.suite][method(run.config)].append(run)
    notes = [f"- {r.path}: no eval.json (not finished?); left out" for r in loaded if not r.results]
    if not has_rliable():
        notes.append('- IQM intervals need rliable (pip install -e ".[report]"); left out')
    md = ["# escp report", "", f"{len(loaded)} runs from {', '.join(map(str, paths))}.", ""]
    figures: list[Path] = []
    for suite, groups in sorted(by_suite.items()):
        lines, made, missing = _suite_section(suite, groups, out)
        md += lines
        figures += made
        notes += missing
    if notes:
        md += ["## Missing", "", *notes, ""]
    (out / "report.md").write_text("\n".join(md) + "\n", encoding="utf-8")
    (out / "report.html").write_text(_html(md, out), encoding="utf-8")
    return [out / "report.md", out / "report.html", *figures]


def _suite_section(
    suite: str, groups: dict[str, list[Run]], out: Path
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
            "After a change: steps until the reward stays within 10% of the new task's, and "
            "until the latent stays within 10% of its range of the new task's:",
            "",
        ]
        md += changes
    else:
        notes.append(f"- {suite}: no recovery or identification steps (eval.json from before them)")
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
    made += [latent_figure(suite, name, group[0], out) for name, group in groups.items()]
    figures = [path for path in made if path is not None]
    for path in figures:
        md += ["", f"![{path.stem}]({path.name})"]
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
        elif line.startswith("#"):
            level = len(line) - len(line.lstrip("#"))
            body.append(f"<h{level}>{html.escape(line.lstrip('# '))}</h{level}>")
        elif line:
            body.append(f"<p>{html.escape(line)}</p>")
    style = "body{font-family:sans-serif;max-width:1100px;margin:auto}td,th{padding:2px 8px}"
    head = f"<head><meta charset='utf-8'><style>{style}</style></head>"
    return f"<!doctype html><html>{head}<body>{''.join(body)}</body></html>\n"
