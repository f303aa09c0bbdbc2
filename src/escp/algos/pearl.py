"""pearl (the paper's baseline, Rakelly et al. 2019): a Gaussian posterior over the episode's
transitions, sampled for the policy and trained through the critic's loss plus a KL."""

from __future__ import annotations

from dataclasses import dataclass, field

from escp.algos.spec import AlgoSpec
from escp.core.config import OffPolicyConfig, PosteriorKL, TransitionSet
from escp.envs.suites import get_suite
from escp.learner.contexts import ContextModel, PearlContext


@dataclass(frozen=True)
class PearlConfig(OffPolicyConfig):
    """pearl: a posterior over the episode's transitions, trained through the critic + KL."""

    algo: str = "pearl"
    encoder: TransitionSet = field(default_factory=TransitionSet)
    objective: PosteriorKL = field(default_factory=PosteriorKL)


def context_model(config: PearlConfig, obs_dim, act_dim, task_contexts, device) -> ContextModel:
    return PearlContext(config, obs_dim, act_dim, get_suite(config.suite).episode_steps, device)


SPEC = AlgoSpec(
    "pearl",
    context_model,
    "PEARL: a posterior over the episode's transitions, trained through the critic + KL",
    PearlConfig,
    packable=False,
)
