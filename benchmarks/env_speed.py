"""Steps/s of the non-stationary wrapper beside the bare gymnasium HalfCheetah-v5, in one run.

    python benchmarks/env_speed.py [--steps 20000] [--repeats 5]

All envs come from gym.make (the same inner wrappers) and take the same pre-drawn actions.
"default task" runs the wrapper with gravity at its default (u = 0), so its ratio to the bare env
is the wrapper's own cost; "changing" switches among the test tasks every 100 steps, so it adds
the simulator's cost of other gravities (a heavier cheetah has more contacts to solve). Rounds
alternate between the envs so that machine noise hits all; medians and ratios are printed.
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import numpy as np

import escp


def steps_per_second(env: gym.Env, actions: np.ndarray) -> float:
    env.reset(seed=0)
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    return len(actions) / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    envs = {
        "bare HalfCheetah-v5": gym.make("HalfCheetah-v5"),
        "wrapper, default task": escp.envs.make("halfcheetah-gravity", tasks=np.zeros((1, 1))),
        "wrapper, test tasks changing/100": escp.envs.make(
            "halfcheetah-gravity", split="test", changing=True, period=100
        ),
    }
    actions = np.random.default_rng(0).uniform(-1, 1, (args.steps, 6)).astype(np.float32)
    rates: dict[str, list[float]] = {name: [] for name in envs}
    for _ in range(args.repeats):
        for name, env in envs.items():
            rates[name].append(steps_per_second(env, actions))
    medians = {name: statistics.median(values) for name, values in rates.items()}
    bare = medians["bare HalfCheetah-v5"]
    print(
        f"{'env':34s} {'steps/s':>8s}  {'/ bare':>6s}   (median of {args.repeats} x {args.steps})"
    )
    for name, rate in medians.items():
        print(f"{name:34s} {rate:8.0f}  {rate / bare:6.3f}")


if __name__ == "__main__":
    main()
