"""Every setting of a run, as frozen dataclasses, and the named presets.

The resolved `Config` is saved as the run's `config.json` and is the only input of a run.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import json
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
ENCODER_KINDS = ("gru", "mlp")
PRECISIONS = ("fp32", "bf16")
TRACKERS = ("none", "wandb")


@dataclass(frozen=True)
class EncoderConfig:
    """The context encoder: MLP pre-layer -> GRU -> linear -> tanh, over the last H transitions."""

    pre_hidden: int = 128
    """width of the MLP layer before the GRU"""
    gru_hidden: int = 64
    """GRU state size"""
    latent_dim: int = 2
    """dimension of the latent context z"""
    history: int = 16
    """H: transitions (s, a, s') the encoder reads, from a zero state (Eq. 7)"""
    latent_std: float = 0.01
    """std of the Gaussian around z while training and collecting; 0 when evaluating"""
    lr: float = 3e-4
    """Adam learning rate of the encoder"""
    kind: str = "gru"
    """gru (the paper's) or mlp: the fast encoder, an MLP (pre_hidden, gru_hidden widths) over
    the flattened window of the last H transitions"""
    exact_next_latent: bool = False
    """give the target policy z' from a second, gradient-free pass over exactly H transitions (as
    when acting); off: the GRU's z' continues z's pass by one step, the state after H+1
    transitions (the MLP reads the last H either way)"""
    full_history: bool = True
    """sac-rnn: carry the GRU state over the whole episode (stored in the replay; updates
    back-propagate through the last H transitions); False: read only the last H"""
    set_hidden: tuple[int, ...] = (128, 128)
    """pearl: hidden widths of the MLP that maps one transition to its Gaussian factor"""
    set_history: int = 0
    """pearl: the most recent transitions of the episode it reads (0: every one so far)"""
    set_samples: int = 16
    """pearl: transitions drawn from that history for each context in a training batch (an update
    evaluates batch x this many factors)"""


@dataclass(frozen=True)
class SACConfig:
    """Contextual SAC: actor pi(a | s, z), twin Q(s, a, z_bar_i), temperature."""

    actor_hidden: tuple[int, ...] = (128, 64)
    """hidden widths of the actor MLP"""
    critic_hidden: tuple[int, ...] = (128, 64)
    """hidden widths of each Q MLP"""
    actor_lr: float = 3e-4
    """Adam learning rate of the actor"""
    critic_lr: float = 1e-3
    """Adam learning rate of the critics"""
    gamma: float = 0.99
    """discount"""
    tau: float = 0.005
    """polyak step of the target critics"""
    batch_size: int = 256
    """windows per update"""
    init_alpha: float = 0.2
    """initial temperature (the fixed one when autotune is off)"""
    autotune_alpha: bool = True
    """learn the temperature towards the target entropy"""
    alpha_lr: float = 1e-2
    """Adam learning rate of log alpha"""
    max_alpha: float = 1.0
    """upper clamp of the learned temperature"""
    target_entropy_scale: float = 1.5
    """target entropy = -scale * action dimension"""
    stop_policy_gradient: bool = True
    """detach z in the actor so no policy gradient reaches the encoder"""
    critic_context: str = "task_mean"
    """escp and its ablations: the critic is given task_mean (z_bar of the transition's training
    task, Eq. 5) or latent (the sample's own z, detached, as osi and dm)"""


@dataclass(frozen=True)
class ObjectiveConfig:
    """The encoder objectives: ESCP's loss (Eq. 6) and its `authors` variant, and the settings of
    the baselines' objectives (dm's model, escp-curl's momentum encoder)."""

    variant: str = "paper"
    """paper: lambda * variance - logdet RBF(z_bar); authors: the released code's loss"""
    variance_weight: float = 1.0
    """lambda: weight of the within-task term (docs/escp.md: 1 beat 50 on the grid world)"""
    rbf_alpha: float = 80.0
    """paper variant: alpha of the relational matrix exp(-alpha ||z_bar_i - z_bar_j||^2)"""
    jitter: float = 1e-3
    """added to the relational matrix's diagonal"""
    ema: float = 0.995
    """eta of the moving-average latents (Eq. 5)"""
    consistency_weight: float = 50.0
    """authors variant: weight of the pooled std"""
    authors_rbf_alpha: float = 3000.0
    """authors variant: alpha of its element-wise kernel mean_d exp(-alpha (y_id - y_jd)^2)
    (the authors' gravity runs used 3000; their code's default is 80)"""
    diversity_weight: float = 0.004
    """authors variant: weight of the log-det term (the authors' gravity runs used 0.004; their
    code's default is 0.025)"""
    std_gate: float = 0.1
    """authors variant: the log-det term is dropped while the pooled std is at least this"""
    min_transitions: int = 100_000
    """authors variant: no encoder loss until the replay holds this many transitions"""
    dynamics_weight: float = 10.0
    """escp-dyn: weight W of its dynamics term W * E||f(s, a, z) - (s' - s)||^2, a model trained
    through z that orders the latent by the dynamics (objectives/dynamics.py). On the grid world
    10 took the settled error on seen winds from 0.117 (ESCP's loss alone) to 0.009
    (docs/algorithms/escp-dyn.md)"""
    dynamics_model: str = "mlp"
    """escp-dyn's dynamics model: mlp (f over [s, a, z], as dm) or affine (h(s, a) + M(s, a) z)"""
    dynamics_hidden: tuple[int, ...] = (128, 64)
    """hidden widths of the dynamics model f (escp-dyn's and the dm baseline's)"""
    contrastive_momentum: float = 0.05
    """escp-curl: step of the momentum key encoder toward the online one (CURL's 0.05)"""
    kl_weight: float = 0.1
    """pearl: weight of KL(posterior || N(0, I)) in the encoder's loss"""


@dataclass(frozen=True)
class PrompConfig:
    """promp (Rothfuss et al. 2019): a meta-learned Gaussian policy adapted by policy-gradient
    steps. On-policy: it reads none of the SAC, encoder or replay settings."""

    hidden: tuple[int, ...] = (64, 64)
    """hidden widths of the policy MLP (ProMP's)"""
    init_log_std: float = 0.0
    """initial log std of the Gaussian policy (a learned parameter, adapted with the rest)"""
    meta_batch: int = 8
    """training tasks sampled per meta-iteration"""
    episodes_per_task: int = 2
    """episodes gathered per task before each inner step and after the last one"""
    inner_steps: int = 1
    """policy-gradient adaptation steps (each on fresh episodes of the policy it adapts)"""
    inner_lr: float = 0.1
    """alpha: step size of the inner policy-gradient step"""
    outer_lr: float = 1e-3
    """Adam learning rate of the meta-update"""
    outer_steps: int = 5
    """clipped meta-objective gradient steps per meta-iteration, on the same episodes"""
    clip: float = 0.3
    """epsilon of the clipped likelihood ratio of the meta-objective"""
    target_inner_kl: float = 0.01
    """the KL penalty of each inner step's policy is halved below target/1.5, doubled above 1.5x"""
    init_kl_penalty: float = 5e-4
    """initial eta of the KL penalty"""
    discount: float = 0.99
    """discount of the returns behind the advantages"""
    adapt_episodes: int = 2
    """episodes the evaluation gathers in each test env per inner step before the evaluated one"""


@dataclass(frozen=True)
class Config:
    """One training run. `train(config, run_dir)` needs nothing else."""

    suite: str = "gridworld"
    """task suite (see `escp envs`)"""
    algo: str = "escp"
    """algorithm (registry name)"""
    seed: int = 0
    """seeds the tasks, the networks, the replay sampling and every env"""
    train_tasks: int = 0
    """number of training tasks (0: the suite's; 25 on gridworld is every wind, so every test
    wind is seen in training)"""
    total_steps: int = 25_000
    """environment steps of training"""
    random_steps: int = 1_000
    """steps of uniform random actions at the start"""
    learning_starts: int = 1_000
    """steps before the first update"""
    updates_per_step: int = 1
    """gradient updates per environment step"""
    replay_capacity: int = 1_000_000
    """replay size in transitions"""
    eval_every: int = 5_000
    """steps between evaluations during training (0: only at the end)"""
    eval_envs: int = 16
    """environments per setting in the evaluations during training (the final one uses all test
    tasks)"""
    final_eval_envs: int = 0
    """environments per setting in the final evaluation (0: every task of the split)"""
    checkpoint_every: int = 5_000
    """steps between checkpoints (each written at the next episode end)"""
    device: str = "auto"
    """auto (cuda when present), cpu or cuda"""
    threads: int = 1
    """torch CPU threads (0: torch's default, one per core). On 2 cores, 2 threads train ESCP
    1.1x faster alone but 6x slower beside any other busy process (`escp bench`,
    docs/speed.md), so 1 is the default; for a single run alone on a bigger machine, try up to
    the cores"""
    track: str = "none"
    """none, or wandb: every scalar of metrics.csv to Weights & Biases as well (`pip install -e
    ".[track]"`; WANDB_MODE=offline keeps it on disk, `wandb sync` sends it later)"""
    track_project: str = "escp"
    """the Weights & Biases project of `--track wandb`"""
    precision: str = "bf16"
    """bf16: the context encoder's products over all steps of a window in bfloat16 while
    training, where the CPU has bf16 matrix units (elsewhere fp32, said at the start; measured
    no worse over 3 seeds on both grid worlds, docs/speed.md); or fp32. Parameters, optimizer
    state, the recurrence, acting and the losses stay float32"""
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    sac: SACConfig = field(default_factory=SACConfig)
    objective: ObjectiveConfig = field(default_factory=ObjectiveConfig)
    promp: PrompConfig = field(default_factory=PrompConfig)

    def __post_init__(self):
        validate(self)


def _check(condition: bool, name: str, accepted: str, value: object) -> None:
    if not condition:
        raise ConfigError(f"{name} must be {accepted}, got {value!r}")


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


def setting_types(section: object = Config, prefix: str = "") -> dict[str, str]:
    """Every setting's dotted name -> its declared type ("int", "float", "tuple[int, ...]")."""
    types: dict[str, str] = {}
    for f in fields(section):
        if f.type in SETTING_TYPES:
            types[prefix + f.name] = f.type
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
        kind = SETTING_TYPES[f.type]
        if not kind.accepts(value):
            raise ConfigError(f"{prefix}{f.name} must be {kind.accepted}, got {value!r}")


def validate(config: Config) -> None:
    """Raise ConfigError naming the first field whose value is not accepted. The algorithm's
    name is the registry's to check (algos.check_algo, where a configuration comes in)."""
    from escp.envs.suites import SUITES

    _check_types(config)
    check_choice("suite", config.suite, SUITES)
    check_choice("device", config.device, ("auto", "cpu", "cuda"))
    check_choice("precision", config.precision, PRECISIONS)
    check_choice("track", config.track, TRACKERS)
    _check(
        re.fullmatch(r"[A-Za-z0-9._-]{1,128}", config.track_project) is not None,
        "track_project",
        "a W&B project name (letters, digits, '.', '_', '-'; at most 128)",
        config.track_project,
    )
    check_choice("objective.variant", config.objective.variant, OBJECTIVE_VARIANTS)
    check_choice("objective.dynamics_model", config.objective.dynamics_model, DYNAMICS_MODELS)
    check_choice("sac.critic_context", config.sac.critic_context, CRITIC_CONTEXTS)
    check_choice("encoder.kind", config.encoder.kind, ENCODER_KINDS)
    for name in ("total_steps", "updates_per_step", "replay_capacity", "eval_envs"):
        _check(getattr(config, name) >= 1, name, "an integer >= 1", getattr(config, name))
    for name in (
        "random_steps",
        "learning_starts",
        "eval_every",
        "checkpoint_every",
        "threads",
        "final_eval_envs",
        "train_tasks",
        "seed",
    ):
        _check(getattr(config, name) >= 0, name, "an integer >= 0", getattr(config, name))
    enc, sac, obj = config.encoder, config.sac, config.objective
    for name in ("pre_hidden", "gru_hidden", "latent_dim", "history"):
        _check(getattr(enc, name) >= 1, f"encoder.{name}", "an integer >= 1", getattr(enc, name))
    _check(enc.latent_std >= 0, "encoder.latent_std", ">= 0", enc.latent_std)
    for name in ("lr",):
        _check(getattr(enc, name) > 0, f"encoder.{name}", "> 0", getattr(enc, name))
    for name in ("actor_lr", "critic_lr", "alpha_lr", "init_alpha", "max_alpha"):
        _check(getattr(sac, name) > 0, f"sac.{name}", "> 0", getattr(sac, name))
    _check(sac.batch_size >= 2, "sac.batch_size", "an integer >= 2", sac.batch_size)
    _check(
        sac.target_entropy_scale > 0,
        "sac.target_entropy_scale",
        "> 0",
        sac.target_entropy_scale,
    )
    _check(0 <= sac.gamma < 1, "sac.gamma", "in [0, 1)", sac.gamma)
    _check(0 < sac.tau <= 1, "sac.tau", "in (0, 1]", sac.tau)
    for name in ("actor_hidden", "critic_hidden"):
        widths = getattr(sac, name)
        _check(len(widths) >= 1 and min(widths) >= 1, f"sac.{name}", "widths >= 1", widths)
    _check(0 <= obj.ema < 1, "objective.ema", "in [0, 1)", obj.ema)
    _check(obj.kl_weight >= 0, "objective.kl_weight", ">= 0", obj.kl_weight)
    _check(enc.set_history >= 0, "encoder.set_history", "an integer >= 0", enc.set_history)
    _check(enc.set_samples >= 1, "encoder.set_samples", "an integer >= 1", enc.set_samples)
    _check(
        len(enc.set_hidden) >= 1 and min(enc.set_hidden) >= 1,
        "encoder.set_hidden",
        "widths >= 1",
        enc.set_hidden,
    )
    _check(
        0 < obj.contrastive_momentum <= 1,
        "objective.contrastive_momentum",
        "in (0, 1]",
        obj.contrastive_momentum,
    )
    positive = (
        "variance_weight",
        "rbf_alpha",
        "authors_rbf_alpha",
        "jitter",
        "consistency_weight",
        "diversity_weight",
        "std_gate",
    )
    for name in positive:
        _check(getattr(obj, name) > 0, f"objective.{name}", "> 0", getattr(obj, name))
    _check(obj.min_transitions >= 0, "objective.min_transitions", ">= 0", obj.min_transitions)
    _check(
        obj.dynamics_weight > 0,
        "objective.dynamics_weight",
        "> 0 (--algo escp is ESCP without the dynamics term)",
        obj.dynamics_weight,
    )
    for section, name in (("objective", "dynamics_hidden"), ("promp", "hidden")):
        widths = getattr(getattr(config, section), name)
        _check(len(widths) >= 1 and min(widths) >= 1, f"{section}.{name}", "widths >= 1", widths)
    _validate_promp(config.promp)


def _validate_promp(pro: PrompConfig) -> None:
    for name in ("meta_batch", "episodes_per_task", "inner_steps", "outer_steps", "adapt_episodes"):
        _check(getattr(pro, name) >= 1, f"promp.{name}", "an integer >= 1", getattr(pro, name))
    for name in ("inner_lr", "outer_lr", "target_inner_kl", "init_kl_penalty"):
        _check(getattr(pro, name) > 0, f"promp.{name}", "> 0", getattr(pro, name))
    _check(0 < pro.clip < 1, "promp.clip", "in (0, 1)", pro.clip)
    _check(0 <= pro.discount <= 1, "promp.discount", "in [0, 1]", pro.discount)
    _check(-5 <= pro.init_log_std <= 2, "promp.init_log_std", "in [-5, 2]", pro.init_log_std)


SECTIONS = {
    "encoder": EncoderConfig,
    "sac": SACConfig,
    "objective": ObjectiveConfig,
    "promp": PrompConfig,
}


def replace(config: Config, **changes: Any) -> Config:
    """A copy of `config` with fields changed; nested fields as 'sac.gamma'."""
    top = {k: v for k, v in changes.items() if "." not in k}
    nested: dict[str, dict[str, Any]] = {}
    for key, value in changes.items():
        if "." in key:
            section, name = key.split(".", 1)
            nested.setdefault(section, {})[name] = value
    for section, values in nested.items():
        current = getattr(config, section, None)
        if not is_dataclass(current):
            raise ConfigError(f"unknown config section {section!r}")
        _check_names(type(current), values, section + ".")
        top[section] = dataclasses.replace(current, **values)
    _check_names(Config, top, "")
    return dataclasses.replace(config, **top)


def _check_names(cls: type, values: dict[str, Any], prefix: str) -> None:
    names = {f.name for f in fields(cls)}
    for key in values:
        if key not in names:
            valid = ", ".join(prefix + n for n in sorted(names))
            raise ConfigError(f"unknown setting {prefix + key!r}; valid settings: {valid}")


def to_dict(config: Config) -> dict[str, Any]:
    """The configuration as plain JSON-able data."""
    return dataclasses.asdict(config)


def from_dict(data: dict[str, Any]) -> Config:
    """Rebuild a Config from `to_dict` output; unknown or ill-typed keys raise ConfigError."""
    if not isinstance(data, dict):
        raise ConfigError(f"a configuration must be a JSON object, got {type(data).__name__}")
    try:
        sections = {}
        for f in fields(Config):
            if f.name in SECTIONS:
                cls = SECTIONS
                section = data.get(f.name, {})
                if not isinstance(section, dict):
                    raise ConfigError(
                        f"configuration section {f.name!r} must be a JSON object, got "
                        f"{type(section).__name__}"
                    )
                section = dict(section)
                _check_names(cls[f.name], section, f.name + ".")
                for setting in fields(cls[f.name]):  # JSON has lists, the config tuples
                    if setting.name in section:
                        kind = SETTING_TYPES[setting.type]
                        section[setting.name] = kind.from_json(section[setting.name])
                sections[f.name] = cls[f.name](**section)
        top = {k: v for k, v in data.items() if k not in sections}
        _check_names(Config, top, "")
        return Config(**top, **sections)
    except TypeError as error:
        raise ConfigError(f"invalid configuration: {error}") from error


def diff(a: Config, b: Config) -> list[str]:
    """Lines 'name: a -> b' for every setting that differs."""
    flat_a, flat_b = flatten(to_dict(a)), flatten(to_dict(b))
    return [f"{k}: {flat_a[k]!r} -> {flat_b[k]!r}" for k in flat_a if flat_a[k] != flat_b[k]]


def flatten(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in data.items():
        if isinstance(value, dict):
            out.update(flatten(value, f"{prefix}{key}."))
        else:
            out[prefix + key] = value
    return out


def dumps(config: Config) -> str:
    """config.json text."""
    return json.dumps(to_dict(config), indent=2) + "\n"


def setting_docs(section: type = Config, prefix: str = "") -> dict[str, str]:
    """Every setting's dotted name -> its docstring (the string under its field)."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(section)))
    body = tree.body[0].body
    docs: dict[str, str] = {}
    for node, after in zip(body, [*body[1:], None], strict=True):
        if not (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)):
            continue
        name = node.target.id
        if name in SECTIONS and not prefix:
            docs.update(setting_docs(SECTIONS[name], f"{name}."))
        elif isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant):
            docs[prefix + name] = " ".join(str(after.value.value).split())
    return docs
