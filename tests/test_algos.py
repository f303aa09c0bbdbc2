"""The bounds as registry entries: `sac` sees the state alone, `oracle` the true context."""

import numpy as np
import pytest
import torch

import escp
from escp.algos import ALGOS, make_learner
from escp.algos.presets import preset
from escp.core.config import replace
from escp.envs import get_suite
from escp.evaluation.rollout import rollout

SMALL = {"sac.actor_hidden": (16,), "sac.critic_hidden": (16,), "sac.batch_size": 16}


def _learner(algo):
    config = preset("quick", "gridworld", algo=algo, **SMALL)
    contexts = get_suite("gridworld").tasks("train") / 2
    return make_learner(config, 2, 2, contexts, torch.device("cpu")), contexts


def test_registry_holds_escp_and_its_two_bounds():
    assert {"escp", "sac", "oracle"} <= set(ALGOS)


def test_sac_acts_on_the_state_alone():
    learner, _ = _learner("sac")
    assert learner.actor.net[0].in_features == 2  # obs only
    assert learner.critic.q1[0].in_features == 2 + 2  # obs + action
    agent = learner.agent(2, -np.ones(2), np.ones(2))
    obs = np.zeros((3, 2), dtype=np.float32)
    a = agent.act(obs, context=np.zeros((3, 2)))
    np.testing.assert_array_equal(a, agent.act(obs, context=np.ones((3, 2))))  # ignores it
    assert agent.latent.shape == (3, 0)


def test_oracle_acts_on_the_true_context_and_refuses_to_act_without_it():
    learner, contexts = _learner("oracle")
    agent = learner.agent(2, -np.ones(2), np.ones(2))
    obs = np.zeros(2, dtype=np.float32)
    agent.act(obs, context=contexts[0])
    np.testing.assert_array_equal(agent.latent, contexts[0].astype(np.float32))
    with pytest.raises(ValueError, match="true context"):
        agent.act(obs)


def test_oracle_critic_is_given_the_context_of_each_transitions_task():
    learner, contexts = _learner("oracle")
    batch_task = torch.tensor([0, 3, 5])
    fake = type("B", (), {"task_id": batch_task})
    ctx = learner.context.for_batch(fake, 0)
    torch.testing.assert_close(ctx.critic, torch.tensor(contexts[[0, 3, 5]], dtype=torch.float32))
    assert float(ctx.loss) == 0.0


def test_in_evaluation_the_oracle_learns_of_a_change_one_step_late():
    learner, _ = _learner("oracle")
    agent = learner.agent(2, -np.ones(2), np.ones(2))
    seen = []
    real_act = agent.act

    def act(obs, deterministic=True, context=None):
        seen.append(np.array(context))
        return real_act(obs, deterministic, context)

    agent.act = act
    make = lambda _i: escp.envs.make("gridworld", "test", changing=True, period=10)  # noqa: E731
    result = rollout(make, 1, agent, seed=0)
    given = np.stack(seen)[:, 0]  # [T, C] the context each action was chosen with
    in_force = result["contexts"][0]  # [T, C] the context that governed each step
    np.testing.assert_array_equal(given[1:], in_force[:-1])
    change = int(np.flatnonzero(result["changed"][0])[0])
    assert not np.array_equal(given[change], in_force[change])  # the change step is a surprise


@pytest.mark.parametrize("algo", ["sac", "oracle"])
def test_the_bounds_train_checkpoint_and_load(tmp_path, algo):
    config = preset(
        "quick", "gridworld", algo=algo, total_steps=400, learning_starts=200, threads=1, **SMALL
    )
    results = escp.train(config, tmp_path / "run", progress=False)
    assert results["changing"]["action_diff"]["all"]["steps"] == 16 * 300  # every test task
    agent = escp.load(tmp_path / "run")
    obs = np.zeros(2, dtype=np.float32)
    assert agent.act(obs, context=np.zeros(2)).shape == (2,)


def _as_stored_before_escp_dyn(config_data: dict, algo: str, weight: float) -> dict:
    """A config as versions before the `escp-dyn` entry wrote it."""
    objective = {k: v for k, v in config_data["objective"].items() if k != "authors_rbf_alpha"}
    objective.update(dynamics_weight=weight, diversity_weight=0.025)  # then the default
    return {**config_data, "algo": algo, "objective": objective}


def test_an_authors_variant_run_from_before_keeps_the_kernel_width_it_trained_with():
    from escp.algos import stored_config, upgrade_stored_config
    from escp.core.config_io import to_dict

    new = preset("paper", "gridworld", **{"objective.variant": "authors"})
    old = _as_stored_before_escp_dyn(to_dict(new), "escp", 0.0)
    objective = stored_config(old).objective
    assert (objective.authors_rbf_alpha, objective.diversity_weight) == (80.0, 0.025)
    assert upgrade_stored_config(to_dict(new)) == to_dict(new)  # today's: as it is


@pytest.mark.parametrize(("weight", "today"), [(10.0, "escp-dyn"), (0.0, "escp")])
def test_a_run_folder_of_escp_from_before_escp_dyn_loads_resumes_and_reports_by_todays_name(
    tmp_path, weight, today
):
    import json

    from escp.cli import main
    from escp.records import files
    from escp.report import method
    from escp.runs import stored

    config = preset("quick", "gridworld", algo=today, total_steps=200, threads=1, **SMALL)
    config = replace(config, learning_starts=100, random_steps=100, final_eval_envs=1)
    run = tmp_path / "run"
    escp.train(config, run, progress=False)
    written = json.loads((run / "config.json").read_text())
    written = {k: v for k, v in written.items() if k not in files.PROVENANCE_KEYS}  # settings
    old = _as_stored_before_escp_dyn(written, "escp", weight)
    (run / "config.json").write_text(json.dumps(old))
    state = torch.load(run / "checkpoint.pt", weights_only=True)
    state["config"] = old
    torch.save(state, run / "checkpoint.pt")

    loaded = stored.read_config(run)
    assert loaded.algo == today and method(loaded) == method(config)  # reported as today's
    assert loaded == config
    agent = escp.load(run)
    assert agent.act(np.zeros(2, dtype=np.float32)).shape == (2,)
    assert main(["train", "--resume", str(run), "--total-steps", "250"]) == 0
    assert main(["eval", str(run), "--envs", "1"]) == 0
    assert stored.read_config(run).algo == today


def _as_stored_before_target_latent(config_data: dict) -> dict:
    """A config as versions before `sac.target_latent` wrote it."""
    sac = {k: v for k, v in config_data["sac"].items() if k != "target_latent"}
    return {**config_data, "sac": sac}


@pytest.mark.parametrize(
    ("algo", "settings", "loaded_as"),
    [
        ("osi", {}, "reused"),
        ("dm", {}, "reused"),
        ("escp", {"sac.critic_context": "latent"}, "reused"),
        ("escp", {}, "next"),  # its critic read z_bar: nothing read the setting
    ],
)
def test_a_config_from_before_target_latent_loads_as_what_its_td_target_read(
    algo, settings, loaded_as
):
    from escp.algos import stored_config, upgrade_stored_config
    from escp.core.config_io import to_dict

    new = preset("paper", "gridworld", algo=algo, **settings)
    assert new.sac.target_latent == "next"  # today's default: the next window's latent
    old = _as_stored_before_target_latent(to_dict(new))
    assert stored_config(old).sac.target_latent == loaded_as
    assert upgrade_stored_config(to_dict(new)) == to_dict(new)  # today's: as it is


def test_an_osi_run_folder_from_before_target_latent_resumes_evaluates_and_reports_as_trained(
    tmp_path,
):
    from escp.cli import main
    from escp.report import method
    from escp.runs import stored

    run, config = _trained_as_stored_before(
        tmp_path, "osi", {"sac.target_latent": "reused"}, _as_stored_before_target_latent
    )

    loaded = stored.read_config(run)
    assert loaded == config and "--sac.target-latent reused" in method(loaded)
    assert main(["train", "--resume", str(run), "--total-steps", "250"]) == 0
    assert main(["eval", str(run), "--envs", "1"]) == 0
    assert stored.read_config(run).sac.target_latent == "reused"


def _as_stored_before_paper_baselines(config_data: dict) -> dict:
    """A config as versions before the paper's forms of osi and dm wrote it: every entry's
    sections in it (ESCP's loss, promp's), no `objective.osi_target`, `encoder.full_history`
    then sac-rnn's alone."""
    import dataclasses

    from escp.core.config import EscpLoss, PrompSettings

    objective = {**dataclasses.asdict(EscpLoss()), **config_data["objective"]}
    objective.pop("osi_target", None)
    encoder = {**config_data["encoder"], "full_history": True, "latent_dim": 2}
    promp = dataclasses.asdict(PrompSettings())
    return {**config_data, "objective": objective, "encoder": encoder, "promp": promp}


@pytest.mark.parametrize("algo", ["osi", "dm"])
def test_an_osi_or_dm_run_from_before_the_papers_forms_resumes_evaluates_and_reports_windowed(
    tmp_path, algo
):
    from escp.cli import main
    from escp.report import method
    from escp.runs import stored

    window = {"encoder.full_history": False}
    if algo == "osi":
        window["objective.osi_target"] = "context"
    run, config = _trained_as_stored_before(
        tmp_path, algo, window, _as_stored_before_paper_baselines
    )

    loaded = stored.read_config(run)
    assert loaded == config and "--encoder.full-history False" in method(loaded)
    assert ("--objective.osi-target context" in method(loaded)) == (algo == "osi")
    assert main(["train", "--resume", str(run), "--total-steps", "250"]) == 0
    assert main(["eval", str(run), "--envs", "1"]) == 0
    assert not stored.read_config(run).encoder.full_history
    assert escp.load(run).act(np.zeros(2, dtype=np.float32)).shape == (2,)


def _trained_as_stored_before(tmp_path, algo: str, settings: dict, as_stored) -> tuple:
    """A tiny run of `algo` whose config.json and checkpoint are rewritten by `as_stored`, as an
    earlier version wrote them: (the run's folder, the config it trained with)."""
    import json

    config = preset(
        "quick", "gridworld", algo=algo, total_steps=200, threads=1, **{**SMALL, **settings}
    )
    config = replace(config, learning_starts=100, random_steps=100, final_eval_envs=1)
    run = tmp_path / "run"
    escp.train(config, run, progress=False)
    (run / "config.json").write_text(
        json.dumps(as_stored(json.loads((run / "config.json").read_text())))
    )
    state = torch.load(run / "checkpoint.pt", weights_only=True)
    state["config"] = as_stored(state["config"])
    torch.save(state, run / "checkpoint.pt")
    return run, config


def test_each_entry_has_its_own_settings_type_and_a_doc_for_every_setting():
    from escp.core.config import Config, OffPolicyConfig, WindowEncoderConfig, setting_docs

    for name, spec in ALGOS.items():
        config = preset("quick", "gridworld", algo=name)
        assert type(config) is spec.settings and issubclass(spec.settings, Config)
        docs = setting_docs(spec.settings)
        assert set(docs) == set(spec.reads), name  # --help-settings explains each one
        assert issubclass(spec.settings, OffPolicyConfig) == (spec.context is not None)
        assert spec.window_encoder == issubclass(spec.settings, WindowEncoderConfig)
    # what only some read: the precision of a window encoder's products, ESCP's loss
    assert not hasattr(preset("quick", algo="sac"), "precision")
    assert not hasattr(preset("quick", algo="osi").encoder, "latent_dim")  # the context's size
    assert preset("quick", algo="osi").objective.ema == 0.995  # its builder's, now a setting
    assert not hasattr(preset("quick", algo="promp"), "sac")


def test_a_config_of_another_type_than_its_algorithms_is_refused_with_the_way_to_build_it(
    tmp_path,
):
    from escp.core.config import OffPolicyConfig

    with pytest.raises(escp.ConfigError, match=r"--algo escp's settings are a EscpConfig.*preset"):
        escp.train(OffPolicyConfig(algo="escp"), tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()
    assert ALGOS["osi"].config(seed=3) == preset("quick", algo="osi").__class__(seed=3)


def test_preset_values_name_settings_that_exist_and_reach_every_entry_with_the_section():
    from escp.core.config import EscpLoss, TransitionGRU, Values

    with pytest.raises(escp.ConfigError, match="unknown setting 'histroy'"):
        Values(TransitionGRU, histroy=8)
    # the grid world's H = 8 reaches every GRU over transitions, the loss weight ESCP's alone
    for algo in ("escp", "osi", "dm", "sac-rnn", "escp-dyn"):
        assert preset("paper", "gridworld", algo=algo).encoder.history == 8
    assert preset("paper", "gridworld", algo="escp-dyn").objective.variance_weight == 0.1
    assert preset("paper", "gridworld-diagonal").objective.variance_weight == 1.0
    assert Values(EscpLoss, jitter=0.5).apply(preset("quick", algo="sac")) == preset(
        "quick", algo="sac"
    )


def test_every_stored_config_of_the_docs_loads_as_its_entrys_type_with_the_values_it_stored():
    """The stored runs were written when every config held every entry's sections: each loads
    as its entry's type, each setting it has at the value stored (the others were unread)."""
    import json
    from pathlib import Path

    from escp.algos import upgrade_stored_config
    from escp.core.config_io import flatten, to_dict
    from escp.records.files import PROVENANCE_KEYS
    from escp.runs.stored import read_config_file

    docs = Path(__file__).resolve().parents[1] / "docs"
    paths = sorted(docs.rglob("config.json"))
    built_in = {"escp", "escp-dyn", "sac", "oracle", "osi", "dm", "sac-rnn", "escp-no-ce"}
    built_in |= {"escp-curl", "pearl", "promp"}
    assert {json.loads(p.read_text())["algo"] for p in paths} >= built_in  # each entry's
    for path in paths:
        stored = json.loads(path.read_text())
        stored = {k: v for k, v in stored.items() if k not in PROVENANCE_KEYS}
        config = read_config_file(path)
        assert type(config) is ALGOS[config.algo].settings
        upgraded = flatten(upgrade_stored_config(stored))
        for name, value in flatten(to_dict(config)).items():
            if name in upgraded:  # else a setting added since: its default, as it trained
                assert upgraded[name] == (list(value) if isinstance(value, tuple) else value)
