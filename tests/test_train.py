"""Runs: CLI, checkpoints, exact resume, loading, and bad input; tiny networks and budgets."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from own_settings import its_own

import escp
from escp.algos import ALGOS
from escp.algos.presets import preset
from escp.cli import main
from escp.learner.sac import TrainingDiverged
from escp.objectives import ESCP_LOSSES
from escp.records import files
from escp.runs import stored

TINY = {
    "encoder.pre_hidden": 16,
    "encoder.gru_hidden": 16,
    "encoder.history": 4,
    "sac.actor_hidden": (16,),
    "sac.critic_hidden": (16,),
    "sac.batch_size": 16,
    "random_steps": 200,
    "learning_starts": 200,
    "checkpoint_every": 300,
    "eval_envs": 2,
    "objective.min_transitions": 0,
}


def tiny(total_steps=600, **overrides):
    algo = overrides.get("algo", "escp")
    settings = {**its_own(algo, TINY), **overrides}
    return preset("quick", "gridworld", total_steps=total_steps, **settings)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """One finished tiny run and its results, for the tests that read a run (each copies it
    before changing anything)."""
    run = tmp_path_factory.mktemp("trained") / "run"
    return run, escp.train(tiny(), run, progress=False)


def _copy(trained, tmp_path) -> Path:
    run = tmp_path / "run"
    shutil.copytree(trained[0], run)
    return run


def test_a_run_writes_its_folder(trained):
    run, results = trained
    assert {p.name for p in run.iterdir()} >= {
        "config.json",
        "metrics.csv",
        "tb",
        "eval.json",
        "checkpoint.pt",
        "status.json",
    }
    assert stored.read_config(run) == tiny()
    assert json.loads((run / "status.json").read_text())["state"] == "finished"
    summary = json.loads((run / "eval.json").read_text())
    assert set(summary["results"]) == {"stationary", "changing", "ood_changing"}
    assert summary["results"] == json.loads(json.dumps(results))
    changing = results["changing"]
    assert changing["episodes"] == 16 and changing["changes"] == 16 * 2
    assert 0 <= changing["action_diff"]["all"]["after_change"] <= 4  # (6 + 6) / 3 at worst
    assert len(changing["action_diff"]["all"]["curve"]) == 300
    assert len(changing["action_diff"]["all"]["adaptation_curve"]) == 100
    assert "train/critic_loss" in (run / "metrics.csv").read_text()


@pytest.mark.parametrize("algo", [n for n, spec in ALGOS.items() if not spec.on_policy])
def test_resume_reaches_the_same_result_as_an_uninterrupted_run(tmp_path, algo):
    # updates from step 100, so that both halves of the split run train; split at the end of
    # the first episode; the final evaluation on one env (it does not touch the weights)
    early = {"algo": algo, "random_steps": 100, "learning_starts": 100, "final_eval_envs": 1}
    escp.train(tiny(total_steps=600, **early), tmp_path / "whole", progress=False)
    escp.train(tiny(total_steps=300, **early), tmp_path / "split", progress=False)
    escp.train(tiny(total_steps=600, **early), tmp_path / "split", resume=True, progress=False)
    whole = files.load_checkpoint(tmp_path / "whole")
    split = files.load_checkpoint(tmp_path / "split")
    assert split["step"] == whole["step"] == 600
    names = [n for n in ("encoder", "objective", "actor", "critic") if n in whole["learner"]]
    for name in names:  # the objective's own state too (dm's model, curl's key encoder)
        for key, value in whole["learner"][name].items():
            torch.testing.assert_close(split["learner"][name][key], value, rtol=0, atol=0)
    assert ("encoder" in names) == (algo not in ("sac", "oracle"))  # the bounds have none
    if "zbar" in whole["learner"]:
        torch.testing.assert_close(split["learner"]["zbar"], whole["learner"]["zbar"])


def test_checkpoint_round_trip_gives_identical_actions(trained):
    first, second = escp.load(trained[0]), escp.load(trained[0])
    env = escp.envs.make("gridworld", split="test", changing=True, period=20)
    obs, _ = env.reset(seed=3)
    first.reset()
    second.reset()
    for _ in range(60):
        action = first.act(obs)
        np.testing.assert_array_equal(action, second.act(obs))
        assert first.latent.shape == (2,)
        obs, *_ = env.step(action)


def test_out_folder_that_is_not_a_run_is_refused(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(files.RunError, match="not an empty folder or an escp run"):
        escp.train(tiny(), tmp_path, progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]


def test_resume_with_a_conflicting_configuration_shows_the_difference(trained, tmp_path):
    run = _copy(trained, tmp_path)
    before = (run / "checkpoint.pt").read_bytes()
    with pytest.raises(files.RunError, match=r"sac.gamma: 0.5 -> 0.9"):
        escp.train(tiny(**{"sac.gamma": 0.9}), run, resume=True, progress=False)
    assert (run / "checkpoint.pt").read_bytes() == before


def test_corrupt_or_foreign_checkpoints_give_an_error(trained, tmp_path):
    path = _copy(trained, tmp_path) / "checkpoint.pt"
    path.write_bytes(b"not a checkpoint")
    with pytest.raises(files.RunError, match="not a readable escp checkpoint"):
        escp.load(tmp_path / "run")
    torch.save({"weights": torch.zeros(3)}, path)
    with pytest.raises(files.RunError, match="not an escp checkpoint"):
        escp.load(tmp_path / "run")
    torch.save({"format": 1, "evil": np.random.default_rng()}, path)  # needs a real unpickler
    with pytest.raises(files.RunError, match="not a readable escp checkpoint"):
        escp.load(tmp_path / "run")


def test_a_non_finite_loss_stops_the_run_and_keeps_the_last_checkpoint(tmp_path, monkeypatch):
    real, calls = ESCP_LOSSES["paper"], {"n": 0}

    def poisoned(*args, **kwargs):
        loss, stats = real(*args, **kwargs)
        calls["n"] += 1
        return (loss * float("nan") if calls["n"] > 250 else loss), stats

    monkeypatch.setitem(ESCP_LOSSES, "paper", poisoned)
    with pytest.raises(TrainingDiverged, match="non-finite"):
        escp.train(tiny(), tmp_path / "run", progress=False)
    status = json.loads((tmp_path / "run" / "status.json").read_text())
    assert status["state"] == "failed" and "non-finite" in status["error"]
    assert files.load_checkpoint(tmp_path / "run")["step"] == 300  # the last good one


def test_invalid_settings_name_the_field_before_anything_is_written(tmp_path):
    with pytest.raises(escp.ConfigError, match="sac.gamma must be in"):
        tiny(**{"sac.gamma": 1.5})
    with pytest.raises(escp.ConfigError, match="unknown setting 'sac.gama'"):
        tiny(**{"sac.gama": 0.9})
    assert tiny(sac={"gamma": 0.9, "batch_size": 32}).sac.batch_size == 32  # a section's dict
    with pytest.raises(escp.ConfigError, match="unknown setting 'sac.gama'"):
        tiny(sac={"gama": 0.9})
    with pytest.raises(escp.ConfigError, match="unknown algo 'dqn'"):
        tiny(algo="dqn")
    assert (
        main(["train", "--suite", "gridworld", "--out", str(tmp_path / "x"), "--sac.gamma", "1.5"])
        == 2
    )
    assert not (tmp_path / "x").exists()


def test_cli_train_resume_and_eval(tmp_path, capsys):
    out = str(tmp_path / "run")
    flags = [f"--{k}" if "." in k else f"--{k.replace('_', '-')}" for k in TINY]
    values = [" ".join(map(str, v)) if isinstance(v, tuple) else str(v) for v in TINY.values()]
    settings = [item for pair in zip(flags, values, strict=True) for item in pair]
    settings = [s for item in settings for s in item.split(" ")]
    args = [
        "train",
        "--suite",
        "gridworld",
        "--algo",
        "escp",
        "--seed",
        "1",
        "--preset",
        "quick",
        "--total-steps",
        "300",
        "--final-eval-envs",  # what this test reads is printed for one env as for all
        "1",
        "--out",
        out,
        *settings,
    ]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "ood_changing" in printed and f"run folder: {out}" in printed
    assert main(["train", "--resume", out, "--total-steps", "600"]) == 0
    assert files.load_checkpoint(out)["step"] == 600
    assert main(["eval", out, "--envs", "2"]) == 0
    assert "stationary" in capsys.readouterr().out
    # the re-evaluation keeps the finished run's training time, every process summed
    wall = json.loads((Path(out) / "eval.json").read_text())["wall_seconds"]
    assert abs(wall - json.loads((Path(out) / "status.json").read_text())["wall_seconds"]) < 1.0
    files.write_status(out, "interrupted", 600, signal="SIGTERM")  # as a stopped run leaves it
    assert files.finished_training_seconds(out) is None
    assert main(["eval", out, "--envs", "2"]) == 0
    assert "wall_seconds" not in json.loads((Path(out) / "eval.json").read_text())
    assert main(["train", "--suite", "gridworld", "--out", out]) == 2  # already a run


def test_resumed_metrics_drop_rows_logged_after_the_checkpoint(tmp_path):
    logger = files.MetricsLogger(tmp_path, tensorboard=False)
    logger.log(300, {"train/episode_return": 1.0})
    logger.log(600, {"train/episode_return": 2.0})  # after the checkpoint at 300, then killed
    logger.close()
    logger = files.MetricsLogger(tmp_path, tensorboard=False, resume_step=300)
    logger.log(600, {"train/episode_return": 3.0})
    logger.close()
    rows = (tmp_path / "metrics.csv").read_text().splitlines()
    assert [row.split(",")[0] for row in rows] == ["step", "300", "600"]
    assert rows[-1].endswith(",3")


def test_training_seconds_sums_the_clock_of_every_process_of_a_resumed_run(tmp_path):
    (tmp_path / "metrics.csv").write_text(  # as versions before the clock went on wrote it
        "step,time,key,value\n"
        "1000,10.0,train/episode_return,1\n"
        "2000,25.5,train/episode_return,2\n"  # the first process, stopped at its checkpoint
        "3000,4.0,train/episode_return,3\n"  # the resumed one: its clock began at 0
        "4000,30.0,train/episode_return,4\n"
        "4000,30.0,eval/changing/return_mean,5\n"
        "40"  # a row cut short by a kill
    )
    assert files.training_seconds(tmp_path) == 55.5
    assert files.training_seconds(tmp_path / "none") is None


def test_a_resumed_run_reports_the_training_time_of_all_its_processes(tmp_path):
    run = tmp_path / "run"
    escp.train(tiny(total_steps=600, final_eval_envs=1), run, progress=False)
    first = json.loads((run / "status.json").read_text())["wall_seconds"]
    escp.train(tiny(total_steps=1200, final_eval_envs=1), run, resume=True, progress=False)
    status = json.loads((run / "status.json").read_text())
    rows = [line.split(",") for line in (run / "metrics.csv").read_text().splitlines()[1:]]
    seconds = [float(time) for _, time, *_ in rows]
    assert seconds == sorted(seconds)  # the clock goes on from the first process's last row
    assert min(float(time) for step, time, *_ in rows if int(step) > 600) >= first - 1.0
    assert status["wall_seconds"] > first and status["wall_seconds"] >= seconds[-1] - 1.0
    assert json.loads((run / "eval.json").read_text())["wall_seconds"] == status["wall_seconds"]
    assert abs(status["wall_seconds"] - files.training_seconds(run)) < 1.0


def test_evaluation_survives_episodes_shorter_than_the_history():
    from escp.evaluation.metrics import latent_separation

    latents = np.zeros((3, 10, 2))
    active = np.zeros((3, 10), dtype=bool)
    active[:, :5] = True
    assert latent_separation(latents, active, skip=16) == {
        "latent_between": 0.0,
        "latent_within": 0.0,
    }


def test_help_settings_lists_the_flags_the_parser_takes(tmp_path, capsys):
    assert (
        main(["train", "--suite", "gridworld", "--out", str(tmp_path / "x"), "--help-settings"])
        == 0
    )
    out = capsys.readouterr().out
    assert "--sac.autotune-alpha" in out and "--sac.no-autotune-alpha" not in out
    assert not (tmp_path / "x").exists()


def test_a_non_finite_action_while_collecting_ends_in_the_diverged_error(tmp_path, monkeypatch):
    from escp.learner.agent import Agent

    real_act = Agent.act

    def poisoned(self, obs, deterministic=True, context=None):
        return real_act(self, obs, deterministic, context) * float("nan")

    monkeypatch.setattr(Agent, "act", poisoned)
    with pytest.raises(TrainingDiverged, match="non-finite action"):
        escp.train(tiny(), tmp_path / "run", progress=False)
    assert json.loads((tmp_path / "run" / "status.json").read_text())["state"] == "failed"


def test_train_tasks_sets_the_number_of_training_tasks_and_is_checked_before_writing(tmp_path):
    from escp.algos import make_trainer

    trainer = make_trainer(tiny(train_tasks=25), tmp_path / "all", progress=False)
    assert trainer.seats[0].env.num_tasks == 25 and trainer.learner.context.zbar.shape == (25, 2)
    with pytest.raises(escp.ConfigError, match="only 25 distinct winds, 26 requested"):
        escp.train(tiny(train_tasks=26), tmp_path / "too-many", progress=False)
    assert not (tmp_path / "too-many").exists()


def test_the_provenance_records_the_cpu_and_the_variables_that_choose_its_kernels(monkeypatch):
    from escp.records.provenance import provenance

    # set here so that the test means the same where the machine sets either
    monkeypatch.setenv("MKL_ENABLE_INSTRUCTIONS", "SSE4_2")
    monkeypatch.delenv("LD_PRELOAD", raising=False)
    cpu = provenance()["cpu"]
    assert cpu["model"] and cpu["torch_capability"] == torch.backends.cpu.get_cpu_capability()
    assert cpu["environment"]["MKL_ENABLE_INSTRUCTIONS"] == "SSE4_2"
    assert "LD_PRELOAD" not in cpu["environment"]
    json.dumps(cpu)  # config.json holds it


def test_config_and_eval_json_record_what_produced_them_and_each_resume(tmp_path, capsys):
    from escp.records.provenance import source_commit

    run = tmp_path / "run"
    config = tiny(total_steps=300, final_eval_envs=1)
    escp.train(config, run, progress=False)
    written = json.loads((run / "config.json").read_text())
    first = written["provenance"]
    assert first["versions"]["torch"] == torch.__version__
    assert set(first["versions"]) == {"escp", "torch", "gymnasium", "mujoco", "numpy"}
    assert first["source"] == source_commit()  # this checkout's commit, or None if installed
    assert first["cpu"]["torch_capability"] == torch.backends.cpu.get_cpu_capability()
    assert "resumed" not in written
    assert (
        json.loads((run / "eval.json").read_text())["provenance"]["versions"] == first["versions"]
    )

    longer = escp.core.config.replace(config, total_steps=400)
    capsys.readouterr()
    escp.train(config, run, resume=True, progress=False)  # finished: evaluated again, said
    assert "had finished at step 300: nothing to train" in capsys.readouterr().err
    escp.train(longer, run, resume=True, progress=False)
    assert "had finished" not in capsys.readouterr().err
    written = json.loads((run / "config.json").read_text())
    assert written["provenance"] == first and len(written["resumed"]) == 2  # one a re-evaluation
    assert stored.read_config(run) == longer


def test_every_command_runs_at_one_torch_thread_and_version_is_printed(capsys):
    from escp.records.provenance import version

    torch.set_num_threads(2)
    try:
        assert main(["envs"]) == 0
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(1)
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip().endswith(f"escp {version()}")


def test_help_settings_needs_no_out_and_shows_only_what_the_algorithm_reads(capsys):
    assert main(["train", "--suite", "gridworld", "--help-settings"]) == 0
    out = capsys.readouterr().out
    assert "--sac.batch-size 256" in out and "--encoder.history 8" in out  # the grid preset
    assert "windows per update" in out  # each setting's doc
    assert main(["train", "--suite", "gridworld", "--algo", "sac", "--help-settings"]) == 0
    out = capsys.readouterr().out
    assert "--sac.batch-size" in out and "--encoder.history" not in out


def test_a_run_can_be_run_again_from_its_config_json_with_flags_on_top(tmp_path, capsys):
    first = tmp_path / "first"
    escp.train(tiny(total_steps=300, final_eval_envs=1), first, progress=False)
    again = tmp_path / "again"
    argv = ["train", "--config", str(first / "config.json"), "--out", str(again), "--seed", "5"]
    assert main(argv) == 0
    assert stored.read_config(again) == escp.core.config.replace(
        tiny(total_steps=300, final_eval_envs=1), seed=5
    )
    capsys.readouterr()
    for argv, message in (
        (["train", "--config", str(first / "config.json")], "needs --out"),
        (
            ["train", "--config", str(first / "config.json"), "--algo", "sac", "--out", "y"],
            "the run's algo is 'escp', not 'sac'",
        ),
        (["train", "--config", str(first), "--out", str(tmp_path / "z")], "is not a file"),
        (
            ["train", "--resume", str(first), "--config", str(first / "config.json")],
            "drop --config",
        ),
    ):
        assert main(argv) == 2
        assert message in capsys.readouterr().err
    assert not (tmp_path / "z").exists() and not (tmp_path / "y").exists()


def test_tensorboard_gets_every_evaluation_the_final_one_included_and_the_hparams(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run = tmp_path / "run"
    escp.train(tiny(total_steps=400, eval_every=200, final_eval_envs=1), run, progress=False)
    events = EventAccumulator(str(run / "tb"))
    events.Reload()
    steps = [event.step for event in events.Scalars("eval/changing/return_mean")]
    assert steps == [200, 400]  # the periodic one and the final one
    assert "hparam/eval/changing/return_mean" in events.Tags()["scalars"]
    plugins = events.PluginTagToContent("hparams")
    assert plugins  # the settings as hparams (TensorBoard's HPARAMS tab)


def test_track_wandb_logs_every_scalar_offline_and_a_resume_continues_its_run(
    tmp_path, monkeypatch
):
    pytest.importorskip("wandb")
    monkeypatch.setenv("WANDB_MODE", "offline")  # no network: the run is kept on disk
    monkeypatch.setenv("WANDB_SILENT", "true")
    run = tmp_path / "run"
    config = tiny(total_steps=300, track="wandb", track_project="escp-test", final_eval_envs=1)
    escp.train(config, run, progress=False)
    run_id = (run / "wandb-id").read_text().strip()
    (record,) = run.glob(f"wandb/offline-run-*-{run_id}/run-{run_id}.wandb")
    logged = record.read_bytes()
    for name in (b"eval/changing/return_mean", b"train/critic_loss", b"train/episode_return"):
        assert name in logged
    escp.train(escp.core.config.replace(config, total_steps=400), run, resume=True, progress=False)
    assert (run / "wandb-id").read_text().strip() == run_id  # the same W&B run, continued
    assert len(list(run.glob(f"wandb/offline-run-*-{run_id}"))) == 2


def test_track_wandb_without_the_package_is_refused_before_anything_is_written(
    tmp_path, monkeypatch
):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "wandb" else real(name, *a)
    )
    with pytest.raises(escp.ConfigError, match="pip install"):
        escp.train(tiny(track="wandb"), tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()


def test_a_budget_that_ends_before_the_first_update_is_said(tmp_path, capsys):
    quick = {"learning_starts": 300, "final_eval_envs": 1}
    escp.train(tiny(total_steps=300, **quick), tmp_path / "run", progress=False)
    err = capsys.readouterr().err
    assert "learning_starts 300 >= total_steps 300: this run makes no gradient update" in err
    escp.train(tiny(total_steps=400, **quick), tmp_path / "run2", progress=False)
    assert "no gradient update" not in capsys.readouterr().err
