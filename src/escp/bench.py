"""`escp bench`: escp's speed and memory beside a reference, measured in the same run.

These machines are noisy, so every figure is a ratio of two measurements taken side by side;
the absolute numbers are given with it. Keys (a contract: each `{"escp", "reference", "ratio"}`):

- env_wrapper_overhead: the non-stationary HalfCheetah vs the bare gymnasium one, steps/s;
  ratio = 1 - wrapper / bare.
- update_sac_vs_sb3, update_escp_vs_sb3: updates/s of escp's `sac` update (256x256, batch 256)
  and of ESCP's (paper sizes, H = 16, batch 256) vs Stable-Baselines3's SAC `train()` at
  256x256, batch 256.
- e2e_sac_vs_sb3, e2e_escp_vs_sb3, e2e_escp_bf16_vs_sb3, e2e_escp_fp32_vs_sb3,
  e2e_escp_fast_vs_sb3: env-steps/s of training (one update per step) on halfcheetah-gravity vs
  SB3 SAC on HalfCheetah-v5; `e2e_escp` is the default, `bf16` and `fp32` are `--precision`,
  `fast` is `--encoder.kind mlp`. All of them, and the study's entries
  below, are timed in interleaved rounds, each figure the median round.
- study_tier1_core_hours: the HalfCheetah study's first tier (3 seeds x escp, sac, oracle, osi,
  dm x 300,000 steps, paper preset) costed in core-hours of training from the measured rates of
  each entry at the default settings; reference: the same 15 runs at SB3 SAC's rate.
- eval_share: the paper preset's evaluation schedule (every 50,000 steps over 10 envs, and the
  final one over every task) as a share of its training wall time, from a timed evaluation
  and the measured ESCP training rate.
- replay_1m_mb: peak memory of a 1M-transition HalfCheetah replay (ratio: the MB figure;
  reference: SB3's ReplayBuffer), each measured in a fresh process.
- contention: ESCP's training rate beside one busy process / alone (ratio).
- threads (not a ratio): ESCP's training rate with 1 and with 2 torch threads, alone and
  beside a busy process: what the default thread count is chosen by.

SB3 is a benchmark-only dependency (`pip install -e ".[bench]"`), imported here and nowhere else.
"""

from __future__ import annotations

import dataclasses
import json
import multiprocessing
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from escp.algos import make_learner, make_trainer
from escp.algos.presets import preset
from escp.core.config import Config, EscpLoss, Values, replace
from escp.core.nets import cpu_bf16_available
from escp.core.replay import ReplayBuffer
from escp.envs import get_suite
from escp.envs.suites import quiet_model_compile
from escp.errors import ConfigError

SUITE = "halfcheetah-gravity"
WIDE = (256, 256)  # SB3's default SAC network, and escp's `sac` in the comparison
AS_SB3 = {"sac.actor_hidden": WIDE, "sac.critic_hidden": WIDE}


@dataclass(frozen=True)
class Budget:
    """How much each figure measures; `quick` is a smoke run for the tests."""

    env_steps: int = 5_000
    updates: int = 300
    repeats: int = 3
    warm_steps: int = 1_000  # transitions in the replay before timed training steps
    e2e_steps: int = 900  # per figure, over `e2e_rounds` interleaved rounds
    e2e_rounds: int = 6
    threads_steps: int = 200
    eval_envs: int = 10


QUICK = Budget(
    env_steps=200,
    updates=5,
    repeats=1,
    warm_steps=300,
    e2e_steps=10,
    e2e_rounds=1,
    threads_steps=5,
    eval_envs=1,
)


def figure(escp: float, reference: float, ratio: float, unit: str) -> dict[str, object]:
    return {
        "escp": round(escp, 3),
        "reference": round(reference, 3),
        "ratio": round(ratio, 3),
        "unit": unit,
    }


def _steps_per_second(env: gym.Env, steps: int) -> float:
    env.reset(seed=0)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(steps)]
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def env_wrapper_overhead(budget: Budget) -> dict[str, object]:
    """The wrapper's own cost: both envs run the default dynamics (task u = 0) from the same
    seeds, so they simulate the same trajectories. (Under the training tasks' gravities the
    bare env itself steps up to 30% slower or 8% faster than at the default: physics.)"""
    spec = get_suite(SUITE)
    with quiet_model_compile():
        bare = gym.make(spec.env_id)
    dim = spec.make("train").space.dim  # the task space's width (a field may vary per row)
    wrapped = spec.make("train", tasks=np.zeros((1, dim)))
    _steps_per_second(wrapped, 100), _steps_per_second(bare, 100)  # warm-up
    rates = {"wrapper": [], "bare": []}
    for _ in range(budget.repeats):
        rates["wrapper"].append(_steps_per_second(wrapped, budget.env_steps))
        rates["bare"].append(_steps_per_second(bare, budget.env_steps))
    w, b = statistics.median(rates["wrapper"]), statistics.median(rates["bare"])
    return figure(w, b, 1 - w / b, "env steps/s")


def _config(algo: str, **changes) -> Config:
    """The paper preset (of `suite`, if a change names one) at the measuring process's thread
    count (a trainer sets its own)."""
    suite = changes.pop("suite", SUITE)
    settings = {"eval_every": 0, "checkpoint_every": 0, "threads": torch.get_num_threads()}
    config = Values(EscpLoss, min_transitions=0).apply(preset("paper", suite, algo=algo))
    return replace(config, **{**settings, **changes})


def random_replay(
    history: int, obs_dim: int, act_dim: int, transitions: int, suite: str = SUITE
) -> ReplayBuffer:
    """A replay of random transitions of the suite's sizes, in its episodes, over its training
    tasks, sampled in windows of `history`: an update costs the same on it as on real data."""
    spec = get_suite(suite)
    replay = ReplayBuffer(transitions, obs_dim, act_dim, history)
    rng = np.random.default_rng(0)
    for i in range(transitions):
        replay.add(
            rng.normal(size=obs_dim),
            rng.uniform(-1, 1, act_dim),
            rng.normal(),
            rng.normal(size=obs_dim),
            False,
            (i // spec.episode_steps) % spec.num_train,
            i % spec.episode_steps == 0,
        )
    return replay


def escp_update_rate(algo: str, budget: Budget, **changes) -> float:
    """Median updates/s of `Learner.update` on a replay of random transitions."""
    config = _config(algo, **changes)
    env = get_suite(SUITE).make("train")
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    learner = make_learner(config, obs_dim, act_dim, env.contexts, torch.device("cpu"))
    history = learner.context.batch_history  # the windows its updates read (0: none)
    replay = random_replay(history, obs_dim, act_dim, max(budget.warm_steps, 2_000))
    batch_size = config.sac.batch_size

    def rate(updates: int) -> float:
        batches = [replay.sample(batch_size, learner.generator) for _ in range(updates)]
        start = time.perf_counter()
        for batch in batches:
            learner.update(batch, len(replay))
        return updates / (time.perf_counter() - start)

    rate(3)  # warm-up
    return statistics.median(rate(budget.updates) for _ in range(budget.repeats))


def _sb3_model(warm: int):
    try:
        from stable_baselines3 import SAC
    except ImportError as error:
        raise ConfigError(
            'escp bench compares with Stable-Baselines3: pip install -e ".[bench]"'
        ) from error
    with quiet_model_compile():
        env = gym.make(get_suite(SUITE).env_id)
    return SAC(
        "MlpPolicy",
        env,
        batch_size=256,
        learning_starts=warm,
        train_freq=1,
        gradient_steps=1,
        buffer_size=max(warm, 10_000) + 10_000,
        policy_kwargs={"net_arch": list(WIDE)},
        device="cpu",
        seed=0,
        verbose=0,
    )


def sb3_update_rate(budget: Budget) -> float:
    model = _sb3_model(budget.warm_steps)
    model.learn(budget.warm_steps)  # fills the buffer, no updates yet

    def rate(updates: int) -> float:
        start = time.perf_counter()
        model.train(gradient_steps=updates, batch_size=256)
        return updates / (time.perf_counter() - start)

    rate(3)
    return statistics.median(rate(budget.updates) for _ in range(budget.repeats))


def _escp_trainer(algo: str, budget: Budget, packs: int = 1, **changes):
    """A ReplayTrainer of `algo` on the suite (`packs` > 1: that many seeds packed), its warm-up
    steps and two updates done."""
    warm = budget.warm_steps
    config = _config(algo, random_steps=warm, learning_starts=warm, **changes)
    seeds = tuple(range(packs)) if packs > 1 else None
    trainer = make_trainer(config, Path("unused"), progress=False, seeds=seeds)
    for _ in range(warm + 2):
        trainer.train_step()
    return trainer


def _timed(step, steps: int) -> float:
    start = time.perf_counter()
    for _ in range(steps):
        step()
    return steps / (time.perf_counter() - start)


def escp_training_rate(algo: str, budget: Budget, steps: int | None = None, **changes) -> float:
    """Env-steps/s of `ReplayTrainer.train_step` (one env step, one update) after the warm-up
    steps."""
    trainer = _escp_trainer(algo, budget, **changes)
    return _timed(trainer.train_step, steps or budget.e2e_steps)


@dataclass(frozen=True)
class TimedRun:
    """What one figure trains: an entry, its settings, and how many seeds are packed."""

    algo: str
    changes: dict
    packs: int = 1


def interleaved_training_rates(runs: dict[str, TimedRun], budget: Budget) -> dict[str, float]:
    """Env-steps/s of training for each run (summed over its packed seeds) and for SB3's SAC
    ("sb3"): every run is warmed up first, then all are timed in turn, `e2e_rounds` rounds of
    e2e_steps / e2e_rounds steps each, and each rate is its median round. A slow spell of the
    machine then falls on every run alike instead of on whichever ran during it."""
    steps = max(1, budget.e2e_steps // budget.e2e_rounds)
    trainers = {
        key: _escp_trainer(run.algo, budget, run.packs, **run.changes) for key, run in runs.items()
    }
    model = _sb3_model(budget.warm_steps)
    model.learn(budget.warm_steps + 2)
    steppers = {key: trainer.train_step for key, trainer in trainers.items()}
    steppers["sb3"] = lambda: None  # timed below, a round at a time
    rounds: dict[str, list[float]] = {key: [] for key in steppers}
    for _ in range(budget.e2e_rounds):
        for key, step in steppers.items():
            if key == "sb3":
                start = time.perf_counter()
                model.learn(steps, reset_num_timesteps=False)
                rounds[key].append(steps / (time.perf_counter() - start))
            else:
                packs = runs[key].packs  # a packed step is an env step of each seed
                rounds[key].append(packs * _timed(step, max(1, steps // packs)))
    return {key: statistics.median(values) for key, values in rounds.items()}


# The HalfCheetah study's first tier (docs/study-halfcheetah.md): what `study_tier1_core_hours`
# costs, from the measured training rates of its entries at the project's default settings.
STUDY_TIER1 = ("escp", "sac", "oracle", "osi", "dm")
STUDY_SEEDS, STUDY_STEPS = 3, 300_000


PACKS = 3  # seeds per process in `packed3_escp_vs_sb3` and the study's packed rates


# What each run of the study's tiers trains (docs/study-halfcheetah.md), by the name it is
# costed under: tier 1, the paper's comparison; tier 2, the further baselines, the ablations and
# Fig. 7's memory lengths; tier 3, Table 2's suite.
STUDY_TIER2 = ("sac-rnn", "pearl", "escp-no-ce", "escp-curl")  # and escp at H = 2 and 32
STUDY_TIER3 = ("escp", "sac", "oracle", "osi")  # on halfcheetah-gravity-damping
# Tier 1 trained osi and dm in ESCP's window form, what their names meant then
# (docs/algorithms/osi.md); tier 1b (amendment 8) trains their paper's form, and escp in the
# authors' gravity configuration.
WINDOW_FORM = {"encoder.full_history": False, "sac.target_latent": "reused"}
TIER1_CHANGES = {"osi": {**WINDOW_FORM, "objective.osi_target": "context"}, "dm": WINDOW_FORM}
STUDY_TIERS: dict[str, dict[str, TimedRun]] = {
    "1": {name: TimedRun(name, TIER1_CHANGES.get(name, {})) for name in STUDY_TIER1},
    "1b": {
        "escp-authors": TimedRun("escp", {"objective.variant": "authors"}),
        "osi": TimedRun("osi", {}),
        "dm": TimedRun("dm", {}),
    },
    "2": {name: TimedRun(name, {}) for name in STUDY_TIER2}
    | {f"escp-h{h}": TimedRun("escp", {"encoder.history": h}) for h in (2, 32)},
    "3": {
        f"{name}-damping": TimedRun(name, {"suite": "halfcheetah-gravity-damping"})
        for name in STUDY_TIER3
    },
}


def scaled_to_idle(rates: dict[str, float], reference: str, idle_rate: float) -> dict[str, float]:
    """Rates measured beside busy processes, scaled so that `reference` (timed in the same
    rounds, then left out) runs at its rate on the idle machine: an estimate of the idle rates,
    if the slowdown fell on every run alike."""
    scale = idle_rate / rates[reference]
    return {name: rate * scale for name, rate in rates.items() if name != reference}


def study_core_hours(rates: dict[str, float], runs: tuple[str, ...] = STUDY_TIER1) -> float:
    """Core-hours of training of a tier of the study (the first by default) at these
    env-steps/s per run name (per core: summed over the seeds a process packs)."""
    return sum(STUDY_SEEDS * STUDY_STEPS / rates[name] / 3600 for name in runs)


def eval_share(budget: Budget, escp_rate: float) -> dict[str, object]:
    """Evaluation wall time of the paper preset's schedule / its training wall time."""
    from escp.evaluation.evaluate import evaluate

    agent = make_trainer(_config("escp"), Path("unused"), progress=False).seats[0].eval_agent
    config = preset("paper", SUITE)  # its schedule
    start = time.perf_counter()
    evaluate(agent, SUITE, 0, budget.eval_envs)
    periodic = (time.perf_counter() - start) * config.eval_envs / budget.eval_envs
    spec = get_suite(SUITE)
    # the final evaluation steps every task of each split: as many envs as they hold
    final = periodic * (spec.num_test * 2 + spec.num_ood) / (3 * config.eval_envs)
    evaluations = (config.total_steps - 1) // config.eval_every
    eval_seconds = evaluations * periodic + final
    train_seconds = config.total_steps / escp_rate
    return figure(eval_seconds, train_seconds, eval_seconds / train_seconds, "seconds")


REPLAY_PROBE = """
import sys
def peak_mb():  # VmHWM, not ru_maxrss: that one carries the parent's peak over fork and exec
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
import numpy as np, torch, gymnasium as gym
before = peak_mb()
if sys.argv[1] == "escp":
    from escp.core.replay import ReplayBuffer
    buffer = ReplayBuffer(1_000_000, 17, 6, 16)
    for tensor in (buffer.transitions, buffer.reward, buffer.terminated, buffer.task_id,
                   buffer.episode, buffer.step):
        tensor.fill_(1)  # touch every page
else:
    from stable_baselines3.common.buffers import ReplayBuffer
    from escp.envs.suites import quiet_model_compile
    with quiet_model_compile():
        env = gym.make("HalfCheetah-v5")
    buffer = ReplayBuffer(1_000_000, env.observation_space, env.action_space, device="cpu")
    for array in (buffer.observations, buffer.next_observations, buffer.actions,
                  buffer.rewards, buffer.dones, buffer.timeouts):
        array.fill(1)
print(peak_mb() - before)
"""


def replay_mb() -> dict[str, object]:
    def probe(kind: str) -> float:
        out = subprocess.run(
            [sys.executable, "-c", REPLAY_PROBE, kind], capture_output=True, text=True, check=True
        )
        return float(out.stdout.strip().splitlines()[-1])

    escp, reference = probe("escp"), probe("sb3")
    return figure(escp, reference, escp, "MB")


def _busy_loop() -> None:
    while True:
        pass


class BusyProcess:
    """One process spinning on a core for as long as the `with` block lasts."""

    def __enter__(self):
        self.process = multiprocessing.get_context("spawn").Process(target=_busy_loop)
        self.process.start()
        time.sleep(0.5)
        return self

    def __exit__(self, *exc):
        self.process.terminate()
        self.process.join()


def thread_rates(budget: Budget) -> dict[str, dict[str, float]]:
    """ESCP's training rate at 1 and 2 torch threads, alone and beside a busy process."""
    before = torch.get_num_threads()
    rates: dict[str, dict[str, float]] = {}
    try:
        for threads in (1, 2):
            torch.set_num_threads(threads)
            alone = escp_training_rate("escp", budget, budget.threads_steps)
            with BusyProcess():
                beside = escp_training_rate("escp", budget, budget.threads_steps)
            rates[str(threads)] = {"alone": round(alone, 2), "beside_busy": round(beside, 2)}
    finally:
        torch.set_num_threads(before)
    return rates


def run_bench(budget: Budget, threads: int = 1, report=print) -> dict[str, object]:
    """Every figure, each reported as soon as it is measured."""
    torch.set_num_threads(threads)
    results: dict[str, object] = {}
    if not cpu_bf16_available():
        report("this CPU has no bf16 matrix units: every bf16 figure below trains in fp32")

    def record(key: str, value: dict[str, object]) -> None:
        results[key] = value
        report(format_row(key, value))

    record("env_wrapper_overhead", env_wrapper_overhead(budget))
    sb3_update = sb3_update_rate(budget)
    for key, algo, changes in (
        ("update_sac_vs_sb3", "sac", AS_SB3),
        ("update_escp_vs_sb3", "escp", {}),
    ):
        rate = escp_update_rate(algo, budget, **changes)
        record(key, figure(rate, sb3_update, rate / sb3_update, "updates/s"))
    e2e_runs = {
        "e2e_sac_vs_sb3": TimedRun("sac", AS_SB3),
        "e2e_escp_vs_sb3": TimedRun("escp", {}),
        "e2e_escp_bf16_vs_sb3": TimedRun("escp", {"precision": "bf16"}),
        "e2e_escp_fp32_vs_sb3": TimedRun("escp", {"precision": "fp32"}),
        "e2e_escp_fast_vs_sb3": TimedRun("escp", {"encoder.kind": "mlp"}),
        "packed3_escp_vs_sb3": TimedRun("escp", {}, PACKS),
    }
    # the study's entries at the paper's sizes (its `sac` is not the 256x256 one above), one
    # seed and PACKS packed seeds a process
    study_runs = {f"study_{algo}": STUDY_TIERS["1"][algo] for algo in STUDY_TIER1}
    study_runs |= {
        f"study_{algo}_packed": dataclasses.replace(STUDY_TIERS["1"][algo], packs=PACKS)
        for algo in STUDY_TIER1
    }
    rates = interleaved_training_rates(e2e_runs | study_runs, budget)
    sb3_e2e = rates["sb3"]
    for key in e2e_runs:
        record(key, figure(rates[key], sb3_e2e, rates[key] / sb3_e2e, "env steps/s"))
    e2e = {key: rates[key] for key in e2e_runs}
    # the way the project would run the study: each entry as it trains fastest per core
    study_rates = {
        algo: max(rates[f"study_{algo}"], rates[f"study_{algo}_packed"]) for algo in STUDY_TIER1
    }
    hours = study_core_hours(study_rates)
    reference = study_core_hours({algo: sb3_e2e for algo in STUDY_TIER1})
    record("study_tier1_core_hours", figure(hours, reference, hours / reference, "core-hours"))
    results["study_tier1_rates"] = {
        algo: {
            "single": round(rates[f"study_{algo}"], 2),
            "packed": round(rates[f"study_{algo}_packed"], 2),
        }
        for algo in STUDY_TIER1
    }
    record("eval_share", eval_share(budget, e2e["e2e_escp_vs_sb3"]))
    record("replay_1m_mb", replay_mb())
    with BusyProcess():
        beside = escp_training_rate("escp", budget)
    alone = e2e["e2e_escp_vs_sb3"]
    record("contention", figure(beside, alone, beside / alone, "env steps/s"))
    results["threads"] = thread_rates(budget)
    report(f"threads (ESCP env steps/s): {json.dumps(results['threads'])}")
    results["machine"] = {
        "cpus": multiprocessing.cpu_count(),
        "torch": torch.__version__,
        "threads": threads,
        "bf16_units": cpu_bf16_available(),  # else every bf16 figure trained in fp32
    }
    return results


def format_row(key: str, value: dict[str, object]) -> str:
    return (
        f"{key:22s} escp {value['escp']:>10.3f}  reference {value['reference']:>10.3f}  "
        f"ratio {value['ratio']:>7.3f}  ({value['unit']})"
    )
