"""The README's Python examples, and docs/extending.md's callback, run as written (at the quick
budget they say), in a folder of their own, as a newcomer pastes them."""

import re
from pathlib import Path

import pytest

README = Path(__file__).parents[1] / "README.md"
EXTENDING = Path(__file__).parents[1] / "docs" / "extending.md"
BLOCKS = re.findall(r"```python\n(.*?)```", README.read_text(encoding="utf-8"), re.S)


def test_the_readme_has_its_python_examples():
    assert len(BLOCKS) >= 2 and any("escp.train(" in block for block in BLOCKS)


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_each_python_block_of_the_readme_runs_as_written(tmp_path, monkeypatch, index):
    monkeypatch.chdir(tmp_path)
    namespace: dict = {"__name__": "__readme__"}
    exec(compile(BLOCKS[index], f"README.md block {index}", "exec"), namespace)
    if "escp.train(" in BLOCKS[index]:  # it trained, acted over a vector env and exported
        assert (tmp_path / "runs" / "grid-quick-1" / "eval.json").is_file()
        assert (tmp_path / "policy.pt").is_file() and namespace["starts"].shape == (4,)


def test_the_early_stop_of_docs_extending_runs_as_written(tmp_path, monkeypatch):
    blocks = re.findall(r"```python\n(.*?)```", EXTENDING.read_text(encoding="utf-8"), re.S)
    (block,) = [b for b in blocks if "class StopAtReturn" in b]
    monkeypatch.chdir(tmp_path)
    namespace: dict = {"__name__": "__extending__"}
    exec(compile(block, "docs/extending.md, the callback", "exec"), namespace)
    status = (tmp_path / "runs" / "early" / "status.json").read_text()
    assert '"finished"' in status  # at its budget, or stopped early by StopAtReturn


def test_docs_extending_shows_the_plugin_that_the_tests_install():
    blocks = re.findall(r"```python\n(.*?)```", EXTENDING.read_text(encoding="utf-8"), re.S)
    demo = Path(__file__).parent / "plugin_demo" / "escp_variance_only.py"
    assert demo.read_text(encoding="utf-8") in blocks  # the page's code is the tested module
