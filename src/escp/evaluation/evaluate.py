"""The evaluation settings and adaptation metrics.

Three settings on held-out tasks, deterministic actions, all envs of a setting stepping together
with one batched forward pass:
- stationary: one episode per test task;
- changing: test tasks, a new one every `period` steps (never the one in force);
- ood_changing: the same over OOD tasks (pre- and post-change tasks both OOD);
- ood_paper_changing, when asked for (`paper_ood`): the same over the paper's OOD split, drawn
  from the whole broader range, most of it inside the training range (envs/params.py).
In the grid world each step also gives the action difference to the optimal move in the paper's
units, d_t = (|dx| + |dy|) / 3 with (dx, dy) = move - optimal move.
"""

from __future__ import annotations

import warnings
from collections import defaultdict
from collections.abc import Callable

import numpy as np

from escp.envs.suites import get_suite
from escp.evaluation.rollout import lockstep
from escp.learner.agent import Agent

SETTINGS = {
    "stationary": ("test", False),
    "changing": ("test", True),
    "ood_changing": ("ood", True),
}
PAPER_OOD_SETTING = {"ood_paper_changing": ("ood-paper", True)}  # Table 1's OOD, on request
ADAPT_WINDOW = 10  # steps after a change counted as adaptation; the curve is read at +10
RECOVERY_THRESHOLD = 0.1  # the paper's level of a recovered action difference (Fig. 4)


def rollout(
    make_env: Callable[[int], object], num_envs: int, agent: Agent, seed: int
) -> dict[str, np.ndarray]:
    """Run one episode in each of `num_envs` envs (env i starts on task i mod n).

    Returns per-env returns [E]; per-step rewards, change flags, true contexts of the task in
    force, its task id and (grid world) action differences [E, T] (NaN after an env's episode
    ended). The agent is given the context of the last step's info (only the oracle reads it),
    so it learns of a change one step after the change took effect, like everyone else.
    """
    envs = [make_env(i) for i in range(num_envs)]
    starts = [
        env.reset(seed=seed + i, options={"task_id": i % env.num_tasks})
        for i, env in enumerate(envs)
    ]
    obs = np.stack([first_obs for first_obs, _ in starts])
    known_context = np.stack([info["context"] for _, info in starts])
    known_task = np.array([info["task_id"] for _, info in starts])
    agent.reset()
    rewards, changes, diffs, latents, contexts, task_ids = [], [], [], [], [], []

    def choose(obs_E):
        actions = agent.act(obs_E, deterministic=True, context=known_context)
        latents.append(agent.latent.copy())
        return actions

    for step in lockstep(envs, obs, choose):
        step_change = np.zeros(num_envs, dtype=bool)
        step_diff = np.full(num_envs, np.nan)
        for i in np.flatnonzero(step.active):
            info = step.infos[i]
            step_change[i] = info["changed"]
            if "optimal_action" in info:
                step_diff[i] = np.abs(info["move"] - info["optimal_action"]).sum() / 3.0
            known_context[i] = info["context"]
            known_task[i] = info["task_id"]
        rewards.append(step.rewards)
        changes.append(step_change)
        diffs.append(step_diff)
        contexts.append(known_context.copy())  # the task that governed this step
        task_ids.append(known_task.copy())
    for env in envs:
        env.close()
    rewards_ET = np.stack(rewards, axis=1)
    return {
        "returns": np.nansum(rewards_ET, axis=1),
        "rewards": rewards_ET,
        "changed": np.stack(changes, axis=1),
        "action_diff": np.stack(diffs, axis=1),
        "latents": np.stack(latents, axis=1),
        "contexts": np.stack(contexts, axis=1),
        "task_ids": np.stack(task_ids, axis=1),
        "active": ~np.isnan(rewards_ET),
    }


def latent_separation(latents_ETZ: np.ndarray, active_ET: np.ndarray, skip: int) -> dict:
    """Between-task distance of the per-episode mean latents and the within-episode spread
    (RMS distance to the episode's mean), from step `skip` on. For stationary episodes, one per
    task, separated contexts have between > within."""
    means, spreads = [], []
    for latents, active in zip(latents_ETZ, active_ET, strict=True):
        steps = latents[skip:][active[skip:]]
        if len(steps):
            means.append(steps.mean(axis=0))
            spreads.append(np.sqrt(((steps - steps.mean(axis=0)) ** 2).sum(-1).mean()))
    if len(means) < 2:  # e.g. every episode ended within H steps
        return {"latent_between": 0.0, "latent_within": float(np.mean(spreads)) if spreads else 0.0}
    means_arr = np.array(means)
    pairwise = np.sqrt(((means_arr[:, None] - means_arr[None]) ** 2).sum(-1))
    off_diagonal = pairwise[~np.eye(len(means_arr), dtype=bool)]
    return {
        "latent_between": float(off_diagonal.mean()) if len(off_diagonal) else 0.0,
        "latent_within": float(np.mean(spreads)) if spreads else 0.0,
    }


def latent_points(result: dict[str, np.ndarray], skip: int) -> list[dict[str, list[float]]]:
    """The mean latent of each task segment (an episode, or the steps between two changes), from
    `skip` steps after its start on, with the segment's true context: what a latent scatter
    plots. Segments shorter than `skip` give none."""
    points = []
    latents, contexts = result["latents"], result["contexts"]
    for env in range(len(latents)):
        starts = [0, *np.flatnonzero(result["changed"][env])]
        ends = [*starts[1:], latents.shape[1]]
        for start, end in zip(starts, ends, strict=True):
            steps = np.arange(start + skip, end)
            steps = steps[result["active"][env, steps]]
            if len(steps):
                points.append(
                    {
                        "context": [round(float(v), 4) for v in contexts[env, steps[0]]],
                        "latent": [round(float(v), 4) for v in latents[env, steps].mean(0)],
                    }
                )
    return points


def latent_trace(result: dict[str, np.ndarray]) -> dict[str, list[list[float]]]:
    """The first env's latent and true context at every step of its episode."""
    active = result["active"][0]
    return {
        "latent": np.round(result["latents"][0][active], 4).tolist(),
        "context": np.round(result["contexts"][0][active], 4).tolist(),
    }


def steady_state(result: dict[str, np.ndarray], skip: int) -> dict[str, dict[int, np.ndarray]]:
    """Per task of a stationary setting (one episode each), from step `skip` on: the mean
    reward per step and the mean latent, the levels a change should bring back."""
    rewards, latents = defaultdict(list), defaultdict(list)  # over the envs of one task
    for env in range(len(result["rewards"])):
        steps = np.flatnonzero(result["active"][env])[skip:]
        if len(steps):
            task = int(result["task_ids"][env, 0])
            rewards[task].append(result["rewards"][env, steps].mean())
            latents[task].append(result["latents"][env, steps].mean(0))
    return {
        "reward": {task: np.mean(values) for task, values in rewards.items()},
        "latent": {task: np.mean(values, axis=0) for task, values in latents.items()},
    }


def change_metrics(
    result: dict[str, np.ndarray], steady: dict[str, dict[int, np.ndarray]], period: int
) -> dict[str, object]:
    """Recovery and identification after each change, from curves aligned on the changes:
    - `reward_curve`: the mean reward per step; `reward_recovery_steps`: the first offset from
      which the mean of |r - r_k| / |r_k| stays below 0.1, r_k the new task's steady reward;
    - for a latent, `identification_curve` (the mean of ||z - z_k|| / ||range||, z_k the new
      task's steady latent, range the spread of the steady latents per dimension) and
      `identification_steps`, the first offset from which it stays below 0.1.
    Tasks without a steady level (not in `steady`) are left out."""
    changed, tasks = result["changed"], result["task_ids"]
    level = _by_task(tasks, steady["reward"], tasks.shape)
    known = np.isfinite(level)
    starts = changed & known
    out: dict[str, object] = {
        "reward_curve": [_number(v) for v in adaptation_curve(result["rewards"], changed, period)]
    }
    relative = np.abs(result["rewards"] - level) / np.maximum(np.abs(level), 1e-6)
    curve = adaptation_curve(np.where(known, relative, np.nan), changed, period, starts)
    out["reward_recovery_steps"] = recovery_steps(curve) if starts.any() else None
    # per new task, its mean reward after a change: recovery against any other level per task
    # (recovery_against: the oracle's, where a method's own level flatters a poor method)
    out["reward_by_new_task"], out["changes_by_new_task"] = {}, {}
    for task in np.unique(tasks[starts]):
        to_task = starts & (tasks == task)
        task_curve = adaptation_curve(result["rewards"], changed, period, to_task)
        out["reward_by_new_task"][str(task)] = [_number(v) for v in task_curve]
        out["changes_by_new_task"][str(task)] = int(to_task.sum())
    if result["latents"].shape[-1] > 0 and steady["latent"]:
        means = np.array(list(steady["latent"].values()))
        spread = float(np.linalg.norm(np.ptp(means, axis=0))) or 1.0
        targets = _by_task(tasks, steady["latent"], result["latents"].shape)
        distance = np.linalg.norm(result["latents"] - targets, axis=-1) / spread
        curve = adaptation_curve(distance, changed, period, starts)
        out["identification_curve"] = [_number(v) for v in curve]
        out["identification_steps"] = recovery_steps(curve) if starts.any() else None
    return out


def recovery_against(
    changing: dict[str, object], levels: dict[str, float], one_sided: bool = False
) -> int | None:
    """Steps after a change until the reward is back near a reference level of the new task:
    the first offset from which the mean over changes (by `changes_by_new_task`) of
    |m_k(t) - L_k| / |L_k| stays below 0.1, m_k the mean reward at offset t after the changes to
    task k (`reward_by_new_task` of a changing result), L_k = levels[k] (e.g. the oracle's
    stationary `task_rewards`). `one_sided`: only a shortfall counts, max(L_k - m_k(t), 0) /
    |L_k|, for a bar to reach (another method's level) rather than a level to settle at (its
    own). Tasks without a level are left out; None when it never does or nothing is known."""
    curves = changing.get("reward_by_new_task") or {}
    counts = changing.get("changes_by_new_task") or {}
    total, weight = None, None
    for task, curve in curves.items():
        if task not in levels:
            continue
        level = float(levels[task])
        rewards = np.array([np.nan if v is None else v for v in curve], dtype=float)
        gap = np.maximum(level - rewards, 0.0) if one_sided else np.abs(rewards - level)
        relative = gap / max(abs(level), 1e-6)  # NaN where the reward is unknown
        known = np.isfinite(relative)
        if total is None:
            total, weight = np.zeros(len(curve)), np.zeros(len(curve))
        total[known] += counts[task] * relative[known]
        weight[known] += counts[task]
    if total is None:
        return None
    with np.errstate(invalid="ignore"):
        return recovery_steps(total / weight)


def _by_task(tasks_ET: np.ndarray, table: dict[int, object], shape: tuple[int, ...]) -> np.ndarray:
    """Each step's value in `table` of the task in force (NaN for a task not in it)."""
    out = np.full(shape, np.nan)
    for task, value in table.items():
        out[tasks_ET == task] = value
    return out


def adaptation_masks(changed_ET: np.ndarray, window: int = ADAPT_WINDOW):
    """Masks [E, T] of the `window` steps from each change on, and of the settled steps (at least
    `window` steps after the episode start and after the last change)."""
    after = np.zeros_like(changed_ET, dtype=bool)
    for offset in range(min(window, changed_ET.shape[1])):
        after[:, offset:] |= changed_ET[:, : changed_ET.shape[1] - offset]
    settled = ~after
    settled[:, :window] = False
    return after, settled


def seen_mask(contexts_ETC: np.ndarray, train_contexts_MC: np.ndarray | None) -> np.ndarray:
    """[E, T]: whether the task in force at each step has a training task's context."""
    if train_contexts_MC is None or len(train_contexts_MC) == 0:
        return np.zeros(contexts_ETC.shape[:2], dtype=bool)
    close = np.isclose(contexts_ETC[:, :, None, :], train_contexts_MC[None, None], atol=1e-6)
    return close.all(-1).any(-1)


def adaptation_curve(
    diff_ET: np.ndarray, changed_ET: np.ndarray, length: int, starts_ET: np.ndarray | None = None
) -> np.ndarray:
    """The mean action difference at offsets 0..length-1 after each change in `starts_ET`
    (default: every change), aligned on the change (offset 0 is the step the new task first
    governs) and averaged over envs and changes; each change's segment ends at the next change
    of `changed_ET` or the episode's end."""
    total, count = np.zeros(length), np.zeros(length)
    horizon = diff_ET.shape[1]
    starts_ET = changed_ET if starts_ET is None else starts_ET
    for env, start in zip(*np.nonzero(starts_ET), strict=True):
        later = np.flatnonzero(changed_ET[env, start + 1 :])
        end = min(start + 1 + later[0] if len(later) else horizon, start + length)
        segment = diff_ET[env, start:end]
        valid = np.isfinite(segment)
        total[: len(segment)][valid] += segment[valid]
        count[: len(segment)][valid] += 1
    with np.errstate(invalid="ignore"):
        return total / count  # NaN where no segment reaches the offset


def recovery_steps(curve: np.ndarray, threshold: float = RECOVERY_THRESHOLD) -> int | None:
    """The first offset from which the curve stays below `threshold` to the end of the
    segment; None when it never does."""
    finite = np.isfinite(curve)
    above = np.flatnonzero(finite & (curve >= threshold))
    if not finite.any():
        return None
    first = 0 if len(above) == 0 else int(above[-1]) + 1
    return first if first < len(curve) and finite[first:].any() else None


def _number(value: float) -> float | None:
    """A JSON-safe figure: rounded, and None (null) where it is not finite."""
    return round(float(value), 4) if np.isfinite(value) else None


def _masked_mean(values_ET: np.ndarray, mask_ET: np.ndarray) -> float | None:
    chosen = values_ET[mask_ET & np.isfinite(values_ET)]
    return _number(chosen.mean()) if len(chosen) else None


def action_diff_summary(
    result: dict[str, np.ndarray], group_ET: np.ndarray, period: int
) -> dict[str, object] | None:
    """The action-difference figures of the steps in `group_ET` (all, seen or unseen tasks):
    the mean, the settled mean, and for a changing setting the mean of the 10 steps from each
    change, the curve aligned on changes (changes grouped by their new task), its value at
    +10 and the recovery steps. None when the group holds no step."""
    diff, changed = result["action_diff"], result["changed"]
    steps = group_ET & np.isfinite(diff)
    if not steps.any():
        return None
    after, settled = adaptation_masks(changed)
    out: dict[str, object] = {
        "steps": int(steps.sum()),
        "mean": _masked_mean(diff, steps),
        "settled": _masked_mean(diff, steps & settled),
    }
    group_changes = changed & group_ET
    if group_changes.any():
        curve = adaptation_curve(diff, changed, period, starts_ET=group_changes)
        out["after_change"] = _masked_mean(diff, steps & after)
        out["at_10"] = _number(curve[ADAPT_WINDOW]) if len(curve) > ADAPT_WINDOW else None
        out["recovery_steps"] = recovery_steps(curve)
        out["adaptation_curve"] = [_number(v) for v in curve]
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # steps where no env of the group is
        out["curve"] = [_number(v) for v in np.nanmean(np.where(steps, diff, np.nan), axis=0)]
    return out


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
                str(task): _number(level) for task, level in steady["reward"].items()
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
