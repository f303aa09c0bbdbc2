"""What a report reads: run folders (config.json, metrics.csv, eval.json) as `Run`s, and the
name of the method each one ran (`method`: its algorithm and the settings in which it differs
from its preset)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from escp.algos.presets import preset
from escp.core.config import Config
from escp.core.config_io import flatten, to_dict
from escp.errors import ConfigError
from escp.records import files
from escp.runs import stored

# the three settings of every evaluation, and their names in tables and figures
SETTING_NAMES = {"stationary": "stationary", "changing": "changing", "ood_changing": "OOD changing"}


SETTINGS = tuple(SETTING_NAMES)


# settings that do not make another method
IGNORED = ("seed", "threads", "device", "track", "track_project")


def _names(section: str, names: str) -> list[str]:
    return [f"{section}.{name}" if section else name for name in names.split()]


# The order a method's flags are written in: the settings' order from when every config held
# every entry's sections (before each entry had its own type, 2026-12-21), so that the names
# in stored reports and the `--label`s of the study's scripts stay as they were. A setting
# added since follows these, in its type's order.
FLAG_ORDER = (
    *_names(
        "",
        "suite algo seed train_tasks total_steps random_steps learning_starts updates_per_step "
        "replay_capacity eval_every eval_envs final_eval_envs checkpoint_every device threads "
        "track track_project precision",
    ),
    *_names(
        "encoder",
        "pre_hidden gru_hidden latent_dim history latent_std lr kind exact_next_latent "
        "step_input full_history set_hidden set_history set_samples",
    ),
    *_names(
        "sac",
        "actor_hidden critic_hidden actor_lr critic_lr gamma tau batch_size init_alpha "
        "autotune_alpha alpha_lr max_alpha target_entropy_scale stop_policy_gradient "
        "critic_context target_latent",
    ),
    *_names(
        "objective",
        "variant variance_weight rbf_alpha jitter ema consistency_weight authors_rbf_alpha "
        "diversity_weight std_gate min_transitions dynamics_weight dynamics_model "
        "dynamics_hidden contrastive_momentum osi_target kl_weight",
    ),
    *_names(
        "promp",
        "hidden init_log_std meta_batch episodes_per_task inner_steps inner_lr outer_lr "
        "outer_steps clip target_inner_kl init_kl_penalty discount adapt_episodes",
    ),
)


@dataclass
class Run:
    path: Path
    config: Config
    results: dict[str, Any] | None  # eval.json's results, None when the run has none
    # {setting: [(step, eval/<setting>/return_mean)]}: the evaluations during training
    curves: dict[str, list[tuple[int, float]]] = field(default_factory=dict)
    provenance: dict[str, Any] | None = None  # config.json's: what started the run
    eval_provenance: dict[str, Any] | None = None  # eval.json's: what evaluated it last
    training_seconds: float | None = None  # its processes' wall time summed (escp/records/files.py)


def find_runs(paths: list[Path]) -> list[Path]:
    """Each path a run folder or a folder holding run folders (a sweep's output); a run named
    twice, as itself and within its sweep's folder, is found once."""
    found = []
    for path in paths:
        if not path.is_dir():  # e.g. the sweep.json that `runs/grid/*` also names
            raise ConfigError(
                f"{path} is not a folder: give run folders, or a folder of runs such as a "
                "sweep's --out (its folder itself, not a glob over its files)"
            )
        if files.is_run(path):
            found.append(path)
            continue
        inner = sorted(p for p in path.iterdir() if p.is_dir() and files.is_run(p))
        if not inner:
            raise ConfigError(f"{path} is neither an escp run nor a folder of runs")
        found += inner
    unique, seen = [], set()  # a run named twice (its folder and its sweep's) counts once
    for path in found:
        if path.resolve() not in seen:
            seen.add(path.resolve())
            unique.append(path)
    return unique


def load_run(path: Path) -> Run:
    config = stored.read_config(path)
    results, evaluated = None, None
    eval_path = path / "eval.json"
    if eval_path.is_file():
        try:
            record = json.loads(eval_path.read_text(encoding="utf-8"))
            results, evaluated = record["results"], record.get("provenance")
        except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError):
            results, evaluated = None, None
    curves: dict[str, list[tuple[int, float]]] = {}
    metrics = path / "metrics.csv"
    # promp evaluates at the end of the iteration that crosses a multiple of eval_every: its
    # steps are put back on that multiple, so seeds line up
    every = config.eval_every or 1
    keys = {f"eval/{setting}/return_mean": setting for setting in SETTINGS}
    if metrics.is_file():
        for step, _, key, value in files.metric_rows(metrics):
            if key in keys:  # the final evaluation stays at the budget, off a multiple or not
                step = config.total_steps if step >= config.total_steps else step // every * every
                curves.setdefault(keys[key], []).append((step, value))
    # only a finished run's time is what it cost (one resumed towards a longer budget keeps
    # its earlier eval.json)
    seconds = files.finished_training_seconds(path)
    return Run(path, config, results, curves, _provenance(path), evaluated, seconds)


def _provenance(path: Path) -> dict[str, Any] | None:
    """config.json's provenance (what started the run), with its `resumed` list beside it."""
    try:
        data = json.loads((path / "config.json").read_text(encoding="utf-8"))
        started = data.get("provenance")
        if isinstance(started, dict) and data.get("resumed"):
            return {**started, "resumed": data["resumed"]}
        return started
    except (OSError, ValueError, AttributeError):
        return None


def method(config: Config) -> str:
    """The algorithm and the settings it reads that differ from its preset, as flags: from
    the paper preset, or from the quick one (`--preset quick` then leads) where that takes
    fewer flags."""
    own = flatten(to_dict(config))  # its type's settings: every one it reads
    later = [name for name in own if name not in FLAG_ORDER]
    order = {name: i for i, name in enumerate([*FLAG_ORDER, *later])}
    own = dict(sorted(own.items(), key=lambda item: order[item[0]]))
    readings = []
    for name in ("paper", "quick"):
        base = flatten(to_dict(preset(name, config.suite, algo=config.algo)))
        flags = [
            f"--{key.replace('_', '-')} {_flag_value(value)}"
            for key, value in own.items()
            if key not in IGNORED and value != base.get(key)
        ]
        readings.append(flags if name == "paper" else ["--preset quick", *flags])
    return " ".join([config.algo, *min(readings, key=len)])


def _flag_value(value: object) -> str:
    return " ".join(map(str, value)) if isinstance(value, (list, tuple)) else str(value)


def action_diff(results: dict, setting: str, group: str) -> dict:
    """A run's action-difference figures of one setting and task group ({} where it has none)."""
    return ((results.get(setting) or {}).get("action_diff") or {}).get(group) or {}


def latent_points(run: Run, setting: str) -> list[dict]:
    """A run's latent points of one setting (eval.json's segment means; [] where it has none)."""
    return ((run.results or {}).get(setting) or {}).get("latent_points") or []


def sees_true_context(group: list[Run]) -> bool:
    """The method is an upper-bound entry (AlgoSpec): given the true context, it infers none."""
    from escp.algos import ALGOS

    return ALGOS[group[0].config.algo].upper_bound


def regression_target(run: Run, contexts: Any) -> np.ndarray | None:
    """What the run's latent estimates at these true contexts [N, C], where it is a regression
    (osi's, AlgoSpec.latent_target: the context, or the authors' normalised parameters), in
    the latent's units [N, Z]; None where the latent is one of its own."""
    from escp.algos import ALGOS

    target_of = ALGOS[run.config.algo].latent_target
    if target_of is None:
        return None
    return target_of(run.config, np.asarray(contexts, dtype=np.float64))
