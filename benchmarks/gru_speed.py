"""What the fused GRU recurrence and bf16 win: the encoder's forward and backward, and the whole
ESCP update, with torch.nn.GRU, the fused recurrence in fp32 and in bf16, timed in interleaved
rounds in one process (medians of the rounds).

    python benchmarks/gru_speed.py [--suite halfcheetah-gravity] [--rounds 10]

"encoder" is one latent pair (the update's encoder pass: H steps with gradient, one more
without) over a batch of 256 windows at the paper's sizes and its backward; "update" is
`Learner.update` at the paper preset on a replay of random transitions. The nn.GRU rows are the
same encoder with the fused path switched off, so each row's parameters and inputs are alike.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from escp.algos import make_learner
from escp.bench import _config, random_replay
from escp.core import fused_gru
from escp.envs import get_suite
from escp.learner.sac import Learner

VARIANTS = {"nn.GRU": ("fp32", False), "fused fp32": ("fp32", True), "fused bf16": ("bf16", True)}


def encoder_ms(learner: Learner, windows: torch.Tensor, repeats: int = 10) -> float:
    encoder = learner.context.encoder
    start = time.perf_counter()
    for _ in range(repeats):
        z, _ = encoder.pair(windows)
        z.sum().backward()
    return (time.perf_counter() - start) / repeats * 1e3


def update_ms(learner: Learner, replay, updates: int) -> float:
    batches = [
        replay.sample(learner.config.sac.batch_size, learner.generator) for _ in range(updates)
    ]
    start = time.perf_counter()
    for batch in batches:
        learner.update(batch, len(replay))
    return (time.perf_counter() - start) / updates * 1e3


def measure(suite: str, rounds: int, updates: int) -> dict[str, dict[str, list[float]]]:
    """Per variant, the encoder's and the update's milliseconds of each round."""
    env = get_suite(suite).make("train")
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    runs = {}
    for name, (precision, _) in VARIANTS.items():
        config = _config("escp", precision=precision)
        learner = make_learner(config, obs_dim, act_dim, env.contexts, torch.device("cpu"))
        replay = random_replay(config.encoder.history, obs_dim, act_dim, 2_000, suite)
        runs[name] = (learner, replay)
    learner, replay = runs["nn.GRU"]
    windows = replay.sample(learner.config.sac.batch_size, torch.Generator().manual_seed(0))
    real_uses_kernel = fused_gru.uses_kernel
    results = {name: {"encoder": [], "update": []} for name in VARIANTS}
    try:
        for round_ in range(rounds + 1):  # round 0 warms up (and builds the kernel)
            for name, (_, fused) in VARIANTS.items():
                fused_gru.uses_kernel = real_uses_kernel if fused else (lambda *_: False)
                learner, replay = runs[name]
                enc = encoder_ms(learner, windows.windows_BTD)
                upd = update_ms(learner, replay, updates)
                if round_:
                    results[name]["encoder"].append(enc)
                    results[name]["update"].append(upd)
    finally:
        fused_gru.uses_kernel = real_uses_kernel
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--suite", default="halfcheetah-gravity")
    parser.add_argument("--rounds", type=int, default=10)
    parser.add_argument("--updates", type=int, default=40, help="updates a round")
    args = parser.parse_args()
    torch.set_num_threads(1)
    results = measure(args.suite, args.rounds, args.updates)
    medians = {
        name: {part: statistics.median(values) for part, values in parts.items()}
        for name, parts in results.items()
    }
    base = medians["nn.GRU"]
    print(f"{args.suite}, batch 256, one thread, medians of {args.rounds} rounds")
    print(f"{'':12s} {'encoder ms':>11s} {'x nn.GRU':>9s} {'update ms':>10s} {'x nn.GRU':>9s}")
    for name, ms in medians.items():
        enc, upd = ms["encoder"], ms["update"]
        print(
            f"{name:12s} {enc:11.2f} {base['encoder'] / enc:9.2f} {upd:10.2f} "
            f"{base['update'] / upd:9.2f}"
        )


if __name__ == "__main__":
    main()
