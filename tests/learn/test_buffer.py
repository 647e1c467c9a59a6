"""Replay ring buffer: wrap-around, seeded sampling, exact state round trip."""

import numpy as np
import pytest

from aam_mujoco.learn import ReplayBuffer


def _fill(buf: ReplayBuffer, start: int, n: int) -> None:
    ids = np.arange(start, start + n)
    obs = np.repeat(ids[:, None].astype(np.float32), buf.obs_dim, axis=1)
    buf.add(obs, ids % 27, ids.astype(np.float32), obs + 0.5, ids % 2 == 0)


def test_wrap_around_overwrites_the_oldest():
    buf = ReplayBuffer(capacity=5, obs_dim=2, seed=0)
    _fill(buf, 0, 3)
    assert len(buf) == 3 and not buf.full and buf.position == 3
    _fill(buf, 3, 4)  # ids 0..6, capacity 5: 0 and 1 are gone
    assert len(buf) == 5 and buf.full and buf.position == 2
    stored = sorted(buf.get(np.arange(5)).rewards.tolist())
    assert stored == [2.0, 3.0, 4.0, 5.0, 6.0]
    b = buf.get(np.arange(5))
    np.testing.assert_array_equal(b.obs[:, 0], b.rewards)  # rows stay aligned across arrays
    np.testing.assert_array_equal(b.next_obs[:, 1], b.rewards + 0.5)
    np.testing.assert_array_equal(b.actions, b.rewards.astype(int) % 27)
    np.testing.assert_array_equal(b.terminated, (b.rewards.astype(int) % 2 == 0).astype(np.float32))


def test_a_batch_larger_than_capacity_keeps_the_newest():
    buf = ReplayBuffer(capacity=4, obs_dim=1, seed=0)
    _fill(buf, 0, 10)
    assert sorted(buf.get(np.arange(4)).rewards.tolist()) == [6.0, 7.0, 8.0, 9.0]


def test_seeded_sampling_is_reproducible_and_uniform():
    a, b, c = (ReplayBuffer(100, 3, seed=s) for s in (7, 7, 8))
    for buf in (a, b, c):
        _fill(buf, 0, 100)
    ia, ib, ic = a.indices(5000), b.indices(5000), c.indices(5000)
    np.testing.assert_array_equal(ia, ib)
    assert not np.array_equal(ia, ic)
    counts = np.bincount(ia, minlength=100)
    assert counts.min() > 20 and counts.max() < 85  # expected 50 each
    np.testing.assert_array_equal(a.sample(8).rewards, b.sample(8).rewards)


def test_state_dict_round_trip_continues_sampling_identically():
    a = ReplayBuffer(6, 2, seed=3)
    _fill(a, 0, 9)
    a.sample(4)
    b = ReplayBuffer(6, 2, seed=99)
    b.load_state_dict(a.state_dict())
    b.set_rng_state(a.rng_state())
    assert len(b) == len(a) and b.position == a.position
    _fill(a, 9, 2)
    _fill(b, 9, 2)
    for _ in range(3):
        x, y = a.sample(5), b.sample(5)
        for f in ("obs", "actions", "rewards", "next_obs", "terminated"):
            np.testing.assert_array_equal(getattr(x, f), getattr(y, f))


def test_bad_input_is_refused():
    buf = ReplayBuffer(4, 3)
    with pytest.raises(ValueError, match="obs"):
        buf.add(np.zeros((2, 4)), [0, 1], [0, 0], np.zeros((2, 4)), False)
    with pytest.raises(ValueError, match="empty"):
        buf.sample(1)
    with pytest.raises(ValueError, match="capacity"):
        ReplayBuffer(0, 3)
