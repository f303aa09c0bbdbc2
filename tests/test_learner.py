"""Gradient routing of the contextual SAC update."""

import numpy as np
import pytest
import torch
from own_settings import its_own

from escp.algos import make_learner
from escp.algos.presets import preset
from escp.core.config_io import diff
from escp.core.replay import ReplayBuffer
from escp.learner.sac import td_target
from escp.objectives import ESCP_LOSSES

SMALL = {
    "encoder.pre_hidden": 16,
    "encoder.gru_hidden": 16,
    "encoder.history": 4,
    "sac.actor_hidden": (16,),
    "sac.critic_hidden": (16,),
    "sac.batch_size": 32,
    "objective.min_transitions": 0,
}


def _setup(**overrides):
    algo = overrides.get("algo", "escp")
    config = preset("quick", "gridworld", **{**its_own(algo, SMALL), **overrides})
    contexts = np.zeros((4, 2))  # only the number of tasks matters to escp
    learner = make_learner(config, 2, 2, contexts, torch.device("cpu"))
    memory_dim = learner.context.memory_dim  # a recurrent state stored with each transition
    replay = ReplayBuffer(500, 2, 2, 4, memory_dim=memory_dim)
    rng = np.random.default_rng(0)
    for i in range(400):
        replay.add(
            rng.normal(size=2),
            rng.uniform(-1, 1, 2),
            rng.normal(),
            rng.normal(size=2),
            False,
            task_id=(i // 50) % 4,
            first=i % 50 == 0,
            memory=rng.normal(size=memory_dim) if memory_dim else None,
        )
    return learner, replay


def _params(module):
    return [p.detach().clone() for p in module.parameters()]


def _changed(before, module):
    return any(not torch.equal(a, b) for a, b in zip(before, module.parameters(), strict=True))


def _without_encoder_loss(monkeypatch):
    """ESCP's loss times zero (its statistics and z_bar as usual)."""
    real = ESCP_LOSSES["paper"]

    def zero(*args, **kwargs):
        loss, stats = real(*args, **kwargs)
        return 0.0 * loss, stats

    monkeypatch.setitem(ESCP_LOSSES, "paper", zero)


def test_only_the_encoder_loss_moves_the_encoder_when_the_policy_gradient_is_stopped(monkeypatch):
    learner, replay = _setup()
    _without_encoder_loss(monkeypatch)
    encoder, actor, critic = (
        _params(m) for m in (learner.context.encoder, learner.actor, learner.critic)
    )
    for _ in range(3):
        learner.update(replay.sample(32, learner.generator), len(replay))
    assert not _changed(encoder, learner.context.encoder)  # neither actor nor critic reached it
    assert _changed(actor, learner.actor) and _changed(critic, learner.critic)


def test_policy_gradient_reaches_the_encoder_when_allowed(monkeypatch):
    learner, replay = _setup(**{"sac.stop_policy_gradient": False})
    _without_encoder_loss(monkeypatch)
    encoder = _params(learner.context.encoder)
    learner.update(replay.sample(32, learner.generator), len(replay))
    assert _changed(encoder, learner.context.encoder)


def test_encoder_loss_moves_the_encoder_and_updates_zbar():
    learner, replay = _setup()
    encoder = _params(learner.context.encoder)
    stats = learner.update(replay.sample(32, learner.generator), len(replay))
    assert _changed(encoder, learner.context.encoder)
    assert learner.context.seen.all() and torch.isfinite(learner.context.zbar).all()
    assert np.isfinite(list(stats.as_floats().values())).all()


def test_critic_target_follows_by_polyak_averaging():
    learner, replay = _setup(**{"sac.tau": 0.5})
    target = _params(learner.critic_target)
    learner.update(replay.sample(32, learner.generator), len(replay))
    for old, new, online in zip(
        target, learner.critic_target.parameters(), learner.critic.parameters(), strict=True
    ):
        torch.testing.assert_close(new, 0.5 * old + 0.5 * online)


def test_exact_next_latent_reads_the_same_h_transitions_as_acting():
    # fp32: which transitions are read is compared exactly (bf16 trains, fp32 acts)
    learner, replay = _setup(**{"encoder.exact_next_latent": True, "precision": "fp32"})
    batch = replay.sample(32, learner.generator)
    z, next_z = learner.context._latents(batch.windows_BTD)
    torch.testing.assert_close(z, learner.context.encoder.last(batch.windows_BTD[:, :-1]))
    torch.testing.assert_close(next_z, learner.context.encoder.last(batch.windows_BTD[:, 1:]))
    shared, _ = _setup(precision="fp32")
    shared.context.encoder.load_state_dict(learner.context.encoder.state_dict())
    z_shared, next_shared = shared.context._latents(batch.windows_BTD)
    torch.testing.assert_close(z_shared, z)  # z is the same either way
    assert not next_shared.requires_grad


@pytest.mark.parametrize("kind", ["gru", "mlp"])
def test_the_latent_pair_is_one_pass_with_gradient_for_z_only(kind):
    # fp32: the pair is compared exactly with the acting path (bf16 trains, fp32 acts)
    learner, replay = _setup(**{"encoder.kind": kind, "precision": "fp32"})
    encoder, windows = learner.context.encoder, replay.sample(32, learner.generator).windows_BTD
    z, next_z = encoder.pair(windows)
    assert z.requires_grad and not next_z.requires_grad
    torch.testing.assert_close(z, encoder.last(windows[:, :-1]))
    if kind == "gru":  # the GRU's z' continues from z's state: the window's H+1 transitions
        every_step = encoder(windows)
        torch.testing.assert_close(z, every_step[:, -2])
        torch.testing.assert_close(next_z, every_step[:, -1])
        torch.testing.assert_close(encoder.last(windows), every_step[:, -1])
    else:  # the MLP reads exactly H: z' is the last H
        torch.testing.assert_close(next_z, encoder.last(windows[:, 1:]))


def test_escp_dyn_trains_a_dynamics_model_through_z_that_reaches_the_encoder(monkeypatch):
    learner, replay = _setup(algo="escp-dyn", **{"objective.dynamics_hidden": (8,)})
    _without_encoder_loss(monkeypatch)  # only the dynamics term is left to move the encoder
    encoder, model = _params(learner.context.encoder), _params(learner.context.objective.dynamics)
    stats = learner.update(replay.sample(32, learner.generator), len(replay))
    assert _changed(encoder, learner.context.encoder)
    assert _changed(model, learner.context.objective.dynamics)
    assert stats.as_floats()["model_error"] > 0
    plain, _ = _setup()
    assert plain.context.objective.dynamics is None  # escp: the paper's loss, no model
    assert "model_error" not in plain.update(replay.sample(32, plain.generator), 400).as_floats()


def test_escp_is_the_papers_loss_on_every_suite_and_escp_dyn_adds_the_term_at_weight_10():
    for suite in ("gridworld", "gridworld-diagonal", "halfcheetah-gravity"):
        escp, hybrid = preset("paper", suite), preset("paper", suite, algo="escp-dyn")
        assert (escp.algo, escp.objective.variant) == ("escp", "paper")
        assert (hybrid.objective.dynamics_weight, hybrid.objective.dynamics_model) == (10.0, "mlp")
        assert diff(escp, hybrid) == ["algo: 'escp' -> 'escp-dyn'"]  # nothing else differs


def test_the_authors_variant_takes_the_authors_gravity_values():
    objective = preset("paper", "halfcheetah-gravity").objective
    assert (objective.authors_rbf_alpha, objective.diversity_weight) == (3000.0, 0.004)
    assert objective.rbf_alpha == 80.0  # the paper variant's own


def test_non_finite_latents_end_in_the_diverged_error_not_a_factorisation_error():
    from escp.learner.sac import TrainingDiverged

    learner, replay = _setup()
    batch = replay.sample(32, learner.generator)
    poisoned = batch._replace(windows_BTD=batch.windows_BTD * float("nan"))
    with pytest.raises(TrainingDiverged, match="non-finite"):
        learner.update(poisoned, len(replay))


def test_the_mlp_encoder_reads_exactly_the_last_h_transitions_of_each_window():
    learner, replay = _setup(**{"encoder.kind": "mlp", "precision": "fp32"})  # compared exactly
    batch = replay.sample(32, learner.generator)
    windows = batch.windows_BTD  # [B, H + 1, D]: z reads rows 0..H-1, z' rows 1..H
    z, next_z = learner.context._latents(windows)
    encoder = learner.context.encoder
    torch.testing.assert_close(z, encoder.last(windows[:, :-1]))
    torch.testing.assert_close(next_z, encoder.last(windows[:, 1:]))
    assert z.requires_grad and not next_z.requires_grad
    oldest, newest = windows.clone(), windows.clone()
    oldest[:, 0] += 1.0
    newest[:, -1] += 1.0
    z_old, next_old = learner.context._latents(oldest)
    z_new, next_new = learner.context._latents(newest)
    assert not torch.allclose(z_old, z) and torch.equal(next_old, next_z)
    assert torch.equal(z_new, z) and not torch.allclose(next_new, next_z)


def test_the_encoder_loss_trains_the_mlp_encoder():
    learner, replay = _setup(**{"encoder.kind": "mlp"})
    before = _params(learner.context.encoder)
    learner.update(replay.sample(32, learner.generator), len(replay))
    assert _changed(before, learner.context.encoder)


@pytest.mark.parametrize(
    ("algo", "settings"),
    [("osi", {}), ("dm", {}), ("escp", {"sac.critic_context": "latent"})],
)
def test_a_critic_that_reads_the_latent_gets_z_of_the_window_ending_at_s_prime_in_its_target(
    algo, settings
):
    # fp32 and the exact second pass: z' is then the encoder over the last H rows, by hand
    window = {"encoder.exact_next_latent": True}
    if algo != "escp":  # osi's and dm's window form (escp's is always)
        window["encoder.full_history"] = False
    learner, replay = _setup(algo=algo, precision="fp32", **window, **settings)
    batch = replay.sample(32, learner.generator)
    ctx = learner.context.for_batch(batch, len(replay), torch.zeros_like)
    encoder, windows = learner.context.encoder, batch.windows_BTD
    z, next_z = encoder.last(windows[:, :-1]), encoder.last(windows[:, 1:])
    assert not torch.allclose(z, next_z)  # else the test could not tell them apart
    torch.testing.assert_close(ctx.critic, z.detach())
    torch.testing.assert_close(ctx.next_critic, next_z)

    alpha = learner.log_alpha.detach().exp().unsqueeze(-1)
    gamma = learner.config.sac.gamma
    with torch.no_grad():  # r + gamma (1 - d) (min Q'(s', a', z') - alpha log pi(a' | s', z'))
        next_action, next_logp = learner.actor.sample(batch.next_obs, next_z, torch.zeros_like)
        q1, q2 = learner.critic_target(batch.next_obs, next_z, next_action)
        by_hand = batch.reward + gamma * (1 - batch.terminated) * (
            torch.min(q1, q2) - alpha * next_logp
        )
    target = td_target(
        learner.actor,
        learner.critic_target,
        batch,
        ctx.next_policy,
        ctx.next_critic,
        alpha,
        gamma,
        torch.zeros_like,
    )
    torch.testing.assert_close(target, by_hand)

    reuse = {**window, "sac.target_latent": "reused"}
    reused, _ = _setup(algo=algo, precision="fp32", **reuse, **settings)
    reused.context.encoder.load_state_dict(encoder.state_dict())
    old = reused.context.for_batch(batch, len(replay), torch.zeros_like)
    torch.testing.assert_close(old.next_critic, old.critic)  # the runs before: z of s at s'


def test_a_critic_that_reads_the_task_mean_reads_it_at_s_prime_too():
    learner, replay = _setup()
    batch = replay.sample(32, learner.generator)
    ctx = learner.context.for_batch(batch, len(replay), torch.zeros_like)
    torch.testing.assert_close(ctx.next_critic, learner.context.zbar[batch.task_id])
    torch.testing.assert_close(ctx.next_critic, ctx.critic)


@pytest.mark.parametrize("algo", ["osi", "dm"])
def test_the_papers_osi_and_dm_run_their_gru_from_the_stored_state_over_the_episodes_rows(algo):
    learner, replay = _setup(algo=algo, precision="fp32")  # full_history: the paper's form
    context = learner.context
    assert context.episode_memory and context.memory_dim == 16
    index = torch.tensor([0, 1, 2, 3, 4, 5, 49, 50, 51, 53, 120, 399])  # episodes start at 0, 50
    batch = replay.batch(index, learner.generator)
    ctx = context.for_batch(batch, len(replay), torch.zeros_like)
    encoder = context.encoder
    with torch.no_grad():  # by hand: one GRU step per row of the transition's episode
        z, next_z = [], []
        for b in range(len(index)):
            state = batch.memory_start_BM[b]
            states = [state]
            for t in range(batch.windows_BTD.shape[1]):
                if batch.window_valid_BT[b, t]:
                    state = encoder.step(batch.windows_BTD[b, t : t + 1], state[None])[0]
                    states.append(state)
            z.append(encoder.latent(states[-2]))
            next_z.append(encoder.latent(states[-1]))
    torch.testing.assert_close(ctx.policy, torch.stack(z))
    torch.testing.assert_close(ctx.next_policy, torch.stack(next_z))
    torch.testing.assert_close(ctx.next_critic, torch.stack(next_z))  # z' of s' in the target
    assert int(batch.window_valid_BT[0].sum()) == 1  # an episode's first transition: z of 0
    torch.testing.assert_close(ctx.policy[0], encoder.latent(torch.zeros(16)))
    assert not ctx.next_policy.requires_grad
    ctx.loss.backward()  # the objective trains the GRU through the window's steps
    assert all(p.grad is not None for p in encoder.gru.parameters())


@pytest.mark.parametrize("kind", ["gru", "mlp"])
def test_the_authors_step_input_reads_the_state_reached_and_the_action_not_the_state_left(kind):
    learner, replay = _setup(
        precision="fp32", **{"encoder.step_input": "authors", "encoder.kind": kind}
    )
    batch = replay.sample(32, learner.generator)
    encoder, windows = learner.context.encoder, batch.windows_BTD[:, :-1]
    left, reached = windows.clone(), windows.clone()
    left[..., :2] += 1.0  # s of each (s, a, s'): obs_dim 2
    reached[..., -2:] += 1.0  # s'
    with torch.no_grad():
        z = encoder.last(windows)
        torch.testing.assert_close(encoder.last(left), z)
        assert not torch.allclose(encoder.last(reached), z)
    learner.update(batch, len(replay))  # and it trains
