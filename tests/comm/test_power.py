"""optimize_power (Alg. 2, corrected): budget, monotone objective, brute-force optimum, batching, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from aam_mujoco.comm import SimChannel, optimize_power, rates_from_gains, slot_objective

P, NOISE = 0.01, 1e-12


def synthetic_gains(n: int, seed: int) -> np.ndarray:
    """Interference-limited cross gains: own links 10^-10..10^-8.5, cross links 10^-12..10^-10 (SNR 10..300)."""
    rng = np.random.default_rng(seed)
    g2 = 10 ** rng.uniform(-12, -10, (n, 3, 3))
    idx = np.arange(3)
    g2[:, idx, idx] = 10 ** rng.uniform(-10, -8.5, (n, 3))
    return g2


def channel_gains(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    ch = SimChannel()
    q = np.zeros((n, 3, 3))
    q[:, :, 0] = np.linspace(-300, 300, n)[:, None] + 40.0 * np.arange(3)
    q[:, :, 1:] = 100.0
    g = ch.gains(rng.uniform(0, 2 * np.pi, (n, 5, 4)), q)
    return g.real**2 + g.imag**2


def value(g2, p, weights=None, objective="sum_rate"):
    w = None if weights is None else np.broadcast_to(weights, p.shape)
    return slot_objective(rates_from_gains(g2, p, NOISE), w, objective)


def brute_force(g2: np.ndarray, weights=None, objective="sum_rate") -> float:
    """Best split on the budget plane Σp = P (tight at the optimum: scaling all powers up raises every SINR):
    a 1/300 simplex grid, then 30 rounds of a shrinking local grid around the best point."""
    def f(shares):
        return value(np.broadcast_to(g2, (len(shares), 3, 3)), shares * P, weights, objective)

    a, b = np.meshgrid(np.linspace(0, 1, 301), np.linspace(0, 1, 301), indexing="ij")
    keep = a + b <= 1
    pts = np.stack([a[keep], b[keep], 1 - a[keep] - b[keep]], axis=1)
    v = f(pts)
    best, h = pts[np.argmax(v)], 1 / 300
    for _ in range(30):
        grid = np.linspace(-2 * h, 2 * h, 21)
        aa, bb = np.meshgrid(best[0] + grid, best[1] + grid, indexing="ij")
        pts = np.stack([aa.ravel(), bb.ravel(), 1 - aa.ravel() - bb.ravel()], axis=1)
        pts = pts[(pts >= 0).all(axis=1)]
        v = f(pts)
        best, h = pts[np.argmax(v)], h / 5
    return float(v.max())


@pytest.mark.parametrize("objective", ["sum_rate", "proportional_fair"])
def test_budget_and_monotone_objective(objective):
    for g2 in (synthetic_gains(40, 0), channel_gains(20, 1)):
        p, hist = optimize_power(g2, P, NOISE, objective=objective, return_history=True)
        assert np.all(p >= 0) and np.all(p.sum(axis=1) <= P)
        steps = np.diff(hist, axis=0)
        assert np.all(steps >= -1e-12 * np.abs(hist[1:]))
        np.testing.assert_allclose(hist[-1], value(g2, p, objective=objective), rtol=1e-14)
        p0 = np.random.default_rng(2).dirichlet(np.ones(3), g2.shape[0]) * P * 0.5
        p2, hist2 = optimize_power(g2, P, NOISE, p0=p0, objective=objective, return_history=True)
        assert np.all(p2.sum(axis=1) <= P) and np.all(np.diff(hist2, axis=0) >= -1e-12 * np.abs(hist2[1:]))


def test_each_iteration_never_decreases_the_rate():
    g2 = synthetic_gains(30, 3)
    p = np.full((30, 3), P / 3)
    prev = value(g2, p)
    for _ in range(25):                                    # one μ → y → p update at a time
        p = optimize_power(g2, P, NOISE, p0=p, max_iter=1)
        cur = value(g2, p)
        assert np.all(cur >= prev - 1e-13 * np.abs(prev))
        assert np.all(p.sum(axis=1) <= P)
        prev = cur


def test_matches_brute_force_sum_rate():
    g2 = np.concatenate([synthetic_gains(8, 4), channel_gains(4, 5)])
    v = value(g2, optimize_power(g2, P, NOISE))
    for n in range(g2.shape[0]):
        assert v[n] == pytest.approx(brute_force(g2[n]), rel=1e-4)


def test_matches_brute_force_weighted_and_proportional_fair():
    g2 = synthetic_gains(5, 6)
    w = np.array([2.0, 1.0, 0.5])
    vw = value(g2, optimize_power(g2, P, NOISE, weights=w), w)
    vf = value(g2, optimize_power(g2, P, NOISE, objective="proportional_fair"), objective="proportional_fair")
    for n in range(5):
        assert vw[n] == pytest.approx(brute_force(g2[n], w), rel=1e-4)
        assert vf[n] == pytest.approx(brute_force(g2[n], objective="proportional_fair"), rel=1e-4)


def test_single_evtol_takes_the_whole_budget():
    g2 = np.array([[[1e-9]], [[3e-11]]])
    p = optimize_power(g2, P, NOISE)
    np.testing.assert_allclose(p[:, 0], P, rtol=1e-12)
    assert np.all(p <= P)


@pytest.mark.parametrize("objective", ["sum_rate", "proportional_fair"])
def test_one_stream_left_takes_the_budget_and_never_exceeds_it(objective):
    """With the other entries of p0 at 0 the root of Σ p(β) = P sits at both ends of the bracket, where the powers
    summed up to 4.4e-16 relative above P (339 of these 2000 slots, AMD EPYC) before they were fitted to it."""
    g2 = synthetic_gains(2000, 11)
    p0 = np.zeros((2000, 3))
    p0[:, 1] = P / 2
    p = optimize_power(g2, P, NOISE, p0=p0, objective=objective)
    assert np.all(p.sum(axis=1) <= P)
    np.testing.assert_allclose(p[:, 1], P, rtol=1e-12)
    assert np.all(p[:, [0, 2]] == 0.0)


def test_newton_and_plain_bisection_agree():
    g2 = synthetic_gains(20, 7)
    a = optimize_power(g2, P, NOISE)
    b = optimize_power(g2, P, NOISE, bisect_only=True)
    np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-15)


def test_batched_equals_per_slot_exactly():
    g2 = np.concatenate([synthetic_gains(10, 8), channel_gains(6, 9)])
    p, hist = optimize_power(g2, P, NOISE, return_history=True)
    for n in range(g2.shape[0]):
        pn, hn = optimize_power(g2[n:n + 1], P, NOISE, return_history=True)
        np.testing.assert_array_equal(p[n], pn[0])
        np.testing.assert_array_equal(hist[: hn.shape[0], n], hn[:, 0])


def test_literal_sinr_optimisation_improves_the_literal_rate():
    g2 = synthetic_gains(6, 10)
    lit = optimize_power(g2, P, NOISE, paper_literal=True)
    eq = np.full((6, 3), P / 3)
    assert np.all(rates_from_gains(g2, lit, NOISE, True).sum(1) >= rates_from_gains(g2, eq, NOISE, True).sum(1))


def test_bad_inputs_raise_naming_the_parameter():
    g2 = synthetic_gains(2, 0)
    with pytest.raises(ValueError, match="gains2"):
        optimize_power(g2[:, :2], P, NOISE)
    with pytest.raises(ValueError, match="gains2"):
        optimize_power(-g2, P, NOISE)
    with pytest.raises(ValueError, match="p_total"):
        optimize_power(g2, 0.0, NOISE)
    with pytest.raises(ValueError, match="p_total"):
        optimize_power(g2, -1.0, NOISE)
    with pytest.raises(ValueError, match="noise"):
        optimize_power(g2, P, 0.0)
    with pytest.raises(ValueError, match="p0"):
        optimize_power(g2, P, NOISE, p0=np.full((2, 3), P))           # over the budget
    with pytest.raises(ValueError, match="weights"):
        optimize_power(g2, P, NOISE, weights=np.ones(4))
    with pytest.raises(ValueError, match="objective"):
        optimize_power(g2, P, NOISE, objective="min_rate")
    with pytest.raises(ValueError, match="max_iter"):
        optimize_power(g2, P, NOISE, max_iter=-1)
