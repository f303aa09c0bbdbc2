"""Updates/s of the ESCP update at the paper's sizes, beside the same SAC update without the
encoder's gradient, in one run.

    python benchmarks/update_speed.py [--suite halfcheetah-gravity] [--updates 200] [--repeats 3]

"escp" is `Learner.update` as training runs it (encoder pass with gradient, encoder loss, critic,
actor, temperature, targets); "escp, mlp" the same with the fast encoder (`--encoder.kind mlp`,
an MLP over the flattened window of H transitions in place of the GRU). "sac part" is the same
learner with the encoder objective switched off and the encoder pass under no_grad, i.e. the
contextual SAC alone: the ratios are what the context encoder costs. All run on the same
pre-filled replay; medians of the repeats.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from escp.algos import make_learner
from escp.algos.presets import preset
from escp.bench import random_replay
from escp.core.config import replace
from escp.core.replay import ReplayBuffer
from escp.envs import get_suite
from escp.learner.sac import Learner
from escp.objectives import NoObjective


def rate(learner: Learner, replay: ReplayBuffer, updates: int) -> float:
    batches = [
        replay.sample(learner.config.sac.batch_size, learner.generator) for _ in range(updates)
    ]
    start = time.perf_counter()
    for batch in batches:
        learner.update(batch, len(replay))
    return updates / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--suite", default="halfcheetah-gravity")
    parser.add_argument("--updates", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    suite = get_suite(args.suite)
    env = suite.make()
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    config = preset("paper", args.suite, **{"objective.min_transitions": 0})
    contexts = env.contexts  # only their number matters to escp
    escp = make_learner(config, obs_dim, act_dim, contexts, torch.device("cpu"))
    fast_config = replace(config, **{"encoder.kind": "mlp"})
    fast = make_learner(fast_config, obs_dim, act_dim, contexts, torch.device("cpu"))
    sac_only = make_learner(config, obs_dim, act_dim, contexts, torch.device("cpu"))
    real_latents = sac_only.context._latents

    def latents_without_gradient(windows):
        with torch.no_grad():
            return real_latents(windows)

    sac_only.context._latents = latents_without_gradient
    sac_only.context.objective = NoObjective(config.objective.ema)  # z_bar only, no loss
    replay = random_replay(config.encoder.history, obs_dim, act_dim, 20_000, args.suite)
    learners = {"escp": escp, "escp, mlp": fast, "sac part": sac_only}
    for learner in learners.values():
        rate(learner, replay, 10)  # warm-up
    results = {name: [] for name in learners}
    for _ in range(args.repeats):
        for name, learner in learners.items():
            results[name].append(rate(learner, replay, args.updates))
    medians = {name: statistics.median(values) for name, values in results.items()}
    print(
        f"{args.suite}: obs {obs_dim}, act {act_dim}, batch {config.sac.batch_size}, "
        f"H {config.encoder.history}, torch threads {torch.get_num_threads()}"
    )
    for name, value in medians.items():
        print(f"{name:10s} {value:7.1f} updates/s")
    for name in ("escp", "escp, mlp"):
        print(f"{name} / sac part: {medians[name] / medians['sac part']:.3f}")


if __name__ == "__main__":
    main()
