"""Fault injection: kills at every stage, damaged run files, and bad flags.

Every case here is also a row of docs/reliability.md (`test_the_reliability_page_lists_every_case`
checks that the page and this module name the same cases).
"""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import escp
from escp.algos import ALGOS
from escp.algos.presets import preset
from escp.cli import main
from escp.cli.settings import setting_flags
from escp.core.config_io import dumps
from escp.records import files
from escp.runs import stored

TINY = {
    "encoder.pre_hidden": 8,
    "encoder.gru_hidden": 8,
    "encoder.history": 4,
    "sac.actor_hidden": (8,),
    "sac.critic_hidden": (8,),
    "sac.batch_size": 16,
    "random_steps": 200,
    "learning_starts": 200,
    "checkpoint_every": 300,
    "eval_every": 0,
    "eval_envs": 2,
    "final_eval_envs": 2,  # the final evaluation too: its figures are compared, not read
    "replay_capacity": 2_000,
    "threads": 1,
    "objective.min_transitions": 0,
}
TOTAL = 900  # three 300-step grid episodes: checkpoints at 300, 600 and 900


def tiny(seed: int = 0):
    return preset("quick", "gridworld", total_steps=TOTAL, seed=seed, **TINY)


def at_collector_step(step: int, action: str) -> str:
    """A patch for a child process: `action` (code lines) runs on the `step`-th env step."""
    action = textwrap.indent(textwrap.dedent(action).strip(), " " * 8)
    return f"""
real = Collector.step
count = {{"n": 0}}
def step(self, random_action):
    count["n"] += 1
    if count["n"] == {step}:
{action}
    return real(self, random_action)
Collector.step = step
"""


# How each kill point is reached: a patch, in a child process, that sends SIGKILL to itself.
KILL_POINTS = {
    "before the first checkpoint": """
        real = files.save_checkpoint
        def save(run_dir, state):
            os.kill(os.getpid(), signal.SIGKILL)
        files.save_checkpoint = save
    """,
    "mid-episode, between checkpoints": at_collector_step(
        450, "os.kill(os.getpid(), signal.SIGKILL)"
    ),
    "during a checkpoint write": """
        real = torch.save
        count = {"n": 0}
        def save(obj, path, *args, **kwargs):
            count["n"] += 1
            if count["n"] == 2:  # half of the checkpoint at step 600 reaches the disk
                with open(path, "wb") as file:
                    file.write(b"PK\\x03\\x04 partial")
                os.kill(os.getpid(), signal.SIGKILL)
            return real(obj, path, *args, **kwargs)
        files.torch.save = save
    """,
    "during the final evaluation": """
        def evaluate(*args, **kwargs):
            os.kill(os.getpid(), signal.SIGKILL)
        replay_trainer.evaluate = evaluate
    """,
}

DRIVER = """
import os, signal, sys, json
import torch
import escp.runs.train as train_module
import escp.training.replay_trainer as replay_trainer  # where a seed evaluates
from escp.records import files
from escp.training.collect import Collector
from escp.algos import stored_config
{patch}
config = stored_config(json.loads(open(sys.argv[1]).read()))
train_module.train(config, sys.argv[2], progress=False)
"""


def _results(run: Path) -> dict:
    return json.loads((run / "eval.json").read_text())["results"]


@pytest.mark.parametrize("point", list(KILL_POINTS))
def test_a_run_killed_at_any_point_resumes_to_the_uninterrupted_result(tmp_path, reference, point):
    config_file = tmp_path / "config.json"
    config_file.write_text(dumps(tiny()))
    script = DRIVER.format(patch=textwrap.dedent(KILL_POINTS[point]))
    run = tmp_path / "run"
    child = subprocess.run(
        [sys.executable, "-c", script, str(config_file), str(run)], capture_output=True
    )
    assert child.returncode == -signal.SIGKILL, child.stderr.decode()[-2000:]
    assert not (run / "eval.json").exists()
    assert main(["train", "--resume", str(run)]) == 0
    assert _results(run) == _results(reference)
    assert json.loads((run / "status.json").read_text())["state"] == "finished"


def _snapshot(run: Path) -> dict[str, bytes]:
    return {str(p.relative_to(run)): p.read_bytes() for p in sorted(run.rglob("*")) if p.is_file()}


def _damage(path: Path, how: str, other: Path) -> None:
    data = path.read_bytes()
    if how == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif how == "emptied":
        path.write_bytes(b"")
    elif how == "junk":
        path.write_bytes(b"\xff\xfe junk \x00\x81 not what escp wrote")
    elif how == "JSON of the wrong shape":
        path.write_text('[1, {"suite": 5}]')
    elif how == "a file of another run":
        shutil.copyfile(other / path.name, path)


DAMAGES = ["truncated", "emptied", "junk", "JSON of the wrong shape", "a file of another run"]
NEEDED = ["config.json", "checkpoint.pt"]  # a command refuses the run, changing nothing
REWRITTEN = ["status.json", "metrics.csv", "eval.json"]  # never trusted: rebuilt or ignored
COMMANDS = {
    "escp eval": lambda run: ["eval", str(run), "--envs", "2"],
    "escp train --resume": lambda run: ["train", "--resume", str(run)],
}


@pytest.fixture(scope="module")
def other_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("other") / "run"
    escp.train(tiny(seed=1), run, progress=False)
    return run


def _one_error_line(err: str) -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("escp: error: "), err
    assert "Traceback" not in err


@pytest.mark.parametrize("command", list(COMMANDS))
@pytest.mark.parametrize("damage", DAMAGES)
@pytest.mark.parametrize("name", NEEDED)
def test_a_damaged_needed_file_is_refused_in_one_line_and_nothing_changes(
    tmp_path, reference, other_run, capsys, name, damage, command
):
    run = tmp_path / "run"
    shutil.copytree(reference, run)
    _damage(run / name, damage, other_run)
    before = _snapshot(run)
    capsys.readouterr()
    assert main(COMMANDS[command](run)) == 2
    err = capsys.readouterr().err
    _one_error_line(err)
    assert name in err or "another run" in err
    assert _snapshot(run) == before


@pytest.mark.parametrize("command", list(COMMANDS))
@pytest.mark.parametrize("damage", DAMAGES)
@pytest.mark.parametrize("name", REWRITTEN)
def test_a_damaged_record_is_rebuilt_and_the_command_succeeds(
    tmp_path, reference, other_run, name, damage, command
):
    run = tmp_path / "run"
    shutil.copytree(reference, run)
    _damage(run / name, damage, other_run)
    assert main(COMMANDS[command](run)) == 0
    assert _results(run) == _results(reference) or command == "escp eval"
    json.loads((run / "eval.json").read_text())  # valid JSON again
    if command == "escp train --resume":
        assert json.loads((run / "status.json").read_text())["state"] == "finished"


def _bad_values(flag: str, current: object) -> list[str]:
    """Values of the wrong type, sign or range for a setting of this kind."""
    if isinstance(current, bool):
        return ["maybe"]
    if isinstance(current, int):
        return ["abc", "2.5", "-1"]
    if flag == "--promp.init-log-std":  # a log: negative values are good ones
        return ["abc", "-6", "3"]
    if isinstance(current, float):
        bounded = {"--sac.gamma": "1", "--sac.tau": "1.5", "--objective.ema": "1"}
        return ["abc", "-1", *([bounded[flag]] if flag in bounded else [])]
    if isinstance(current, tuple):
        return ["x", "0"]
    if flag == "--track-project":  # a free name, but one W&B can use
        return ["bad/name"]
    return ["nope"]


def _train_flag_cases() -> list[tuple[str, str, str]]:
    """(algo, flag, bad value) for every setting of every entry, each flag with the first
    entry (in the registry's order) that has it."""
    cases, seen = [], set()
    for algo in ALGOS:
        for flag, (_, current) in setting_flags(preset("quick", algo=algo)).items():
            if flag not in seen:
                seen.add(flag)
                cases += [(algo, flag, value) for value in _bad_values(flag, current)]
    return cases


TRAIN_FLAG_CASES = _train_flag_cases()
SWEEP_ONE_RUN = ["sweep", "--suites", "gridworld", "--algos", "sac", "--seeds", "0", "--out", "OUT"]
OTHER_FLAG_CASES = [
    ["eval", "RUN", "--envs", "abc"],
    ["eval", "RUN", "--envs", "0"],
    ["eval", "RUN", "--envs", "-1"],
    ["eval", "RUN", "--period", "abc"],
    ["eval", "RUN", "--period", "0"],
    ["eval", "RUN", "--period", "-3"],
    ["eval", "RUN", "--bogus", "1"],
    ["eval", "RUN", "--threads", "-1"],
    ["demo", "--steps", "x"],
    ["demo", "--steps", "0"],
    ["demo", "--steps", "-1"],
    ["demo", "--period", "0"],
    ["demo", "--seed", "x"],
    ["demo", "--split", "nope"],
    ["demo", "--suite", "nope"],
    ["train", "--suite", "nope", "--out", "OUT"],
    ["train", "--suite", "gridworld", "--preset", "nope", "--out", "OUT"],
    ["train", "--suite", "gridworld"],
    ["train", "--resume", "OUT"],
    ["train", "--config", "OUT", "--out", "OUT"],
    ["train", "--resume", "RUN", "--config", "RUN"],
    ["train", "--suite", "gridworld", "--seeds", "0", "0", "--out", "OUT"],
    ["train", "--suite", "gridworld", "--seeds", "x", "--out", "OUT"],
    ["train", "--suite", "gridworld", "--seed", "1", "--seeds", "0", "1", "--out", "OUT"],
    ["train", "--suite", "gridworld", "--algo", "pearl", "--seeds", "0", "1", "--out", "OUT"],
    [*SWEEP_ONE_RUN, "--pack", "0"],
    [*SWEEP_ONE_RUN, "--pack", "x"],
    [*SWEEP_ONE_RUN, "--workers", "0"],
    [*SWEEP_ONE_RUN, "--workers"],
    ["report", "RUN"],
    ["report", "RUN", "--out"],
    ["export", "RUN"],
    ["export", "OUT", "--out", "OUT"],
    ["envs", "extra"],
    ["status"],
    ["status", "OUT"],
    ["nope"],
]


@pytest.mark.parametrize(("algo", "flag", "value"), TRAIN_FLAG_CASES)
def test_every_train_flag_with_a_bad_value_fails_in_one_line_writing_nothing(
    tmp_path, capsys, algo, flag, value
):
    out = tmp_path / "out"
    args = ["train", "--suite", "gridworld", "--algo", algo, "--preset", "quick", "--out", str(out)]
    args += [flag, value]
    assert main(args) == 2
    _one_error_line(capsys.readouterr().err)
    assert not out.exists()


@pytest.mark.parametrize("args", OTHER_FLAG_CASES, ids=" ".join)
def test_every_other_command_with_a_bad_value_fails_in_one_line(tmp_path, reference, capsys, args):
    run = tmp_path / "run"
    shutil.copytree(reference, run)
    before = _snapshot(run)
    args = [str(run) if a == "RUN" else str(tmp_path / "out") if a == "OUT" else a for a in args]
    assert main(args) == 2
    _one_error_line(capsys.readouterr().err)
    assert not (tmp_path / "out").exists()
    assert _snapshot(run) == before


def test_a_bad_value_names_the_flag_the_value_and_what_is_accepted(tmp_path, capsys):
    assert main(["eval", str(tmp_path), "--envs", "abc"]) == 2
    assert capsys.readouterr().err == (
        "escp: error: --envs got 'abc'; expected INT (see `escp eval --help`)\n"
    )
    assert main([*SWEEP_ONE_RUN[:-1], str(tmp_path / "sweep"), "--workers", "0"]) == 2
    said = capsys.readouterr()
    assert said.out == "" and "--workers must be an integer >= 1, got 0" in said.err


def test_a_killed_fresh_folder_is_named_and_resumes_from_zero(tmp_path, capsys):
    run = tmp_path / "run"
    files.write_config(run, tiny())
    files.write_status(run, "fresh", 0)
    assert main(["eval", str(run)]) == 2
    assert "fresh run" in capsys.readouterr().err
    assert main(["train", "--suite", "gridworld", "--out", str(run)]) == 2  # use --resume


def test_the_reliability_page_lists_every_case():
    page = (Path(__file__).parents[1] / "docs" / "reliability.md").read_text()
    for case in [*KILL_POINTS, *DAMAGES, *NEEDED, *REWRITTEN, *COMMANDS]:
        assert case in page, case
    assert f"{len(TRAIN_FLAG_CASES)} bad values" in page
    assert f"{len(OTHER_FLAG_CASES)} bad arguments" in page


def _strict_json(text: str):
    def refuse(constant):
        raise ValueError(f"{constant} is not JSON")

    return json.loads(text, parse_constant=refuse)


@pytest.mark.parametrize("period", [1, 5, 10])
def test_a_short_period_writes_null_never_nan(tmp_path, reference, period):
    run = tmp_path / "run"
    shutil.copytree(reference, run)
    assert main(["eval", str(run), "--envs", "2", "--period", str(period)]) == 0
    results = _strict_json((run / "eval.json").read_text())["results"]
    assert results["changing"]["action_diff"]["all"]["at_10"] is None  # no offset +10 exists


def test_a_config_json_with_a_fractional_step_count_is_refused(tmp_path, reference):
    run = tmp_path / "run"
    shutil.copytree(reference, run)
    data = json.loads((run / "config.json").read_text())
    data["total_steps"] = 2500.5
    (run / "config.json").write_text(json.dumps(data))
    with pytest.raises(files.RunError, match="total_steps must be an integer, got 2500.5"):
        stored.read_config(run)


def test_a_resume_on_another_device_type_reseeds_the_sampler_after_restoring_the_count():
    import torch

    from escp.algos import make_learner

    config = tiny()
    learner = make_learner(config, 2, 2, escp.envs.make("gridworld").contexts, torch.device("cpu"))
    state = learner.state_dict()
    state["updates"] = 1234
    state["generator"] = torch.zeros(5, dtype=torch.uint8)  # another device's state layout
    learner.load_state_dict(state)
    expected = torch.Generator().manual_seed(config.seed + 1234)
    assert torch.equal(learner.generator.get_state(), expected.get_state())


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ('{"sac": 5}', "section 'sac' must be a JSON object"),
        ("[1, 2]", "must be a JSON object, got list"),
        ('"gridworld"', "must be a JSON object, got str"),
    ],
)
def test_a_config_json_of_the_wrong_shape_names_the_problem(tmp_path, capsys, text, problem):
    run = tmp_path / "run"
    files.write_config(run, tiny())
    (run / "config.json").write_text(text)
    assert main(["train", "--resume", str(run)]) == 2
    err = capsys.readouterr().err
    _one_error_line(err)
    assert problem in err


@pytest.mark.parametrize("name", ["config.json", "eval.json"])
def test_one_damaged_run_is_left_out_of_a_report_and_status_says_it_is_damaged(
    tmp_path, reference, other_run, capsys, name
):
    runs_dir = tmp_path / "runs"
    for run in ("good", "bad"):
        shutil.copytree(reference, runs_dir / run)
    _damage(runs_dir / "bad" / name, "truncated", other_run)
    capsys.readouterr()
    assert main(["status", str(runs_dir)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert "bad: finished at step" in lines[0] and ", but damaged: " in lines[0]
    assert name in lines[0].split(", but damaged: ")[1]
    assert "good: finished at step" in lines[1] and "but damaged" not in lines[1]
    assert main(["report", str(runs_dir), "--out", str(tmp_path / "report")]) == 0
    md = (tmp_path / "report" / "report.md").read_text()
    assert "runs/bad: damaged (" in md and "left out" in md
    assert "left out" in capsys.readouterr().err
    _damage(runs_dir / "good" / name, "truncated", other_run)  # none readable: one clear error
    assert main(["report", str(runs_dir), "--out", str(tmp_path / "report2")]) == 2
    _one_error_line(capsys.readouterr().err)


def test_a_newcomers_slips_each_get_one_line_that_says_what_is_wrong(tmp_path, reference, capsys):
    (tmp_path / "afile").write_text("")
    cases = {
        (
            "train",
            "--suit",
            "gridworld",
            "--out",
            str(tmp_path / "x"),
        ): "--suit: did you mean --suite?",
        ("eval", str(tmp_path / "nowhere")): "nowhere does not exist: give a run folder",
        ("eval", str(reference), "--out", str(tmp_path / "afile" / "e.json")): "afile is a file",
    }
    for argv, message in cases.items():
        assert main(list(argv)) == 2
        err = capsys.readouterr().err
        _one_error_line(err)
        assert message in err
    assert not (tmp_path / "x").exists()
