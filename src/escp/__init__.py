"""escp: ESCP and its baselines for environments whose dynamics change mid-episode."""

from escp import envs
from escp.callbacks import Callback
from escp.config import Config
from escp.errors import ConfigError
from escp.presets import preset
from escp.train import train
from escp.trained import export_policy, load, load_policy

__version__ = "0.1.0"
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
    "train",
]
