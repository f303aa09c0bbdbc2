"""Algorithms as registry entries over the one contextual-SAC core.

An entry says what the policy and the critic are given as context and what trains it (a context
model, escp.contexts, built from an encoder and an encoder objective, escp.objectives); the SAC
update is shared. Baselines add entries here; they never copy the training loop. Each entry has
its own settings type, composed of the sections of escp/config.py it reads: a setting it does
not have is refused (never a silent no-op), and its builder reads nothing else.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from escp.config import (
    Config,
    ContrastiveLoss,
    CriticContext,
    DmObjective,
    EncoderSAC,
    EpisodeMemory,
    EscpDynLoss,
    EscpEncoder,
    EscpLoss,
    EscpSAC,
    LatentSize,
    MovingAverage,
    OffPolicyConfig,
    OsiObjective,
    PosteriorKL,
    PrompSettings,
    SACSettings,
    TargetLatent,
    TransitionGRU,
    TransitionSet,
    WindowEncoderConfig,
    WindowReading,
    check_choice,
    replace,
    setting_types,
)
from escp.config_io import from_dict
from escp.contexts import (
    ContextFactory,
    ContextModel,
    EncoderContext,
    NoContext,
    PearlContext,
    RecurrentContext,
    TrueContext,
)
from escp.envs.suites import Suite, get_suite
from escp.errors import ConfigError
from escp.nets import (
    ContextEncoder,
    RecurrentEncoder,
    WindowEncoder,
    WindowMLPEncoder,
    cpu_bf16_available,
    transition_features,
)
from escp.objectives import (
    ContextRegression,
    ContrastiveObjective,
    DynamicsObjective,
    EncoderObjective,
    EscpObjective,
    NoObjective,
    dynamics_model,
)
from escp.promp import PrompLearner, PrompTrainer
from escp.replay_trainer import ReplayTrainer
from escp.sac import Learner
from escp.trainer_base import TrainingLoop


@dataclass(frozen=True)
class AlgoSpec:
    """One algorithm: its context model, a line for listings, its settings type (a dataclass
    deriving from `Config`: the settings it has are the ones it reads, and a flag for any other
    is refused, never a silent no-op), and how it trains: its learner and trainer, by default
    the SAC learner over its context model and the replay-based trainer.

    An on-policy entry (promp) has no context model: it brings its own learner and trainer
    and shares the envs, the evaluation and the run folders."""

    name: str
    context: ContextFactory | None
    description: str
    settings: type[Config] = OffPolicyConfig
    on_policy: bool = False
    packable: bool = True  # its seeds can train packed in one learner (ContextModel.pack)
    # where packing depends on its settings: (config) -> why it cannot be packed, or ''
    unpackable_because: Callable[[Config], str] | None = None
    # it sees the true context: its stationary reward per task is the level every method's
    # reward recovery is also measured against (report.reference_levels)
    upper_bound: bool = False
    # its latent estimates the true context, in the context's units (osi): the report draws
    # the two on one scale, where a latent of its own gets an axis of its own
    latent_is_context: bool = False
    # (preset base, preset name, suite) -> its own budget, where it trains by other units
    budget: Callable[[Config, str, Suite], Config] | None = None
    # An entry without a context model brings its own learner and trainer, both (promp's):
    # (config, obs_dim, act_dim, training tasks' contexts [M, C], device) -> its learner, with
    # agent(obs_dim, low, high), eval(), state_dict() and load_state_dict();
    # (config, run_dir, progress) -> its trainer, one seed a run.
    learner: Callable[[Config, int, int, np.ndarray, torch.device], Any] | None = None
    trainer: Callable[[Config, Path, bool], TrainingLoop] | None = None

    @property
    def window_encoder(self) -> bool:
        """It reads a window through the encoder of `--encoder.*`: what `--precision` reaches."""
        return issubclass(self.settings, WindowEncoderConfig)

    @property
    def reads(self) -> tuple[str, ...]:
        """Every setting it has (dotted names): its settings type's."""
        return tuple(setting_types(self.settings))

    def config(self, **values: Any) -> Config:
        """Its settings type with `values` (top-level ones; `replace` for dotted names)."""
        return self.settings(**{"algo": self.name, **values})

    def __post_init__(self) -> None:
        own = (self.learner is not None, self.trainer is not None)
        if own != (self.context is None,) * 2:
            raise ValueError(
                f"{self.name}: an entry names a context model (for the shared SAC learner and "
                "the replay trainer) or its own learner and trainer, both; not a mix"
            )
        if not (isinstance(self.settings, type) and issubclass(self.settings, Config)):
            raise ValueError(f"{self.name}: settings must be a dataclass deriving from Config")
        if issubclass(self.settings, OffPolicyConfig) == (self.context is None):
            raise ValueError(
                f"{self.name}: an entry over the SAC learner has settings deriving from "
                "OffPolicyConfig; one with its own learner and trainer, from Config"
            )

    @property
    def sac_based(self) -> bool:
        """It trains the shared SAC learner over its context model: what packing, bf16
        products and `escp export` work on."""
        return self.context is not None

    @property
    def can_pack(self) -> bool:
        """Its seeds can train packed in one learner (packing is the SAC learner's)."""
        return self.sac_based and self.packable

    def make_learner(
        self, config: Config, obs_dim: int, act_dim: int, task_contexts, device: torch.device
    ) -> Any:
        """Its learner: to train with, or to load a run's checkpoint into (escp.trained)."""
        if self.learner is not None:
            return self.learner(config, obs_dim, act_dim, task_contexts, device)
        return Learner(config, obs_dim, act_dim, task_contexts, device, self.context)

    def make_trainer(
        self,
        config: Config,
        run_dir: Path,
        progress: bool = True,
        seeds: tuple[int, ...] | None = None,
        run_dirs: list[Path] | None = None,
    ) -> TrainingLoop:
        """Its trainer of one run, or of `seeds` packed in one learner (each into run_dir/
        seed-S, or into `run_dirs`); ConfigError, before anything is built, where it cannot
        be packed."""
        if seeds is not None and not self.packs(config):
            raise ConfigError(self.packing_refusal(config))
        if self.trainer is not None:
            return self.trainer(config, run_dir, progress)
        return ReplayTrainer(config, run_dir, progress, seeds, run_dirs, make_context=self.context)

    def packs(self, config: Config) -> bool:
        """Whether seeds of `config` can train packed in one learner."""
        return self.can_pack and not (self.unpackable_because and self.unpackable_because(config))

    def packing_refusal(self, config: Config) -> str:
        if self.on_policy:
            why = "it trains on-policy, without the replay-based learner"
        elif not self.sac_based:
            why = "it trains with a learner of its own, not the shared SAC learner"
        elif self.unpackable_because and self.unpackable_because(config):
            why = self.unpackable_because(config)
        else:
            why = "its context model trains one seed at a time"
        return (
            f"--algo {self.name} cannot be packed: {why}; run its seeds as separate runs "
            "(escp sweep without --pack)"
        )


def _episode_memory_unpackable(config: Config) -> str:
    """osi's and dm's paper form carries one seed's GRU state over each episode."""
    if config.encoder.full_history:
        return (
            "its GRU carries one seed's state over the episode (--encoder.full-history False, "
            "ESCP's window, packs)"
        )
    return ""


def _promp_budget(base: Config, name: str, suite: Suite) -> Config:
    """promp's own budget: on-policy, it needs far more env steps than the replay-based entries,
    and each costs far less (no update per step; docs/algorithms/promp.md)."""
    if name == "quick":  # two meta-iterations of two tasks, one episode before and after a step
        steps = 2 * 2 * (base.promp.inner_steps + 1) * suite.episode_steps
        return replace(
            base,
            total_steps=steps,
            eval_every=0,
            eval_envs=4,
            checkpoint_every=steps // 2,
            **{"promp.meta_batch": 2, "promp.episodes_per_task": 1, "promp.adapt_episodes": 1},
        )
    steps = 5_000_000 if suite.is_gridworld else 20_000_000
    return replace(base, total_steps=steps, eval_every=steps // 10, checkpoint_every=steps // 20)


def packable(config: Config) -> bool:
    """Whether seeds of `config` can train packed in one learner (seed_group.py)."""
    return ALGOS[config.algo].packs(config)


def uses_bf16(config: Config) -> bool:
    """`--precision bf16` on a CPU that has bf16 matrix units (else the run trains in fp32)."""
    return config.precision == "bf16" and cpu_bf16_available()


def make_window_encoder(
    config: Config, obs_dim: int, act_dim: int, latent_dim: int | None = None, bounded=True
) -> WindowEncoder:
    """The windowed encoder of `--encoder.kind`: the GRU, or the MLP over the whole window."""
    enc = config.encoder
    features = transition_features(obs_dim, act_dim)
    latent_dim = enc.latent_dim if latent_dim is None else latent_dim
    bf16 = uses_bf16(config)
    skip = obs_dim if enc.step_input == "authors" else 0  # (a, s') of each (s, a, s')
    if enc.kind == "mlp":
        hidden = (enc.pre_hidden, enc.gru_hidden)
        return WindowMLPEncoder(features, enc.history, hidden, latent_dim, bounded, bf16, skip)
    return ContextEncoder(features, enc.pre_hidden, enc.gru_hidden, latent_dim, bounded, bf16, skip)


def make_encoder_context(
    config: Config,
    encoder: WindowEncoder,
    objective: EncoderObjective,
    task_contexts: np.ndarray,
    device: torch.device,
    *,
    actor_gradient: bool | None = None,
    critic_reads_task_mean: bool | None = None,
    episode_memory: bool = False,
) -> EncoderContext:
    """Where an entry leaves a choice (None), the run's settings decide it."""
    if actor_gradient is None:
        actor_gradient = not config.sac.stop_policy_gradient
    if critic_reads_task_mean is None:
        critic_reads_task_mean = config.sac.critic_context == "task_mean"
    return EncoderContext(
        config,
        encoder,
        objective,
        len(task_contexts),
        device,
        actor_gradient=actor_gradient,
        critic_reads_task_mean=critic_reads_task_mean,
        episode_memory=episode_memory,
    )


# The entries' settings types and context models. A type derives from the run type its loop
# reads (OffPolicyConfig; WindowEncoderConfig where its encoder reads windows, for
# `--precision`) and names its sections; the builder reads nothing else.


@dataclass(frozen=True)
class EscpConfig(WindowEncoderConfig):
    """escp: ESCP's encoder, its contextual SAC and its loss (Eq. 6)."""

    algo: str = "escp"
    encoder: EscpEncoder = field(default_factory=EscpEncoder)
    sac: EscpSAC = field(default_factory=EscpSAC)
    objective: EscpLoss = field(default_factory=EscpLoss)


def _escp(config: EscpConfig, obs_dim, act_dim, task_contexts, device) -> ContextModel:
    objective = EscpObjective(config.objective)
    encoder = make_window_encoder(config, obs_dim, act_dim)
    return make_encoder_context(config, encoder, objective, task_contexts, device)


@dataclass(frozen=True)
class EscpDynConfig(EscpConfig):
    """escp-dyn: ESCP's, with a dynamics model through z in its loss."""

    algo: str = "escp-dyn"
    objective: EscpDynLoss = field(default_factory=EscpDynLoss)


def _escp_dyn(config: EscpDynConfig, obs_dim, act_dim, task_contexts, device) -> ContextModel:
    obj = config.objective
    model = dynamics_model(
        obj.dynamics_model, obs_dim, act_dim, config.encoder.latent_dim, obj.dynamics_hidden
    )
    encoder = make_window_encoder(config, obs_dim, act_dim)
    return make_encoder_context(config, encoder, EscpObjective(obj, model), task_contexts, device)


@dataclass(frozen=True)
class NoLossSAC(CriticContext, TargetLatent, SACSettings):
    """escp-no-ce's SAC: the policy gradient reaches z (it is what trains the encoder)."""


@dataclass(frozen=True)
class EscpNoCeConfig(WindowEncoderConfig):
    """escp-no-ce: ESCP without its encoder loss; the moving averages are still kept."""

    algo: str = "escp-no-ce"
    encoder: EscpEncoder = field(default_factory=EscpEncoder)
    sac: NoLossSAC = field(default_factory=NoLossSAC)
    objective: MovingAverage = field(default_factory=MovingAverage)


def _escp_no_ce(config: EscpNoCeConfig, obs_dim, act_dim, task_contexts, device) -> ContextModel:
    encoder = make_window_encoder(config, obs_dim, act_dim)
    objective = NoObjective(config.objective.ema)  # the actor's loss trains the encoder
    context = make_encoder_context
    return context(config, encoder, objective, task_contexts, device, actor_gradient=True)


@dataclass(frozen=True)
class EscpCurlConfig(EscpConfig):
    """escp-curl: ESCP with a contrastive loss in place of its own."""

    algo: str = "escp-curl"
    objective: ContrastiveLoss = field(default_factory=ContrastiveLoss)


def _escp_curl(config: EscpCurlConfig, obs_dim, act_dim, task_contexts, device) -> ContextModel:
    encoder = make_window_encoder(config, obs_dim, act_dim)
    objective = ContrastiveObjective(
        encoder,
        config.encoder.latent_dim,
        config.objective.contrastive_momentum,
        config.objective.ema,
    )
    return make_encoder_context(config, encoder, objective, task_contexts, device)


def _baseline_encoder(
    config: OsiConfig | DmConfig,
    obs_dim: int,
    act_dim: int,
    latent_dim: int | None = None,
    bounded=True,
) -> ContextEncoder | WindowMLPEncoder:
    """osi's and dm's encoder: the windowed one, or with `encoder.full_history` (the paper's
    form) the same GRU carried over the whole episode."""
    if config.encoder.full_history and config.encoder.kind != "gru":
        raise ConfigError(
            f"--encoder.kind {config.encoder.kind} reads a window of the last H transitions and "
            "cannot carry a state over the episode: with it, pass --encoder.full-history False "
            f"(--algo {config.algo} then reads ESCP's window)"
        )
    return make_window_encoder(config, obs_dim, act_dim, latent_dim, bounded)


def _baseline_context(config, encoder, objective, task_contexts, device) -> ContextModel:
    """osi's and dm's context: the critic reads the sample's latent; over the whole episode
    in the paper's form (`encoder.full_history`)."""
    choices = {"critic_reads_task_mean": False, "episode_memory": config.encoder.full_history}
    return make_encoder_context(config, encoder, objective, task_contexts, device, **choices)


@dataclass(frozen=True)
class OsiEncoder(EpisodeMemory, WindowReading, TransitionGRU):
    """osi's encoder: ESCP's, whose latent is the size of the context it regresses, over the
    whole episode in the paper's form."""


@dataclass(frozen=True)
class OsiConfig(WindowEncoderConfig):
    """osi: a GRU regresses the task's parameters; the policy and the critic see the estimate."""

    algo: str = "osi"
    encoder: OsiEncoder = field(default_factory=OsiEncoder)
    sac: EncoderSAC = field(default_factory=EncoderSAC)
    objective: OsiObjective = field(default_factory=OsiObjective)


def _osi(config: OsiConfig, obs_dim, act_dim, task_contexts, device) -> ContextModel:
    contexts = np.array(task_contexts)
    authors = config.objective.osi_target == "authors"
    if authors:  # the parameters min-max normalised, through the encoder's tanh
        contexts = get_suite(config.suite).normalised_parameters(contexts)
    targets = torch.tensor(contexts, dtype=torch.float32)
    encoder = _baseline_encoder(config, obs_dim, act_dim, targets.shape[1], bounded=authors)
    objective = ContextRegression(targets, config.objective.ema)
    return _baseline_context(config, encoder, objective, task_contexts, device)


@dataclass(frozen=True)
class DmEncoder(EpisodeMemory, EscpEncoder):
    """dm's encoder: ESCP's, over the whole episode in the paper's form."""


@dataclass(frozen=True)
class DmConfig(WindowEncoderConfig):
    """dm: a GRU's z and a model f(s, a, z) predict s' - s; the policy and the critic see z."""

    algo: str = "dm"
    encoder: DmEncoder = field(default_factory=DmEncoder)
    sac: EncoderSAC = field(default_factory=EncoderSAC)
    objective: DmObjective = field(default_factory=DmObjective)


def _dm(config: DmConfig, obs_dim, act_dim, task_contexts, device) -> ContextModel:
    obj = config.objective
    encoder = _baseline_encoder(config, obs_dim, act_dim)
    objective = DynamicsObjective(
        obs_dim, act_dim, config.encoder.latent_dim, obj.dynamics_hidden, obj.ema
    )
    return _baseline_context(config, encoder, objective, task_contexts, device)


@dataclass(frozen=True)
class SacRnnEncoder(EpisodeMemory, LatentSize, TransitionGRU):
    """sac-rnn's two GRUs (the actor's and the critic's), each over the whole episode."""


@dataclass(frozen=True)
class SacRnnConfig(OffPolicyConfig):
    """sac-rnn: SAC whose actor and critic each read the episode through a GRU of their own."""

    algo: str = "sac-rnn"
    encoder: SacRnnEncoder = field(default_factory=SacRnnEncoder)


def _sac_rnn(config: SacRnnConfig, obs_dim, act_dim, task_contexts, device) -> ContextModel:
    enc = config.encoder
    features = transition_features(obs_dim, act_dim)
    actor, critic = (
        RecurrentEncoder(features, enc.pre_hidden, enc.gru_hidden, enc.latent_dim) for _ in "ac"
    )
    return RecurrentContext(config, actor, critic, device)


@dataclass(frozen=True)
class PearlConfig(OffPolicyConfig):
    """pearl: a posterior over the episode's transitions, trained through the critic + KL."""

    algo: str = "pearl"
    encoder: TransitionSet = field(default_factory=TransitionSet)
    objective: PosteriorKL = field(default_factory=PosteriorKL)


def _pearl(config: PearlConfig, obs_dim, act_dim, task_contexts, device) -> ContextModel:
    return PearlContext(config, obs_dim, act_dim, get_suite(config.suite).episode_steps, device)


def _true(config: OffPolicyConfig, obs_dim, act_dim, task_contexts, device) -> ContextModel:
    return TrueContext(torch.tensor(np.array(task_contexts), dtype=torch.float32, device=device))


def _none(config: OffPolicyConfig, obs_dim, act_dim, task_contexts, device) -> ContextModel:
    return NoContext(device)


@dataclass(frozen=True)
class PrompConfig(Config):
    """promp: its own on-policy learner; none of the SAC, encoder or replay settings."""

    algo: str = "promp"
    promp: PrompSettings = field(default_factory=PrompSettings)


ALGOS: dict[str, AlgoSpec] = {
    spec.name: spec
    for spec in (
        AlgoSpec(
            "escp",
            _escp,
            "ESCP (the paper's): variance + log-det encoder loss; policy sees z, critic z_bar",
            EscpConfig,
        ),
        AlgoSpec(
            "escp-dyn",
            _escp_dyn,
            "ESCP's loss plus dm's dynamics model through z (ours, beyond the paper)",
            EscpDynConfig,
        ),
        AlgoSpec("sac", _none, "SAC on the state alone: the lower bound"),
        AlgoSpec(
            "oracle",
            _true,
            "SAC given the true context in place of z and z_bar: the upper bound",
            upper_bound=True,
        ),
        AlgoSpec(
            "osi",
            _osi,
            "OSI (the paper's: a GRU over the whole episode regresses the normalised parameters; "
            "--encoder.full-history False: ESCP's window); policy and critic see the prediction",
            OsiConfig,
            latent_is_context=True,
            unpackable_because=_episode_memory_unpackable,
        ),
        AlgoSpec(
            "dm",
            _dm,
            "DM (the paper's: a GRU over the whole episode; --encoder.full-history False: ESCP's "
            "window) and a model f(s, a, z) predict s' - s; policy and critic see z",
            DmConfig,
            unpackable_because=_episode_memory_unpackable,
        ),
        AlgoSpec(
            "sac-rnn",
            _sac_rnn,
            "SAC-RNN: actor and critic each read the episode through their own GRU",
            SacRnnConfig,
            packable=False,
        ),
        AlgoSpec(
            "escp-no-ce",
            _escp_no_ce,
            "ESCP without its encoder loss: the policy gradient trains the encoder",
            EscpNoCeConfig,
        ),
        AlgoSpec(
            "escp-curl",
            _escp_curl,
            "ESCP with a contrastive encoder loss (same task = positive pair)",
            EscpCurlConfig,
            packable=False,
        ),
        AlgoSpec(
            "pearl",
            _pearl,
            "PEARL: a posterior over the episode's transitions, trained through the critic + KL",
            PearlConfig,
            packable=False,
        ),
        AlgoSpec(
            "promp",
            None,
            "ProMP: a meta-learned policy adapted by policy-gradient steps (on-policy)",
            PrompConfig,
            on_policy=True,
            packable=False,
            budget=_promp_budget,
            learner=PrompLearner,
            trainer=PrompTrainer,
        ),
    )
}


def every_setting() -> set[str]:
    """The dotted names of every entry's settings (the flags some entry takes)."""
    return {name for spec in ALGOS.values() for name in spec.reads}


def check_settings(algo: str, names: list[str]) -> None:
    """ConfigError for the first setting in `names` (dotted) that `algo` does not have: one
    of another entry (listing the ones of that section, or the top-level ones, it has), or
    none at all."""
    reads = ALGOS[algo].reads
    for name in names:
        if name in reads:
            continue
        flag = "--" + name.replace("_", "-")
        if name not in every_setting():
            raise ConfigError(
                f"unknown setting {flag}; `escp train --suite SUITE --algo {algo} --out DIR "
                "--help-settings` lists them"
            )
        section = name.split(".")[0] if "." in name else ""
        ours = [n for n in reads if (n.split(".")[0] == section if section else "." not in n)]
        read = ["--" + n.replace("_", "-") for n in ours]
        where = f"of the {section} settings" if section else "of the top-level settings"
        none = f"it takes no {section}.* settings"
        takes = f"{where} it takes {', '.join(read)}" if read else none
        raise ConfigError(f"{flag} is not a setting of --algo {algo}; {takes}")


def check_config(config: Config) -> None:
    """ConfigError unless `config` is of its algorithm's settings type."""
    check_algo(config.algo)
    wanted = ALGOS[config.algo].settings
    if type(config) is not wanted:
        raise ConfigError(
            f"--algo {config.algo}'s settings are a {wanted.__name__}, got a "
            f"{type(config).__name__}: build them with escp.preset(name, suite, "
            f"algo={config.algo!r}, ...) or escp.algos.ALGOS[{config.algo!r}].config(...)"
        )


def check_algo(name: str) -> None:
    """ConfigError unless `name` is a registry entry (listing them)."""
    check_choice("algo", name, ALGOS)


def make_learner(
    config: Config, obs_dim: int, act_dim: int, task_contexts, device: torch.device
) -> Any:
    """The learner of `config.algo` (AlgoSpec.make_learner)."""
    check_config(config)
    return ALGOS[config.algo].make_learner(config, obs_dim, act_dim, task_contexts, device)


def make_trainer(
    config: Config,
    run_dir: str | Path,
    progress: bool = True,
    seeds: tuple[int, ...] | None = None,
    run_dirs: list[Path] | None = None,
) -> TrainingLoop:
    """The trainer of `config.algo` (AlgoSpec.make_trainer)."""
    check_config(config)
    return ALGOS[config.algo].make_trainer(config, Path(run_dir), progress, seeds, run_dirs)


def stored_config(data: dict) -> Config:
    """The config of a stored config.json, checkpoint, exported policy or sweep's request, of
    its algorithm's settings type (upgraded to today's names and forms)."""
    if not isinstance(data, dict):
        raise ConfigError(f"a configuration must be a JSON object, got {type(data).__name__}")
    check_algo(data.get("algo", Config.algo))
    data = upgrade_stored_config(data)
    return from_dict(data, ALGOS[data.get("algo", Config.algo)].settings)


def upgrade_stored_config(data: dict) -> dict:
    """A stored config.json (or a checkpoint's config) in today's names and meanings.

    Written before `--precision`: it trained in fp32, whatever today's default. Written before
    the `escp-dyn` entry (it has no `objective.authors_rbf_alpha`, added in the same change):
    see `_upgrade_before_escp_dyn`. Written before `sac.target_latent`: a critic that read the
    latent was given z of s in the TD target too (`reused`). Written before the paper's forms
    of osi and dm (no `objective.osi_target`, added in the same change): see
    `_upgrade_before_paper_baselines`. Written before each entry had its own settings type
    (every section in every config, most of them unread): see `_own_settings`."""
    if not isinstance(data, dict) or data.get("algo", Config.algo) not in ALGOS:
        return data  # stored_config names what is wrong with it
    data = _upgrade_before_target_latent(_upgrade_before_escp_dyn(data))
    data = _upgrade_before_paper_baselines(data)
    spec = ALGOS[data.get("algo", Config.algo)]  # escp-dyn's name may be new
    if spec.window_encoder and "precision" not in data:
        data = {**data, "precision": "fp32"}
    return _own_settings(data, spec.settings)


def _own_settings(data: dict, settings: type[Config]) -> dict:
    """The settings of its type alone: a config written before the types held every entry's
    settings (each section, whether or not its entry read it). A name that is no entry's
    setting is kept, for from_dict to refuse."""
    known, own = every_setting(), set(setting_types(settings))

    def kept(name: str) -> bool:
        return name in own or name not in known  # the others: another entry's, unread

    out: dict[str, Any] = {}
    for key, value in data.items():
        if not isinstance(value, dict):
            if kept(key):
                out[key] = value
            continue
        section = {k: v for k, v in value.items() if kept(f"{key}.{k}")}
        if section or any(name.startswith(key + ".") for name in own):
            out[key] = section
    return out


def _upgrade_before_paper_baselines(data: dict) -> dict:
    """A config without `objective.osi_target`: osi and dm then read ESCP's window whatever
    `encoder.full_history` said (sac-rnn's setting alone), and osi regressed the context."""
    objective = data.get("objective", {}) if isinstance(data, dict) else None
    if not isinstance(objective, dict) or "osi_target" in objective:
        return data
    # written before the types: every objective section had ESCP's variant (dm's has not)
    if data.get("algo") not in ("osi", "dm") or "variant" not in objective:
        return data
    encoder = data.get("encoder", {})
    if not isinstance(encoder, dict):
        return data  # from_dict names what is wrong with it
    return {
        **data,
        "encoder": {**encoder, "full_history": False},
        "objective": {**objective, "osi_target": "context"},
    }


# The entries whose critic reads the sample's latent whatever `sac.critic_context` (_osi, _dm)
CRITIC_READS_LATENT = ("osi", "dm")


def _upgrade_before_target_latent(data: dict) -> dict:
    """A config without `sac.target_latent`: `reused` where the critic read the latent (the TD
    target then reused z of s at s'), today's default elsewhere (nothing read it)."""
    sac = data.get("sac", {}) if isinstance(data, dict) else None
    if not isinstance(sac, dict) or "target_latent" in sac:
        return data
    reads_latent = data.get("algo") in CRITIC_READS_LATENT or sac.get("critic_context") == "latent"
    if not reads_latent:
        return data
    return {**data, "sac": {**sac, "target_latent": "reused"}}


def _upgrade_before_escp_dyn(data: dict) -> dict:
    """A config written before the `escp-dyn` entry, in today's names; a newer one (it has
    `objective.authors_rbf_alpha`, added in the same change) as it is.

    Then `escp` with `objective.dynamics_weight` > 0 was the hybrid that is now `escp-dyn`, and
    `escp` with 0 the paper's method (the weight could be 0; today it is read by escp-dyn alone,
    which needs it > 0); the authors variant read `objective.rbf_alpha`, and its weight
    `objective.diversity_weight` had another default."""
    objective = data.get("objective") if isinstance(data, dict) else None
    if not isinstance(objective, dict) or "authors_rbf_alpha" in objective:
        return data
    if "variant" not in objective:  # an objective of today's other entries
        return data
    objective = dict(objective)
    if objective.get("variant") == "authors":  # what it read then, under the names of today
        objective["authors_rbf_alpha"] = objective.get("rbf_alpha", 80.0)
    else:  # the paper's loss reads neither: today's defaults stand in
        objective.pop("diversity_weight", None)
        objective["authors_rbf_alpha"] = EscpLoss().authors_rbf_alpha
    data = {**data, "objective": objective}
    weight = objective.get("dynamics_weight")
    if isinstance(weight, (int, float)) and not isinstance(weight, bool):
        if weight > 0 and data.get("algo") == "escp":
            data["algo"] = "escp-dyn"
        elif weight == 0:  # what no entry but the hybrid read: today's default stands in
            del objective["dynamics_weight"]
    return data
