"""The registry: every algorithm by name (`ALGOS`, in the order `escp algos` lists them), and
what the rest of the package asks of it: an algorithm's settings checked, its learner and its
trainer built. Each entry lives in a module of its own beside this one (its settings type, its
context model, its `SPEC`); plugins add theirs at run time (escp/plugins.py)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

import escp.algos.dm as dm
import escp.algos.escp as escp_entry
import escp.algos.escp_curl as escp_curl
import escp.algos.escp_dyn as escp_dyn
import escp.algos.escp_no_ce as escp_no_ce
import escp.algos.oracle as oracle
import escp.algos.osi as osi
import escp.algos.pearl as pearl
import escp.algos.promp as promp
import escp.algos.sac as sac
import escp.algos.sac_rnn as sac_rnn
from escp.core.config import Config, check_choice
from escp.errors import ConfigError
from escp.training.loop import TrainingLoop

ENTRIES = (escp_entry, escp_dyn, sac, oracle, osi, dm, sac_rnn, escp_no_ce, escp_curl, pearl, promp)
ALGOS = {entry.SPEC.name: entry.SPEC for entry in ENTRIES}


def packable(config: Config) -> bool:
    """Whether seeds of `config` can train packed in one learner (training/seed_group.py)."""
    return ALGOS[config.algo].packs(config)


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
