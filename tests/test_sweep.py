"""`escp sweep`: runs every (suite, algo, seed), skips finished runs, resumes killed ones and
records a failure without stopping the others."""

import fcntl
import functools
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
import torch

import escp
from escp.cli import main
from escp.records import files
from escp.runs import executors, stored

TINY = [
    "--preset", "quick", "--total-steps", "200", "--random-steps", "100",
    "--learning-starts", "100", "--checkpoint-every", "100", "--final-eval-envs", "1",
    "--sac.actor-hidden", "16", "--sac.critic-hidden", "16", "--sac.batch-size", "16",
]  # fmt: skip


def _sweep(out, *extra):
    base = ["sweep", "--suites", "gridworld", "--algos", "sac", "--seeds", "0", "1"]
    return main([*base, "--out", str(out), *TINY, *extra])


def _outcomes(out):
    return {r["name"]: r for r in json.loads((out / "sweep.json").read_text())["runs"]}


@pytest.fixture(scope="module")
def first_sweep(tmp_path_factory):
    """One sweep of two seeds from an empty folder; tests go on from copies of it."""
    out = tmp_path_factory.mktemp("first") / "sweep"
    assert _sweep(out) == 0
    return out


@pytest.fixture
def swept(first_sweep, tmp_path):
    """A copy of the first sweep's folder, for a test to go on from (a run's folder is not
    tied to its path: what a new machine copies back is one)."""
    return shutil.copytree(first_sweep, tmp_path / "sweep")


def test_a_sweep_runs_everything_then_skips_what_is_finished(swept, monkeypatch):
    out = swept
    first = _outcomes(out)
    assert {r["outcome"] for r in first.values()} == {"trained"}
    for name in ("gridworld-sac-0", "gridworld-sac-1"):
        assert stored.read_config(out / name).seed == int(name[-1])
        assert (out / name / "eval.json").is_file()
    stamp = (out / "gridworld-sac-0" / "checkpoint.pt").stat().st_mtime_ns
    given = []  # what the workers are given: nothing, every run being finished
    real = executors.run_local
    monkeypatch.setattr(
        executors, "run_local", lambda tasks, *a: given.extend(tasks) or real(tasks, *a)
    )
    assert _sweep(out) == 0
    assert given == []
    assert {r["outcome"] for r in _outcomes(out).values()} == {"skipped"}
    assert (out / "gridworld-sac-0" / "checkpoint.pt").stat().st_mtime_ns == stamp


def test_a_finished_runs_record_without_its_checkpoint_is_skipped_and_still_evaluates(swept):
    # what docs/study-halfcheetah/save_records.sh keeps of a run and a new machine copies back
    out = swept
    record = out / "gridworld-sac-0"
    assert main(["export", str(record), "--out", str(record / "policy.pt")]) == 0
    (record / "checkpoint.pt").unlink()
    shutil.rmtree(record / "tb")
    before = (record / "eval.json").read_bytes()
    assert _sweep(out) == 0
    assert _outcomes(out)["gridworld-sac-0"]["outcome"] == "skipped"
    assert (record / "eval.json").read_bytes() == before and not files.has_checkpoint(record)
    agent = escp.load_policy(record / "policy.pt")  # what the report's re-evaluation acts with
    assert agent.act(np.zeros((1, agent.obs_dim), dtype=np.float32)).shape == (1, 2)


def test_a_killed_run_resumes_and_a_longer_budget_extends_a_finished_one(swept):
    out = swept
    killed = out / "gridworld-sac-0"
    (killed / "eval.json").unlink()  # what a kill leaves: a checkpoint, no evaluation
    files.write_status(killed, "killed", 200)
    assert _sweep(out) == 0
    outcomes = _outcomes(out)
    assert outcomes["gridworld-sac-0"]["outcome"] == "resumed"
    assert outcomes["gridworld-sac-1"]["outcome"] == "skipped"
    assert _sweep(out, "--total-steps", "300") == 0
    assert {r["outcome"] for r in _outcomes(out).values()} == {"resumed"}
    assert files.load_checkpoint(killed)["step"] == 300


def test_packed_seeds_sweep_into_their_own_folders_as_unpacked_ones_do(tmp_path, first_sweep):
    packed, alone = tmp_path / "packed", first_sweep  # alone: read, not changed
    assert _sweep(packed, "--pack", "2", "--workers", "1") == 0
    assert {r["outcome"] for r in _outcomes(packed).values()} == {"trained"}
    for name in ("gridworld-sac-0", "gridworld-sac-1"):
        assert stored.read_config(packed / name).seed == int(name[-1])
        got, want = (files.load_checkpoint(d / name)["learner"]["actor"] for d in (packed, alone))
        for key, value in want.items():
            assert torch.allclose(got[key], value, rtol=1e-4, atol=1e-5), (name, key)
    # a pack whose seeds cannot go on together goes on seed by seed
    killed = packed / "gridworld-sac-1"
    (killed / "eval.json").unlink()
    files.write_status(killed, "killed", 200)
    assert _sweep(packed, "--pack", "2", "--total-steps", "300") == 0
    outcomes = _outcomes(packed)
    assert (
        outcomes["gridworld-sac-0"]["outcome"]
        == outcomes["gridworld-sac-1"]["outcome"]
        == "resumed"
    )


def test_pack_refuses_an_entry_that_cannot_be_packed_before_writing(tmp_path, capsys):
    out = tmp_path / "sweep"
    base = ["sweep", "--suites", "gridworld", "--algos", "sac", "pearl", "--seeds", "0", "1"]
    assert main([*base, "--out", str(out), "--pack", "2", "--preset", "quick"]) == 2
    assert "--algo pearl cannot be packed" in capsys.readouterr().err
    assert not out.exists()


def test_a_failing_run_is_recorded_and_the_others_finish(swept, capsys):
    out = swept
    broken = out / "gridworld-sac-1"
    (broken / "status.json").unlink()  # not finished, and its checkpoint is damaged
    (broken / "checkpoint.pt").write_bytes(b"not a checkpoint")
    (out / "gridworld-sac-0" / "status.json").unlink()  # this one just resumes
    assert _sweep(out) == 1
    outcomes = _outcomes(out)
    assert outcomes["gridworld-sac-1"]["outcome"] == "failed"
    assert "not a readable escp checkpoint" in outcomes["gridworld-sac-1"]["error"]
    assert outcomes["gridworld-sac-0"]["outcome"] == "resumed"
    assert "failed: gridworld-sac-1" in capsys.readouterr().out


def test_a_sweep_checks_every_configuration_before_it_writes_anything(tmp_path, capsys):
    out = tmp_path / "sweep"
    cases = {
        ("--algos", "sac", "dqn"): "unknown algo 'dqn'",
        ("--algos", "sac", "escp", "--encoder.history", "4"): "not a setting of --algo sac",
        ("--algos", "sac", "--executor", "slurm"): "unknown executor 'slurm'",
        ("--algos", "sac", "--executor", "ray"): "needs --address",
        ("--algos", "sac", "--workers", "0"): "--workers must be",
        ("--algos", "sac", "sac"): "--algos names sac more than once",
    }
    for args, message in cases.items():
        argv = ["sweep", "--suites", "gridworld", "--seeds", "0", "--out", str(out), *args]
        assert main(argv) == 2, args
        assert message in capsys.readouterr().err, args
        assert not out.exists()
    assert main(["sweep", "--suites", "gridworld", "--out", str(out)]) == 2
    assert "needs --algos, --seeds" in capsys.readouterr().err


@pytest.fixture
def ray_head(monkeypatch):
    """A Ray head on loopback for this test alone (auth off: a throwaway local cluster)."""
    monkeypatch.setenv("RAY_AUTH_MODE", "disabled")  # read when ray is imported
    # Ray's workers run at nice 15: beside other work on this machine they would all but stop
    monkeypatch.setenv("RAY_worker_niceness", "0")
    pytest.importorskip("ray")  # the dev extra installs it
    # `ray stop --force` ends every Ray process of the machine: one head at a time, across
    # pytest-xdist's workers too, or one test's teardown kills the other's cluster
    with open(Path(tempfile.gettempdir()) / "escp-tests-ray.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        yield from _ray_head()


def _ray_head():
    port = _free_port()
    ray_bin = Path(sys.executable).parent / "ray"
    start = [str(ray_bin), "start", "--head", "--node-ip-address=127.0.0.1", f"--port={port}"]
    start += ["--num-cpus=2", "--include-dashboard=false", "--disable-usage-stats"]
    temp = tempfile.mkdtemp(prefix="ray")  # short: Ray's socket paths must fit 107 characters
    start += [f"--temp-dir={temp}"]
    # started as `nohup ray start --head &` starts it, SIGINT ignored, as its workers inherit:
    # Ray's cancel (SIGINT) must reach the runs all the same
    deaf = functools.partial(signal.signal, signal.SIGINT, signal.SIG_IGN)
    subprocess.run(start, check=True, capture_output=True, timeout=120, preexec_fn=deaf)
    try:
        yield f"127.0.0.1:{port}"
    finally:
        import ray

        ray.shutdown()
        subprocess.run([str(ray_bin), "stop", "--force"], capture_output=True, timeout=120)
        shutil.rmtree(temp, ignore_errors=True)


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def test_the_ray_executor_runs_the_sweep_on_a_local_head(tmp_path, ray_head):
    out = tmp_path / "sweep"
    assert _sweep(out, "--executor", "ray", "--address", ray_head) == 0
    assert {r["outcome"] for r in _outcomes(out).values()} == {"trained"}
    assert all((out / f"gridworld-sac-{seed}" / "eval.json").is_file() for seed in (0, 1))
    # a Ray task never trains a folder that another process holds
    from escp.records.safety import RunLock

    with RunLock(out / "gridworld-sac-0", "another sweep"):
        assert _sweep(out, "--executor", "ray", "--address", ray_head, "--total-steps", "700") == 0
    outcomes = _outcomes(out)
    assert outcomes["gridworld-sac-0"]["outcome"] == "in use"
    assert "another sweep" in outcomes["gridworld-sac-0"]["detail"]
    assert outcomes["gridworld-sac-1"]["outcome"] == "resumed"


def test_sigterm_to_a_ray_sweep_stops_its_runs_and_the_same_command_resumes(tmp_path, ray_head):
    from escp.records import files
    from escp.records.safety import lock_is_held

    out = tmp_path / "sweep"
    argv = ["sweep", "--suites", "gridworld", "--algos", "sac", "--seeds", "0", "1", "--out"]
    argv += [str(out), "--executor", "ray", "--address", ray_head, *TINY, "--total-steps", "2000"]
    parent = subprocess.Popen(
        [sys.executable, "-m", "escp.cli", *argv],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "RAY_AUTH_MODE": "disabled"},
    )
    deadline = time.time() + 300
    while not any(files.has_checkpoint(out / f"gridworld-sac-{s}") for s in (0, 1)):
        assert parent.poll() is None and time.time() < deadline, parent.stderr.read()[-2000:]
        time.sleep(0.2)
    parent.send_signal(signal.SIGTERM)
    err = parent.communicate(timeout=300)[1]
    assert parent.returncode == 128 + signal.SIGTERM, err[-2000:]
    outcomes = _outcomes(out)
    assert set(outcomes) == {"gridworld-sac-0", "gridworld-sac-1"}
    for name, outcome in outcomes.items():
        assert outcome["outcome"] in ("interrupted", "not started", "failed"), outcome
        if (out / name).exists():
            deadline = time.time() + 60  # a cancelled task's process lets go of its lock
            while lock_is_held(out / name) and time.time() < deadline:
                time.sleep(0.5)
            assert not lock_is_held(out / name)
            assert files.read_status(out / name)["state"] in ("interrupted", "fresh", "dead")
    assert _sweep(out, "--executor", "ray", "--address", ray_head, "--total-steps", "2000") == 0
    assert {o["outcome"] for o in _outcomes(out).values()} <= {"resumed", "trained"}


def test_a_pack_with_a_seed_that_failed_before_goes_on_seed_by_seed(tmp_path):
    out = tmp_path / "sweep"
    assert _sweep(out, "--pack", "2", "--total-steps", "100") == 0
    failed = out / "gridworld-sac-1"
    files.write_status(failed, "failed", 100, error="TrainingDiverged: a loss became non-finite")
    (failed / "eval.json").unlink()
    from escp.runs.pack import _start

    assert _start(failed, "resumable") is None  # so the pack goes on seed by seed
    assert _start(out / "gridworld-sac-0", "resumable") == ("resumable", True, 100)
    assert _sweep(out, "--pack", "2", "--total-steps", "200") == 0
    outcomes = _outcomes(out)
    assert {o["outcome"] for o in outcomes.values()} == {"resumed"}
    for name in ("gridworld-sac-0", "gridworld-sac-1"):
        assert files.load_checkpoint(out / name)["step"] == 200
