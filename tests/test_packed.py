"""Seeds packed in one learner: each packed seed's updates are its single run's, within float
tolerance; the state round-trips through single-run checkpoints; what cannot be packed is
refused."""

import json

import numpy as np
import pytest
import torch
from own_settings import its_own

import escp
from escp.algos import ALGOS, make_learner
from escp.algos.presets import preset
from escp.cli import main
from escp.core import fused_gru
from escp.core.config import replace
from escp.core.packing import stack_modules
from escp.core.replay import ReplayBuffer, stack_batches
from escp.errors import ConfigError
from escp.records import files
from escp.runs import stored
from escp.training.seed_group import PackedSeeds, seed_slice, stack_states

SMALL = {
    "encoder.pre_hidden": 16,
    "encoder.gru_hidden": 16,
    "encoder.latent_dim": 3,
    "encoder.history": 4,
    "sac.actor_hidden": (16,),
    "sac.critic_hidden": (16, 16),
    "sac.batch_size": 32,
    "objective.min_transitions": 0,
    "objective.dynamics_hidden": (16,),
    "precision": "fp32",
}
SEEDS = (3, 7)
UPDATES = 3


def _config(algo, seed, **changes):
    if algo in ("osi", "dm"):  # their window form packs; the paper's is refused (below)
        changes = {"encoder.full_history": False, **changes}
    return preset("quick", "gridworld", algo=algo, seed=seed, **{**its_own(algo, SMALL), **changes})


def _contexts(seed):  # a seed's own training tasks, as a suite draws them by the seed
    return np.random.default_rng(seed).uniform(-1, 1, (4, 2))


def _replay(seed):
    replay = ReplayBuffer(500, 2, 2, 4)
    rng = np.random.default_rng(seed)
    for i in range(400):
        replay.add(
            rng.normal(size=2),
            rng.uniform(-1, 1, 2),
            rng.normal(),
            rng.normal(size=2),
            i % 97 == 0,
            task_id=(i // 50) % 4,
            first=i % 50 == 0,
        )
    return replay


def _single_runs(algo, **changes):
    """Each seed alone, as a single run does it: its learner, then its updates."""
    runs = []
    for seed in SEEDS:
        learner = make_learner(
            _config(algo, seed, **changes), 2, 2, _contexts(seed), torch.device("cpu")
        )
        replay = _replay(seed)
        stats = [
            learner.update(replay.sample(32, learner.generator), len(replay)).as_floats()
            for _ in range(UPDATES)
        ]
        runs.append((learner.state_dict(), stats))
    return runs


def _packed_run(algo, **changes):
    configs = [_config(algo, seed, **changes) for seed in SEEDS]
    group = PackedSeeds(
        configs,
        2,
        2,
        [_contexts(s) for s in SEEDS],
        torch.device("cpu"),
        ALGOS[configs[0].algo].context,
    )
    replays = [_replay(seed) for seed in SEEDS]
    stats = []
    for _ in range(UPDATES):
        batch = stack_batches(
            [r.sample(32, g) for r, g in zip(replays, group.generators, strict=False)]
        )
        update = group.learner.update(batch, len(replays[0]))
        stats.append([update.of_seed(k).as_floats() for k in range(len(SEEDS))])
    return group, stats


def _assert_states_close(packed_state, single_state, path=""):
    if isinstance(single_state, dict):
        assert set(packed_state) == set(single_state), path
        for key in single_state:
            _assert_states_close(packed_state[key], single_state[key], f"{path}/{key}")
    elif isinstance(single_state, torch.Tensor):
        assert packed_state.shape == single_state.shape, path
        if single_state.dtype in (torch.bool, torch.uint8, torch.int64, torch.int32):
            assert torch.equal(packed_state, single_state), path
        else:
            torch.testing.assert_close(packed_state, single_state, rtol=1e-4, atol=2e-5, msg=path)
    else:
        assert packed_state == single_state, path


PACKABLE = ["escp", "sac", "oracle", "osi", "dm", "escp-dyn", "escp-no-ce"]


@pytest.mark.parametrize("algo", PACKABLE)
def test_a_packed_seeds_updates_are_its_single_runs(algo):
    singles = _single_runs(algo)
    packed, packed_stats = _packed_run(algo)
    for k, (single_state, single_stats) in enumerate(singles):
        for step in range(UPDATES):
            got, want = packed_stats[step][k], single_stats[step]
            assert set(got) == set(want)
            for name in want:
                assert got[name] == pytest.approx(want[name], rel=1e-4, abs=1e-5), (step, name)
        _assert_states_close(packed.state(k), single_state)


@pytest.mark.skipif(fused_gru.kernel() is None, reason="no fused GRU kernel")
def test_the_packed_gru_trains_through_the_fused_recurrence(monkeypatch):
    calls = []
    real = fused_gru._Recurrence.apply
    monkeypatch.setattr(
        fused_gru._Recurrence, "apply", lambda *a: calls.append(a[0].shape) or real(*a)
    )
    _packed_run("escp")
    assert calls and all(len(shape) == 4 and shape[0] == len(SEEDS) for shape in calls)


def test_the_mlp_encoder_and_the_authors_loss_pack_too():
    for changes in ({"encoder.kind": "mlp"}, {"objective.variant": "authors"}):
        singles = _single_runs("escp", **changes)
        packed, _ = _packed_run("escp", **changes)
        for k, (single_state, _) in enumerate(singles):
            _assert_states_close(packed.state(k), single_state)


def test_seed_states_round_trip_and_a_packed_run_continues_like_singles():
    packed, _ = _packed_run("escp")
    states = [packed.state(k) for k in range(len(SEEDS))]
    configs = [_config("escp", seed) for seed in SEEDS]
    resumed = PackedSeeds(
        configs,
        2,
        2,
        [_contexts(s) for s in SEEDS],
        torch.device("cpu"),
        ALGOS[configs[0].algo].context,
    )
    resumed.load_states(states)
    for k in range(len(SEEDS)):
        _assert_states_close(resumed.state(k), states[k])
    # a packed seed's state is a single run's: a single learner loads it as it is
    single = make_learner(configs[1], 2, 2, _contexts(SEEDS[1]), torch.device("cpu"))
    single.load_state_dict(states[1])
    _assert_states_close(single.state_dict(), states[1])


def test_each_seed_acts_with_its_own_trained_networks():
    packed, _ = _packed_run("escp")
    obs = np.zeros(2)
    actions = []
    for k in range(len(SEEDS)):
        agent = packed.agent(k, 2, np.full(2, -1.0), np.full(2, 1.0))
        actions.append(agent.act(obs, deterministic=True))
        # its view moves with the packed parameters: the trained seed, not a copy of its start
        torch.testing.assert_close(agent.actor.net[0].weight, packed.learner.actor.net[0].weight[k])
    assert not np.allclose(actions[0], actions[1])


@pytest.mark.parametrize("algo", ["pearl", "sac-rnn", "escp-curl"])
def test_a_context_model_that_cannot_be_packed_is_refused(algo, tmp_path):
    from escp.algos import make_trainer

    with pytest.raises(ConfigError, match=f"--algo {algo} cannot be packed"):
        make_trainer(_config(algo, 3), tmp_path / "p", progress=False, seeds=SEEDS)
    assert not (tmp_path / "p").exists()
    # below the registry, a group asked to pack it anyway says what is missing
    configs = [_config(algo, seed) for seed in SEEDS]
    with pytest.raises(ConfigError, match="has no packed form"):
        PackedSeeds(
            configs,
            2,
            2,
            [_contexts(s) for s in SEEDS],
            torch.device("cpu"),
            ALGOS[configs[0].algo].context,
        )


def test_packed_seeds_must_differ():
    configs = [_config("sac", 1), _config("sac", 1)]
    with pytest.raises(ConfigError, match="must differ"):
        PackedSeeds(
            configs, 2, 2, [_contexts(1)] * 2, torch.device("cpu"), ALGOS[configs[0].algo].context
        )


def test_stacked_modules_keep_their_names_and_slice_back():
    torch.manual_seed(0)
    nets = [
        torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.ReLU(), torch.nn.Linear(4, 2))
        for _ in "ab"
    ]
    packed = stack_modules(nets)
    assert set(packed.state_dict()) == set(nets[0].state_dict())
    x = torch.randn(2, 5, 3)
    torch.testing.assert_close(packed(x)[1], nets[1](x[1]))
    sliced = seed_slice(packed.state_dict(), 1)
    for name, value in nets[1].state_dict().items():
        assert torch.equal(sliced[name], value)
    restacked = stack_states([net.state_dict() for net in nets])
    for name, value in packed.state_dict().items():
        assert torch.equal(restacked[name], value)


# --- packed runs: escp.train(..., seeds=...) and `escp train --seeds` ---

RUN = {
    **{k: v for k, v in SMALL.items() if k != "objective.dynamics_hidden"},
    "sac.batch_size": 16,
    "random_steps": 100,
    "learning_starts": 100,
    "checkpoint_every": 150,
    "eval_envs": 2,
    "final_eval_envs": 2,
}


def _run_config(total_steps=300, **changes):
    return preset("quick", "gridworld", total_steps=total_steps, **{**RUN, **changes})


def _learner_state(run_dir):
    return files.load_checkpoint(run_dir)["learner"]


def test_a_packed_run_writes_each_seed_as_the_single_run_of_that_seed(tmp_path):
    config = _run_config()
    packed = escp.train(config, tmp_path / "packed", seeds=(4, 5), progress=False)
    assert set(packed) == {4, 5}
    for seed in (4, 5):
        seed_dir = tmp_path / "packed" / f"seed-{seed}"
        assert stored.read_config(seed_dir) == replace(config, seed=seed)
        assert json.loads((seed_dir / "status.json").read_text())["state"] == "finished"
        single = escp.train(replace(config, seed=seed), tmp_path / f"single-{seed}", progress=False)
        saved_packed, saved_single = (
            files.load_checkpoint(seed_dir),
            files.load_checkpoint(tmp_path / f"single-{seed}"),
        )
        assert saved_packed["step"] == saved_single["step"] == 300
        # the same data: collection and replay sampling are the seed's own streams
        assert torch.equal(saved_packed["replay"]["task_id"], saved_single["replay"]["task_id"])
        _assert_states_close(saved_packed["learner"], saved_single["learner"])
        stationary = packed[seed]["stationary"]["return_mean"]
        assert stationary == pytest.approx(single["stationary"]["return_mean"], rel=1e-3, abs=1e-2)


def test_a_packed_run_resumes_exactly_and_a_seed_resumes_alone(tmp_path):
    escp.train(_run_config(600), tmp_path / "whole", seeds=(0, 1), progress=False)
    escp.train(_run_config(300), tmp_path / "split", seeds=(0, 1), progress=False)
    escp.train(_run_config(600), tmp_path / "split", seeds=(0, 1), resume=True, progress=False)
    for seed in (0, 1):
        whole = _learner_state(tmp_path / "whole" / f"seed-{seed}")
        split = _learner_state(tmp_path / "split" / f"seed-{seed}")
        for key, value in whole["actor"].items():
            torch.testing.assert_close(split["actor"][key], value, rtol=0, atol=0)
        torch.testing.assert_close(split["zbar"], whole["zbar"], rtol=0, atol=0)
    # a packed seed's folder is a single run's: it goes on alone
    alone = tmp_path / "split" / "seed-1"
    escp.train(replace(_run_config(750), seed=1), alone, resume=True, progress=False)
    assert files.load_checkpoint(alone)["step"] == 750


def test_packed_seeds_at_different_steps_are_refused_together(tmp_path):
    escp.train(_run_config(300), tmp_path / "run", seeds=(0, 1), progress=False)
    escp.train(
        replace(_run_config(450), seed=1), tmp_path / "run" / "seed-1", resume=True, progress=False
    )
    with pytest.raises(files.RunError, match="resume each seed alone"):
        escp.train(_run_config(600), tmp_path / "run", seeds=(0, 1), resume=True, progress=False)


@pytest.mark.parametrize("algo", ["pearl", "promp", "osi", "dm"])
def test_an_entry_that_cannot_be_packed_is_refused_before_anything_is_written(tmp_path, algo):
    config = preset("quick", "gridworld", algo=algo, total_steps=300)
    with pytest.raises(ConfigError, match=f"--algo {algo} cannot be packed") as refused:
        escp.train(config, tmp_path / "run", seeds=(0, 1), progress=False)
    assert not (tmp_path / "run").exists()
    if algo in ("osi", "dm"):  # the paper's form: one seed's GRU state over each episode
        assert "--encoder.full-history False, ESCP's window, packs" in str(refused.value)


def test_cli_trains_packed_seeds_and_resumes_them_together(tmp_path, capsys):
    out = tmp_path / "cli"
    flags = ["--suite", "gridworld", "--preset", "quick", "--total-steps", "300"]
    flags += [
        f"--{k.replace('_', '-')}={' '.join(map(str, v)) if isinstance(v, tuple) else v}"
        for k, v in RUN.items()
        if k not in ("sac.actor_hidden", "sac.critic_hidden")
    ]
    assert main(["train", *flags, "--seeds", "2", "3", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "seed 2:" in printed and str(out / "seed-3") in printed
    assert main(["train", "--resume", str(out), "--total-steps", "450"]) == 0
    for seed in (2, 3):
        assert files.load_checkpoint(out / f"seed-{seed}")["step"] == 450
    assert (
        main(["train", *flags, "--seed", "1", "--seeds", "2", "3", "--out", str(tmp_path / "x")])
        == 2
    )
    assert "drop --seed" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_packed_seeds_out_of_phase_checkpoint_after_one_episode_overdue(tmp_path):
    """Seeds whose episodes end at different steps may never start one together: they
    checkpoint where they are once an episode's length overdue (a single run always waits)."""
    from escp.algos import make_trainer
    from escp.envs.suites import get_suite

    length = get_suite("gridworld").episode_steps
    packed = make_trainer(_run_config(), tmp_path / "p", progress=False, seeds=(0, 1))
    single = make_trainer(_run_config(), tmp_path / "s", progress=False)
    for trainer in (packed, single):
        trainer.train_step()  # every seat is inside its first episode now
        assert not trainer.ready_to_checkpoint(0)
    assert packed.ready_to_checkpoint(length)
    assert not single.ready_to_checkpoint(10 * length)
    packed.seats[1].collector.obs = None  # the other one at an episode start too
    packed.seats[0].collector.obs = None
    assert packed.ready_to_checkpoint(0)
