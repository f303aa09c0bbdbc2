"""escp: ESCP and its baselines for environments whose dynamics change mid-episode."""

from escp import envs
from escp.algos.presets import preset
from escp.core.config import Config
from escp.errors import ConfigError
from escp.plugins import load_plugins, register_algorithm, register_suite
from escp.runs.train import train
from escp.runs.trained import export_policy, load, load_policy
from escp.training.callbacks import Callback

__version__ = "0.1.0"
load_plugins()  # the installed distributions' algorithms and suites (escp/plugins.py)
__all__ = [
    "Callback",
    "Config",
    "ConfigError",
    "__version__",
    "envs",
    "export_policy",
    "load",
    "load_policy",
    "preset",
    "register_algorithm",
    "register_suite",
    "train",
]
