"""The compiled kernels against the numpy expressions they replace: the same bits, NaN and signed zeros included."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aam_mujoco.physics import kernels as K


def _values(rng: np.random.Generator, shape: tuple[int, ...], scale: float = 10.0) -> np.ndarray:
    """Random values with ties, signed zeros, NaNs and infinities sprinkled in."""
    a = rng.normal(size=shape) * scale
    flat = a.reshape(-1)
    picks = rng.integers(0, flat.size, size=max(1, flat.size // 8))
    flat[picks] = rng.choice([0.0, -0.0, np.nan, np.inf, -np.inf, 1.0, -1.0], size=picks.size)
    return a


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal to the bit, NaNs at the same places and zeros of the same sign."""
    return np.array_equal(a, b, equal_nan=True) and np.array_equal(np.signbit(a), np.signbit(b))


@pytest.mark.parametrize("count", [1, 3, 100])
def test_clip_commands_is_numpy_maximum_then_minimum(count: int) -> None:
    rng = np.random.default_rng(count)
    t = _values(rng, (count, 8), 2e4)
    lo, hi = np.zeros((count, 8)), np.full((count, 8), 1.5e4)
    lo.reshape(-1)[::5] = -0.0                     # a tie of signed zeros picks numpy's operand
    out = np.full_like(t, 7.0)
    t[-1, -1] = np.nan
    assert K.clip_commands(t, lo, hi, out) and np.all(out == 7.0)      # a NaN: refused, nothing written
    finite = np.nan_to_num(t, nan=1.0)
    assert not K.clip_commands(finite, lo, hi, out)
    assert _same(out, np.minimum(np.maximum(finite, lo), hi))


def test_within_limits_rejects_nan_and_anything_outside() -> None:
    lo, hi = np.zeros((3, 8)), np.ones((3, 8))
    u = np.full((3, 8), 0.5)
    assert K.within_limits(u, lo, hi)
    for value in (np.nan, 1.0 + 1e-16 * 4, -1e-300):
        v = u.copy()
        v[2, 7] = value
        assert K.within_limits(v, lo, hi) == bool(np.all((v >= lo) & (v <= hi)))
    assert K.within_limits(np.ones((3, 8)), lo, hi) and K.within_limits(np.zeros((3, 8)), lo, hi)


def test_rotor_lag_and_drag_are_the_numpy_steps() -> None:
    rng = np.random.default_rng(7)
    a, cmd = _values(rng, (100, 8), 1e4), _values(rng, (100, 8), 1e4)
    with np.errstate(invalid="ignore"):
        want = a + (cmd - a) * 0.125
    K.rotor_lag(a, cmd, 0.125)
    assert _same(a, want)
    qvel = _values(rng, (100, 6), 30.0)
    vel, wind = qvel[:, 0:3], _values(rng, (100, 3), 5.0)             # a strided view, as MuJoCo's qvel
    with np.errstate(invalid="ignore"):
        rel = vel - wind
        want = rel * (np.hypot(np.hypot(rel[:, 0], rel[:, 1]), rel[:, 2]) * -0.8)[:, None]
    out = np.zeros((101, 6))[1:, 0:3]                                 # as xfrc_applied[1:M+1, 0:3]
    K.drag_forces(vel, wind, -0.8, out)
    assert _same(out, want)


def test_thrust_vector_matches_the_numpy_chain() -> None:
    rng = np.random.default_rng(11)
    M = 200
    k = np.array([2000.0, 2000.0 * 9.81, math.tan(0.5), 4e4, 4e4 ** 2 * (1 + 1e-12), 0.1 * 2000 * 9.81, 0.9, 1.0])
    accel, vel, wind, extra = (_values(rng, (M, 3), s) for s in (30.0, 40.0, 5.0, 300.0))
    yaw = _values(rng, (M,), 3.0)
    sat, B, n, alpha, nb = np.zeros(M, bool), np.zeros((M, 2, 3)), np.zeros(M), np.zeros(M), np.zeros(M)
    with np.errstate(invalid="ignore"):
        K.thrust_vector(accel, vel, wind, True, extra, True, yaw, k, True, sat, B, n, alpha, nb)
        # the numpy chain of the controller before the kernels
        F = accel.T * k[0]
        rel = (vel - wind).T
        sp = np.hypot(np.hypot(rel[0], rel[1]), rel[2]) * k[6]
        F = F + rel * sp
        F = F + extra.T
        F[2] = F[2] + k[1]
        want_sat = F[2] > k[3]
        F[2] = np.minimum(np.maximum(F[2], k[5]), k[3])
        h = np.hypot(F[0], F[1])
        t1 = np.minimum(F[2] * k[2], np.sqrt(k[4] - F[2] * F[2]))
        scale = t1 / np.maximum(h, t1)
        F[0], F[1] = F[0] * scale, F[1] * scale
        want_sat |= scale < 1.0
        want_n = np.hypot(np.minimum(h, t1), F[2])
        b3 = F / want_n
        c, s = np.cos(yaw), np.sin(yaw)
        want_alpha = b3[1] * s + b3[0] * c
        want_nb = np.sqrt(1.0 - want_alpha * want_alpha)
    assert _same(n, want_n) and _same(alpha, want_alpha) and _same(nb, want_nb)
    assert _same(B[:, 0, :], b3.T) and _same(B[:, 1, 0], c) and _same(B[:, 1, 1], s)
    assert np.array_equal(sat, want_sat)


def test_attitude_state_matches_the_numpy_chain() -> None:
    rng = np.random.default_rng(13)
    M = 150
    V, W = _values(rng, (M, 2, 3), 1.0), _values(rng, (M, 3), 2.0)
    alpha, nb, n = _values(rng, (M,), 0.5), np.abs(_values(rng, (M,), 1.0)), _values(rng, (M,), 3e4)
    nb[::17] = 0.0                                                    # x / 0 is inf or NaN, as in numpy
    x = np.zeros((14, M))
    K.attitude_state(V, alpha, nb, n, W, x)
    v3, w = V[:, 0, :].T, V[:, 1, :].T
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        v1 = (w - v3 * alpha) / nb
        want = np.empty((14, M))
        want[0] = n * v3[2]
        want[1] = v3[1] - (v3[0] * v1[1] - v3[1] * v1[0])
        want[2] = v1[2] - v3[0]
        want[3] = (v3[1] * v1[2] - v3[2] * v1[1]) - v1[1]
        want[4:7], want[7] = W.T, W[:, 0]
        want[8:11] = W.T * W.T
        want[11:14] = W.T * want[5:8]
    assert _same(x, want)
