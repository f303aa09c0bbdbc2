"""How runs really end: a second writer, SIGTERM and SIGINT at several points, a full disk, a
folder removed under the run, and a "running" folder whose process is dead.

Every case is also a row of docs/reliability.md (the last test checks that the page names them).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from test_faults import TOTAL, _results, _snapshot, at_collector_step, tiny

import escp
from escp.cli import main
from escp.core.config_io import to_dict
from escp.records import files
from escp.records.safety import LOCK_NAME, RunLock, lock_is_held
from escp.runs import stored
from escp.runs.pack import run_pack
from escp.training.collect import Collector

# A child that trains a fresh folder with `escp train --resume` (so its exit code is the CLI's)
# after a patch that sends itself signals at one point of the run.
DRIVER = """
import importlib, os, signal, sys, time
import torch
import escp.training.replay_trainer as replay_trainer  # where a seed evaluates
from escp.records import files
from escp.cli import main
from escp.training.collect import Collector
from escp.core.config_io import to_dict
# SIGINT as a terminal's foreground process has it, however pytest was started (a background
# job inherits it ignored, and a run then stays deaf to it: test_an_ignored_sigint_...)
signal.signal(signal.SIGINT, signal.default_int_handler)
{patch}
sys.exit(main(["train", "--resume", sys.argv[1]]))
"""

SIGNAL_POINTS = {
    "mid-episode, between checkpoints": at_collector_step(450, "os.kill(os.getpid(), SIGNAL)"),
    "during a checkpoint write": """
        real = torch.save
        count = {"n": 0}
        def save(obj, path, *args, **kwargs):
            count["n"] += 1
            if count["n"] == 2:  # the checkpoint at step 600, half written
                os.kill(os.getpid(), SIGNAL)
            return real(obj, path, *args, **kwargs)
        files.torch.save = save
    """,
    "during the final evaluation": """
        real = replay_trainer.evaluate
        def evaluate(*args, **kwargs):
            os.kill(os.getpid(), SIGNAL)
            return real(*args, **kwargs)
        replay_trainer.evaluate = evaluate
    """,
    "a second signal mid-episode": at_collector_step(
        450,
        """
        os.kill(os.getpid(), SIGNAL)
        time.sleep(1.5)  # sooner would be the same request, sent twice
        os.kill(os.getpid(), SIGNAL)  # impatient: end now
        """,
    ),
}
# the step of the checkpoint each point leaves, and whether it is an episode boundary (300 steps)
# from which the resumed run must reach the uninterrupted run's results exactly
CHECKPOINT_AFTER = {
    "mid-episode, between checkpoints": (450, False),
    "during a checkpoint write": (600, True),
    "during the final evaluation": (TOTAL, True),
    "a second signal mid-episode": (300, True),
}


def _fresh_folder(path: Path) -> Path:
    files.write_config(path, tiny())
    files.write_status(path, "fresh", 0)
    return path


def _child(run: Path, patch: str, signum: int = signal.SIGTERM) -> subprocess.CompletedProcess:
    script = DRIVER.format(patch=textwrap.dedent(patch).replace("SIGNAL", str(int(signum))))
    return subprocess.run(
        [sys.executable, "-c", script, str(run)], capture_output=True, text=True, timeout=600
    )


def _status(run: Path) -> dict:
    return json.loads((run / "status.json").read_text())


@pytest.mark.parametrize("point", list(SIGNAL_POINTS))
def test_sigterm_checkpoints_says_how_to_continue_and_the_resume_finishes(
    tmp_path, reference, point
):
    run = _fresh_folder(tmp_path / "run")
    child = _child(run, SIGNAL_POINTS[point])
    assert child.returncode == 128 + signal.SIGTERM, child.stderr[-2000:]
    assert (
        "interrupted by SIGTERM; the last checkpoint is intact; continue with: escp train "
        f"--resume {run}" in child.stderr
    )
    step, at_boundary = CHECKPOINT_AFTER[point]
    assert files.load_checkpoint(run)["step"] == step
    assert _status(run) | {"time": 0} == {
        "state": "interrupted",
        "step": step,
        "time": 0,
        "signal": "SIGTERM",
    }
    assert not list(run.glob("*.tmp")) and not (run / "eval.json").exists()
    assert not lock_is_held(run)  # the kernel let go of it
    assert main(["train", "--resume", str(run)]) == 0
    assert _status(run)["state"] == "finished"
    if at_boundary:
        assert _results(run) == _results(reference)


def test_sigint_ends_the_same_way_with_its_own_exit_code(tmp_path):
    run = _fresh_folder(tmp_path / "run")
    child = _child(run, SIGNAL_POINTS["mid-episode, between checkpoints"], signal.SIGINT)
    assert child.returncode == 128 + signal.SIGINT, child.stderr[-2000:]
    assert "interrupted by SIGINT" in child.stderr
    assert _status(run)["state"] == "interrupted" and files.load_checkpoint(run)["step"] == 450


def test_an_ignored_sigint_leaves_the_run_to_finish(tmp_path):
    """A background job (`cmd &` without job control, nohup) inherits SIGINT ignored: a
    terminal's Ctrl-C is not meant for it, and the run trains on; SIGTERM still stops it."""
    run = _fresh_folder(tmp_path / "run")
    deaf = "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
    child = _child(run, deaf + SIGNAL_POINTS["mid-episode, between checkpoints"], signal.SIGINT)
    assert child.returncode == 0, child.stderr[-2000:]
    assert "interrupted" not in child.stderr and _status(run)["state"] == "finished"


def test_a_second_writer_is_refused_in_one_line_and_changes_nothing(tmp_path, reference, capsys):
    run = tmp_path / "run"
    shutil.copytree(reference, run)
    before = _snapshot(run)
    with RunLock(run, "a test"):
        for argv in (
            ["train", "--resume", str(run), "--total-steps", "1200"],
            ["eval", str(run), "--envs", "1"],
        ):
            assert main(argv) == 2
            err = capsys.readouterr().err.strip()
            assert err.count("\n") == 0
            assert f"is in use by process {os.getpid()}" in err and "(a test, since" in err
        (outcome,) = run_pack([run.name], [to_dict(stored.read_config(run))], str(tmp_path))
    snapshot = {k: v for k, v in _snapshot(run).items() if k != LOCK_NAME}
    assert snapshot == {k: v for k, v in before.items() if k != LOCK_NAME}
    assert outcome["outcome"] in ("skipped", "in use")  # finished: a sweep leaves it alone
    assert main(["eval", str(run), "--envs", "1"]) == 0  # once the lock is free


def test_a_sweep_never_starts_a_run_that_another_process_holds(tmp_path):
    run = _fresh_folder(tmp_path / "gridworld-escp-0")
    with RunLock(run, "another sweep"):
        (outcome,) = run_pack([run.name], [to_dict(stored.read_config(run))], str(tmp_path))
    assert outcome["outcome"] == "in use" and "another sweep" in outcome["detail"]
    assert not files.has_checkpoint(run)


WAIT_AT_STEP = at_collector_step(
    450,
    """
    open(sys.argv[1] + ".reached", "w").close()
    time.sleep(600)  # until the test kills it
    """,
)


def test_two_trainings_of_one_folder_and_a_dead_running_folder(tmp_path, reference, capsys):
    run = _fresh_folder(tmp_path / "run")
    script = DRIVER.format(patch=textwrap.dedent(WAIT_AT_STEP))
    child = subprocess.Popen([sys.executable, "-c", script, str(run)], stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 300
        while not Path(f"{run}.reached").exists():
            assert child.poll() is None and time.time() < deadline, "the child never got there"
            time.sleep(0.2)
        assert main(["train", "--resume", str(run)]) == 2  # the second writer
        assert f"in use by process {child.pid}" in capsys.readouterr().err
        assert main(["status", str(run)]) == 0
        assert f"running, checkpoint at step 300 (process {child.pid} on" in capsys.readouterr().out
    finally:
        child.kill()  # SIGKILL: no chance to say anything
        child.wait()
    assert _status(run)["state"] == "running"  # what the dead process left
    assert files.read_status(run)["state"] == "dead"
    assert main(["status", str(tmp_path)]) == 0  # a folder of runs works too
    out = capsys.readouterr().out
    assert "dead: its status says running at step 300" in out
    assert f"continue with: escp train --resume {run}" in out
    assert main(["train", "--resume", str(run)]) == 0
    assert _results(run) == _results(reference)


def _fill_disk_at_step(monkeypatch, step: int, fill) -> None:
    real, count = Collector.step, {"n": 0}

    def patched(self, random_action):
        count["n"] += 1
        if count["n"] == step:
            fill()
        return real(self, random_action)

    monkeypatch.setattr(Collector, "step", patched)


@pytest.fixture
def small_disk(tmp_path):
    """A 4 MB tmpfs (root only; skipped elsewhere)."""
    mount = tmp_path / "disk"
    mount.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a small tmpfs needs root")
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(mount)])
    if done.returncode != 0:
        pytest.skip("this machine does not allow mounting a tmpfs")
    yield mount
    subprocess.run(["umount", "-l", str(mount)])


def _fill(folder: Path) -> None:
    with open(folder / "filler", "wb") as handle:
        try:
            while True:
                handle.write(b"\0" * 65536)
                handle.flush()
        except OSError:
            pass


def test_a_full_disk_keeps_the_last_checkpoint_and_resumes_once_space_is_free(
    small_disk, reference, monkeypatch, capsys
):
    run = _fresh_folder(small_disk / "run")
    real, count = files.save_checkpoint, {"n": 0}

    def save(run_dir, state):
        count["n"] += 1
        if count["n"] == 2:  # the disk fills just before the checkpoint at step 600
            _fill(small_disk)
        real(run_dir, state)

    monkeypatch.setattr(files, "save_checkpoint", save)
    assert main(["train", "--resume", str(run)]) == 1
    err = capsys.readouterr().err
    assert f"could not write {run}/checkpoint.pt" in err
    assert "a checkpoint of this run needs about" in err and "are free there" in err
    assert f"the last checkpoint is intact; continue with: escp train --resume {run}" in err
    assert not list(run.glob("*.tmp"))
    assert files.load_checkpoint(run)["step"] == 300  # intact and loadable
    assert _status(run)["state"] == "failed" and "could not write" in _status(run)["error"]
    (small_disk / "filler").unlink()
    monkeypatch.undo()
    assert main(["train", "--resume", str(run)]) == 0
    assert _results(run) == _results(reference)


def test_a_failing_checkpoint_write_is_said_in_one_line_without_a_small_disk(
    tmp_path, monkeypatch, capsys
):
    # what torch.save raises on a full disk, for machines where no tmpfs can be mounted
    def full(*args, **kwargs):
        raise RuntimeError("[enforce fail at inline_container.cc:778] . unexpected pos 64")

    run = _fresh_folder(tmp_path / "run")
    monkeypatch.setattr(files.torch, "save", full)
    assert main(["train", "--resume", str(run)]) == 1
    err = capsys.readouterr().err
    assert f"could not write {run}/checkpoint.pt: [enforce fail" in err
    assert not list(run.glob("*.tmp")) and not files.has_checkpoint(run)
    assert f"no checkpoint was written yet; escp train --resume {run} starts it again" in err
    assert _status(run)["state"] == "failed"


def test_a_run_folder_removed_under_the_run_ends_in_one_line(tmp_path, monkeypatch, capsys):
    run = _fresh_folder(tmp_path / "run")
    _fill_disk_at_step(monkeypatch, 450, lambda: shutil.rmtree(run))
    assert main(["train", "--resume", str(run)]) == 1
    lines = capsys.readouterr().err.splitlines()
    # no progress bar, nor the note of a CPU without bf16 units at the start
    err = [line for line in lines if line.strip() and "step/s" not in line and "bf16" not in line]
    assert len(err) == 2 and err[0].startswith(f"escp: error: could not write {run}/"), err
    assert err[1] == f"{run} is gone; nothing of the run is left"


def test_status_names_every_state(tmp_path, reference, capsys):
    cases = {"finished": "finished at step 900"}
    for state, extra, expected in (
        ("interrupted", {"signal": "SIGTERM"}, "interrupted by SIGTERM, checkpoint at step 300"),
        ("killed", {}, "interrupted by SIGINT, checkpoint at step 300"),  # older versions
        ("failed", {"error": "boom"}, "failed at step 300: boom"),
        ("running", {}, "dead: its status says running at step 300"),
    ):
        run = tmp_path / state
        shutil.copytree(reference, run)
        files.write_status(run, state, 300, **extra)
        cases[state] = expected
    shutil.copytree(reference, tmp_path / "finished")
    assert main(["status", str(tmp_path)]) == 0
    lines = dict(line.split(": ", 1) for line in capsys.readouterr().out.splitlines())
    for state, expected in cases.items():
        assert lines[str(tmp_path / state)].startswith(expected), lines[str(tmp_path / state)]


def test_a_run_trains_with_no_lock_left_behind_to_block_the_next_command(tmp_path):
    run = tmp_path / "run"
    escp.train(tiny(), run, progress=False)
    assert not lock_is_held(run)
    assert main(["eval", str(run), "--envs", "1"]) == 0


def test_a_refused_new_run_leaves_no_folder_behind(tmp_path):
    out = tmp_path / "new"
    config = tiny()
    with pytest.raises(escp.errors.ConfigError):
        escp.train(escp.core.config.replace(config, device="cuda"), out, progress=False)
    assert not out.exists()


def test_the_reliability_page_lists_every_ending():
    page = (Path(__file__).parents[1] / "docs" / "reliability.md").read_text()
    for case in SIGNAL_POINTS:
        assert case in page, case
    assert "escp status" in page


def _sweep_argv(out: Path, seeds: list[int], workers: int, total_steps: int) -> list[str]:
    """A local sweep of tiny `sac` runs on the grid world, checkpointed every 300 steps."""
    argv = ["sweep", "--suites", "gridworld", "--algos", "sac", "--seeds", *map(str, seeds)]
    argv += ["--out", str(out), "--workers", str(workers), "--preset", "quick"]
    argv += ["--total-steps", str(total_steps), "--checkpoint-every", "300"]
    argv += ["--final-eval-envs", "1", "--sac.batch-size", "16"]
    return [*argv, "--sac.actor-hidden", "16", "--sac.critic-hidden", "16"]


def _start_sweep(argv: list[str]) -> subprocess.Popen:
    """The sweep in a process group of its own, which the test signals or kills whole, taking
    SIGINT as a terminal's foreground job does (a test run started in the background, `cmd &`,
    passes SIGINT on ignored)."""
    command = [sys.executable, "-m", "escp.cli", *argv]
    pipe = subprocess.PIPE
    return subprocess.Popen(
        command,
        stdout=pipe,
        stderr=pipe,
        text=True,
        start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )


def _wait_for_checkpoint(parent: subprocess.Popen, run: Path) -> None:
    deadline = time.time() + 300
    while not files.has_checkpoint(run):
        assert parent.poll() is None and time.time() < deadline, parent.stderr.read()[-2000:]
        time.sleep(0.1)


def _wait_for_line(parent: subprocess.Popen, text: str) -> None:
    while text not in (line := parent.stdout.readline()):
        assert line, parent.stderr.read()[-2000:]  # the sweep ended before saying it


@contextlib.contextmanager
def _reaped(parent: subprocess.Popen):
    """The sweep and its processes are killed at the end, whatever happened."""
    try:
        yield parent
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(parent.pid, signal.SIGKILL)


def _outcomes(out: Path) -> dict[str, dict]:
    return {o["name"]: o for o in json.loads((out / "sweep.json").read_text())["runs"]}


def test_sigterm_to_a_sweep_checkpoints_its_running_run_and_starts_no_other(tmp_path):
    out, first = tmp_path / "sweep", tmp_path / "sweep" / "gridworld-sac-0"
    argv = _sweep_argv(out, [0, 1, 2], workers=1, total_steps=2000)  # signalled at step 300
    with _reaped(_start_sweep(argv)) as parent:
        _wait_for_checkpoint(parent, first)
        parent.send_signal(signal.SIGTERM)
        err = parent.communicate(timeout=300)[1]
    assert parent.returncode == 128 + signal.SIGTERM, err[-2000:]
    assert "interrupted by SIGTERM" in err and "the same command again continues" in err
    outcomes = _outcomes(out)
    assert outcomes["gridworld-sac-0"]["outcome"] == "interrupted"
    assert [outcomes[f"gridworld-sac-{s}"]["outcome"] for s in (1, 2)] == ["not started"] * 2
    assert _status(first)["state"] == "interrupted" and not lock_is_held(first)
    assert not (out / "gridworld-sac-1").exists() and not (out / ".stopping").exists()
    assert main(_sweep_argv(out, [0], workers=1, total_steps=2000)) == 0  # seed 0 alone
    assert _status(first)["state"] == "finished"


@contextlib.contextmanager
def _seed_0_training_beside_seed_1_in_use(out: Path):
    """A sweep of seeds 0 and 1 on two processes, seed 1's folder held by this test (its
    process answers "in use" and ends), yielded once seed 0 has a checkpoint."""
    argv = _sweep_argv(out, [0, 1], workers=2, total_steps=20000)
    with RunLock(out / "gridworld-sac-1", "this test"), _reaped(_start_sweep(argv)) as parent:
        _wait_for_line(parent, "gridworld-sac-1: in use")
        _wait_for_checkpoint(parent, out / "gridworld-sac-0")
        yield parent


def test_sigterm_to_a_sweep_with_an_idle_worker_checkpoints_the_running_run(tmp_path):
    # Seed 1's folder is held by this test, so its process answers "in use" at once while seed
    # 0 trains (with a pool of long-lived workers, it then waited idle, and the signal passed
    # on to it broke the pool: the running run reported as dead, the sweep hung).
    out, first = tmp_path / "sweep", tmp_path / "sweep" / "gridworld-sac-0"
    with _seed_0_training_beside_seed_1_in_use(out) as parent:
        parent.send_signal(signal.SIGTERM)
        err = parent.communicate(timeout=120)[1]  # it hung here on an idle worker's death
    assert parent.returncode == 128 + signal.SIGTERM, err[-2000:]
    outcomes = _outcomes(out)
    assert outcomes["gridworld-sac-1"]["outcome"] == "in use"
    assert outcomes["gridworld-sac-0"]["outcome"] == "interrupted", outcomes["gridworld-sac-0"]
    assert "worker died" not in err, err[-2000:]
    assert _status(first)["state"] == "interrupted" and not lock_is_held(first)


def _alive(pid: int) -> bool:
    """Whether a process runs (a zombie, dead but not yet reaped, does not)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _workers_of(parent: int) -> list[int]:
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            pid, rest = stat.read_text().split(" ", 1)
            cmdline = (stat.parent / "cmdline").read_bytes()
        except OSError:
            continue
        if rest.rsplit(")", 1)[1].split()[1] == str(parent) and b"spawn_main" in cmdline:
            found.append(int(pid))
    return found


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_workers_of_a_sweep_killed_outright_still_end_on_sigterm(tmp_path):
    # Once the sweep is killed outright (SIGKILL, the OOM killer), the signal that cleans up
    # its orphaned processes must end them (the one training after its checkpoint).
    out, first = tmp_path / "sweep", tmp_path / "sweep" / "gridworld-sac-0"
    with _seed_0_training_beside_seed_1_in_use(out) as parent:
        workers = _workers_of(parent.pid)  # the one training (the other has ended)
        assert workers
        parent.kill()
        parent.wait()
        deadline = time.time() + 120
        while any(_alive(pid) for pid in workers):
            assert time.time() < deadline, [pid for pid in workers if _alive(pid)]
            for pid in workers:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGTERM)
            time.sleep(1.5)  # past the window in which a repeat counts as the same request
    assert _status(first)["state"] == "interrupted" and files.has_checkpoint(first)
    assert not lock_is_held(first)


def test_a_sweep_process_killed_outright_fails_its_own_run_only(tmp_path):
    # The out-of-memory killer takes one run's process: that run is recorded as failed, the
    # others train to their end, and the same command again resumes the killed one.
    out, first = tmp_path / "sweep", tmp_path / "sweep" / "gridworld-sac-0"
    argv = _sweep_argv(out, [0, 1, 2], workers=2, total_steps=3000)
    with _reaped(_start_sweep(argv)) as parent:
        _wait_for_checkpoint(parent, first)
        holder = json.loads((first / LOCK_NAME).read_text())["pid"]  # the run's own process
        assert holder != parent.pid
        os.kill(holder, signal.SIGKILL)
        err = parent.communicate(timeout=300)[1]
    assert parent.returncode == 1, err[-2000:]  # a run failed
    outcomes = _outcomes(out)
    assert outcomes["gridworld-sac-0"]["outcome"] == "failed"
    assert "worker died: killed by SIGKILL" in outcomes["gridworld-sac-0"]["error"]
    assert [outcomes[f"gridworld-sac-{s}"]["outcome"] for s in (1, 2)] == ["trained"] * 2
    assert not lock_is_held(first)
    assert main(argv) == 0  # the same command: seed 0 resumes, the others are skipped
    assert _outcomes(out)["gridworld-sac-0"]["outcome"] == "resumed"
    assert _status(first)["state"] == "finished"


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_ctrl_c_while_a_sweeps_processes_start_fails_no_run(tmp_path):
    # Ctrl-C in a terminal reaches every process of the group, here while each pack's process
    # still imports: the sweep alone takes it, and no run is recorded as failed.
    out = tmp_path / "sweep"
    with _reaped(_start_sweep(_sweep_argv(out, [0, 1, 2], workers=2, total_steps=2000))) as parent:
        deadline = time.time() + 60
        while len(_workers_of(parent.pid)) < 2:
            assert parent.poll() is None and time.time() < deadline, parent.stderr.read()
            time.sleep(0.02)
        os.killpg(parent.pid, signal.SIGINT)
        err = parent.communicate(timeout=120)[1]
    assert parent.returncode == 128 + signal.SIGINT, err[-2000:]
    assert [o["outcome"] for o in _outcomes(out).values()] == ["not started"] * 3, err[-2000:]
    assert "Traceback" not in err, err[-2000:]
