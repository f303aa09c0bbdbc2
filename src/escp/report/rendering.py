"""A report's files: report.md and a self-contained report.html (tables and figures per
suite, the provenance, what is missing), made in a scratch folder and moved in whole."""

from __future__ import annotations

import base64
import html
import os
import shutil
import sys
import tempfile
from collections import defaultdict
from pathlib import Path

from escp.errors import ConfigError
from escp.report import figures, tables
from escp.report.figures import CAPTIONS, FORMATS, Figures
from escp.report.loading import Run, action_diff, find_runs, load_run, method, sees_true_context
from escp.runs import stored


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
        problem = stored.damage(path)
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
    _refuse_a_seed_twice(loaded, labels)
    out.parent.mkdir(parents=True, exist_ok=True)
    scratch = Path(tempfile.mkdtemp(prefix=f".{out.name}-", dir=out.parent))
    try:
        into = Figures(scratch, tuple(formats), dpi)
        written = _write(paths, loaded, into, labels, out, damaged)
        out.mkdir(exist_ok=True)
        for path in written:
            path.replace(out / path.name)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return [out / path.name for path in written]


def _refuse_a_seed_twice(loaded: list[Run], labels: dict[str, str]) -> None:
    """A seed counts once in a method's mean and standard error: two evaluated runs of one
    suite, method (as labelled) and seed, e.g. the same run kept in two sweeps' folders, are
    refused, naming both."""
    seen: dict[tuple[str, str, int], Path] = {}
    for run in loaded:
        if not run.results:  # left out of the tables anyway
            continue
        name = method(run.config)
        key = (run.config.suite, labels.get(name, name), run.config.seed)
        if key in seen:
            raise ConfigError(
                f"{seen[key]} and {run.path} are both {key[0]}, `{key[1]}`, seed {key[2]}; a "
                "seed counts once in a method's figures: give one of them (name run folders "
                "instead of their sweep's folder to leave one out)"
            )
        seen[key] = run.path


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
    if not tables.has_rliable():
        notes.append('- IQM intervals need rliable (pip install -e ".[report]"); left out')
    md = [
        "# escp report",
        "",
        f"{len(loaded)} runs from {', '.join(_as_seen_from(final, p) for p in paths)}.",
        "",
    ]
    drawn: list[Path] = []
    for suite, groups in sorted(by_suite.items()):
        lines, made, missing = _suite_section(suite, _in_label_order(groups, labels), figures_to)
        md += lines
        drawn += [file for png in made for file in figures_to.files(png)]
        notes += missing
    renamed = {name: short for name, short in labels.items() if short != name}  # not the order
    if renamed:
        md += ["## Labels", "", *[f"- `{short}`: `{name}`" for name, short in renamed.items()], ""]
    md += ["## Provenance", "", *tables.provenance_lines(loaded), ""]
    if notes:
        md += ["## Missing", "", *notes, ""]
    (out / "report.md").write_text("\n".join(md) + "\n", encoding="utf-8")
    (out / "report.html").write_text(_html(md, out), encoding="utf-8")
    return [out / "report.md", out / "report.html", *drawn]


def _in_label_order(groups: dict[str, list[Run]], labels: dict[str, str]) -> dict[str, list[Run]]:
    """A suite's methods in the order their --label flags were given, the unlabelled ones after
    in the order their runs were found: a comparison reads in the order its author chose."""
    order = {short: i for i, short in enumerate(dict.fromkeys(labels.values()))}
    names = sorted(groups, key=lambda name: order.get(name, len(order)))  # stable: found order
    return {name: groups[name] for name in names}


def _suite_section(
    suite: str, groups: dict[str, list[Run]], out: Figures
) -> tuple[list[str], list[Path], list[str]]:
    """One suite's tables and figures: (markdown lines, figures written, missing notes)."""
    md = [f"## {suite}", "", "Returns (mean ± standard error over seeds):", ""]
    md += tables.returns_table(groups)
    notes = []
    if any(action_diff(r.results, "changing", "all") for g in groups.values() for r in g):
        md += ["", "Action difference to the optimal move (lower is better):", ""]
        md += tables.adaptation_table(groups)
    else:
        notes.append(f"- {suite}: no per-step action difference (not a grid world)")
    changes = tables.change_table(groups)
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
    estimates = tables.estimate_table(groups)
    if estimates:
        md += [
            "",
            "Where a latent is a regression (`osi`'s estimate of its target: the context, or "
            "the normalised parameters): how far it settles from the target, the distance of "
            "each task segment's mean latent (from the encoder's window on) from its target, in "
            "% of the span of the stationary tasks' targets (lower is better). A latent that "
            "tracks the changes is about as close when changing as when stationary:",
            "",
            *estimates,
        ]
    cost = tables.cost_table(groups)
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
        figures.learning_curves(suite, groups, out),
        figures.adaptation_figure(suite, groups, out),
        figures.reward_figure(suite, groups, out),
        figures.recovery_figure(suite, groups, out),
    ]
    # an upper bound's latent is the true context it is given: no inference to draw
    made += [
        figures.latent_figure(suite, name, group[0], out)
        for name, group in groups.items()
        if not sees_true_context(group)
    ]
    drawn = [path for path in made if path is not None]
    for path in drawn:
        md += ["", f"![{path.stem}]({path.name})", "", f"*{CAPTIONS[path.stem.split('-')[0]]}*"]
    return [*md, ""], drawn, notes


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
