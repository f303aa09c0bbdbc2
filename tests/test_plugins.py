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


def test_a_plugins_algorithm_and_suite_are_seen_by_every_command(tmp_path):
    env = _site(tmp_path, PLUGIN)
    listed = _escp(["algos"], env, tmp_path)
    assert listed.returncode == 0 and "escp-variance-only" in listed.stdout, listed.stderr
    suites = _escp(["envs"], env, tmp_path)
    assert "halfcheetah-damping" in suites.stdout, suites.stderr
    run = tmp_path / "run"
    small = ["--sac.actor-hidden", "16", "--sac.critic-hidden", "16", "--sac.batch-size", "16"]
    small += ["--encoder.pre-hidden", "8", "--encoder.gru-hidden", "8", "--encoder.history", "4"]
    small += ["--random-steps", "100", "--learning-starts", "100", "--final-eval-envs", "1"]
    args = ["train", "--suite", "gridworld", "--algo", "escp-variance-only", "--preset", "quick"]
    trained = _escp([*args, *small, "--total-steps", "400", "--out", str(run)], env, tmp_path)
    assert trained.returncode == 0, trained.stderr
    assert "train/variance_only" in (run / "metrics.csv").read_text()
    assert _escp(["eval", str(run), "--envs", "1"], env, tmp_path).returncode == 0
    refused = _escp(
        [*args, "--objective.rbf-alpha", "3", "--out", str(tmp_path / "x")], env, tmp_path
    )
    assert (
        refused.returncode == 2 and "not a setting of --algo escp-variance-only" in refused.stderr
    )
    made = subprocess.run(
        [
            sys.executable,
            "-c",
            "import gymnasium as gym, escp; "
            "env = gym.make('escp/halfcheetah-damping-v0', split='test', changing=True); "
            "print(env.reset(seed=0)[1]['context'].shape)",
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert made.returncode == 0 and made.stdout.strip() == "(1,)", made.stderr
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
