"""escp: ESCP and its baselines for environments whose dynamics change mid-episode."""

from escp import envs
from escp.errors import ConfigError

__version__ = "0.1.0"
__all__ = ["ConfigError", "__version__", "envs"]
