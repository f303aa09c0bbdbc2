"""Replay windows at episode starts, ends and ring wrap, and the same window at acting time."""

import io

import numpy as np
import pytest
import torch

from escp.algos import make_learner
from escp.algos.presets import preset
from escp.core.replay import ReplayBuffer
from escp.envs import make

H = 4


def _fill(replay, episode_lengths, obs_dim=2, act_dim=1):
    """Transitions whose features encode (episode, step) so windows can be read back."""
    for e, length in enumerate(episode_lengths):
        for t in range(length):
            obs = np.array([e + 1, t], dtype=float)[:obs_dim]
            replay.add(
                obs,
                np.full(act_dim, 0.5),
                1.0,
                obs + 100,
                t == length - 1 and e == 0,
                task_id=e,
                first=t == 0,
            )


def test_windows_are_zero_padded_before_the_episode_start():
    replay = ReplayBuffer(100, 2, 1, H)
    _fill(replay, [3, 10])
    windows = replay.windows(torch.arange(len(replay)))  # [N, H+1, D]
    # transition 0 of episode 0: H empty rows, then itself
    assert torch.all(windows[0, :H] == 0) and windows[0, H, 0] == 1
    # transition 2 of episode 0: 2 empty rows, then steps 0, 1, 2
    assert torch.all(windows[2, :2] == 0) and windows[2, 2:, 1].tolist() == [0, 1, 2]
    # transition 0 of episode 1 does not see episode 0
    assert torch.all(windows[3, :H] == 0) and windows[3, H, 0] == 2
    # a full window inside episode 1
    assert windows[3 + 7, :, 1].tolist() == [3, 4, 5, 6, 7]


def test_windows_survive_the_ring_wrapping_over_old_rows():
    replay = ReplayBuffer(8, 2, 1, H)
    _fill(replay, [5, 6])  # 11 transitions into 8 rows: episode 0's first 3 are overwritten
    assert len(replay) == 8
    newest = (replay.cursor - 1) % 8
    window = replay.windows(torch.tensor([newest]))[0]
    assert window[:, 1].tolist() == [1, 2, 3, 4, 5] and torch.all(window[:, 0] == 2)
    oldest_ep1 = (newest - 5) % 8  # step 0 of episode 1, right after episode 0's last rows
    window = replay.windows(torch.tensor([oldest_ep1]))[0]
    assert torch.all(window[:H] == 0)


def test_sampled_batch_holds_the_last_transition_of_its_window():
    replay = ReplayBuffer(100, 2, 1, H)
    _fill(replay, [20, 20])
    batch = replay.sample(16, torch.Generator().manual_seed(0))
    assert batch.windows_BTD.shape == (16, H + 1, 5)
    torch.testing.assert_close(batch.windows_BTD[:, -1, :2], batch.obs)
    torch.testing.assert_close(batch.windows_BTD[:, -1, 3:], batch.next_obs)
    assert batch.task_id.dtype == torch.int64


def test_acting_window_equals_the_training_window_for_the_same_step():
    env = make("gridworld", changing=True, period=7)
    small = {"encoder.pre_hidden": 8, "encoder.gru_hidden": 8, "encoder.history": H}
    learner = make_learner(preset("quick", "gridworld", **small), 2, 2, env.contexts, "cpu")
    agent = learner.agent(2, -np.ones(2), np.ones(2))
    replay = ReplayBuffer(1000, 2, 2, H)
    acting_windows = []
    for episode in range(2):
        obs, _ = env.reset(seed=episode)
        agent.reset()
        for t in range(12):
            action = agent.act(obs, deterministic=False)
            acting_windows.append(agent.windows_ETD[0].clone())
            next_obs, reward, terminated, _, info = env.step(action)
            replay.add(
                obs,
                agent.last_action[0],
                reward,
                next_obs,
                terminated,
                info["task_id"],
                first=t == 0,
            )
            obs = next_obs
    training = replay.windows(torch.arange(len(replay)))[:, :H]  # z_t reads transitions < t
    torch.testing.assert_close(torch.stack(acting_windows), training)


def test_a_halfcheetah_row_costs_180_bytes_and_int64_checkpoints_still_load():
    replay = ReplayBuffer(10, 17, 6, 16)  # HalfCheetah: 1M rows in 180 MB
    rng = np.random.default_rng(0)
    for t in range(13):
        obs, next_obs = rng.normal(size=17), rng.normal(size=17)
        replay.add(
            obs, rng.uniform(-1, 1, 6), 1.0, next_obs, False, task_id=t // 6, first=t % 6 == 0
        )
    tensors = [v for v in replay.state_dict().values() if isinstance(v, torch.Tensor)]
    assert sum(t.element_size() * t.numel() for t in tensors) == 180 * 10  # the ring is full
    old = {  # a checkpoint written when the ids were int64
        k: v.long() if isinstance(v, torch.Tensor) and not v.is_floating_point() else v
        for k, v in replay.state_dict().items()
    }
    restored = ReplayBuffer(10, 17, 6, 16)
    restored.load_state_dict(old)
    index = torch.arange(10)
    generator = torch.Generator().manual_seed(0)
    assert torch.equal(restored.windows(index), replay.windows(index))
    task_ids = restored.batch(index, generator).task_id
    assert torch.equal(task_ids, replay.batch(index, generator).task_id)
    assert task_ids.dtype == torch.int64 and task_ids.tolist() == [
        1,
        1,
        2,
        0,
        0,
        0,
        1,
        1,
        1,
        1,
    ]  # 13 into 10 rows


def _tensors(replay):
    names = ("transitions", "reward", "terminated", "task_id", "episode", "step", "memory")
    return {name: getattr(replay, name) for name in names}


def _stream(replay, start, stop):
    """Transitions start .. stop-1 of one fixed stream of 6-step episodes."""
    for k in range(start, stop):
        obs = np.array([k, k % 6], dtype=float)
        memory = np.full(3, k / 10)
        replay.add(obs, [0.5], 1.0, obs + 1, False, (k // 6) % 3, first=k % 6 == 0, memory=memory)
    return replay


def _ring(capacity=20):
    return ReplayBuffer(capacity, 2, 1, H, memory_dim=3)


def test_a_checkpoint_holds_only_the_written_rows_and_resumes_exactly():
    for written in (17, 27):  # a ring not yet full, and one that has wrapped
        state = _stream(_ring(), 0, written).state_dict()
        rows = {k: v.shape[0] for k, v in state.items() if isinstance(v, torch.Tensor)}
        assert set(rows.values()) == {min(written, 20)}, rows  # not the capacity until full
        saved = io.BytesIO()
        torch.save(state, saved)
        used = _stream(_ring(), 100, 125)  # a buffer that held other rows: none of them stays
        for resumed in (_ring(), used):
            saved.seek(0)
            resumed.load_state_dict(torch.load(saved))
            for more in (0, 10):  # as loaded, then 10 more added (over the ring's start)
                whole = _stream(_ring(), 0, written + more)
                if more:
                    _stream(resumed, written, written + more)
                for name, tensor in _tensors(whole).items():
                    assert torch.equal(getattr(resumed, name), tensor), (written, more, name)
                one, other = (
                    r.sample(64, torch.Generator().manual_seed(3)) for r in (whole, resumed)
                )
                for a, b in zip(one, other, strict=True):
                    assert (a is None and b is None) or torch.equal(a, b)
    empty = _ring(100_000).state_dict()
    saved = io.BytesIO()
    torch.save(_stream(_ring(100_000), 0, 17).state_dict(), saved)
    assert len(saved.getvalue()) < 20_000  # the whole ring would be about 5.6 MB
    assert all(v.shape[0] == 0 for v in empty.values() if isinstance(v, torch.Tensor))


def test_a_checkpoint_of_the_old_form_every_row_of_the_capacity_still_loads():
    written = _stream(_ring(), 0, 17)
    restored = _ring()
    restored.load_state_dict(written.state_dict() | _tensors(written))
    for name, tensor in _tensors(written).items():
        assert torch.equal(getattr(restored, name), tensor), name


def test_a_damaged_replay_checkpoint_is_refused_with_the_field_it_breaks():
    replay = ReplayBuffer(50, 2, 1, H)
    _fill(replay, [6, 4])
    state = replay.state_dict()
    state["reward"] = state["reward"][:-1]
    with pytest.raises(ValueError, match=r"replay field reward has shape \(9,\) for 10 stored"):
        ReplayBuffer(50, 2, 1, H).load_state_dict(state)
    bigger = _stream(_ring(30), 0, 35).state_dict()  # a full ring of 30 rows does not fit 40
    with pytest.raises(ValueError, match="replay of 30 rows with its cursor at 5 does not fit"):
        _ring(40).load_state_dict(bigger)
