"""What produced a run's files: package versions, the source commit, the command line, the host.

Written into config.json (when the run starts, and once more for each resume) and eval.json, so
that a result can be traced to the code and the command that made it.
"""

from __future__ import annotations

import functools
import platform
import socket
import subprocess
import sys
from importlib import metadata
from pathlib import Path

PACKAGES = ("escp", "torch", "gymnasium", "mujoco", "numpy")


def version() -> str:
    """escp's installed version."""
    try:
        return metadata.version("escp")
    except metadata.PackageNotFoundError:  # run from a source tree that was never installed
        return "unknown"


@functools.cache
def source_commit() -> dict[str, object] | None:
    """The git commit of the checkout escp runs from, and whether it had uncommitted changes;
    None when escp is not installed from a git checkout (or git is missing)."""
    root = Path(__file__).resolve().parents[2]  # src/escp/provenance.py -> the checkout
    if not (root / ".git").exists():
        return None
    try:
        commit = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
            timeout=10,
        ).stdout.strip()
        changes = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            check=True,
            timeout=10,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return {"commit": commit, "uncommitted_changes": bool(changes)}


def provenance() -> dict[str, object]:
    """Versions, source commit, command line, Python and host of this process."""
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return {
        "versions": versions,
        "source": source_commit(),
        "command": sys.argv,
        "python": platform.python_version(),
        "host": socket.gethostname(),
    }
