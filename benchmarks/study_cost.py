"""What a tier of the HalfCheetah study costs on this machine: each run's training rate (env
steps/s, one env step and one update each, the paper preset, one torch thread) beside
Stable-Baselines3's SAC timed in the same rounds, and the core-hours of 3 seeds x 300,000 steps
(docs/study-halfcheetah.md; the tiers are escp.bench.STUDY_TIERS).

    python benchmarks/study_cost.py [--tier 1|1b|2|3] [--precision fp32|bf16] [--rounds 4]
        [--steps 600] [--escp-rate R]

The runs are warmed up, then timed in interleaved rounds (bench.interleaved_training_rates),
so a slow spell of the machine falls on all of them alike; a rate is its median round. Run it on
an idle machine. Beside busy processes, `--escp-rate R` (escp's rate measured on the idle
machine in one process, e.g. `study_tier1_rates.escp.single` of `escp bench`, not its packed
rate) times tier 1's `escp` in the same rounds and scales every rate by R / its measured rate
(bench.scaled_to_idle): an estimate of the idle figures, which assumes the slowdown falls on
every run alike.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace

import torch

from escp.bench import (
    STUDY_TIERS,
    Budget,
    interleaved_training_rates,
    scaled_to_idle,
    study_core_hours,
)
from escp.core.nets import cpu_bf16_available

REFERENCE = "escp (tier 1)"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tier", choices=sorted(STUDY_TIERS), default="1")
    parser.add_argument("--precision", choices=("fp32", "bf16"), default="fp32")
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--steps", type=int, default=600, help="timed steps per run, all rounds")
    parser.add_argument("--escp-rate", type=float, help="escp's env steps/s on the idle machine")
    args = parser.parse_args()
    torch.set_num_threads(1)
    if args.precision == "bf16" and not cpu_bf16_available():
        print("this CPU has no bf16 matrix units: the runs train in fp32")
    budget = Budget(warm_steps=1000, e2e_steps=args.steps, e2e_rounds=args.rounds)
    precision = {"precision": args.precision}
    tier = STUDY_TIERS[args.tier]
    runs = {name: replace(run, changes=run.changes | precision) for name, run in tier.items()}
    if args.escp_rate is not None:
        runs[REFERENCE] = replace(STUDY_TIERS["1"]["escp"], changes=precision)
    rates = interleaved_training_rates(runs, budget)
    sb3 = rates.pop("sb3")  # SB3's SAC, timed in the same rounds
    if args.escp_rate is not None:
        scale = args.escp_rate / rates[REFERENCE]
        print(f"rates scaled by {scale:.2f}: escp's idle {args.escp_rate} / measured here")
        rates = scaled_to_idle(rates, REFERENCE, args.escp_rate)
    print(json.dumps({name: round(rate, 1) for name, rate in rates.items()}, indent=1))
    print(f"SB3 SAC (reference, same rounds, unscaled): {sb3:.1f} env steps/s")
    hours = study_core_hours(rates, tuple(tier))
    print(f"tier {args.tier}: {hours:.1f} core-hours ({len(tier)} runs x 3 seeds x 300,000 steps)")


if __name__ == "__main__":
    main()
