"""A stored configuration read back: config.json, a checkpoint's, an exported policy's or a
sweep's request, of its algorithm's settings type, every earlier form upgraded to today's names
and meanings (each upgrade tested in tests/test_algos.py)."""

from __future__ import annotations

from typing import Any

from escp.algos.registry import ALGOS, check_algo, every_setting
from escp.core.config import Config, EscpLoss, setting_types
from escp.core.config_io import from_dict
from escp.errors import ConfigError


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
