"""What packing seeds wins on the update: K seeds' updates as one PackedLearner.update against
K single learners' updates, in interleaved rounds in one process (medians of the rounds, CPU
time of this process, so that a busy machine slows both sides alike).

    python benchmarks/packed_speed.py [--algos escp sac] [--packs 3] [--rounds 8]

Each row: the milliseconds of one update per seed, single and packed, and their ratio (above 1:
packing wins). The paper preset on halfcheetah-gravity, on replays of random transitions.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from escp.bench import SUITE, _config, random_replay
from escp.config import replace
from escp.envs import get_suite
from escp.packed_learner import PackedLearner
from escp.replay import stack_batches
from escp.sac import Learner


def per_seed_ms(algo: str, packs: int, rounds: int, updates: int, **changes) -> tuple[float, float]:
    env = get_suite(SUITE).make("train")
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    configs = [replace(_config(algo, **changes), seed=seed) for seed in range(packs)]
    cpu = torch.device("cpu")
    singles = [Learner(c, obs_dim, act_dim, env.contexts, cpu) for c in configs]
    packed = PackedLearner(configs, obs_dim, act_dim, [env.contexts] * packs, cpu)
    replays = [random_replay(c, obs_dim, act_dim, 2_000) for c in configs]

    def single_round() -> float:
        batches = [
            [r.sample(256, s.generator) for r, s in zip(replays, singles, strict=False)]
            for _ in range(updates)
        ]
        start = time.process_time()
        for per_seed in batches:
            for learner, batch in zip(singles, per_seed, strict=False):
                learner.update(batch, 2_000)
        return (time.process_time() - start) / (updates * packs) * 1e3

    def packed_round() -> float:
        batches = [
            stack_batches(
                [r.sample(256, g) for r, g in zip(replays, packed.generators, strict=False)]
            )
            for _ in range(updates)
        ]
        start = time.process_time()
        for batch in batches:
            packed.update(batch, 2_000)
        return (time.process_time() - start) / (updates * packs) * 1e3

    single_round(), packed_round()  # warm-up: the kernel's first call, allocator pools
    times: dict[str, list[float]] = {"single": [], "packed": []}
    for index in range(rounds):
        order = (("single", single_round), ("packed", packed_round))
        for name, measure in order if index % 2 == 0 else order[::-1]:
            times[name].append(measure())
    return statistics.median(times["single"]), statistics.median(times["packed"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algos", nargs="+", default=["escp", "sac"])
    parser.add_argument("--packs", type=int, default=3)
    parser.add_argument("--rounds", type=int, default=8)
    parser.add_argument("--updates", type=int, default=10)
    parser.add_argument("--precision", nargs="+", default=["bf16", "fp32"])
    args = parser.parse_args()
    torch.set_num_threads(1)
    header = f"{'algo':<8} {'precision':<9} {'single ms':>10} {'packed ms':>10} {'gain':>6}"
    print(f"{header}  (per seed, K={args.packs})")
    for algo in args.algos:
        for precision in args.precision:
            single, packed = per_seed_ms(
                algo, args.packs, args.rounds, args.updates, precision=precision
            )
            print(
                f"{algo:<8} {precision:<9} {single:>10.2f} {packed:>10.2f} {single / packed:>6.2f}"
            )


if __name__ == "__main__":
    main()
