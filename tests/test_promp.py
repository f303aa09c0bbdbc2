"""promp: its own on-policy learner over the shared envs, evaluation, run folders and CLI. The
inner step is each task's policy gradient, the meta-gradient flows through it, the test-time
steps adapt each env's policy from that env's episodes, and a run resumes exactly."""

import json

import numpy as np
import pytest
import torch

import escp
from escp.algos.presets import preset
from escp.algos.promp import (
    Episodes,
    PrompTrainer,
    advantages,
    gather,
    gaussian_kl,
    init_params,
    inner_step,
    linear_baseline,
    log_prob,
    per_task,
)
from escp.cli import main
from escp.envs import get_suite
from escp.records import files

SMALL = {"promp.hidden": (16,), "final_eval_envs": 2, "threads": 1}


def _config(**overrides):
    return preset("quick", "gridworld", algo="promp", seed=0, **{**SMALL, **overrides})


def _episodes(tasks=2, steps=50, obs_dim=3, act_dim=2, seed=0) -> Episodes:
    g = torch.Generator().manual_seed(seed)
    return Episodes(
        obs=torch.randn(tasks, steps, obs_dim, generator=g),
        actions=torch.randn(tasks, steps, act_dim, generator=g),
        advantages=torch.randn(tasks, steps, generator=g),
        mask=torch.ones(tasks, steps),
        returns=np.zeros((tasks, 1)),
        steps=tasks * steps,
    )


def test_the_inner_step_is_each_tasks_own_policy_gradient():
    torch.manual_seed(0)
    params = [p.requires_grad_(True) for p in init_params(3, 2, (8,), 0.0)]
    data = _episodes()
    adapted = inner_step(per_task(params, 2), data, 0.1, create_graph=False)
    for m in range(2):  # grad of mean_t log pi(a_t | s_t) A_t on task m's steps alone
        objective = (log_prob(params, data.obs[m], data.actions[m]) * data.advantages[m]).mean()
        grads = torch.autograd.grad(objective, params)
        for p, g, new in zip(params, grads, adapted, strict=True):
            torch.testing.assert_close(new[m], p + 0.1 * g)


def test_the_meta_gradient_flows_through_the_inner_step():
    torch.manual_seed(0)
    params = [p.requires_grad_(True) for p in init_params(3, 2, (8,), 0.0)]
    pre, post = _episodes(seed=0), _episodes(seed=1)

    def outer(create_graph: bool) -> list[torch.Tensor]:
        adapted = inner_step(per_task(params, 2), pre, 0.5, create_graph=create_graph)
        if not create_graph:  # first-order: the adapted parameters as constants
            adapted = [a.detach().requires_grad_(True) for a in adapted]
        loss = (log_prob(adapted, post.obs, post.actions) * post.advantages).mean()
        return torch.autograd.grad(loss, params if create_graph else adapted)

    second = outer(True)
    first = [g.sum(0) for g in outer(False)]  # d/dtheta of theta' = theta + ... without curvature
    assert max(float((a - b).abs().max()) for a, b in zip(second, first, strict=True)) > 1e-4


def test_kl_of_a_policy_to_itself_is_zero_and_grows_as_it_moves():
    torch.manual_seed(0)
    params = init_params(3, 2, (8,), 0.0)
    obs = torch.randn(5, 3)
    assert float(gaussian_kl(params, params, obs).abs().max()) < 1e-6
    moved = [p + 0.1 for p in params]
    farther = [p + 0.3 for p in params]
    assert (
        0
        < float(gaussian_kl(params, moved, obs).mean())
        < float(gaussian_kl(params, farther, obs).mean())
    )


def test_the_baseline_fits_returns_that_its_features_span_and_advantages_are_normalised():
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(3, 40, 2))
    returns = 2.0 * obs[..., 0] - obs[..., 1] ** 2 + 0.5 * (np.arange(40) / 100.0) + 1.0
    mask = np.ones((3, 40))
    np.testing.assert_allclose(linear_baseline(obs, returns, mask), returns, atol=1e-3)
    rewards = rng.normal(size=(2, 3, 40))
    rewards_mask = np.ones_like(rewards)
    rewards_mask[:, :, 30:] = 0  # episodes that ended at step 30
    adv = advantages(obs[None].repeat(2, 0), rewards * rewards_mask, rewards_mask, 0.99)
    assert np.all(adv[:, :, 30:] == 0)
    valid = adv[:, :, :30].reshape(2, -1)
    np.testing.assert_allclose(valid.mean(-1), 0, atol=1e-6)
    np.testing.assert_allclose(valid.std(-1), 1, atol=1e-3)


def test_gather_masks_ended_episodes_and_keeps_each_tasks_own_policy():
    spec = get_suite("gridworld")
    envs = [[spec.make("train", changing=False, seed=0)] for _ in range(2)]
    torch.manual_seed(0)
    params = init_params(2, 2, (8,), -20.0)  # near-deterministic
    params_M = [p.detach().clone() for p in per_task(params, 2)]
    params_M[-2][1] += 5.0  # task 1's policy pushes hard the other way
    data = gather(envs, [0, 0], np.zeros((2, 1), int), params_M, torch.Generator(), 0.99)
    assert data.steps == 2 * 300 and data.mask.sum() == 600
    assert data.obs.shape == (2, 300, 2)
    assert not torch.allclose(data.actions[0], data.actions[1])


def test_test_time_adaptation_gives_each_env_its_own_policy_from_its_own_episodes():
    trainer = PrompTrainer(_config(), "unused", progress=False)
    agent = trainer.learner.agent(2, -np.ones(2), np.ones(2))
    obs = np.zeros((2, 2), dtype=np.float32)
    before = agent.act(obs)
    spec = get_suite("gridworld")
    # Two envs on the two most different training winds.
    winds = spec.tasks("train")
    far = [int(np.argmin(winds.sum(1))), int(np.argmax(winds.sum(1)))]

    def make_env(_index):  # env i starts on task i mod 2 of these two
        return spec.make("train", changing=False, tasks=winds[far])

    agent.adapt(make_env, 2, seed=0)
    after = agent.act(obs)
    assert not np.allclose(before, after)  # the adapted policies act
    assert not np.allclose(after[0], after[1])  # and differ between the two winds
    agent.reset()  # a new episode keeps the adaptation
    np.testing.assert_array_equal(agent.act(obs), after)
    assert agent.latent.shape == (2, 0)


def test_the_kl_penalty_doubles_above_its_target_and_halves_below():
    trainer = PrompTrainer(
        _config(**{"promp.target_inner_kl": 1e-9, "promp.outer_lr": 1e-2}), "unused", False
    )
    first = trainer.learner.kl_penalty[0]
    trainer.iterate()
    assert trainer.learner.kl_penalty[0] == 2 * first  # moved far past a tiny target
    trainer = PrompTrainer(_config(**{"promp.target_inner_kl": 1e3}), "unused", False)
    trainer.iterate()
    assert trainer.learner.kl_penalty[0] == first / 2


@pytest.mark.parametrize("suite", ["gridworld", "halfcheetah-gravity"])
def test_promp_trains_resumes_and_evaluates_from_the_cli(tmp_path, suite):
    out = str(tmp_path / "run")
    args = ["train", "--suite", suite, "--algo", "promp", "--out", out, "--preset", "quick"]
    args += ["--promp.hidden", "16", "--final-eval-envs", "1", "--threads", "1"]
    per_iteration = 2 * 2 * get_suite(suite).episode_steps  # 2 tasks, before and after the step
    assert main([*args, "--total-steps", str(per_iteration)]) == 0
    assert files.load_checkpoint(out)["step"] == per_iteration
    assert main(["train", "--resume", out, "--total-steps", str(2 * per_iteration)]) == 0
    assert files.load_checkpoint(out)["step"] == 2 * per_iteration
    assert main(["eval", out, "--envs", "1"]) == 0
    results = json.loads((tmp_path / "run" / "eval.json").read_text())["results"]
    assert all(np.isfinite(results[s]["return_mean"]) for s in results)
    assert "promp/inner_kl_0" in (tmp_path / "run" / "metrics.csv").read_text()


def test_a_resumed_promp_run_matches_the_uninterrupted_one(tmp_path):
    step = 1200  # one quick meta-iteration on the grid world
    escp.train(_config(total_steps=3 * step), tmp_path / "whole", progress=False)
    escp.train(_config(total_steps=step), tmp_path / "split", progress=False)
    escp.train(_config(total_steps=3 * step), tmp_path / "split", resume=True, progress=False)
    whole, split = (files.load_checkpoint(tmp_path / n)["learner"] for n in ("whole", "split"))
    assert split["iterations"] == whole["iterations"] == 3
    for a, b in zip(whole["params"], split["params"], strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert split["kl_penalty"] == whole["kl_penalty"]


def test_promp_refuses_the_replay_and_sac_settings_and_others_refuse_its_own(tmp_path, capsys):
    cases = {
        ("promp", "--sac.batch-size", "16"): "it takes no sac.* settings",
        ("promp", "--learning-starts", "10"): "of the top-level settings it takes",
        ("promp", "--encoder.history", "4"): "it takes no encoder.* settings",
        ("escp", "--promp.inner-lr", "0.1"): "it takes no promp.* settings",
    }
    for (algo, flag, value), message in cases.items():
        out = tmp_path / algo
        argv = ["train", "--suite", "gridworld", "--algo", algo, flag, value, "--out", str(out)]
        assert main(argv) == 2
        assert message in capsys.readouterr().err
        assert not out.exists()


def test_promp_has_its_own_budget_and_loads_for_acting(tmp_path):
    assert preset("paper", "gridworld", algo="promp").total_steps == 5_000_000
    assert preset("paper", "gridworld").total_steps == 25_000
    assert preset("quick", "gridworld", algo="promp").total_steps == 2 * 1200  # two iterations
    escp.train(_config(total_steps=1200), tmp_path / "run", progress=False)
    agent = escp.load(tmp_path / "run")
    assert agent.act(np.zeros(2, dtype=np.float32)).shape == (2,)
