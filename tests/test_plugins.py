"""An algorithm and a suite defined outside the package (tests/plugin_demo/), offered by an
installed distribution's entry points, are seen by every command of a fresh process; a broken
plugin is skipped with a warning."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import escp
from escp.errors import ConfigError

DEMO = Path(__file__).parent / "plugin_demo"
ESCP = [sys.executable, "-m", "escp.cli"]


def _site(tmp_path: Path, entry_points: str) -> dict[str, str]:
    """A folder holding a distribution's metadata with these entry points, as pip installs it,
    and the environment of a process that sees it and the demo's module."""
    info = tmp_path / "site" / "escp_plugin_demo-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: escp-plugin-demo\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(entry_points)
    path = os.pathsep.join([str(tmp_path / "site"), str(DEMO), os.environ.get("PYTHONPATH", "")])
    return {**os.environ, "PYTHONPATH": path, "OMP_NUM_THREADS": "1"}


PLUGIN = """[escp.algorithms]
escp-variance-only = escp_variance_only:ALGORITHM

[escp.suites]
halfcheetah-damping = escp_variance_only:SUITE
"""


def _escp(args, env, cwd):
    return subprocess.run(
        [*ESCP, *args], env=env, cwd=cwd, capture_output=True, text=True, timeout=600
    )


# One fresh process (each costs seconds of imports) that makes the plugin's environment through
# gymnasium after `import escp` alone, then runs each command as `escp COMMAND` would, and
# prints what each returned and wrote.
EVERY_COMMAND = """
import contextlib, io, json, sys
import gymnasium as gym, escp
env = gym.make("escp/halfcheetah-damping-v0", split="test", changing=True)
made = str(env.reset(seed=0)[1]["context"].shape)
from escp.cli import main
said = []
for argv in json.loads(sys.argv[1]):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    said.append({"code": code, "out": out.getvalue(), "err": err.getvalue()})
print(json.dumps({"made": made, "said": said}))
"""


def test_a_plugins_algorithm_and_suite_are_seen_by_every_command(tmp_path):
    run = tmp_path / "run"
    small = ["--sac.actor-hidden", "16", "--sac.critic-hidden", "16", "--sac.batch-size", "16"]
    small += ["--encoder.pre-hidden", "8", "--encoder.gru-hidden", "8", "--encoder.history", "4"]
    small += ["--random-steps", "100", "--learning-starts", "100", "--final-eval-envs", "1"]
    args = ["train", "--suite", "gridworld", "--algo", "escp-variance-only", "--preset", "quick"]
    commands = [
        ["algos"],
        ["envs"],
        [*args, *small, "--total-steps", "400", "--out", str(run)],
        ["eval", str(run), "--envs", "1"],
        [*args, "--objective.rbf-alpha", "3", "--out", str(tmp_path / "x")],
    ]
    child = subprocess.run(
        [sys.executable, "-c", EVERY_COMMAND, json.dumps(commands)],
        env=_site(tmp_path, PLUGIN),
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert child.returncode == 0, child.stderr[-2000:]
    result = json.loads(child.stdout.strip().splitlines()[-1])
    assert result["made"] == "(1,)"
    listed, suites, trained, evaluated, refused = result["said"]
    assert listed["code"] == 0 and "escp-variance-only" in listed["out"], listed["err"]
    assert "halfcheetah-damping" in suites["out"], suites["err"]
    assert trained["code"] == 0, trained["err"]
    assert "train/variance_only" in (run / "metrics.csv").read_text()
    assert evaluated["code"] == 0, evaluated["err"]
    assert refused["code"] == 2 and "not a setting of --algo escp-variance-only" in refused["err"]
    assert not (tmp_path / "x").exists()
    assert json.loads((run / "config.json").read_text())["algo"] == "escp-variance-only"


def test_a_broken_plugin_is_skipped_with_a_warning_and_the_rest_work(tmp_path):
    broken = PLUGIN.replace(
        "escp-variance-only = escp_variance_only:ALGORITHM",
        "escp-variance-only = escp_variance_only:ALGORITHM\nbroken = no_such_module:SPEC",
    )
    env = _site(tmp_path, broken)
    listed = _escp(["algos"], env, tmp_path)
    assert listed.returncode == 0 and "escp-variance-only" in listed.stdout
    assert "the plugin broken = no_such_module:SPEC (escp.algorithms) was not loaded" in (
        listed.stderr
    )


def test_register_from_the_users_own_code_and_a_taken_name_is_refused():
    sys.path.insert(0, str(DEMO))
    try:
        import escp_variance_only as demo
    finally:
        sys.path.remove(str(DEMO))
    from escp.algos import ALGOS
    from escp.envs.suites import SUITES

    try:
        escp.register_suite(demo.SUITE)
        assert "escp/halfcheetah-damping-v0" in __import__("gymnasium").registry
        escp.register_algorithm(demo.ALGORITHM)
        with pytest.raises(ConfigError, match="'escp' exists already"):
            escp.register_algorithm(escp.algos.AlgoSpec("escp", demo.variance_only_context, "x"))
    finally:
        ALGOS.pop(demo.ALGORITHM.name, None)
        SUITES.pop(demo.SUITE.name, None)
