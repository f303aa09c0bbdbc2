"""What packing seeds wins on the update: K seeds' updates as one stacked update
(seed_group.PackedSeeds) against K single learners' updates, in interleaved rounds in one
process (medians of the rounds).

    python benchmarks/packed_speed.py [--algos escp sac] [--packs 3] [--rounds 8]
    python benchmarks/packed_speed.py --device cuda --packs 1 2 4 8 16   # the GPU table

Each row: the milliseconds of one update per seed, single and packed, and their ratio (above 1:
packing wins). The paper preset on halfcheetah-gravity, on replays of random transitions. On
the CPU the time is this process's CPU time, so that a busy machine slows both sides alike; on
a GPU it is wall time, synchronised after each round.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from escp.algos import ALGOS, make_learner
from escp.bench import SUITE, _config, random_replay
from escp.core.config import replace
from escp.core.replay import Batch, stack_batches
from escp.envs import get_suite
from escp.training.seed_group import PackedSeeds


def _clock(device: torch.device):
    if device.type == "cuda":

        def wall() -> float:
            torch.cuda.synchronize(device)
            return time.perf_counter()

        return wall
    return time.process_time


def per_seed_ms(
    algo: str, packs: int, rounds: int, updates: int, device: torch.device, **changes
) -> tuple[float, float]:
    """(single, packed) milliseconds per seed per update."""
    env = get_suite(SUITE).make("train")
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    configs = [replace(_config(algo, **changes), seed=seed) for seed in range(packs)]
    singles = [make_learner(c, obs_dim, act_dim, env.contexts, device) for c in configs]
    replays = [random_replay(s.context.batch_history, obs_dim, act_dim, 2_000) for s in singles]
    samplers = [torch.Generator().manual_seed(seed) for seed in range(packs)]  # on the CPU
    clock = _clock(device)

    def sample(index: int) -> Batch:  # drawn on the CPU, moved before the clock starts
        batch = replays[index].sample(256, samplers[index])
        return Batch(*(None if t is None else t.to(device) for t in batch))

    def single_round() -> float:
        batches = [[sample(k) for k in range(packs)] for _ in range(updates)]
        start = clock()
        for per_seed in batches:
            for learner, batch in zip(singles, per_seed, strict=True):
                learner.update(batch, 2_000)
        return (clock() - start) / (updates * packs) * 1e3

    if packs == 1:  # a pack of one: the single learner is the reference and the row
        single_round()
        times = [single_round() for _ in range(rounds)]
        return statistics.median(times), statistics.median(times)
    packed = PackedSeeds(
        configs, obs_dim, act_dim, [env.contexts] * packs, device, ALGOS[configs[0].algo].context
    ).learner  # the stacked learner: one update for all K seeds

    def packed_round() -> float:
        batches = [stack_batches([sample(k) for k in range(packs)]) for _ in range(updates)]
        start = clock()
        for batch in batches:
            packed.update(batch, 2_000)
        return (clock() - start) / (updates * packs) * 1e3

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
    parser.add_argument("--packs", nargs="+", type=int, default=[3])
    parser.add_argument("--rounds", type=int, default=8)
    parser.add_argument("--updates", type=int, default=10)
    parser.add_argument("--precision", nargs="+", default=["bf16", "fp32"])
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args()
    torch.set_num_threads(1)
    device = torch.device(args.device)
    header = (
        f"{'algo':<8} {'precision':<9} {'K':>3} {'single ms':>10} {'packed ms':>10} {'gain':>6}"
    )
    print(f"{header}  (per seed, on {device})")
    for algo in args.algos:
        for precision in args.precision:
            for packs in args.packs:
                single, packed = per_seed_ms(
                    algo, packs, args.rounds, args.updates, device, precision=precision
                )
                gain = single / packed
                print(
                    f"{algo:<8} {precision:<9} {packs:>3} {single:>10.2f} {packed:>10.2f} "
                    f"{gain:>6.2f}",
                    flush=True,
                )


if __name__ == "__main__":
    main()
