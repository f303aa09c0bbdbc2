"""How far the replay's stored GRU states are from fresh ones, in a trained run of osi's or dm's
paper form (`encoder.full_history`).

An update starts from the state stored with its window's first row, which the encoder of
collection time computed (R2D2's stored state), and back-propagates through the window's H
transitions. The authors' code instead recomputes each sampled trajectory's states with the
current encoder. This measures what the difference does to what an update reads: over the
replay of a run's checkpoint, with the checkpoint's encoder, the latent an update computes (the
replay's batch and the encoder's `pair_from`, the training code itself: from the stored state,
through the window's H transitions) against the latent of the fresh state (the encoder over the
episode from its start), for rows drawn uniformly as an update draws them. Windows that begin
at their episode's start read no stored state: their gap is rounding only.

    python docs/algorithms/stored_state.py RUN_DIR [--samples 4096] [--seed 0]

It reads only the run folder (its config.json and checkpoint.pt) and writes nothing. One torch
thread; about 10 s and 1-2 GB of memory for a 300,000-step HalfCheetah run.
"""

from __future__ import annotations

import argparse
import itertools
from pathlib import Path

import torch

from escp.algos import make_learner
from escp.core.replay import ReplayBuffer
from escp.records import files
from escp.runs import stored
from escp.training.loop import training_env


def fresh_states(encoder, transitions_ND, episode_N, step_N) -> torch.Tensor:
    """The state before each row [N, H]: the encoder over the row's episode from its start."""
    fresh = torch.zeros(len(transitions_ND), encoder.state_dim)
    starts = [*torch.nonzero(step_N == 0).flatten().tolist(), len(step_N)]
    for begin, end in itertools.pairwise(starts):
        same = episode_N[begin:end] == episode_N[begin]
        if not same.all():
            raise SystemExit(f"rows {begin}..{end - 1} are not one episode: a wrapped replay")
        if end - begin > 1:
            states = encoder.gru(encoder.pre(transitions_ND[begin : end - 1]).unsqueeze(0))[0]
            fresh[begin + 1 : end] = states[0]
    return fresh


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--samples", type=int, default=4096)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    config = stored.read_config(args.run_dir)
    if not getattr(getattr(config, "encoder", None), "full_history", False):
        raise SystemExit(f"{args.run_dir} is not a whole-episode run (encoder.full_history)")
    state = files.load_checkpoint(args.run_dir)
    env = training_env(config)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    learner = make_learner(config, obs_dim, act_dim, env.contexts, torch.device("cpu"))
    learner.load_state_dict(state["learner"])
    context = learner.context
    capacity, history = config.replay_capacity, context.batch_history
    replay = ReplayBuffer(capacity, obs_dim, act_dim, history, memory_dim=context.memory_dim)
    replay.load_state_dict(state["replay"])
    n, window = len(replay), config.encoder.history
    if n >= config.replay_capacity:
        raise SystemExit("the replay is full (its ring has wrapped): not measured here")
    generator = torch.Generator().manual_seed(args.seed)
    with torch.no_grad():
        episode, step = replay.episode[:n], replay.step[:n]
        fresh = fresh_states(context.encoder, replay.transitions[:n], episode, step)
        t = torch.randint(n, (args.samples,), generator=generator)  # as an update draws
        batch = replay.batch(t, generator)  # what an update reads, through its own code
        z_update, _ = context.encoder.pair_from(
            batch.windows_BTD, batch.window_valid_BT, batch.memory_start_BM
        )
        z_fresh = context.encoder.latent(fresh[t])
    gap = (z_update - z_fresh).abs()
    span = z_fresh.amax(0) - z_fresh.amin(0)
    inside = step[t] >= window  # the window starts inside its episode: from a stored state
    starts = t[inside] - window
    third = n // 3
    print(f"{args.run_dir}: {n} transitions, windows of H = {window}, {args.samples} drawn")
    print(
        f"{inside.float().mean():.1%} of the windows start from a stored state (the others "
        f"from zero at their episode's start); at their first row, |stored - fresh state| "
        f"{(replay.memory[starts] - fresh[starts]).norm(dim=-1).mean():.3f}, |fresh state| "
        f"{fresh[starts].norm(dim=-1).mean():.3f}"
    )
    for c in range(gap.shape[1]):
        print(
            f"z[{c}] after the window: |stored-state z - fresh z| mean {gap[:, c].mean():.4f} "
            f"({gap[inside, c].mean():.4f} over the windows from a stored state), 90th "
            f"percentile {gap[:, c].quantile(0.9):.4f}, max {gap[:, c].max():.4f}; the fresh z's "
            f"span over the samples {span[c]:.3f}"
        )
    print(
        f"windows whose z is off by more than 10% of its span: "
        f"{((gap / span) > 0.1).any(-1).float().mean():.2%}; mean gap of windows collected in "
        f"the run's first third {gap[t < third].mean():.4f}, its last third "
        f"{gap[t >= n - third].mean():.4f}"
    )


if __name__ == "__main__":
    main()
