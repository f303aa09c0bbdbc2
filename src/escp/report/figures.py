"""The report's figures (matplotlib, drawn off screen): learning curves, the adaptation and
reward curves aligned on changes, the recovery steps and each method's latents; `Figures` says
where they go and in which formats."""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from escp.report.loading import (
    SETTING_NAMES,
    Run,
    action_diff,
    latent_points,
    regression_target,
)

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
    _draw_groups(left, groups, lambda r: action_diff(r, "stationary", "seen").get("curve"))
    if not _draw_groups(
        right, groups, lambda r: action_diff(r, "changing", "seen").get("adaptation_curve")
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
    OOD crosses; a 1-D latent against the true context, or against its target where it is a
    regression), and the latent through one changing episode beside the true context (beside
    its target, on its own axis, where it is a regression)."""
    results = run.results or {}
    inside = latent_points(run, "stationary") + latent_points(run, "changing")
    ood = latent_points(run, "ood_changing")
    trace = (results.get("changing") or {}).get("latent_trace")
    if not inside or not trace:
        return None
    plt = _figure()
    from matplotlib.colors import Normalize

    # constrained: the colour bar's label and the trace's axis label never overlap
    fig, (scatter, lines) = plt.subplots(1, 2, figsize=(12, 4), layout="constrained")
    colours = [p["context"][0] for p in inside + ood]
    scale = Normalize(min(colours), max(colours))  # one scale for both sets of points
    # osi's latent is its estimate of a target (the context, or the authors' normalised
    # parameters): drawn on the target's own scale, so that a poor estimate looks poor (two
    # autoscaled axes would stretch it to fit); a latent of its own has an axis of its own
    one_dim = len(inside[0]["latent"]) == 1  # then against the context, not a flat row
    ys = []
    for points, marker, label in ((inside, "o", "in distribution"), (ood, "x", "OOD")):
        if not points:
            continue
        z = np.array([p["latent"] for p in points])
        colour = np.array([p["context"][0] for p in points])
        target = regression_target(run, [p["context"] for p in points])
        regression = target is not None  # the same for both sets: the run's algorithm's
        against = colour if target is None else target[:, 0]  # the context, or the target
        y = against if one_dim else z[:, 1]
        ys += list(y)
        drawn = scatter.scatter(
            z[:, 0], y, c=colour, marker=marker, cmap="viridis", norm=scale, label=label
        )
    if one_dim and regression:
        low, high = min(ys), max(ys)
        scatter.plot([low, high], [low, high], color="grey", linewidth=0.8, label="z = target")
    fig.colorbar(drawn, ax=scatter, label="true context[0] (±1 bounds training)")
    ylabel = "z[1]" if not one_dim else "target[0]" if regression else "true context[0]"
    scatter.set(xlabel="z[0]", ylabel=ylabel, title=f"{name}, seed {run.config.seed}: task latents")
    scatter.legend(fontsize=7, loc="best")
    latent, context = np.array(trace["latent"]), np.array(trace["context"])
    for d in range(min(latent.shape[1], 3)):
        lines.plot(latent[:, d], label=f"z[{d}]")
    lines.set(xlabel="step of a changing episode", title="latent trace")
    if not regression:
        lines.set_ylabel("latent")
        twin = lines.twinx()
        twin.plot(context[:, 0], color="black", linestyle="--", linewidth=1, label="context[0]")
        twin.set_ylabel("true context[0]")
    else:  # what it regresses, in its own units: a latent that tracks it lies on it
        lines.set_ylabel("latent, its target")
        twin, goal = lines, regression_target(run, context)
        latents = list(lines.lines)  # each z[d]'s target in its colour (one: in black)
        for d, line in enumerate(latents):
            colour = "black" if len(latents) == 1 else line.get_color()
            lines.plot(goal[:, d], color=colour, linestyle="--", linewidth=1, label=f"target[{d}]")
    handles = lines.get_legend_handles_labels()[0]
    if twin is not lines:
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
        seen = [d for r in group if r.results and (d := action_diff(r.results, "changing", "seen"))]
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
    "segment (its mean), coloured by the true context; dots in distribution, crosses out of "
    "distribution; a one-dimensional latent is drawn against the true context, or, where it "
    "is a regression (`osi`'s estimate), against its target, beside the line z = target. "
    "Right: the latent through one changing episode beside the true context (dashed, on an "
    "axis of its own), or, for a regression, beside its target (dashed) on the latent's own "
    "axis. The context is the suite's parameter normalised so that ±1 bounds the training "
    "range: the wind over 2 in the grid worlds, the log-1.5 scale of gravity (or damping) "
    "over 3 on MuJoCo.",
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
