"""The paper's evaluation protocol, and the table `escp eval` prints of it.

Three settings on held-out tasks, deterministic actions, all envs of a setting stepping together
with one batched forward pass:
- stationary: one episode per test task;
- changing: test tasks, a new one every `period` steps (never the one in force);
- ood_changing: the same over OOD tasks (pre- and post-change tasks both OOD);
- ood_paper_changing, when asked for (`paper_ood`): the same over the paper's OOD split, drawn
  from the whole broader range, most of it inside the training range (envs/params.py).
In the grid world each step also gives the action difference to the optimal move in the paper's
units, d_t = (|dx| + |dy|) / 3 with (dx, dy) = move - optimal move. rollout.py records the
episodes, metrics.py measures them; this module runs the settings and summarises each.
"""

from __future__ import annotations

import numpy as np

from escp.envs.suites import get_suite
from escp.evaluation.metrics import (
    ADAPT_WINDOW,
    RECOVERY_THRESHOLD,
    action_diff_summary,
    change_metrics,
    json_number,
    latent_points,
    latent_separation,
    latent_trace,
    seen_mask,
    steady_state,
)
from escp.evaluation.rollout import rollout
from escp.learner.agent import Agent

SETTINGS = {
    "stationary": ("test", False),
    "changing": ("test", True),
    "ood_changing": ("ood", True),
}
PAPER_OOD_SETTING = {"ood_paper_changing": ("ood-paper", True)}  # Table 1's OOD, on request


def summarize(
    result: dict[str, np.ndarray],
    history: int = 0,
    train_contexts: np.ndarray | None = None,
    period: int = 100,
) -> dict[str, object]:
    """Means and spreads of one setting; in the grid world the action-difference figures for
    all test tasks, for seen ones (a training task's context) and for unseen ones; for
    stationary episodes, how well the latents separate the tasks."""
    returns = result["returns"]
    summary: dict[str, object] = {
        "return_mean": float(returns.mean()),
        "return_std": float(returns.std()),
        "episodes": len(returns),
        "changes": int(result["changed"].sum()),
    }
    if np.isfinite(result["action_diff"]).any():
        seen = seen_mask(result["contexts"], train_contexts)
        groups = {"all": np.ones_like(seen), "seen": seen, "unseen": ~seen}
        summary["action_diff"] = {
            name: action_diff_summary(result, mask, period) for name, mask in groups.items()
        }
    if result["latents"].shape[-1] > 0:
        if not result["changed"].any():
            summary.update(latent_separation(result["latents"], result["active"], skip=history))
        summary["latent_points"] = latent_points(result, skip=history)
        if result["changed"].any():
            summary["latent_trace"] = latent_trace(result)
    return summary


def evaluate(
    agent: Agent,
    suite: str,
    seed: int,
    num_envs: int | None = None,
    period: int | None = None,
    paper_ood: bool = False,
) -> dict[str, dict[str, object]]:
    """The three settings (and the paper's OOD split with `paper_ood`); `num_envs` defaults to
    the number of tasks of the split. Seen and unseen tasks are told apart by
    `agent.train_contexts`."""
    spec = get_suite(suite)
    period = spec.period if period is None else period
    results, steady = {}, None
    settings = {**SETTINGS, **(PAPER_OOD_SETTING if paper_ood else {})}
    for setting, (split, changing) in settings.items():
        count = num_envs or spec.num_tasks(split)

        def make_env(_index: int, split=split, changing=changing):
            return spec.make(split, changing=changing, period=period, seed=seed)

        agent.adapt(make_env, count, seed=20_000 + seed)  # promp's test-time steps; else none
        result = rollout(make_env, count, agent, seed=10_000 + seed)
        # Latent statistics skip the steps before the window fills, at most half a period (a
        # pearl agent's window is the whole episode).
        warmup = min(agent.history, period // 2)
        results[setting] = summarize(result, warmup, agent.train_contexts, period)
        if not changing:
            steady = steady_state(result, warmup)
            results[setting]["task_rewards"] = {
                str(task): json_number(level) for task, level in steady["reward"].items()
            }
        elif split == "test" and steady is not None:  # steady levels exist for test tasks
            results[setting].update(change_metrics(result, steady, period))
    return results


def _steps(value: int | None) -> str:
    return "never" if value is None else f"{value} steps"


def _figure(value: object) -> str:
    return "-" if value is None else f"{value:.3f}"


def _action_diff_rows(r: dict[str, object]) -> list[str]:
    """One row per task group: steps, mean, settled, value at +10, recovery steps."""
    rows = []
    for group, figures in r["action_diff"].items():
        if figures is None:
            rows.append(f"{group:7s} {0:6d} {'-':>8s} {'-':>8s} {'-':>8s} {'-':>9s}")
            continue
        if "recovery_steps" in figures:
            steps = figures["recovery_steps"]
            recovery = "never" if steps is None else str(steps)
        else:
            recovery = "-"
        rows.append(
            f"{group:7s} {figures['steps']:6d} {_figure(figures['mean']):>8s} "
            f"{_figure(figures['settled']):>8s} {_figure(figures.get('at_10')):>8s} "
            f"{recovery:>9s}"
        )
    return rows


def format_table(results: dict[str, dict[str, object]]) -> str:
    """The evaluation as a text table; in the grid world one row per task group (all, seen,
    unseen) with the action difference overall, settled, at +10 after a change, and the steps
    after a change until it stays below 0.1."""
    has_diff = any("action_diff" in r for r in results.values())
    width = max(14, *(len(setting) for setting in results))
    header = f"{'setting':{width}s} {'return':>17s}"
    if has_diff:
        header += (
            f"  {'tasks':7s} {'steps':>6s} {'act.diff':>8s} {'settled':>8s} {'at +10':>8s} "
            f"{'recovery':>9s}"
        )
    lines = [header, "-" * len(header)]
    for setting, r in results.items():
        line = f"{setting:{width}s} {r['return_mean']:9.1f} ± {r['return_std']:5.1f}"
        if "action_diff" not in r:
            lines.append(line)
            continue
        for i, row in enumerate(_action_diff_rows(r)):
            lines.append((line if i == 0 else " " * len(line)) + "  " + row)
    if has_diff:
        lines.append(
            f"action difference to the optimal move; at +10: {ADAPT_WINDOW} steps after a "
            f"change; recovery: steps after a change until it stays below {RECOVERY_THRESHOLD}"
        )
    for setting, r in results.items():
        if "reward_recovery_steps" in r:
            back = _steps(r["reward_recovery_steps"])
            line = f"{setting}, after a change: reward back within 10% of the new task's: {back}"
            if "identification_steps" in r:
                line += f"; latent within 10% of its range: {_steps(r['identification_steps'])}"
            lines.append(line)
    stationary = results.get("stationary", {})
    if "latent_between" in stationary:
        lines.append(
            f"latents, stationary test tasks: between-task distance "
            f"{stationary['latent_between']:.3f}, within-task spread "
            f"{stationary['latent_within']:.3f}"
        )
    return "\n".join(lines)
