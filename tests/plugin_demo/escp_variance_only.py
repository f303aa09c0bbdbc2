"""A plugin from outside the package, as docs/extending.md writes one: ESCP's variance term alone
(an ablation without the log-det that keeps tasks apart), offered through the entry-point group
`escp.algorithms`, and HalfCheetah with changing joint damping through `escp.suites`.
tests/test_plugins.py installs the entry points as an installed distribution's metadata would."""

from dataclasses import dataclass, field

from escp.algos import AlgoSpec, make_encoder_context, make_window_encoder
from escp.core.config import EscpEncoder, EscpSAC, MovingAverage, WindowEncoderConfig
from escp.envs.suites import Suite
from escp.objectives import EncoderObjective, ObjectiveOutput
from escp.objectives.base import moving_average, per_task, task_means


def variance_only_loss(z_BZ, task_id, zbar_MZ, seen_M, ema: float):
    """E||z - sg(z_bar_task)||^2 over the batch: (loss, updated z_bar, seen)."""
    means, counts = task_means(z_BZ, task_id, zbar_MZ.shape[-2])
    zbar, seen = moving_average(zbar_MZ, seen_M, means, counts, ema)
    loss = (z_BZ - per_task(zbar.detach(), task_id)).pow(2).sum(-1).mean(-1)
    return loss, zbar.detach(), seen


class VarianceOnly(EncoderObjective):
    def __init__(self, ema: float):
        super().__init__()
        self.ema = ema

    def forward(self, z_BZ, batch, zbar_MZ, seen_M, replay_size):
        loss, zbar, seen = variance_only_loss(z_BZ, batch.task_id, zbar_MZ, seen_M, self.ema)
        return ObjectiveOutput(loss, {"variance_only": loss.detach()}, zbar, seen)


@dataclass(frozen=True)
class VarianceOnlyConfig(WindowEncoderConfig):
    """Its settings: ESCP's encoder and contextual SAC (and --precision), and of an objective
    only the moving average's rate; any other flag is refused."""

    algo: str = "escp-variance-only"
    encoder: EscpEncoder = field(default_factory=EscpEncoder)
    sac: EscpSAC = field(default_factory=EscpSAC)
    objective: MovingAverage = field(default_factory=MovingAverage)


def variance_only_context(config: VarianceOnlyConfig, obs_dim, act_dim, task_contexts, device):
    # the package's encoder (--encoder.kind, --encoder.step-input, --precision) and context
    # (--sac.stop-policy-gradient, --sac.critic-context): every setting its type has is honoured
    encoder = make_window_encoder(config, obs_dim, act_dim)
    objective = VarianceOnly(config.objective.ema)
    return make_encoder_context(config, encoder, objective, task_contexts, device)


ALGORITHM = AlgoSpec(
    "escp-variance-only",
    variance_only_context,
    "ESCP's variance term alone (no log-det): an ablation",
    VarianceOnlyConfig,
)

SUITE = Suite(
    "halfcheetah-damping",
    "HalfCheetah-v5",
    ("dof_damping_1_dim",),  # every joint's damping scaled by one factor
    description="HalfCheetah-v5 with joint damping varying",
    preset="mujoco",  # its `paper` preset: the authors' MuJoCo budget (escp/algos/presets.py)
)
