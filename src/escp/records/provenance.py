"""What produced a run's files: package versions, the source commit, the command line, the host
and the CPU kernels.

Written into config.json (when the run starts, and once more for each resume) and eval.json, so
that a result can be traced to the code and the command that made it.
"""

from __future__ import annotations

import functools
import os
import platform
import socket
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import torch

from escp.core.nets import cpu_bf16_available

PACKAGES = ("escp", "torch", "gymnasium", "mujoco", "numpy")

# Variables that choose which CPU kernels (so which order of float additions) a process runs, or
# how many threads: a run's numbers depend on them (docs/speed.md: MKL's AVX2 path on AMD).
KERNEL_ENVIRONMENT = (
    "LD_PRELOAD",
    "ATEN_CPU_CAPABILITY",
    "MKL_ENABLE_INSTRUCTIONS",
    "MKL_CBWR",
    "MKL_DEBUG_CPU_TYPE",
    "OPENBLAS_CORETYPE",
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
)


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
    root = Path(__file__).resolve().parents[3]  # src/escp/records/provenance.py -> the checkout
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


@functools.cache
def cpu_model() -> str:
    """The CPU's model name as the kernel reports it (platform.processor() is often empty)."""
    try:
        with open("/proc/cpuinfo") as cpuinfo:
            for line in cpuinfo:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def cpu_kernels() -> dict[str, object]:
    """The CPU, the instruction set torch's own kernels dispatch to, whether it has the bf16
    matrix units that `--precision bf16` needs (without them the run trains in fp32), and the
    set variables that change which kernels run."""
    return {
        "model": cpu_model(),
        "torch_capability": torch.backends.cpu.get_cpu_capability(),
        "bf16_matrix_units": cpu_bf16_available(),
        "environment": {n: os.environ[n] for n in KERNEL_ENVIRONMENT if n in os.environ},
    }


def provenance() -> dict[str, object]:
    """Versions, source commit, command line, Python, host and CPU kernels of this process."""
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
        "cpu": cpu_kernels(),
    }
