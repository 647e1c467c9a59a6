"""optimize_phases (Alg. 3): Armijo ascent never decreases the objective, wrapped phases, batching, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aam_mujoco.comm import SimChannel, SimConfig, optimize_phases, wrap_phase
from aam_mujoco.comm.phase import ascend_phases
from tests.helpers.platoon_positions import corridor


def start(ch: SimChannel, n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0, 2 * np.pi, (n, ch.L, ch.K))


@pytest.mark.parametrize("kw", [{}, {"weights": np.array([3.0, 1.0, 0.2])}, {"objective": "proportional_fair"},
                                {"paper_literal": True}])
def test_ascent_never_decreases_and_wraps(kw):
    ch = SimChannel(SimConfig(layers=3, atoms_per_layer=9))
    q = corridor(8)
    p = np.random.default_rng(0).dirichlet(np.ones(3), 8) * 0.01
    theta0 = start(ch, 8, 1)
    res = optimize_phases(ch, theta0, p, q, max_iter=60, **kw)
    assert np.all(np.diff(res.history, axis=0) >= 0.0)
    assert np.all(res.theta >= 0.0) and np.all(res.theta < 2 * np.pi)
    np.testing.assert_array_equal(res.history[-1], res.objective)
    obj = kw.get("objective", "sum_rate")
    initial = ch.objective(theta0, p, q, weights=kw.get("weights"), objective=obj,
                           paper_literal=kw.get("paper_literal", False))
    np.testing.assert_array_equal(res.history[0], initial)
    if not kw.get("paper_literal"):
        assert np.all(res.objective > initial)


def test_each_accepted_step_meets_the_armijo_condition():
    ch = SimChannel(SimConfig(layers=3, atoms_per_layer=4))
    q = corridor(5)
    p = np.full((5, 3), 0.01 / 3)
    hh = np.conj(ch.downlink(q))
    w = np.ones((5, 3))
    theta = start(ch, 5, 2)
    for _ in range(10):
        f0 = ch.objective(theta, p, q)
        grad = ch.sum_rate_gradient(theta, p, q)
        new, val, _, iters, step = ascend_phases(ch, theta, p, hh, w, "sum_rate", max_iter=1, tol=0.0)
        moved = iters == 1
        assert np.all(step[moved] <= math.pi / np.abs(grad[moved]).max(axis=(1, 2)) * (1 + 1e-12))
        assert np.all(val[moved] >= f0[moved] + 1e-3 * step[moved] * (grad[moved] ** 2).sum(axis=(1, 2)))
        np.testing.assert_allclose(new[moved], wrap_phase(theta[moved] + step[moved, None, None] * grad[moved]))
        theta = new


def test_converges_to_a_stationary_point():
    ch = SimChannel(SimConfig(layers=2, atoms_per_layer=4))
    q = corridor(3, x0=-200, x1=200)
    p = np.full((3, 3), 0.01 / 3)
    res = optimize_phases(ch, start(ch, 3, 3), p, q, max_iter=3000, tol=1e-15)
    g0 = np.abs(ch.sum_rate_gradient(start(ch, 3, 3), p, q)).max()
    assert np.abs(ch.sum_rate_gradient(res.theta, p, q)).max() < 1e-4 * g0


def test_batched_equals_per_slot_exactly():
    ch = SimChannel(SimConfig(layers=4, atoms_per_layer=9))
    q = corridor(6)
    p = np.random.default_rng(4).dirichlet(np.ones(3), 6) * 0.01
    theta0 = start(ch, 6, 5)
    res = optimize_phases(ch, theta0, p, q, max_iter=40)
    for n in range(6):
        one = optimize_phases(ch, theta0[n:n + 1], p[n:n + 1], q[n:n + 1], max_iter=40)
        np.testing.assert_array_equal(one.theta[0], res.theta[n])
        np.testing.assert_array_equal(one.rates[0], res.rates[n])
        assert one.iterations[0] == res.iterations[n]


def test_wrap_phase_range():
    x = np.array([-1e-17, -2 * np.pi, 2 * np.pi, 7.0, -7.0, np.nextafter(2 * np.pi, 0), 0.0, 1e3])
    w = wrap_phase(x)
    assert np.all(w >= 0) and np.all(w < 2 * np.pi)
    np.testing.assert_allclose(np.exp(1j * w), np.exp(1j * x), atol=1e-12)
    np.testing.assert_array_equal(wrap_phase(w), w)                      # idempotent
    inside = np.random.default_rng(0).uniform(0, 2 * np.pi, 1000)
    np.testing.assert_array_equal(wrap_phase(inside), inside)


def test_bad_inputs_raise_naming_the_parameter():
    ch = SimChannel()
    q = corridor(2)
    p = np.full((2, 3), 0.001)
    theta = np.zeros((2, 5, 4))
    with pytest.raises(ValueError, match="theta"):
        optimize_phases(ch, np.zeros((2, 5, 9)), p, q)
    with pytest.raises(ValueError, match="positions"):
        optimize_phases(ch, theta, p, q[:, :, :2])
    with pytest.raises(ValueError, match="p"):
        optimize_phases(ch, theta, np.full((2, 3), -1.0), q)
    with pytest.raises(ValueError, match="max_iter"):
        optimize_phases(ch, theta, p, q, max_iter=-2)
    with pytest.raises(ValueError, match="armijo_c"):
        optimize_phases(ch, theta, p, q, armijo_c=0.0)
    with pytest.raises(ValueError, match="shrink"):
        optimize_phases(ch, theta, p, q, shrink=1.5)


@pytest.mark.parametrize("objective", ["sum_rate", "proportional_fair"])
def test_lbfgs_never_decreases_and_reaches_a_stationary_point_in_fewer_iterations(objective):
    ch = SimChannel(SimConfig(layers=3, atoms_per_layer=16))
    q = corridor(6)
    p = np.random.default_rng(0).dirichlet(np.ones(3), 6) * 0.01
    theta0 = start(ch, 6, 1)
    # tol 1e-14: the stop tests the gain in f, not ∇f, so it means stationarity only near f's rounding (f ≈ 7.6:
    # 1e-14 * f is ~85 ulps). With tol 1e-12, slot 3 crawls along a flat valley gaining 1e-11..1e-10 per
    # iteration; depending on the BLAS's last bits (AMD EPYC, OpenBLAS 0.3.31, batched products before and after
    # they went per slot) it stopped at iteration 400 on one gain below 7.6e-12 with max|∇f| = 3.3e-4 * g0, or ran
    # into the former cap of 500 at 1.2e-4 * g0. With 1e-14 every slot stopped on the tolerance, after at most 581
    # (561) iterations, at max|∇f| <= 2.3e-6 * g0 (1.6e-6). The cap of 2000 is only a safety net: no slot may
    # reach it.
    lb = optimize_phases(ch, theta0, p, q, objective=objective, method="lbfgs", max_iter=2000, tol=1e-14)
    arm = optimize_phases(ch, theta0, p, q, objective=objective, max_iter=500, tol=1e-14)
    assert np.all(np.diff(lb.history, axis=0) >= 0.0)
    assert np.all(lb.theta >= 0.0) and np.all(lb.theta < 2 * np.pi)
    np.testing.assert_allclose(lb.objective, ch.objective(lb.theta, p, q, objective=objective), rtol=1e-12)
    np.testing.assert_array_equal(lb.history[-1], lb.objective)
    assert np.all(lb.iterations < 2000)                                  # stopped on the tolerance
    assert np.all(arm.iterations == 500)                                 # Alg. 3 is still far from stationary ...
    assert lb.iterations.sum() < arm.iterations.sum()                     # ... so quasi-Newton: fewer iterations
    g = np.abs(ch.sum_rate_gradient(lb.theta, p, q, objective=objective)).max(axis=(1, 2))
    g0 = np.abs(ch.sum_rate_gradient(theta0, p, q, objective=objective)).max(axis=(1, 2))
    assert np.all(g < 1e-4 * g0)                                          # a stationary point
    ref = optimize_phases(ch, theta0, p, q, objective=objective, method="lbfgs_scipy", max_iter=50)
    assert np.all(ref.objective >= ch.objective(theta0, p, q, objective=objective))


def test_lbfgs_batched_equals_per_slot_exactly():
    ch = SimChannel(SimConfig(layers=4, atoms_per_layer=9))
    q = corridor(5)
    p = np.random.default_rng(4).dirichlet(np.ones(3), 5) * 0.01
    theta0 = start(ch, 5, 5)
    res = optimize_phases(ch, theta0, p, q, max_iter=40, method="lbfgs")
    for n in range(5):
        one = optimize_phases(ch, theta0[n:n + 1], p[n:n + 1], q[n:n + 1], max_iter=40, method="lbfgs")
        np.testing.assert_array_equal(one.theta[0], res.theta[n])
        assert one.iterations[0] == res.iterations[n]


def test_unknown_phase_method_names_the_allowed_values():
    ch = SimChannel()
    q = corridor(2)
    p = np.full((2, 3), 0.001)
    with pytest.raises(ValueError, match="phase_method: must be one of 'armijo', 'lbfgs', 'lbfgs_scipy'"):
        optimize_phases(ch, np.zeros((2, 5, 4)), p, q, method="newton")
    with pytest.raises(ValueError, match="paper_literal"):
        optimize_phases(ch, np.zeros((2, 5, 4)), p, q, method="lbfgs", paper_literal=True)
