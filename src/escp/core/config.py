"""Every setting of a run, as frozen dataclasses: each field with its default, its docstring
and the check of its values (`setting`), in the sections that entries share (SAC's, the
encoders', the objectives') and the run types (`Config`, what every run has; `OffPolicyConfig`
with the replay and SAC; `WindowEncoderConfig` with `--precision`); the one table of their
types (SETTING_TYPES) that validation, loading and the CLI share; `replace` for changed copies;
`Values`, typed preset values.

Each entry's settings type (in its module of escp/algos/) derives from a run type and names its
sections. The resolved config is saved as the run's `config.json` (config_io.py) and is the only
input of a run; the named presets are escp/algos/presets.py's.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import math
import re
import textwrap
from collections.abc import Callable
from dataclasses import dataclass, field, fields, is_dataclass
from typing import Any

from escp.errors import ConfigError, check_choice

OBJECTIVE_VARIANTS = ("paper", "authors")
DYNAMICS_MODELS = ("affine", "mlp")
CRITIC_CONTEXTS = ("task_mean", "latent")
TARGET_LATENTS = ("next", "reused")
OSI_TARGETS = ("authors", "context")
STEP_INPUTS = ("transition", "authors")
ENCODER_KINDS = ("gru", "mlp")
PRECISIONS = ("fp32", "bf16")
TRACKERS = ("none", "wandb")


@dataclass(frozen=True)
class Check:
    """What a setting's value must be beyond its type, beside the field it checks:
    `name: int = setting(16, AT_LEAST_1)`. `choices` (a callable: the suites are only known
    once they are registered) makes it a choice among names."""

    accepts: Callable[[Any], bool]
    accepted: str  # "an integer >= 1", for "history must be an integer >= 1, got 0"
    choices: Callable[[], Any] | None = None

    def __call__(self, name: str, value: object) -> None:
        """Raise ConfigError unless `value` is accepted for the setting `name`."""
        if self.choices is not None:
            check_choice(name, value, self.choices())
        elif not self.accepts(value):
            raise ConfigError(f"{name} must be {self.accepted}, got {value!r}")


def one_of(choices: Any) -> Check:
    """A choice among `choices` (or what the callable `choices` returns)."""
    return Check(lambda v: True, "", choices if callable(choices) else lambda: choices)


def setting(default: Any, check: Check | None = None) -> Any:
    """A field of a section with its default and the check of its values."""
    return field(default=default, metadata={"check": check} if check else {})


def _suites() -> Any:
    from escp.envs.suites import SUITES  # the registry of suites, which imports this module

    return SUITES


AT_LEAST_0 = Check(lambda v: v >= 0, "an integer >= 0")
AT_LEAST_1 = Check(lambda v: v >= 1, "an integer >= 1")
POSITIVE = Check(lambda v: v > 0, "> 0")
NON_NEGATIVE = Check(lambda v: v >= 0, ">= 0")
WIDTHS = Check(lambda widths: len(widths) >= 1 and min(widths) >= 1, "widths >= 1")
WANDB_PROJECT = Check(
    lambda name: re.fullmatch(r"[A-Za-z0-9._-]{1,128}", name) is not None,
    "a W&B project name (letters, digits, '.', '_', '-'; at most 128)",
)


# The sections. Each is a group of settings that some entries share; an entry's settings type
# (in its module of escp/algos/) composes the ones it reads, so a setting it does not have cannot
# be passed to it. A section built from smaller ones inherits their fields, each defined once.


@dataclass(frozen=True)
class EncoderRate:
    """How fast an encoder learns."""

    lr: float = setting(3e-4, POSITIVE)
    """Adam learning rate of the encoder"""


@dataclass(frozen=True)
class LatentSize:
    """The size of a latent the entry chooses (osi's is the context's)."""

    latent_dim: int = setting(2, AT_LEAST_1)
    """dimension of the latent context z"""


@dataclass(frozen=True)
class TransitionGRU(EncoderRate):
    """A GRU over transitions: MLP pre-layer -> GRU -> linear, over the last H transitions."""

    pre_hidden: int = setting(128, AT_LEAST_1)
    """width of the MLP layer before the GRU"""
    gru_hidden: int = setting(64, AT_LEAST_1)
    """GRU state size"""
    history: int = setting(16, AT_LEAST_1)
    """H: transitions (s, a, s') the encoder reads, from a zero state (Eq. 7)"""
    latent_std: float = setting(0.01, NON_NEGATIVE)
    """std of the Gaussian around z while training and collecting; 0 when evaluating"""


@dataclass(frozen=True)
class WindowReading:
    """How a window encoder reads its window (the encoder of escp, osi, dm and the ablations)."""

    kind: str = setting("gru", one_of(ENCODER_KINDS))
    """gru (the paper's) or mlp: the fast encoder, an MLP (pre_hidden, gru_hidden widths) over
    the flattened window of the last H transitions"""
    exact_next_latent: bool = False
    """give the target policy z' from a second, gradient-free pass over exactly H transitions (as
    when acting); off: the GRU's z' continues z's pass by one step, the state after H+1
    transitions (the MLP reads the last H either way)"""
    step_input: str = setting("transition", one_of(STEP_INPUTS))
    """what one step of the encoder reads: transition, (s_k, a_k, s_k+1); or authors, (s_k,
    a_k-1), the state reached and the action that led to it, as the authors' encoder (the
    last H of them end at the current state; at an episode's first steps theirs also reads
    (s_0, 0), here the window's zero rows stand before the first transition)"""


@dataclass(frozen=True)
class EpisodeMemory:
    """A recurrent state carried over the whole episode (the paper's baselines)."""

    full_history: bool = True
    """carry the GRU state over the whole episode (stored in the replay; updates start from it
    and back-propagate through the last H transitions), as the paper's baselines (the authors'
    rnn_fix_length 0); False: read only the last H from a zero state, ESCP's truncated
    history"""

    def check_together(self, section: str, algo: str) -> None:
        """ConfigError for the window encoder's settings (where the section has them) that a
        state carried over the episode cannot honour."""
        if not self.full_history:
            return
        window_form = (
            f"pass --{section}.full-history False (--algo {algo} then reads ESCP's window)"
        )
        if getattr(self, "kind", "gru") == "mlp":
            raise ConfigError(
                f"--{section}.kind mlp reads a window of the last H transitions and cannot carry "
                f"a state over the episode: with it, {window_form}"
            )
        if getattr(self, "exact_next_latent", False):
            raise ConfigError(
                f"--{section}.exact-next-latent is the window's second pass; over the whole "
                f"episode z' is already the state after one more transition: with it, "
                f"{window_form}"
            )


@dataclass(frozen=True)
class EscpEncoder(WindowReading, LatentSize, TransitionGRU):
    """ESCP's context encoder: MLP pre-layer -> GRU -> linear -> tanh, over the last H
    transitions from a zero state."""


@dataclass(frozen=True)
class TransitionSet(LatentSize, EncoderRate):
    """pearl's encoder: a Gaussian factor of each transition, multiplied into a posterior."""

    set_hidden: tuple[int, ...] = setting((128, 128), WIDTHS)
    """hidden widths of the MLP that maps one transition to its Gaussian factor"""
    set_history: int = setting(0, AT_LEAST_0)
    """the most recent transitions of the episode it reads (0: every one so far)"""
    set_samples: int = setting(16, AT_LEAST_1)
    """transitions drawn from that history for each context in a training batch (an update
    evaluates batch x this many factors)"""


@dataclass(frozen=True)
class SACSettings:
    """SAC: actor pi(a | s, z), twin Q(s, a, c), temperature (z and c the entry's contexts)."""

    actor_hidden: tuple[int, ...] = setting((128, 64), WIDTHS)
    """hidden widths of the actor MLP"""
    critic_hidden: tuple[int, ...] = setting((128, 64), WIDTHS)
    """hidden widths of each Q MLP"""
    actor_lr: float = setting(3e-4, POSITIVE)
    """Adam learning rate of the actor"""
    critic_lr: float = setting(1e-3, POSITIVE)
    """Adam learning rate of the critics"""
    gamma: float = setting(0.99, Check(lambda v: 0 <= v < 1, "in [0, 1)"))
    """discount"""
    tau: float = setting(0.005, Check(lambda v: 0 < v <= 1, "in (0, 1]"))
    """polyak step of the target critics"""
    batch_size: int = setting(256, Check(lambda v: v >= 2, "an integer >= 2"))
    """windows per update"""
    init_alpha: float = setting(0.2, POSITIVE)
    """initial temperature (the fixed one when autotune is off)"""
    autotune_alpha: bool = True
    """learn the temperature towards the target entropy"""
    alpha_lr: float = setting(1e-2, POSITIVE)
    """Adam learning rate of log alpha"""
    max_alpha: float = setting(1.0, POSITIVE)
    """upper clamp of the learned temperature"""
    target_entropy_scale: float = setting(1.5, POSITIVE)
    """target entropy = -scale * action dimension"""


@dataclass(frozen=True)
class TargetLatent:
    """Where a critic that reads a latent finds it at s'."""

    target_latent: str = setting("next", one_of(TARGET_LATENTS))
    """where the critic reads the latent (osi, dm, --sac.critic-context latent): the TD target's
    context at s' is next (z' of the window ending at s', as the policy's there and as the
    authors' code) or reused (z of s, from the window before: what such runs trained before
    2026-12-21, which stored configs without this setting load as)"""


@dataclass(frozen=True)
class CriticContext:
    """What ESCP's critic is given."""

    critic_context: str = setting("task_mean", one_of(CRITIC_CONTEXTS))
    """the critic is given task_mean (z_bar of the transition's training task, Eq. 5) or latent
    (the sample's own z, detached, as osi and dm)"""


@dataclass(frozen=True)
class EncoderSAC(TargetLatent, SACSettings):
    """SAC over an encoder's latent that the policy gradient may train (osi, dm)."""

    stop_policy_gradient: bool = True
    """detach z in the actor so no policy gradient reaches the encoder"""


@dataclass(frozen=True)
class EscpSAC(CriticContext, EncoderSAC):
    """ESCP's contextual SAC: the policy sees z, the critic z_bar (or z)."""


@dataclass(frozen=True)
class MovingAverage:
    """The moving-average latent of each training task (Eq. 5), z_bar, kept by every encoder
    objective: ESCP's critic reads it, and the report's latent figures."""

    ema: float = setting(0.995, Check(lambda v: 0 <= v < 1, "in [0, 1)"))
    """eta of the moving-average latents (Eq. 5)"""


@dataclass(frozen=True)
class EscpLoss(MovingAverage):
    """ESCP's encoder loss (Eq. 6) and its `authors` variant."""

    variant: str = setting("paper", one_of(OBJECTIVE_VARIANTS))
    """paper: lambda * variance - logdet RBF(z_bar); authors: the released code's loss"""
    variance_weight: float = setting(1.0, POSITIVE)
    """lambda: weight of the within-task term (docs/escp.md: 1 beat 50 on the grid world)"""
    rbf_alpha: float = setting(80.0, POSITIVE)
    """paper variant: alpha of the relational matrix exp(-alpha ||z_bar_i - z_bar_j||^2)"""
    jitter: float = setting(1e-3, POSITIVE)
    """added to the relational matrix's diagonal"""
    consistency_weight: float = setting(50.0, POSITIVE)
    """authors variant: weight of the pooled std"""
    authors_rbf_alpha: float = setting(3000.0, POSITIVE)
    """authors variant: alpha of its element-wise kernel mean_d exp(-alpha (y_id - y_jd)^2)
    (the authors' gravity runs used 3000; their code's default is 80)"""
    diversity_weight: float = setting(0.004, POSITIVE)
    """authors variant: weight of the log-det term (the authors' gravity runs used 0.004; their
    code's default is 0.025)"""
    std_gate: float = setting(0.1, POSITIVE)
    """authors variant: the log-det term is dropped while the pooled std is at least this"""
    min_transitions: int = setting(100_000, NON_NEGATIVE)
    """authors variant: no encoder loss until the replay holds this many transitions"""


@dataclass(frozen=True)
class DynamicsModel:
    """A model f(s, a, z) of s' - s (dm's objective, and escp-dyn's second term)."""

    dynamics_hidden: tuple[int, ...] = setting((128, 64), WIDTHS)
    """hidden widths of the dynamics model f"""


@dataclass(frozen=True)
class EscpDynLoss(DynamicsModel, EscpLoss):
    """escp-dyn's loss: ESCP's plus a dynamics model trained through z."""

    dynamics_weight: float = setting(
        10.0, Check(lambda v: v > 0, "> 0 (--algo escp is ESCP without the dynamics term)")
    )
    """weight W of the dynamics term W * E||f(s, a, z) - (s' - s)||^2, a model trained through z
    that orders the latent by the dynamics (objectives/dynamics.py). On the grid world 10 took
    the settled error on seen winds from 0.117 (ESCP's loss alone) to 0.009
    (docs/algorithms/escp-dyn.md)"""
    dynamics_model: str = setting("mlp", one_of(DYNAMICS_MODELS))
    """the dynamics model: mlp (f over [s, a, z], as dm) or affine (h(s, a) + M(s, a) z)"""


@dataclass(frozen=True)
class DmObjective(DynamicsModel, MovingAverage):
    """dm's objective: the dynamics model's error, through z."""


@dataclass(frozen=True)
class OsiObjective(MovingAverage):
    """osi's objective: regression of the true context."""

    osi_target: str = setting("authors", one_of(OSI_TARGETS))
    """what the encoder regresses. authors: each varying parameter's value min-max normalised
    over the training range to [0, 1], linear in the parameter (a multiplier 1.5**u for
    MuJoCo, the wind for the grid world), through the encoder's tanh, as the authors' code;
    context: info["context"] itself (u / L, [-1, 1] in training), no tanh"""


@dataclass(frozen=True)
class ContrastiveLoss(MovingAverage):
    """escp-curl's objective: InfoNCE with a momentum key encoder."""

    contrastive_momentum: float = setting(0.05, Check(lambda v: 0 < v <= 1, "in (0, 1]"))
    """step of the momentum key encoder toward the online one (CURL's 0.05)"""


@dataclass(frozen=True)
class PosteriorKL:
    """pearl's objective: the critic's loss through z, plus a KL to the prior."""

    kl_weight: float = setting(0.1, NON_NEGATIVE)
    """weight of KL(posterior || N(0, I)) in the encoder's loss"""


@dataclass(frozen=True)
class PrompSettings:
    """promp (Rothfuss et al. 2019): a meta-learned Gaussian policy adapted by policy-gradient
    steps. On-policy: it reads none of the SAC, encoder or replay settings."""

    hidden: tuple[int, ...] = setting((64, 64), WIDTHS)
    """hidden widths of the policy MLP (ProMP's)"""
    init_log_std: float = setting(0.0, Check(lambda v: -5 <= v <= 2, "in [-5, 2]"))
    """initial log std of the Gaussian policy (a learned parameter, adapted with the rest)"""
    meta_batch: int = setting(8, AT_LEAST_1)
    """training tasks sampled per meta-iteration"""
    episodes_per_task: int = setting(2, AT_LEAST_1)
    """episodes gathered per task before each inner step and after the last one"""
    inner_steps: int = setting(1, AT_LEAST_1)
    """policy-gradient adaptation steps (each on fresh episodes of the policy it adapts)"""
    inner_lr: float = setting(0.1, POSITIVE)
    """alpha: step size of the inner policy-gradient step"""
    outer_lr: float = setting(1e-3, POSITIVE)
    """Adam learning rate of the meta-update"""
    outer_steps: int = setting(5, AT_LEAST_1)
    """clipped meta-objective gradient steps per meta-iteration, on the same episodes"""
    clip: float = setting(0.3, Check(lambda v: 0 < v < 1, "in (0, 1)"))
    """epsilon of the clipped likelihood ratio of the meta-objective"""
    target_inner_kl: float = setting(0.01, POSITIVE)
    """the KL penalty of each inner step's policy is halved below target/1.5, doubled above 1.5x"""
    init_kl_penalty: float = setting(5e-4, POSITIVE)
    """initial eta of the KL penalty"""
    discount: float = setting(0.99, Check(lambda v: 0 <= v <= 1, "in [0, 1]"))
    """discount of the returns behind the advantages"""
    adapt_episodes: int = setting(2, AT_LEAST_1)
    """episodes the evaluation gathers in each test env per inner step before the evaluated one"""


# The run types. `Config` is what every run has; an entry's settings type (escp/algos/)
# derives from the one of these its training loop reads, adding its sections.


@dataclass(frozen=True)
class Config:
    """One training run: the settings every entry has. `train(config, run_dir)` needs nothing
    else; the config is of its algorithm's own type (escp/algos/: `escp algos`, or
    `escp.preset(...)`, which builds it)."""

    suite: str = setting("gridworld", one_of(_suites))
    """task suite (see `escp envs`)"""
    algo: str = "escp"
    """algorithm (registry name)"""
    seed: int = setting(0, AT_LEAST_0)
    """seeds the tasks, the networks, the replay sampling and every env"""
    train_tasks: int = setting(0, AT_LEAST_0)
    """number of training tasks (0: the suite's; 25 on gridworld is every wind, so every test
    wind is seen in training)"""
    total_steps: int = setting(25_000, AT_LEAST_1)
    """environment steps of training"""
    eval_every: int = setting(5_000, AT_LEAST_0)
    """steps between evaluations during training (0: only at the end)"""
    eval_envs: int = setting(16, AT_LEAST_1)
    """environments per setting in the evaluations during training (the final one uses all test
    tasks)"""
    final_eval_envs: int = setting(0, AT_LEAST_0)
    """environments per setting in the final evaluation (0: every task of the split)"""
    checkpoint_every: int = setting(5_000, AT_LEAST_0)
    """steps between checkpoints (each written at the next episode end)"""
    device: str = setting("auto", one_of(("auto", "cpu", "cuda")))
    """auto (cuda when present), cpu or cuda"""
    threads: int = setting(1, AT_LEAST_0)
    """torch CPU threads (0: torch's default, one per core). On 2 cores, 2 threads train ESCP
    1.1x faster alone but 6x slower beside any other busy process (`escp bench`,
    docs/speed.md), so 1 is the default; for a single run alone on a bigger machine, try up to
    the cores"""
    track: str = setting("none", one_of(TRACKERS))
    """none, or wandb: every scalar of metrics.csv to Weights & Biases as well (`pip install -e
    ".[track]"`; WANDB_MODE=offline keeps it on disk, `wandb sync` sends it later)"""
    track_project: str = setting("escp", WANDB_PROJECT)
    """the Weights & Biases project of `--track wandb`"""

    def __post_init__(self):
        validate(self)


@dataclass(frozen=True)
class OffPolicyConfig(Config):
    """A run of the replay-based SAC learner (every entry but promp): the replay and SAC."""

    algo: str = "sac"
    random_steps: int = setting(1_000, AT_LEAST_0)
    """steps of uniform random actions at the start"""
    learning_starts: int = setting(1_000, AT_LEAST_0)
    """steps before the first update"""
    updates_per_step: int = setting(1, AT_LEAST_1)
    """gradient updates per environment step"""
    replay_capacity: int = setting(1_000_000, AT_LEAST_1)
    """replay size in transitions"""
    sac: SACSettings = field(default_factory=SACSettings)


@dataclass(frozen=True)
class WindowEncoderConfig(OffPolicyConfig):
    """A run whose encoder reads windows (escp, its ablations, osi, dm): the precision of its
    products. Its entry adds the encoder (a `WindowReading` section) and the rest."""

    precision: str = setting("bf16", one_of(PRECISIONS))
    """bf16: the context encoder's products over all steps of a window in bfloat16 while
    training, where the CPU has bf16 matrix units (elsewhere fp32, said at the start; measured
    no worse over 3 seeds on both grid worlds, docs/speed.md); or fp32. Parameters, optimizer
    state, the recurrence, acting and the losses stay float32"""


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _parse_bool(word: str) -> bool:
    if word.lower() not in ("true", "false"):
        raise ValueError(word)
    return word.lower() == "true"


@dataclass(frozen=True)
class SettingType:
    """One declared type of a setting, the one place that knows it: what a value must be
    (validation and loading), how a flag's words become one (the CLI), and how JSON holds it."""

    accepts: Callable[[object], bool]
    accepted: str  # for validation's messages: "an integer"
    takes: str  # for a flag's messages: "--x takes an integer"
    parse: Callable[[Any], object]  # a flag's word (its words, `many`) -> the value, or ValueError
    many: bool = False  # the flag takes several words
    from_json: Callable[[object], object] = lambda value: value  # JSON's list -> a tuple


SETTING_TYPES: dict[str, SettingType] = {
    "int": SettingType(_is_int, "an integer", "an integer", int),
    "float": SettingType(
        lambda v: isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v),
        "a finite number",
        "a number",
        float,
    ),
    "bool": SettingType(
        lambda v: isinstance(v, bool), "true or false", "True or False", _parse_bool
    ),
    "str": SettingType(lambda v: isinstance(v, str), "a string", "a name", str),
    "tuple[int, ...]": SettingType(
        lambda v: isinstance(v, tuple) and all(_is_int(w) for w in v),
        "a list of integers",
        "integers (e.g. {flag} 128 64)",
        lambda words: tuple(int(word) for word in words),
        many=True,
        from_json=lambda value: tuple(value) if isinstance(value, list) else value,
    ),
}


def kind_of(f: dataclasses.Field) -> str:
    """A field's declared type by name ("int", "tuple[int, ...]", a section's class name),
    whether its module wrote annotations as strings (`from __future__ import annotations`) or
    as types."""
    if isinstance(f.type, str):
        return f.type
    return f.type.__name__ if isinstance(f.type, type) else str(f.type)


def is_section(f: dataclasses.Field) -> bool:
    """The field holds a section (a dataclass of settings), not one setting."""
    return kind_of(f) not in SETTING_TYPES


def setting_types(section: type, prefix: str = "") -> dict[str, str]:
    """Every setting's dotted name -> its declared type ("int", "float", "tuple[int, ...]"), of
    a run type (an entry's settings type) or a section."""
    types: dict[str, str] = {}
    for f in fields(section):
        if not is_section(f):
            types[prefix + f.name] = kind_of(f)
        else:  # a section: its dataclass is the field's default factory
            types.update(setting_types(f.default_factory, f"{prefix}{f.name}."))
    return types


def _check_types(section: object, prefix: str = "") -> None:
    """Raise ConfigError for the first field whose value has the wrong type (2500.5 steps)."""
    for f in fields(section):
        value = getattr(section, f.name)
        if is_dataclass(value):
            _check_types(value, f"{prefix}{f.name}.")
            continue
        kind = SETTING_TYPES[kind_of(f)]
        if not kind.accepts(value):
            raise ConfigError(f"{prefix}{f.name} must be {kind.accepted}, got {value!r}")


def validate(config: Config) -> None:
    """Raise ConfigError naming the first field whose value is not accepted: its type, then the
    check beside each field (`setting`), in the order of the fields. The algorithm's name is
    the registry's to check (algos.check_algo, where a configuration comes in)."""
    _check_types(config)
    _check_values(config)
    for f in fields(config):  # then the settings of a section that exclude each other
        section = getattr(config, f.name)
        if is_dataclass(section) and hasattr(section, "check_together"):
            section.check_together(f.name, config.algo)


def _check_values(section: object, prefix: str = "") -> None:
    for f in fields(section):
        value = getattr(section, f.name)
        if is_dataclass(value):
            _check_values(value, f"{prefix}{f.name}.")
        elif "check" in f.metadata:
            f.metadata["check"](prefix + f.name, value)


def replace(config: Config, **changes: Any) -> Config:
    """A copy of `config` with fields changed; nested fields as 'sac.gamma' or as a section's
    dict, sac={"gamma": 0.9}."""
    top: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = {}
    for key, value in changes.items():
        if "." in key:
            section, name = key.split(".", 1)
            nested.setdefault(section, {})[name] = value
        elif isinstance(value, dict) and is_dataclass(getattr(config, key, None)):
            nested.setdefault(key, {}).update(value)
        else:
            top[key] = value
    for section, values in nested.items():
        current = getattr(config, section, None)
        if not is_dataclass(current):
            raise ConfigError(
                f"--algo {config.algo} has no settings {section}.*; its sections: "
                f"{', '.join(_sections(type(config))) or 'none'}"
            )
        check_names(type(current), values, section + ".")
        top[section] = dataclasses.replace(current, **values)
    check_names(type(config), top, "")
    return dataclasses.replace(config, **top)


def _sections(cls: type) -> list[str]:
    return [f.name for f in fields(cls) if is_section(f)]


class Values:
    """Preset values for the settings of one section type (or of a run type, for its top-level
    settings), given to every run whose settings have that section: `Values(TransitionGRU,
    history=8)` sets the history of every encoder that is a GRU over transitions. A name the
    section does not have fails where the values are written (escp/algos/presets.py)."""

    def __init__(self, section: type, **values: Any):
        check_names(section, values, "")
        self.section, self.values = section, values

    def apply(self, config: Config) -> Config:
        """`config` with these values where it has the section; as it is otherwise."""
        if isinstance(config, self.section):
            return dataclasses.replace(config, **self.values)
        for f in fields(config):
            part = getattr(config, f.name)
            if isinstance(part, self.section):
                changed = dataclasses.replace(part, **self.values)
                return dataclasses.replace(config, **{f.name: changed})
        return config

    def __repr__(self) -> str:
        shown = ", ".join(f"{k}={v!r}" for k, v in self.values.items())
        return f"Values({self.section.__name__}, {shown})"


def check_names(cls: type, values: dict[str, Any], prefix: str) -> None:
    names = {f.name for f in fields(cls)}
    for key in values:
        if key not in names:
            valid = ", ".join(prefix + n for n in sorted(names))
            raise ConfigError(f"unknown setting {prefix + key!r}; valid settings: {valid}")


def setting_docs(section: type, prefix: str = "") -> dict[str, str]:
    """Every setting's dotted name -> its docstring (the string under its field, in the class
    that defines the field: a section built from smaller ones has theirs)."""
    own: dict[str, str] = {}
    for cls in reversed(section.__mro__):
        if is_dataclass(cls):
            own.update(_field_docs(cls))
    docs: dict[str, str] = {}
    for f in fields(section):
        if not is_section(f):
            if f.name in own:
                docs[prefix + f.name] = own[f.name]
        else:
            docs.update(setting_docs(f.default_factory, f"{prefix}{f.name}."))
    return docs


def _field_docs(cls: type) -> dict[str, str]:
    """The docstrings under the fields that `cls` itself writes."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body
    docs: dict[str, str] = {}
    for node, after in zip(body, [*body[1:], None], strict=True):
        if not (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)):
            continue
        if isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant):
            docs[node.target.id] = " ".join(str(after.value.value).split())
    return docs
