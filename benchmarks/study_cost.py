"""What the HalfCheetah study's first tier costs on this machine: each entry's training rate
(env steps/s, one env step and one update each, the paper preset, one torch thread) beside
Stable-Baselines3's SAC timed in the same rounds, and the core-hours of 3 seeds x 300,000 steps
(docs/study-halfcheetah.md).

    python benchmarks/study_cost.py [--precision fp32|bf16] [--rounds 4] [--steps 600]

The entries are warmed up, then timed in interleaved rounds (bench.interleaved_training_rates),
so a slow spell of the machine falls on all of them alike; a rate is its median round. Run it on
an idle machine: beside a busy process the figures say little.
"""

from __future__ import annotations

import argparse
import json

import torch

from escp.bench import STUDY_TIER1, Budget, TimedRun, interleaved_training_rates, study_core_hours
from escp.nets import cpu_bf16_available


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--precision", choices=("fp32", "bf16"), default="fp32")
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--steps", type=int, default=600, help="timed steps per entry, all rounds")
    args = parser.parse_args()
    torch.set_num_threads(1)
    if args.precision == "bf16" and not cpu_bf16_available():
        print("this CPU has no bf16 matrix units: the entries train in fp32")
    budget = Budget(warm_steps=1000, e2e_steps=args.steps, e2e_rounds=args.rounds)
    entries = {algo: TimedRun(algo, {"precision": args.precision}) for algo in STUDY_TIER1}
    rates = interleaved_training_rates(entries, budget)
    reference = rates.pop("sb3")  # SB3's SAC, timed in the same rounds: the reference
    print(json.dumps({k: round(v, 1) for k, v in rates.items()}, indent=1))
    print(f"SB3 SAC (reference, same rounds): {reference:.1f} env steps/s")
    print(f"tier 1: {study_core_hours(rates):.1f} core-hours")


if __name__ == "__main__":
    main()
