"""The fast path at fleet size (``phase_method="joint"``): the same optimum as the block-coordinate reference on
warm slots, stationarity (phases by the public gradient, powers by finite differences), the budget to the bit,
bit-identical reruns and batching, and "auto" (the ascent's own value and gradient: test_lbfgs.py)."""

from __future__ import annotations

import numpy as np
import pytest

from aam_mujoco.comm import SimChannel, SimConfig, Station, optimize_joint


def geometry(rng: np.random.Generator, m: int) -> np.ndarray:
    q = np.zeros((m, 3))
    q[:, 0], q[:, 1], q[:, 2] = rng.uniform(-400, 400, m), rng.uniform(-200, 200, m), rng.uniform(50, 200, m)
    return q


def warm_slot(seed: int, objective: str):
    """A random geometry, its reference solution, and the geometry one slot later (every eVTOL moved 40 m)."""
    rng = np.random.default_rng(seed)
    m = int(rng.integers(3, 7))
    ch = SimChannel(SimConfig(layers=3, atoms_per_layer=16, antennas=m))
    q0 = geometry(rng, m)
    step = rng.normal(size=(m, 3))
    q1 = (q0 + 40.0 * step / np.linalg.norm(step, axis=1, keepdims=True))[None]
    prev = optimize_joint(ch, q0[None], objective=objective, tol=1e-12, max_iter=20_000)
    return ch, q1, prev


@pytest.mark.parametrize("objective", ["sum_rate", "proportional_fair"])
@pytest.mark.parametrize("seed", range(4))
def test_fast_path_reaches_the_reference_optimum_on_warm_slots(objective, seed):
    ch, q, prev = warm_slot(seed, objective)
    ref = optimize_joint(ch, q, theta0=prev.theta, p0=prev.p, objective=objective, tol=1e-12, max_iter=20_000)
    fast = optimize_joint(ch, q, theta0=prev.theta, p0=prev.p, objective=objective, phase_method="joint")
    assert fast.converged.all()
    served = ref.rates > 1e-6                        # sum-rate optima switch some streams off (rate 0)
    np.testing.assert_allclose(fast.rates[served], ref.rates[served], rtol=1e-3)
    assert np.all(fast.rates[~served] < 1e-3)
    assert fast.objective[0] >= ref.objective[0] - 1e-5 * abs(ref.objective[0])
    default = optimize_joint(ch, q, theta0=prev.theta, p0=prev.p, objective=objective)     # today's station
    assert fast.objective[0] >= default.objective[0] - 1e-5 * abs(default.objective[0])


@pytest.mark.parametrize("objective", ["sum_rate", "proportional_fair"])
def test_fast_path_is_stationary(objective):
    ch, q, prev = warm_slot(7, objective)
    fast = optimize_joint(ch, q, theta0=prev.theta, p0=prev.p, objective=objective, phase_method="joint")
    f = fast.objective[0]
    g_theta = ch.sum_rate_gradient(fast.theta, fast.p, q, objective=objective)
    assert np.abs(g_theta).max() <= 1e-3 * max(1.0, abs(f))
    # powers: the KKT condition on the budget face, p_j (∂f/∂p_j − λ) = 0, by central differences of the objective
    p = fast.p[0]
    h = 1e-6 * ch.config.p_total
    fd = np.empty(ch.M)
    for j in range(ch.M):
        up, dn = p.copy(), p.copy()
        up[j] += h
        dn[j] = max(dn[j] - h, 0.0)
        fd[j] = (ch.objective(fast.theta, up[None], q, objective=objective)[0]
                 - ch.objective(fast.theta, dn[None], q, objective=objective)[0]) / (up[j] - dn[j])
    lam = (p * fd).sum() / p.sum()
    assert np.abs(p * (fd - lam)).max() <= 1e-3 * lam * ch.config.p_total / ch.M     # 0.1 % of a fair share's
    assert np.all(fd[p < 1e-6 * ch.config.p_total] <= lam * (1 + 1e-3))   # a stream left off would not help


def test_budget_to_the_bit_and_reruns_are_exact():
    ch = SimChannel(SimConfig(layers=3, atoms_per_layer=16, antennas=7, p_total=0.1))      # 7 · (P/7) rounds up
    rng = np.random.default_rng(11)
    q = np.stack([geometry(rng, 7) for _ in range(4)])
    for objective in ("sum_rate", "proportional_fair"):
        a = optimize_joint(ch, q, objective=objective, phase_method="joint", restarts=2, seed=5)
        b = optimize_joint(ch, q, objective=objective, phase_method="joint", restarts=2, seed=5)
        assert np.all(a.p.sum(axis=1) <= ch.config.p_total) and np.all(a.p >= 0.0)
        for x, y in ((a.theta, b.theta), (a.p, b.p), (a.rates, b.rates)):
            np.testing.assert_array_equal(x, y)
        start = optimize_joint(ch, q, objective=objective, max_iter=0)
        assert np.all(a.objective >= start.objective)                 # never below its start
        assert np.all(np.diff(a.history, axis=0) >= 0.0)
        np.testing.assert_array_equal(a.history[-1], a.objective)
        np.testing.assert_allclose(a.rates, ch.rates(a.theta, a.p, q), rtol=1e-12)


def test_joint_batches_exactly():
    ch = SimChannel(SimConfig(layers=3, atoms_per_layer=16, antennas=4))
    rng = np.random.default_rng(2)
    q = np.stack([geometry(rng, 4) for _ in range(3)])
    th0 = rng.uniform(0, 2 * np.pi, (3, 3, 16))
    res = optimize_joint(ch, q, theta0=th0, objective="proportional_fair", phase_method="joint")
    for n in range(3):
        one = optimize_joint(ch, q[n:n + 1], theta0=th0[n:n + 1], objective="proportional_fair", phase_method="joint")
        np.testing.assert_array_equal(one.theta[0], res.theta[n])
        np.testing.assert_array_equal(one.p[0], res.p[n])


def test_auto_is_alg3_below_16_atoms_and_joint_from_there():
    assert SimConfig().joint_method == "armijo"                                  # the paper: L = 5, K = 4, M = 3
    assert SimConfig(atoms_per_layer=9).joint_method == "armijo"
    assert SimConfig(atoms_per_layer=16).joint_method == "joint"
    assert SimConfig(atoms_per_layer=16, phase_method="lbfgs").joint_method == "lbfgs"
    q = np.array([[[-40.0, 100.0, 100.0], [0.0, 100.0, 100.0], [40.0, 100.0, 100.0]]])
    st = Station(SimConfig(), seed=3)
    rates, p, theta = st.serve(q[0])
    ref = optimize_joint(SimChannel(SimConfig()), q, restarts=3, seed=int(np.random.default_rng(3).integers(2**31)))
    np.testing.assert_array_equal(rates, ref.rates[0])
    with pytest.raises(ValueError, match="phase_method: must be one of"):
        SimConfig(phase_method="newton")
    with pytest.raises(ValueError, match="phase_method: must be one of 'armijo', 'lbfgs', 'lbfgs_scipy', 'joint'"):
        optimize_joint(SimChannel(), q, phase_method="bfgs")
    with pytest.raises(ValueError, match="'joint' needs the exact gradient"):
        optimize_joint(SimChannel(), q, phase_method="joint", paper_literal=True)
