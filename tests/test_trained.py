"""`escp export`: a run's policy alone, acting exactly as `escp.load` does."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from own_settings import its_own

import escp
from escp.algos.presets import preset
from escp.cli import main
from escp.envs import get_suite

TINY = {
    "total_steps": 300,
    "random_steps": 100,
    "learning_starts": 100,
    "checkpoint_every": 0,
    "final_eval_envs": 1,
    "encoder.history": 4,
    "encoder.pre_hidden": 16,
    "encoder.gru_hidden": 16,
    "sac.actor_hidden": (16,),
    "sac.critic_hidden": (16,),
    "sac.batch_size": 16,
}


def _run(tmp_path, algo):
    run = tmp_path / f"{algo}-run"
    escp.train(preset("quick", "gridworld", algo=algo, **its_own(algo, TINY)), run, progress=False)
    return run


def _rollout(agent, steps=60):
    env = get_suite("gridworld").make("test", changing=True, period=20, seed=3)
    obs, info = env.reset(seed=3)
    agent.reset()
    actions, latents = [], []
    for _ in range(steps):
        actions.append(agent.act(obs, context=info["context"]))
        latents.append(None if agent.latent is None else np.array(agent.latent))
        obs, _, terminated, truncated, info = env.step(actions[-1])
        if terminated or truncated:
            break
    return np.array(actions), latents


@pytest.mark.parametrize("algo", ["escp", "sac-rnn", "pearl", "oracle"])
def test_an_exported_policy_acts_exactly_as_the_loaded_run(tmp_path, algo):
    run = _run(tmp_path, algo)
    out = tmp_path / "policy.pt"
    escp.export_policy(run, out)
    actions, latents = _rollout(escp.load(run))
    exported_actions, exported_latents = _rollout(escp.load_policy(out))
    np.testing.assert_array_equal(exported_actions, actions)
    for a, b in zip(latents, exported_latents, strict=True):
        np.testing.assert_array_equal(a, b)
    record = torch.load(out, weights_only=True)  # plain tensors and containers only
    assert "replay" not in str(record.keys()) and "opt" not in str(record)
    # the checkpoint also holds the critics, their targets and the optimizers' moments (its
    # replay only the rows written: 300 here)
    assert out.stat().st_size < (run / "checkpoint.pt").stat().st_size / 2


def test_export_from_the_command_line_refuses_to_overwrite(tmp_path, capsys):
    run = _run(tmp_path, "escp")
    out = tmp_path / "policy.pt"
    assert main(["export", str(run), "--out", str(out)]) == 0
    assert "written:" in capsys.readouterr().out
    before = out.read_bytes()
    assert main(["export", str(run), "--out", str(out)]) == 2
    assert "exists" in capsys.readouterr().err
    assert out.read_bytes() == before
    assert main(["export", str(run), "--out", str(tmp_path / "no" / "p.pt")]) == 2
    assert main(["export", str(tmp_path / "nothing"), "--out", str(tmp_path / "p.pt")]) == 2
    assert not (tmp_path / "p.pt").exists()


def test_load_policy_refuses_a_file_that_is_not_an_exported_policy(tmp_path):
    run = _run(tmp_path, "sac")
    with pytest.raises(escp.ConfigError, match="not a policy written by escp export"):
        escp.load_policy(run / "checkpoint.pt")
    (tmp_path / "junk.pt").write_bytes(b"not torch")
    with pytest.raises(escp.ConfigError, match="not a policy written by escp export"):
        escp.load_policy(tmp_path / "junk.pt")
    torch.save({"format": Path("code")}, tmp_path / "pickled.pt")  # an object, not tensors
    with pytest.raises(escp.ConfigError) as refused:
        escp.load_policy(tmp_path / "pickled.pt")
    assert "could run code on loading" in str(refused.value)
    assert len(str(refused.value).splitlines()) == 1  # one line, not torch's nine


def test_loading_what_is_not_a_run_folder_says_what_it_is(tmp_path):
    (tmp_path / "policy.pt").write_bytes(b"not a run")
    with pytest.raises(escp.ConfigError, match=r"a file: an exported policy .* escp.load_policy"):
        escp.load(tmp_path / "policy.pt")
    for name in ("seed-0", "seed-1"):
        (tmp_path / "packed" / name).mkdir(parents=True)
        (tmp_path / "packed" / name / "config.json").write_text("{}")
    with pytest.raises(escp.ConfigError, match=r"holds runs: name one of them \(seed-0, seed-1\)"):
        escp.load(tmp_path / "packed")
    with pytest.raises(escp.ConfigError, match=r"missing does not exist: give a run folder"):
        escp.load(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(escp.ConfigError, match=r"is not an escp run \(no config.json\)$"):
        escp.load(tmp_path / "empty")


def test_eval_of_an_exported_policy_gives_the_runs_results_and_writes_only_to_out(tmp_path, capsys):
    run = _run(tmp_path, "escp")
    policy = tmp_path / "record" / "policy.pt"  # a study's record: the policy, no checkpoint
    policy.parent.mkdir()
    escp.export_policy(run, policy)
    assert main(["eval", str(run), "--envs", "2", "--period", "20"]) == 0
    from_run = json.loads((run / "eval.json").read_text())
    out = tmp_path / "again.json"
    assert main(["eval", str(policy), "--envs", "2", "--period", "20", "--out", str(out)]) == 0
    from_policy = json.loads(out.read_text())
    assert from_policy["results"] == from_run["results"]
    assert from_policy["step"] == from_run["step"] and from_policy["policy"] == str(policy)
    assert sorted(p.name for p in policy.parent.iterdir()) == ["policy.pt"]  # nothing beside it

    other = tmp_path / "seed-5.json"
    assert main(["eval", str(policy), "--envs", "2", "--seed", "5", "--out", str(other)]) == 0
    assert json.loads(other.read_text())["seed"] == 5
    assert json.loads(other.read_text())["results"] != from_run["results"]  # other tasks
    capsys.readouterr()

    before = (run / "eval.json").read_bytes()
    assert main(["eval", str(run), "--seed", "5"]) == 2  # eval.json keeps the run's seed
    assert "needs --out" in capsys.readouterr().err
    assert main(["eval", str(policy), "--out", str(out)]) == 2  # nothing is overwritten
    assert "exists" in capsys.readouterr().err
    assert main(["eval", str(policy), "--seed", "-1"]) == 2
    assert (run / "eval.json").read_bytes() == before
    assert json.loads(out.read_text()) == from_policy


def test_a_record_without_its_checkpoint_points_at_its_policy(tmp_path, capsys):
    run = _run(tmp_path, "sac")
    escp.export_policy(run, run / "policy.pt")
    (run / "checkpoint.pt").unlink()
    assert main(["eval", str(run), "--envs", "1"]) == 2
    assert f"escp eval {run / 'policy.pt'}" in capsys.readouterr().err
