"""`escp report DIR... --out OUT`: tables and figures from run folders, in report.md and a
self-contained report.html.

It reads run folders only (config.json, metrics.csv, eval.json), of any sweep or none
(loading.py), and writes tables (tables.py) and figures (figures.py) into report.md and
report.html (rendering.py). Runs are
grouped by suite and method, a method being the algorithm plus every setting in which it differs
from its preset (the seed, threads and device aside), so `escp --encoder.history 2` is a method
of its own. Per suite: returns in the three settings as mean ± standard error over seeds and the
IQM with a 95% stratified-bootstrap interval (rliable); in the grid worlds the action-difference
figures and the recovery steps; where a latent is a regression (osi's), how far it settles from
its target; learning curves; the adaptation curve aligned on changes; the
latent scatter coloured by the true context and a latent trace through a changing episode, for
every method that infers its context (an upper bound, given it, has none).
Whatever is missing (a run without eval.json, a method with one seed) is said in the report.
"""

from escp.report.figures import (
    CAPTIONS,
    FORMATS,
    Figures,
    adaptation_figure,
    file_slug,
    latent_figure,
    learning_curves,
    method_style,
    recovery_figure,
    reward_figure,
)
from escp.report.loading import (
    SETTING_NAMES,
    SETTINGS,
    Run,
    action_diff,
    find_runs,
    load_run,
    method,
    regression_target,
    sees_true_context,
)
from escp.report.rendering import build
from escp.report.tables import (
    PAPER_OOD,
    adaptation_table,
    change_table,
    cost_table,
    estimate_error,
    estimate_errors,
    estimate_table,
    has_rliable,
    iqm_interval,
    provenance_lines,
    reference_levels,
    returns_table,
)

__all__ = [
    "CAPTIONS",
    "FORMATS",
    "PAPER_OOD",
    "SETTINGS",
    "SETTING_NAMES",
    "Figures",
    "Run",
    "action_diff",
    "adaptation_figure",
    "adaptation_table",
    "build",
    "change_table",
    "cost_table",
    "estimate_error",
    "estimate_errors",
    "estimate_table",
    "file_slug",
    "find_runs",
    "has_rliable",
    "iqm_interval",
    "latent_figure",
    "learning_curves",
    "load_run",
    "method",
    "method_style",
    "provenance_lines",
    "recovery_figure",
    "reference_levels",
    "regression_target",
    "returns_table",
    "reward_figure",
    "sees_true_context",
]
