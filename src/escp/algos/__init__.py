"""Algorithms as registry entries over the one contextual-SAC core.

An entry says what the policy and the critic are given as context and what trains it (a
context model, escp.learner.contexts, built from an encoder and an encoder objective,
escp.objectives); the SAC update is shared. Baselines add entries; they never copy the training
loop. Each entry has a module of its own here (`escp.py`, `osi.py`, ...: its settings type,
composed of the sections of escp/core/config.py it reads, its context model and its `SPEC`): a
setting it does not have is refused (never a silent no-op), and its builder reads nothing else.
`spec.py` says what an entry is, `encoders.py` holds what entries share, `registry.py` looks
them up, `upgrades.py` reads stored configurations of every earlier form and `presets.py` holds
every preset value.
"""

from escp.algos.dm import DmConfig, DmEncoder
from escp.algos.encoders import (
    make_encoder_context,
    make_window_encoder,
    uses_bf16,
)
from escp.algos.escp import EscpConfig
from escp.algos.escp_curl import EscpCurlConfig
from escp.algos.escp_dyn import EscpDynConfig
from escp.algos.escp_no_ce import EscpNoCeConfig, NoLossSAC
from escp.algos.osi import OsiConfig, OsiEncoder
from escp.algos.pearl import PearlConfig
from escp.algos.promp import PrompConfig
from escp.algos.registry import (
    ALGOS,
    check_algo,
    check_config,
    check_settings,
    every_setting,
    make_learner,
    make_trainer,
    packable,
)
from escp.algos.sac_rnn import SacRnnConfig, SacRnnEncoder
from escp.algos.spec import AlgoSpec
from escp.algos.upgrades import CRITIC_READS_LATENT, stored_config, upgrade_stored_config

__all__ = [
    "ALGOS",
    "CRITIC_READS_LATENT",
    "AlgoSpec",
    "DmConfig",
    "DmEncoder",
    "EscpConfig",
    "EscpCurlConfig",
    "EscpDynConfig",
    "EscpNoCeConfig",
    "NoLossSAC",
    "OsiConfig",
    "OsiEncoder",
    "PearlConfig",
    "PrompConfig",
    "SacRnnConfig",
    "SacRnnEncoder",
    "check_algo",
    "check_config",
    "check_settings",
    "every_setting",
    "make_encoder_context",
    "make_learner",
    "make_trainer",
    "make_window_encoder",
    "packable",
    "stored_config",
    "upgrade_stored_config",
    "uses_bf16",
]
