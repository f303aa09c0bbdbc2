"""The baselines and ablations as registry entries: each trains, resumes and evaluates from the
CLI on a grid world and on MuJoCo, its objective does what it is for, and its gradients go where
its docs page says."""

import itertools
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from own_settings import its_own
from test_learner import SMALL as LEARNER_SMALL

import escp
from escp.algos import ALGOS, make_trainer
from escp.algos.presets import preset
from escp.cli import main
from escp.errors import ConfigError
from escp.learner.sac import actor_loss, critic_loss, td_target
from escp.records import files
from escp.runs import stored

# the entries with a GRU over the last H transitions
WINDOWED = ["escp", "escp-dyn", "osi", "dm", "escp-no-ce", "escp-curl", "sac-rnn"]
SMALL = {**LEARNER_SMALL, "objective.dynamics_hidden": (16,)}
CLI_SMALL = [
    "--sac.actor-hidden",
    "16",
    "--sac.critic-hidden",
    "16",
    "--sac.batch-size",
    "16",
    "--random-steps",
    "100",
    "--learning-starts",
    "100",
    "--checkpoint-every",
    "100",
    "--final-eval-envs",
    "1",
    "--preset",
    "quick",
    "--threads",
    "1",
]


@pytest.mark.parametrize("suite", ["gridworld", "halfcheetah-gravity"])
@pytest.mark.parametrize("algo", [n for n, spec in ALGOS.items() if not spec.on_policy])
def test_every_algorithm_trains_resumes_and_evaluates_from_the_cli(tmp_path, algo, suite):
    out = str(tmp_path / "run")
    args = ["train", "--suite", suite, "--algo", algo, "--out", out, *CLI_SMALL]
    if algo in WINDOWED:
        args += ["--encoder.history", "4", "--encoder.pre-hidden", "8", "--encoder.gru-hidden", "8"]
    if algo == "pearl":
        args += ["--encoder.set-hidden", "16", "--encoder.set-samples", "4"]
    assert main([*args, "--total-steps", "200"]) == 0
    assert files.load_checkpoint(out)["step"] == 200
    assert main(["train", "--resume", out, "--total-steps", "300"]) == 0
    assert files.load_checkpoint(out)["step"] == 300
    if suite == "gridworld":  # the resume's final evaluation wrote eval.json; so does `eval`
        assert main(["eval", out, "--envs", "1"]) == 0  # (a HalfCheetah one takes 3000 steps)
    results = json.loads((tmp_path / "run" / "eval.json").read_text())["results"]
    assert all(np.isfinite(results[s]["return_mean"]) for s in results)
    assert json.loads((tmp_path / "run" / "status.json").read_text())["state"] == "finished"


@pytest.mark.parametrize("algo", ["escp", "osi"])
def test_the_fast_encoder_trains_resumes_and_evaluates_from_the_cli(tmp_path, capsys, algo):
    out = str(tmp_path / "run")
    args = ["train", "--suite", "gridworld", "--algo", algo, "--out", out, *CLI_SMALL]
    args += ["--encoder.kind", "mlp", "--encoder.history", "4", "--encoder.pre-hidden", "8"]
    if algo == "osi":  # the paper's osi carries a GRU over the episode; the MLP reads a window
        assert main([*args, "--total-steps", "200"]) == 2
        assert "pass --encoder.full-history False" in capsys.readouterr().err
        assert not (tmp_path / "run").exists()
        args += ["--encoder.full-history", "False"]
    assert main([*args, "--total-steps", "200"]) == 0
    assert main(["train", "--resume", out, "--total-steps", "300"]) == 0
    assert files.load_checkpoint(out)["step"] == 300
    assert main(["eval", out, "--envs", "1"]) == 0
    assert stored.read_config(out).encoder.kind == "mlp"


@pytest.mark.parametrize("algo", ["osi", "dm"])
def test_the_windows_second_pass_is_refused_over_the_whole_episode(tmp_path, capsys, algo):
    out = tmp_path / "run"
    args = ["train", "--suite", "gridworld", "--algo", algo, "--out", str(out), *CLI_SMALL]
    assert main([*args, "--encoder.exact-next-latent", "True", "--total-steps", "200"]) == 2
    assert "pass --encoder.full-history False" in capsys.readouterr().err
    assert not out.exists()
    # a sweep refuses it with the plan, before any run is given to a worker
    sweep = ["sweep", "--suites", "gridworld", "--algos", "escp", algo, "--seeds", "0"]
    assert main([*sweep, "--out", str(out), "--encoder.exact-next-latent", "True"]) == 2
    assert "pass --encoder.full-history False" in capsys.readouterr().err
    assert not out.exists()
    with pytest.raises(ConfigError, match="cannot carry a state over the episode"):
        preset("quick", "gridworld", algo=algo, **{"encoder.kind": "mlp"})


def test_an_option_the_algorithm_does_not_take_is_refused_before_anything_is_written(
    tmp_path, capsys
):
    cases = {
        ("sac", "--encoder.history"): "it takes no encoder.* settings",
        ("oracle", "--objective.rbf-alpha"): "it takes no objective.* settings",
        ("osi", "--encoder.latent-dim"): "--encoder.history",  # what it does take
        ("escp-no-ce", "--objective.variance-weight"): "not a setting of --algo escp-no-ce",
        ("escp", "--objective.contrastive-momentum"): "not a setting of --algo escp",
        ("escp", "--objective.dynamics-weight"): "not a setting of --algo escp;",
        ("escp-dyn", "--objective.dynamics-weight"): "must be > 0 (--algo escp is ESCP without",
        ("sac-rnn", "--encoder.kind"): "not a setting of --algo sac-rnn",
    }
    values = {"--encoder.history": "8", "--encoder.latent-dim": "3", "--encoder.kind": "mlp"}
    values[("escp-dyn", "--objective.dynamics-weight")] = "0"  # 0 is escp: refused by name
    for (algo, flag), message in cases.items():
        out = tmp_path / algo
        value = values.get((algo, flag), values.get(flag, "0.5"))
        argv = ["train", "--suite", "gridworld", "--algo", algo, flag, value]
        assert main([*argv, "--out", str(out)]) == 2
        assert message in capsys.readouterr().err
        assert not out.exists()
    assert main(["train", "--suite", "gridworld", "--algo", "pearl2", "--out", str(out)]) == 2
    assert "valid choices: escp, escp-dyn, sac, oracle, osi, dm" in capsys.readouterr().err


def _trainer(tmp_path, algo, steps=600, **overrides):
    """A trainer whose replay holds `steps` random transitions of the grid world's training
    tasks, and a fixed batch of it."""
    config = preset(
        "quick", "gridworld", algo=algo, seed=0, **{**its_own(algo, SMALL), **overrides}
    )
    trainer = make_trainer(config, tmp_path / algo, progress=False)
    for _ in range(steps):
        trainer.seats[0].collector.step(random_action=True)
    batch = trainer.seats[0].replay.sample(256, torch.Generator().manual_seed(1)) if steps else None
    return trainer, batch


def _train(trainer, updates: int) -> None:
    for _ in range(updates):
        batch = trainer.seats[0].replay.sample(32, trainer.learner.generator)
        trainer.learner.update(batch, len(trainer.seats[0].replay))


def _objective_stat(trainer, batch, name: str) -> float:
    with torch.no_grad():
        context = trainer.learner.context
        z = context.encoder.last(batch.windows_BTD[:, :-1])
        out = context.objective(z, batch, context.zbar, context.seen, len(trainer.seats[0].replay))
    return float(out.stats[name])


def test_osi_prediction_error_on_fixed_windows_falls_as_it_trains(tmp_path):
    trainer, batch = _trainer(tmp_path, "osi")
    assert trainer.learner.context.policy_dim == 2  # the grid world's context (wind / 2)
    before = _objective_stat(trainer, batch, "context_error")
    _train(trainer, 300)
    after = _objective_stat(trainer, batch, "context_error")
    assert after < 0.5 * before


def test_dm_model_error_on_fixed_windows_falls_as_it_trains(tmp_path):
    trainer, batch = _trainer(tmp_path, "dm")
    before = _objective_stat(trainer, batch, "model_error")
    _train(trainer, 300)
    after = _objective_stat(trainer, batch, "model_error")
    assert after < 0.5 * before


def test_curl_tells_the_tasks_apart_as_it_trains(tmp_path):
    trainer, batch = _trainer(tmp_path, "escp-curl", **{"encoder.latent_dim": 4})
    before = _objective_stat(trainer, batch, "contrastive_accuracy")
    _train(trainer, 300)
    after = _objective_stat(trainer, batch, "contrastive_accuracy")
    assert after > before + 0.1  # 16 tasks: chance is about 1/16
    key, online = trainer.learner.context.objective.key_encoder, trainer.learner.context.encoder
    assert not any(p.requires_grad for p in key.parameters())  # moved by momentum only
    assert any(
        not torch.equal(k, o) for k, o in zip(key.parameters(), online.parameters(), strict=True)
    )


# Which loss reaches the encoder, per entry (the docs pages say the same).
ROUTES = {
    "escp": {"own"},
    "escp-dyn": {"own"},
    "escp-no-ce": {"actor"},
    "escp-curl": {"own"},
    "osi": {"own"},
    "dm": {"own"},
}


def _losses_that_reach(trainer, batch, parameters) -> set[str]:
    """Which of the update's losses (critic, actor, the context's own) send a non-zero
    gradient to `parameters`, computed from the contexts exactly as the update uses them."""
    learner = trainer.learner
    ctx = learner.context.for_batch(batch, len(trainer.seats[0].replay))
    alpha = learner.log_alpha.detach().exp()
    target = td_target(
        learner.actor, learner.critic_target, batch, ctx.next_policy, ctx.next_critic, alpha, 0.99
    )
    losses = {
        "critic": critic_loss(learner.critic, batch, ctx.critic, target)[0],
        "actor": actor_loss(
            learner.actor, learner.critic, batch.obs, ctx.policy, ctx.critic.detach(), alpha
        )[0],
        "own": ctx.loss,
    }
    reached = set()
    for name, loss in losses.items():
        if not loss.requires_grad:  # a constant (no loss of its own)
            continue
        grads = torch.autograd.grad(loss, parameters, retain_graph=True, allow_unused=True)
        if any(g is not None and g.abs().sum() > 0 for g in grads):
            reached.add(name)
    return reached


@pytest.mark.parametrize("algo", ROUTES)
def test_each_loss_reaches_the_encoder_only_where_the_entry_says(tmp_path, algo):
    assert set(ROUTES) == set(WINDOWED) - {"sac-rnn"}
    trainer, batch = _trainer(tmp_path, algo, steps=200)
    context = trainer.learner.context
    assert _losses_that_reach(trainer, batch, list(context.encoder.parameters())) == ROUTES[algo]
    own = [p for p in context.objective.parameters() if p.requires_grad]
    if own:  # the objective's own parameters (dm's model, curl's W) learn from its loss
        assert _losses_that_reach(trainer, batch, own) == {"own"}


def test_sac_rnn_trains_the_actors_gru_by_the_actor_loss_and_the_critics_by_the_critic_loss(
    tmp_path,
):
    trainer, batch = _trainer(tmp_path, "sac-rnn", steps=200)
    context = trainer.learner.context
    assert _losses_that_reach(trainer, batch, list(context.actor_encoder.parameters())) == {"actor"}
    assert _losses_that_reach(trainer, batch, list(context.critic_encoder.parameters())) == {
        "critic"
    }
    target = [p.clone() for p in context.critic_encoder_target.parameters()]
    _train(trainer, 1)
    tau = trainer.config.sac.tau
    for old, new, online in zip(
        target,
        context.critic_encoder_target.parameters(),
        context.critic_encoder.parameters(),
        strict=True,
    ):
        torch.testing.assert_close(new, (1 - tau) * old + tau * online)


def test_osi_and_dm_critics_see_the_samples_latent_and_escp_the_task_mean_unless_told(tmp_path):
    window = {"encoder.full_history": False}  # ESCP's window; the paper's form below
    cases = [("osi", window, False), ("dm", window, False), ("escp", {}, True)]
    cases += [("escp", {"sac.critic_context": "latent"}, False), ("osi", {}, False)]
    cases.append(("dm", {}, False))
    for i, (algo, settings, reads_task_mean) in enumerate(cases):
        trainer, batch = _trainer(tmp_path / str(i), algo, steps=200, **settings)
        context = trainer.learner.context
        ctx = context.for_batch(batch, len(trainer.seats[0].replay))
        if reads_task_mean:
            torch.testing.assert_close(ctx.critic, context.zbar[batch.task_id])
        elif context.episode_memory:
            start = batch.memory_start_BM
            z, _ = context.encoder.pair_from(batch.windows_BTD, batch.window_valid_BT, start)
            torch.testing.assert_close(ctx.critic, z.detach())
        else:
            z = context.encoder.last(batch.windows_BTD[:, :-1])
            torch.testing.assert_close(ctx.critic, z.detach())


def test_escp_dyn_takes_either_dynamics_model(tmp_path):
    from escp.objectives.dynamics import AffineDynamics, MlpDynamics

    for name, model in (("affine", AffineDynamics), ("mlp", MlpDynamics)):
        settings = {"objective.dynamics_weight": 1.0, "objective.dynamics_model": name}
        trainer, batch = _trainer(tmp_path / name, "escp-dyn", steps=200, **settings)
        assert isinstance(trainer.learner.context.objective.dynamics, model)
        assert "model_error" in trainer.learner.context.for_batch(batch, 200).stats


def test_every_algorithm_has_a_docs_page_and_a_row_in_the_index():
    docs = Path(__file__).parents[1] / "docs"
    index = (docs / "algorithms" / "README.md").read_text()
    for name in ALGOS:
        page = docs / "escp.md" if name == "escp" else docs / "algorithms" / f"{name}.md"
        assert page.is_file(), page
        assert f"| `{name}` |" in index


def test_pearl_posterior_narrows_as_transitions_arrive_and_ignores_their_order(tmp_path):
    trainer, _ = _trainer(tmp_path, "pearl", steps=300, **{"encoder.set_hidden": (16,)})
    context = trainer.learner.context
    assert context.history == 300  # the grid world's whole episode by default
    episode = trainer.seats[0].replay.transitions[:300].unsqueeze(0)  # the first episode, in order
    stds = []
    for filled in (0, 1, 10, 100, 300):
        window = torch.cat(
            [torch.zeros(1, 300 - filled, episode.shape[-1]), episode[:, :filled]], 1
        )
        stds.append(context.posterior(window, torch.tensor([filled]))[1].sqrt())
    torch.testing.assert_close(stds[0], torch.ones_like(stds[0]))  # no transition: the prior
    assert all((later < earlier).all() for earlier, later in itertools.pairwise(stds))
    shuffled = episode[:, torch.randperm(300)]
    torch.testing.assert_close(
        context.posterior(shuffled, torch.tensor([300])),
        context.posterior(episode, torch.tensor([300])),
    )


def test_pearl_draws_its_training_context_from_the_same_episode_before_the_transition(tmp_path):
    trainer, _ = _trainer(tmp_path, "pearl", steps=700, **{"encoder.set_samples": 64})
    replay = trainer.seats[0].replay
    index = torch.tensor([0, 1, 150, 299, 300, 450])  # episodes start at 0, 300, 600
    rows, valid, count = replay.episode_context(index, torch.Generator().manual_seed(0))
    assert count.tolist() == [0, 1, 150, 299, 0, 150]
    assert not valid[0].any() and not valid[4].any()  # the first step has no context
    for b, i in enumerate(index.tolist()):
        start = i - int(count[b])
        allowed = replay.transitions[start:i]
        for k in valid[b].nonzero().flatten().tolist():
            assert (allowed == rows[b, k]).all(-1).any()  # one of the earlier transitions
    assert valid[2].all() and valid[3].all()


def test_pearl_scaled_factors_stand_for_every_transition_they_were_drawn_from():
    from escp.objectives.pearl import gaussian_posterior

    mu, var = torch.full((1, 4, 2), 0.5), torch.full((1, 4, 2), 2.0)  # 4 drawn of 40 alike
    drawn = gaussian_posterior(mu, var, torch.ones(1, 4), torch.tensor([10.0]))
    every = gaussian_posterior(mu.repeat(1, 10, 1), var.repeat(1, 10, 1), torch.ones(1, 40))
    torch.testing.assert_close(drawn, every)


def test_pearl_trains_its_encoder_through_the_critic_and_the_kl_never_the_actor(tmp_path):
    trainer, batch = _trainer(tmp_path, "pearl", steps=400)
    factors = list(trainer.learner.context.factors.parameters())
    assert _losses_that_reach(trainer, batch, factors) == {"critic", "own"}  # own: the KL


def test_a_dropped_first_step_leaves_the_next_stored_one_first_of_its_episode(tmp_path):
    trainer, _ = _trainer(tmp_path, "pearl", steps=300)  # one whole episode stored
    real_step, calls = trainer.seats[0].env.step, {"n": 0}

    def unstable_first(action):
        out = real_step(action)
        calls["n"] += 1
        return (*out[:4], {**out[4], "sim_unstable": True}) if calls["n"] == 1 else out

    trainer.seats[0].env.step = unstable_first
    trainer.seats[0].collector.step(random_action=True)  # the new episode's first step: dropped
    trainer.seats[0].collector.step(random_action=True)
    replay = trainer.seats[0].replay
    assert replay.episodes == 2 and int(replay.episode[300]) == 1 and int(replay.step[300]) == 0


@pytest.mark.parametrize("full_history", [True, False])
def test_sac_rnn_trains_on_the_latent_it_acted_with(tmp_path, full_history):
    settings = {"encoder.full_history": full_history, "encoder.latent_std": 0.0}
    trainer, _ = _trainer(tmp_path, "sac-rnn", steps=0, **settings)
    acted = []
    for _ in range(150):  # the policy acting (not random actions), so z is what it chose with
        trainer.seats[0].collector.step(random_action=False)
        acted.append(torch.as_tensor(trainer.seats[0].collector.agent.latent))
    context = trainer.learner.context
    assert context.memory_dim == (32 if full_history else 0)  # two GRU states of 16
    index = torch.arange(150)
    batch = trainer.seats[0].replay.batch(index, torch.Generator().manual_seed(0))
    with torch.no_grad():
        ctx = context.for_batch(batch, len(trainer.seats[0].replay))
    torch.testing.assert_close(ctx.policy, torch.stack(acted), atol=1e-5, rtol=0)
    if full_history:  # it reads more than the window: from a zero state z comes out otherwise
        encoder = context.actor_encoder
        zero = torch.zeros(150, encoder.state_dim)
        with torch.no_grad():
            windowed = encoder.latent(encoder.run(batch.windows_BTD, batch.window_valid_BT, zero))
        late = slice(20, 150)  # beyond the first H = 4 steps of the episode
        assert not torch.allclose(windowed[late, -2], ctx.policy[late], atol=1e-4)


@pytest.mark.parametrize("algo", ["osi", "dm"])
def test_the_papers_osi_and_dm_act_on_the_whole_episode_and_train_on_what_they_acted_with(
    tmp_path, algo
):
    trainer, _ = _trainer(tmp_path, algo, steps=0, **{"encoder.latent_std": 0.0})
    acted = []
    for _ in range(150):  # the policy acting (not random actions), so z is what it chose with
        trainer.seats[0].collector.step(random_action=False)
        acted.append(torch.as_tensor(trainer.seats[0].collector.agent.latent))
    context = trainer.learner.context
    assert context.memory_dim == 16  # the GRU's state, stored with each transition
    batch = trainer.seats[0].replay.batch(torch.arange(150), torch.Generator().manual_seed(0))
    with torch.no_grad():
        ctx = context.for_batch(batch, len(trainer.seats[0].replay))
    torch.testing.assert_close(ctx.policy, torch.stack(acted), atol=1e-5, rtol=0)
    torch.testing.assert_close(ctx.next_policy[:-1], torch.stack(acted)[1:], atol=1e-5, rtol=0)
    with torch.no_grad():  # it reads more than the window: ESCP's window gives another z
        windowed = context.encoder.last(batch.windows_BTD[:, :-1])
    late = slice(20, 150)  # beyond the first H = 4 steps of the episode
    assert not torch.allclose(windowed[late], ctx.policy[late], atol=1e-4)
    assert type(context).pack([context, context]) is None  # one seed's GRU state per run


def test_the_papers_osi_regresses_the_parameters_normalised_as_the_authors_through_a_tanh():
    contexts = np.array([[-1.0], [0.0], [1.0], [-4 / 3], [4 / 3]])  # u / 3: u = -3, 0, 3, -4, 4
    g = -9.81 * 1.5 ** (3 * contexts)  # gravity's z, min-max normalised over the training range
    low, high = -9.81 * 1.5**3, -9.81 * 1.5**-3
    by_hand = (g - low) / (high - low)  # strongest gravity 0, weakest 1; OOD -0.55 and 1.03
    from escp.envs import get_suite

    got = get_suite("halfcheetah-gravity").normalised_parameters(contexts)
    np.testing.assert_allclose(got, by_hand)
    np.testing.assert_allclose(got[[3, 4], 0], [1.032, -0.548], atol=1e-3)
    winds = np.array([[-1.0, -0.5], [0.0, 1.0]])  # the grid world's context: wind / 2
    grid = get_suite("gridworld").normalised_parameters(winds)
    np.testing.assert_allclose(grid, (2 * winds + 2) / 4)

    config = preset("quick", "halfcheetah-gravity", algo="osi", **its_own("osi", SMALL))
    from escp.algos import make_learner

    learner = make_learner(config, 17, 6, contexts[:3], torch.device("cpu"))
    targets = learner.context.objective.targets
    torch.testing.assert_close(targets, torch.tensor(by_hand[:3], dtype=torch.float32))
    assert learner.context.encoder.bounded  # through the tanh
    context = escp.core.config.replace(config, **{"objective.osi_target": "context"})
    plain = make_learner(context, 17, 6, contexts[:3], torch.device("cpu"))
    torch.testing.assert_close(plain.context.objective.targets, torch.tensor(contexts[:3]).float())
    assert not plain.context.encoder.bounded


def test_the_stored_state_measure_finds_no_gap_where_the_encoder_never_changed(
    tmp_path, capsys, monkeypatch
):
    """docs/algorithms/stored_state.py against a run without updates: every stored state is the
    one its episode's transitions give from a zero state, so the fresh states match them."""
    import importlib.util

    script = Path(__file__).parents[1] / "docs" / "algorithms" / "stored_state.py"
    spec = importlib.util.spec_from_file_location("stored_state", script)
    measure = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(measure)
    out = tmp_path / "run"
    args = ["train", "--suite", "gridworld", "--algo", "osi", "--out", str(out), *CLI_SMALL]
    assert main([*args, "--learning-starts", "1000", "--total-steps", "300"]) == 0
    replay = files.load_checkpoint(out)["replay"]
    assert files.load_checkpoint(out)["learner"]["updates"] == 0
    learner_encoder = escp.load(out).context_model.encoder
    n = int(replay["size"])
    with torch.no_grad():
        fresh = measure.fresh_states(
            learner_encoder, replay["transitions"][:n], replay["episode"][:n], replay["step"][:n]
        )
    assert fresh.abs().max() > 0.1  # states that carry something
    torch.testing.assert_close(fresh, replay["memory"][:n], atol=1e-5, rtol=0)
    monkeypatch.setattr("sys.argv", ["stored_state.py", str(out), "--samples", "64"])
    measure.main()
    assert "mean 0.0000" in capsys.readouterr().out
