"""What is measured from recorded episodes (rollout.py's `rollout` result): the action
difference to the optimal move (the grid world) and its curves aligned on changes, the steps to
recover and to identify a new task, and the latents' statistics.
"""

from __future__ import annotations

import warnings
from collections import defaultdict

import numpy as np

ADAPT_WINDOW = 10  # steps after a change counted as adaptation; the curve is read at +10
RECOVERY_THRESHOLD = 0.1  # the paper's level of a recovered action difference (Fig. 4)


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
    reward_curve = adaptation_curve(result["rewards"], changed, period)
    out: dict[str, object] = {"reward_curve": [json_number(v) for v in reward_curve]}
    relative = np.abs(result["rewards"] - level) / np.maximum(np.abs(level), 1e-6)
    curve = adaptation_curve(np.where(known, relative, np.nan), changed, period, starts)
    out["reward_recovery_steps"] = recovery_steps(curve) if starts.any() else None
    # per new task, its mean reward after a change: recovery against any other level per task
    # (recovery_against: the oracle's, where a method's own level flatters a poor method)
    out["reward_by_new_task"], out["changes_by_new_task"] = {}, {}
    for task in np.unique(tasks[starts]):
        to_task = starts & (tasks == task)
        task_curve = adaptation_curve(result["rewards"], changed, period, to_task)
        out["reward_by_new_task"][str(task)] = [json_number(v) for v in task_curve]
        out["changes_by_new_task"][str(task)] = int(to_task.sum())
    if result["latents"].shape[-1] > 0 and steady["latent"]:
        means = np.array(list(steady["latent"].values()))
        spread = float(np.linalg.norm(np.ptp(means, axis=0))) or 1.0
        targets = _by_task(tasks, steady["latent"], result["latents"].shape)
        distance = np.linalg.norm(result["latents"] - targets, axis=-1) / spread
        curve = adaptation_curve(distance, changed, period, starts)
        out["identification_curve"] = [json_number(v) for v in curve]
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


def json_number(value: float) -> float | None:
    """A JSON-safe figure: rounded, and None (null) where it is not finite."""
    return round(float(value), 4) if np.isfinite(value) else None


def _masked_mean(values_ET: np.ndarray, mask_ET: np.ndarray) -> float | None:
    chosen = values_ET[mask_ET & np.isfinite(values_ET)]
    return json_number(chosen.mean()) if len(chosen) else None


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
        out["at_10"] = json_number(curve[ADAPT_WINDOW]) if len(curve) > ADAPT_WINDOW else None
        out["recovery_steps"] = recovery_steps(curve)
        out["adaptation_curve"] = [json_number(v) for v in curve]
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # steps where no env of the group is
        out["curve"] = [json_number(v) for v in np.nanmean(np.where(steps, diff, np.nan), axis=0)]
    return out
