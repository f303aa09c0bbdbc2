"""Encoder objectives, one file each: what trains a context encoder (objectives/base.py).

escp: ESCP's variance + log-det loss (Eq. 6) or the authors' variant, `ESCP_LOSSES`; osi: the
true context regressed; dynamics: a model of s' - s through z (dm, and escp-dyn's term); curl:
contrastive, same task = positive pair; none: no loss of its own (the RL losses train the
encoder).
"""

from escp.objectives.base import EncoderObjective, ObjectiveOutput
from escp.objectives.curl import ContrastiveObjective
from escp.objectives.dynamics import DynamicsObjective, dynamics_model
from escp.objectives.escp import ESCP_LOSSES, EncoderStats, EscpObjective
from escp.objectives.none import NoObjective
from escp.objectives.osi import ContextRegression

__all__ = [
    "ESCP_LOSSES",
    "ContextRegression",
    "ContrastiveObjective",
    "DynamicsObjective",
    "EncoderObjective",
    "EncoderStats",
    "EscpObjective",
    "NoObjective",
    "ObjectiveOutput",
    "dynamics_model",
]
