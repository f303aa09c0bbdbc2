"""Evaluation sees what acting sees; adaptation metrics aligned on changes; seen vs unseen."""

import json
import shutil

import gymnasium as gym
import numpy as np
import pytest
import torch
from own_settings import its_own

import escp
from escp.algos import make_learner
from escp.algos.presets import preset
from escp.core.replay import ReplayBuffer
from escp.envs import get_suite
from escp.evaluation.evaluate import evaluate, format_table, summarize
from escp.evaluation.metrics import (
    adaptation_curve,
    change_metrics,
    latent_points,
    latent_trace,
    recovery_against,
    recovery_steps,
    seen_mask,
)
from escp.evaluation.rollout import rollout

H = 4
SMALL = {
    "encoder.pre_hidden": 16,
    "encoder.gru_hidden": 16,
    "encoder.history": H,
    "sac.actor_hidden": (16,),
    "sac.critic_hidden": (16,),
}


class Recorder(gym.Wrapper):
    """Keeps (s, s') of every step, copied, as the env produced them."""

    def __init__(self, env):
        super().__init__(env)
        self.steps: list[tuple[np.ndarray, np.ndarray]] = []
        self.num_tasks = env.num_tasks

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._obs = obs.copy()
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.steps.append((self._obs, obs.copy()))
        self._obs = obs.copy()
        return obs, reward, terminated, truncated, info


def _agent(algo="escp"):
    config = preset("quick", "gridworld", algo=algo, **its_own(algo, SMALL))
    contexts = get_suite("gridworld").tasks("train") / 2
    learner = make_learner(config, 2, 2, contexts, torch.device("cpu"))
    return learner.agent(2, -np.ones(2), np.ones(2))


def test_every_evaluation_window_is_the_replay_window_of_the_same_trajectory():
    agent = _agent()
    recorders, windows, actions = [], [], []
    real_act = agent.act

    def recording_act(obs, deterministic=True, context=None):
        scaled = real_act(obs, deterministic, context)
        windows.append(agent.windows_ETD.clone())  # what the encoder read for this action
        actions.append(agent.last_action.copy())
        return scaled

    agent.act = recording_act

    def make_env(_index):
        recorders.append(Recorder(escp.envs.make("gridworld", "test", changing=True, period=7)))
        return recorders[-1]

    rollout(make_env, 3, agent, seed=0)  # the loop writes next observations into its buffer
    windows_TETD = torch.stack(windows)
    for e, recorder in enumerate(recorders):
        replay = ReplayBuffer(1000, 2, 2, H)
        for t, (obs, next_obs) in enumerate(recorder.steps):
            replay.add(obs, actions[t][e], 0.0, next_obs, False, 0, first=t == 0)
        expected = replay.windows(torch.arange(len(replay)))[:, :H]  # z_t reads steps < t
        torch.testing.assert_close(windows_TETD[:, e], expected, rtol=0, atol=0)
        # and the windows hold real displacements: wind and moves make s' differ from s
        assert (expected[H:, -1, :2] != expected[H:, -1, 4:]).any()


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("runs") / "run"
    config = preset(
        "quick",
        "gridworld",
        total_steps=600,
        random_steps=200,
        learning_starts=200,
        threads=1,
        **{**SMALL, "sac.batch_size": 16, "objective.min_transitions": 0},
    )
    escp.train(config, run, progress=False)
    return run


def test_a_loaded_agent_acts_the_same_on_a_reused_buffer_as_on_fresh_arrays(trained_run):
    env = escp.envs.make("gridworld", split="test", changing=True, period=20)
    fresh, reused = escp.load(trained_run), escp.load(trained_run)
    obs, _ = env.reset(seed=5)
    buffer = obs.copy()
    fresh.reset()
    reused.reset()
    for _ in range(60):
        action = fresh.act(obs.copy())
        np.testing.assert_array_equal(action, reused.act(buffer))
        obs, *_ = env.step(action)
        buffer[:] = obs  # the caller writes the next observation in place
    np.testing.assert_array_equal(fresh.windows_ETD.numpy(), reused.windows_ETD.numpy())


def test_adaptation_curve_is_aligned_on_each_change_and_ends_at_the_next():
    diff = np.zeros((2, 12))
    changed = np.zeros((2, 12), dtype=bool)
    changed[0, [2, 8]] = True
    changed[1, 4] = True
    diff[0, 2:5] = 1.0  # env 0 recovers 3 steps after its first change...
    diff[0, 8] = 1.0  # ...and 1 step after its second
    diff[1, 4:6] = 0.5
    curve = adaptation_curve(diff, changed, length=6)
    np.testing.assert_allclose(curve, [2.5 / 3, 1.5 / 3, 1 / 3, 0, 0, 0])
    # env 0's first segment stops at step 8: offsets 6.. belong to its second change
    long = adaptation_curve(diff, changed, length=9)
    assert np.isnan(long[-1])  # no segment reaches offset 8 (env 1 ends at step 11)
    assert recovery_steps(curve) == 3
    assert recovery_steps(np.array([0.5, 0.05, 0.2, 0.05])) == 3
    assert recovery_steps(np.array([0.05, 0.2])) is None  # never: above at its last offset
    assert recovery_steps(np.zeros(5)) == 0


def test_seen_tasks_are_those_with_a_training_context():
    train = np.array([[0.5, 0.5], [-1.0, 0.0]])
    contexts = np.array([[[0.5, 0.5], [0.5, -0.5]], [[-1.0, 0.0], [1.0, 1.0]]])
    np.testing.assert_array_equal(seen_mask(contexts, train), [[True, False], [True, False]])


def test_summary_splits_seen_and_unseen_and_writes_no_nan():
    result = {
        "returns": np.array([1.0, 2.0]),
        "rewards": np.ones((2, 4)),
        "changed": np.array([[False, False, True, False], [False] * 4]),
        "action_diff": np.array([[0.0, 0.0, 1.0, 0.0], [0.5, 0.5, 0.5, 0.5]]),
        "latents": np.zeros((2, 4, 2)),
        "contexts": np.array([[[0, 0]] * 4, [[1, 1]] * 4], dtype=float),
        "active": np.ones((2, 4), dtype=bool),
    }
    summary = summarize(result, train_contexts=np.array([[0.0, 0.0]]), period=2)
    groups = summary["action_diff"]
    assert groups["seen"]["steps"] == 4 and groups["unseen"]["steps"] == 4
    assert groups["seen"]["adaptation_curve"] == [1.0, 0.0]
    assert groups["seen"]["recovery_steps"] == 1
    assert groups["unseen"]["mean"] == 0.5 and "recovery_steps" not in groups["unseen"]
    assert groups["seen"]["at_10"] is None  # the segments are shorter than 10 steps
    table = format_table({"changing": summary})
    assert "seen" in table and "unseen" in table and "nan" not in table.lower()


def test_grid_evaluation_reports_every_group_and_the_recovery(trained_run):
    results = evaluate(escp.load(trained_run), "gridworld", seed=0, num_envs=4, period=50)
    changing = results["changing"]["action_diff"]
    assert set(changing) == {"all", "seen", "unseen"}
    assert len(changing["all"]["adaptation_curve"]) == 50
    assert changing["all"]["steps"] == 4 * 300
    counts = [g["steps"] for g in (changing["seen"], changing["unseen"]) if g is not None]
    assert sum(counts) == changing["all"]["steps"]
    assert "recovery" in format_table(results)


def test_a_segment_ends_at_the_next_change_of_any_group():
    diff = np.arange(8, dtype=float)[None]
    changed = np.zeros((1, 8), dtype=bool)
    changed[0, [2, 5]] = True
    starts = np.zeros_like(changed)
    starts[0, 2] = True  # only the first change is in the group; the second still ends it
    curve = adaptation_curve(diff, changed, length=5, starts_ET=starts)
    np.testing.assert_array_equal(curve[:3], [2, 3, 4])
    assert np.isnan(curve[3:]).all()


def test_in_the_diagonal_world_a_change_is_a_change_of_wind():
    env = escp.envs.make("gridworld-diagonal", "ood", changing=True, period=5, seed=0)
    _, info = env.reset(seed=0)
    previous, changes = info["context"], 0
    for _ in range(200):
        _, _, _, truncated, info = env.step(env.action_space.sample())
        assert info["changed"] == (not np.array_equal(info["context"], previous))
        changes += info["changed"]
        previous = info["context"]
        if truncated:
            break
    assert changes > 0  # 16 ids over two winds: the others switch ids, not winds


def test_latent_points_are_segment_means_after_the_warmup_with_their_context():
    latents = np.zeros((1, 8, 2))
    latents[0, :4] = [[9, 9], [1, 1], [1, 1], [1, 1]]  # step 0 is the warm-up
    latents[0, 4:] = [[9, 9], [3, 3], [5, 5], [4, 4]]
    contexts = np.zeros((1, 8, 2))
    contexts[0, 4:] = [0.5, -0.5]
    changed = np.zeros((1, 8), dtype=bool)
    changed[0, 4] = True
    result = {
        "latents": latents,
        "contexts": contexts,
        "changed": changed,
        "active": np.ones((1, 8), dtype=bool),
    }
    points = latent_points(result, skip=1)
    assert points == [
        {"context": [0.0, 0.0], "latent": [1.0, 1.0]},
        {"context": [0.5, -0.5], "latent": [4.0, 4.0]},
    ]
    trace = latent_trace(result)
    assert len(trace["latent"]) == 8 and trace["context"][-1] == [0.5, -0.5]


def _one_change(T=12, change=4):
    """One env, task 0 then task 1 from step `change`; rewards 1 then 2, but 0 for the 3 steps
    after the change (far from task 1's steady reward of 2)."""
    changed = np.zeros((1, T), dtype=bool)
    changed[0, change] = True
    tasks = np.where(np.arange(T) < change, 0, 1)[None]
    rewards = np.where(tasks == 0, 1.0, 2.0)
    rewards[0, change : change + 3] = 0.0
    return T, change, changed, tasks, rewards


def test_a_policy_that_recovers_in_k_steps_reports_k_for_reward_and_latent():
    T, change, changed, tasks, rewards = _one_change()
    latents = np.where(tasks[..., None] == 0, 0.0, 1.0) * np.ones((1, T, 2))
    latents[0, change : change + 2] = 0.0  # still task 0's latent for 2 steps
    result = {"rewards": rewards, "changed": changed, "task_ids": tasks, "latents": latents}
    steady = {
        "reward": {0: 1.0, 1: 2.0},
        "latent": {0: np.zeros(2), 1: np.ones(2)},
    }
    metrics = change_metrics(result, steady, period=8)
    assert metrics["reward_recovery_steps"] == 3
    assert metrics["identification_steps"] == 2
    assert metrics["reward_curve"][:4] == [0.0, 0.0, 0.0, 2.0]
    result["latents"] = np.zeros((1, T, 0))  # no latent: no identification
    assert "identification_steps" not in change_metrics(result, steady, period=8)


def test_recovery_against_a_fixed_level_tells_a_poor_policy_from_a_recovered_one():
    T, _, changed, tasks, rewards = _one_change()
    result = {
        "rewards": rewards,
        "changed": changed,
        "task_ids": tasks,
        "latents": np.zeros((1, T, 0)),
    }
    own = {"reward": {0: 1.0, 1: 2.0}, "latent": {}}
    metrics = change_metrics(result, own, period=8)
    assert metrics["reward_by_new_task"] == {"1": [0.0, 0.0, 0.0, 2.0, 2.0, 2.0, 2.0, 2.0]}
    assert metrics["changes_by_new_task"] == {"1": 1}
    # one change per task: the same steps as against its own level
    assert recovery_against(metrics, {"1": 2.0}) == metrics["reward_recovery_steps"] == 3
    assert recovery_against(metrics, {"1": 2.1}) == 3  # within 10% of a slightly better level
    # a policy at 2 where the oracle earns 10 has not recovered, though it is at its own level
    assert recovery_against(metrics, {"1": 10.0}) is None
    # above a bar: recovered when one-sided (the oracle's level), not when settling at a level
    assert recovery_against(metrics, {"1": 1.5}) is None
    assert recovery_against(metrics, {"1": 1.5}, one_sided=True) == 3
    assert recovery_against(metrics, {"1": 10.0}, one_sided=True) is None
    assert recovery_against(metrics, {"7": 2.0}) is None  # no level for the new task
    assert recovery_against({}, {"1": 2.0}) is None  # an eval.json from before these figures


def test_recovery_against_weighs_each_new_task_by_its_changes():
    changing = {
        "reward_by_new_task": {"0": [0.0, 1.0, 1.0], "1": [5.0, 5.0, 0.0]},
        "changes_by_new_task": {"0": 3, "1": 1},
    }
    # relative errors: task 0 [1, 0, 0] x3, task 1 [0, 0, 1] x1 -> [0.75, 0, 0.25]: never
    assert recovery_against(changing, {"0": 1.0, "1": 5.0}) is None
    changing["changes_by_new_task"] = {"0": 9, "1": 1}  # [0.9, 0, 0.1]: still at the threshold
    assert recovery_against(changing, {"0": 1.0, "1": 5.0}) is None
    changing["reward_by_new_task"]["1"] = [5.0, 5.0, 4.8]  # [0.9, 0, 0.004]: from step 1
    assert recovery_against(changing, {"0": 1.0, "1": 5.0}) == 1


def test_evaluation_reports_recovery_and_identification_for_test_changes(trained_run):
    results = evaluate(escp.load(trained_run), "gridworld", seed=0, num_envs=4, period=50)
    changing = results["changing"]
    assert len(changing["reward_curve"]) == 50 and len(changing["identification_curve"]) == 50
    assert "reward_recovery_steps" in changing and "identification_steps" in changing
    assert "reward_recovery_steps" not in results["ood_changing"]  # no steady level for OOD
    levels = results["stationary"]["task_rewards"]
    assert sorted(levels, key=int) == [str(t) for t in range(len(levels))]  # every test task
    assert set(changing["reward_by_new_task"]) <= set(levels)
    assert 0 < sum(changing["changes_by_new_task"].values()) <= changing["changes"]  # known levels
    assert "latent within 10% of its range" in format_table(results)


def test_the_papers_ood_split_is_a_fourth_setting_on_request(trained_run, tmp_path, capsys):
    from escp.cli import main

    run = tmp_path / "run"
    shutil.copytree(trained_run, run)
    agent = escp.load(run)
    results = evaluate(agent, "gridworld", seed=0, num_envs=4, period=50, paper_ood=True)
    assert list(results) == ["stationary", "changing", "ood_changing", "ood_paper_changing"]
    assert "ood_paper_changing" not in evaluate(agent, "gridworld", seed=0, num_envs=4)
    assert main(["eval", str(run), "--envs", "2", "--paper-ood"]) == 0
    assert "ood_paper_changing" in capsys.readouterr().out
    stored = json.loads((run / "eval.json").read_text())
    assert stored["paper_ood"] is True and "ood_paper_changing" in stored["results"]
