"""The evaluation settings and adaptation metrics.

Three settings on held-out tasks, deterministic actions, all envs of a setting stepping together
with one batched forward pass:
- stationary: one episode per test task;
- changing: test tasks, a new one every `period` steps (never the one in force);
- ood_changing: the same over OOD tasks (pre- and post-change tasks both OOD).
In the grid world each step also gives the action difference to the optimal move in the paper's
units, d_t = (|dx| + |dy|) / 3 with (dx, dy) = move - optimal move.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from escp.agent import Agent
from escp.envs.suites import get_suite

SETTINGS = {
    "stationary": ("test", False),
    "changing": ("test", True),
    "ood_changing": ("ood", True),
}
ADAPT_WINDOW = 10  # steps after a change counted as adaptation


def rollout(
    make_env: Callable[[int], object], num_envs: int, agent: Agent, seed: int
) -> dict[str, np.ndarray]:
    """Run one episode in each of `num_envs` envs (env i starts on task i mod n).

    Returns per-env returns [E], per-step rewards, change flags and (grid world) action
    differences [E, T] (NaN after an env's episode ended).
    """
    envs = [make_env(i) for i in range(num_envs)]
    obs = np.stack(
        [
            env.reset(seed=seed + i, options={"task_id": i % env.num_tasks})[0]
            for i, env in enumerate(envs)
        ]
    )
    agent.reset()
    active = np.ones(num_envs, dtype=bool)
    rewards, changes, diffs, latents = [], [], [], []
    while active.any():
        actions = agent.act(obs, deterministic=True)
        latents.append(agent.latent.copy())
        step_reward = np.full(num_envs, np.nan)
        step_change = np.zeros(num_envs, dtype=bool)
        step_diff = np.full(num_envs, np.nan)
        for i in np.flatnonzero(active):
            next_obs, reward, terminated, truncated, info = envs[i].step(actions[i])
            step_reward[i] = reward
            step_change[i] = info["changed"]
            if "optimal_action" in info:
                step_diff[i] = np.abs(info["move"] - info["optimal_action"]).sum() / 3.0
            obs[i] = next_obs
            if terminated or truncated:
                active[i] = False
        rewards.append(step_reward)
        changes.append(step_change)
        diffs.append(step_diff)
    for env in envs:
        env.close()
    rewards_ET = np.stack(rewards, axis=1)
    return {
        "returns": np.nansum(rewards_ET, axis=1),
        "rewards": rewards_ET,
        "changed": np.stack(changes, axis=1),
        "action_diff": np.stack(diffs, axis=1),
        "latents": np.stack(latents, axis=1),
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


def adaptation_masks(changed_ET: np.ndarray, window: int = ADAPT_WINDOW):
    """Masks [E, T] of the `window` steps from each change on, and of the settled steps (at least
    `window` steps after the episode start and after the last change)."""
    after = np.zeros_like(changed_ET, dtype=bool)
    for offset in range(window):
        after[:, offset:] |= changed_ET[:, : changed_ET.shape[1] - offset]
    settled = ~after
    settled[:, :window] = False
    return after, settled


def summarize(result: dict[str, np.ndarray], history: int = 0) -> dict[str, object]:
    """Means and spreads of one setting, with action-difference metrics where there are any,
    and (for stationary episodes) how well the latents separate the tasks."""
    returns = result["returns"]
    summary: dict[str, object] = {
        "return_mean": float(returns.mean()),
        "return_std": float(returns.std()),
        "episodes": len(returns),
        "changes": int(result["changed"].sum()),
    }
    diff = result["action_diff"]
    if np.isfinite(diff).any():
        after, settled = adaptation_masks(result["changed"])
        summary["action_diff"] = float(np.nanmean(diff))
        summary["action_diff_settled"] = float(np.nanmean(np.where(settled, diff, np.nan)))
        if after.any():
            summary["action_diff_after_change"] = float(np.nanmean(np.where(after, diff, np.nan)))
        summary["action_diff_curve"] = [round(float(v), 4) for v in np.nanmean(diff, axis=0)]
    if not result["changed"].any():
        summary.update(latent_separation(result["latents"], result["active"], skip=history))
    return summary


def evaluate(
    agent: Agent, suite: str, seed: int, num_envs: int | None = None, period: int | None = None
) -> dict[str, dict[str, object]]:
    """All three settings; `num_envs` defaults to the number of tasks of the split."""
    spec = get_suite(suite)
    results = {}
    for setting, (split, changing) in SETTINGS.items():
        count = num_envs or spec.num_tasks(split)

        def make_env(_index: int, split=split, changing=changing):
            return spec.make(split, changing=changing, period=period, seed=seed)

        result = rollout(make_env, count, agent, seed=10_000 + seed)
        results[setting] = summarize(result, history=agent.history)
    return results


def format_table(results: dict[str, dict[str, object]]) -> str:
    """The evaluation as a small text table."""
    has_diff = any("action_diff" in r for r in results.values())
    header = f"{'setting':14s} {'return':>18s}"
    if has_diff:
        header += f" {'act.diff':>9s} {'after chg':>9s} {'settled':>8s}"
    lines = [header, "-" * len(header)]
    for setting, r in results.items():
        line = f"{setting:14s} {r['return_mean']:10.1f} ± {r['return_std']:6.1f}"
        if has_diff:
            after = r.get("action_diff_after_change")
            line += f" {r['action_diff']:9.3f} {'-' if after is None else f'{after:.3f}':>9s}"
            line += f" {r['action_diff_settled']:8.3f}"
        lines.append(line)
    stationary = results.get("stationary", {})
    if "latent_between" in stationary:
        lines.append(
            f"latents, stationary test tasks: between-task distance "
            f"{stationary['latent_between']:.3f}, within-task spread "
            f"{stationary['latent_within']:.3f}"
        )
    return "\n".join(lines)
