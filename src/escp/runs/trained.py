"""Trained agents: from a run folder (`load`), to a file of their own (`export_policy`) and
back (`load_policy`).

`export_policy(run, file)` writes the networks that act (the actor and the context model's
encoder) with what building them needs; `load_policy(file)` gives back an Agent that acts
exactly as `load(run)`'s. No replay, no critic, no optimizer state: a few hundred kB where the
checkpoint is megabytes. The file loads with `torch.load(..., weights_only=True)`.
"""

from __future__ import annotations

import pickle
from pathlib import Path

import torch

from escp.algos import ALGOS, make_learner, stored_config
from escp.core.config import Config
from escp.core.config_io import to_dict
from escp.core.nets import Actor
from escp.errors import ConfigError
from escp.learner.agent import Agent
from escp.records import files
from escp.runs import stored
from escp.training.loop import training_env

FORMAT = "escp-policy/1"


def load(run_dir: str | Path, device: str = "cpu"):
    """The trained agent of a run: `reset()`, `act(obs, deterministic=True)`, `latent`."""
    return load_with_step(run_dir, device)[0]


def load_with_step(run_dir: str | Path, device: str = "cpu"):
    """The trained agent of a run and the training step of its checkpoint."""
    run_dir = Path(run_dir)
    config = stored.read_config(run_dir)
    state = files.load_checkpoint(run_dir)
    stored.check_checkpoint_config(run_dir, state, config)
    env = training_env(config)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    learner = make_learner(config, obs_dim, act_dim, env.contexts, torch.device(device))
    try:
        learner.load_state_dict(state["learner"])
    except (KeyError, RuntimeError, ValueError, TypeError) as error:
        raise files.RunError(
            f"the checkpoint in {run_dir} does not match its config.json: {error}"
        ) from error
    learner.eval()
    agent = learner.agent(obs_dim, env.action_space.low, env.action_space.high)
    env.close()
    return agent, int(state["step"])


def export_policy(run_dir: str | Path, out: str | Path) -> Path:
    """Write the acting part of a run's checkpoint to `out` (which must not exist yet)."""
    run_dir, out = Path(run_dir), Path(out)
    if out.exists():
        raise ConfigError(f"{out} exists; give a new file (nothing is overwritten)")
    if not out.parent.is_dir():
        raise ConfigError(f"the folder of {out} does not exist")
    config = stored.read_config(run_dir)
    if not ALGOS[config.algo].sac_based:
        raise ConfigError(
            f"--algo {config.algo} trains a learner of its own, not the SAC actor and context "
            "model that a policy file holds: it has no stand-alone policy to export; use "
            "escp.load on its run folder"
        )
    agent, step = load_with_step(run_dir)
    record = {
        "format": FORMAT,
        "config": to_dict(config),
        "step": step,
        "obs_dim": agent.obs_dim,
        "action_low": torch.tensor(agent.low),
        "action_high": torch.tensor(agent.high),
        "action_dtype": str(agent.action_dtype),
        "train_contexts": torch.tensor(agent.train_contexts),
        "networks": [module.state_dict() for module in _acting(agent)],
    }
    temporary = out.with_name(f".{out.name}.tmp")
    torch.save(record, temporary)
    temporary.replace(out)
    return out


def _acting(agent: Agent) -> list[torch.nn.Module]:
    """The modules whose weights decide the actions, in a fixed order."""
    return [agent.actor, *agent.context_model.modules()]


def load_policy(path: str | Path, device: str = "cpu") -> Agent:
    """The Agent of an exported policy: `act`, `predict`, `reset`, `latent` as `escp.load`'s."""
    return load_policy_with_config(path, device)[0]


def load_policy_with_config(path: str | Path, device: str = "cpu") -> tuple[Agent, Config, int]:
    """An exported policy's Agent, the configuration of the run it came from and the training
    step it was exported at (what evaluating it needs: the suite, the seed)."""
    path = Path(path)
    try:
        record = torch.load(path, map_location=device, weights_only=True)
    except pickle.UnpicklingError as error:  # torch's nine lines, said in one
        raise ConfigError(
            f"{path} is not a policy written by escp export: it pickles objects other than "
            "tensors, which could run code on loading, so it is not loaded"
        ) from error
    except Exception as error:  # not a torch file
        first = str(error).strip().splitlines()[:1]
        raise ConfigError(
            f"{path} is not a policy written by escp export: {first[0] if first else error!r}"
        ) from error
    if not isinstance(record, dict) or record.get("format") != FORMAT:
        raise ConfigError(f"{path} is not a policy written by escp export ({FORMAT})")
    config = stored_config(record["config"])
    low, high = record["action_low"].numpy(), record["action_high"].numpy()
    obs_dim, act_dim = int(record["obs_dim"]), len(low)
    contexts = record["train_contexts"].numpy()
    torch_device = torch.device(device)
    context = ALGOS[config.algo].context(config, obs_dim, act_dim, contexts, torch_device)
    actor = Actor(obs_dim, context.policy_dim, act_dim, config.sac.actor_hidden).to(device)
    agent = Agent(
        context,
        actor,
        obs_dim=obs_dim,
        action_low=low.astype(record["action_dtype"]),
        action_high=high.astype(record["action_dtype"]),
        device=torch_device,
        train_contexts=contexts,
    )
    modules = _acting(agent)
    if len(modules) != len(record["networks"]):
        held = len(record["networks"])
        raise ConfigError(f"{path} holds {held} networks, expected {len(modules)}")
    for module, state in zip(modules, record["networks"], strict=True):
        module.load_state_dict(state)
        module.eval()
    return agent, config, int(record["step"])
