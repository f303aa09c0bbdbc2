"""escp: ESCP and its baselines for environments whose dynamics change mid-episode."""

from escp import envs
from escp.callbacks import Callback
from escp.config import Config
from escp.errors import ConfigError
from escp.plugins import load_plugins, register_algorithm, register_suite
from escp.presets import preset
from escp.train import train
from escp.trained import export_policy, load, load_policy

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
