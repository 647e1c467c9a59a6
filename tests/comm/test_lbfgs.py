"""The compiled L-BFGS of the SIM (comm/lbfgs.py): its direction against the dense BFGS inverse-Hessian update, its
value and gradient (phases, and powers through the softmax; all antenna rows, and fewer) against the channel's
objective and central differences, the antennas' row basis, and its softmax within the budget under numpy's sum."""

from __future__ import annotations

import numpy as np
import pytest

from aam_mujoco.comm import SimChannel, SimConfig
from aam_mujoco.comm.lbfgs import _buffers, _direction, _gradient, _softmax, _value, channel_link


def bfgs_product(g: np.ndarray, s: np.ndarray, y: np.ndarray) -> np.ndarray:
    """H g with H built densely: H0 = (s·y / y·y of the newest) I, then the BFGS inverse update for each pair,
    oldest (row 0) to newest (Nocedal and Wright, eq. 6.17)."""
    dim = g.size
    h = np.eye(dim) * ((s[-1] @ y[-1]) / (y[-1] @ y[-1]) if len(s) else 1.0)
    for sj, yj in zip(s, y, strict=True):
        rho = 1.0 / (sj @ yj)
        v = np.eye(dim) - rho * np.outer(yj, sj)
        h = v.T @ h @ v + rho * np.outer(sj, sj)
    return h @ g


@pytest.mark.parametrize("count, head", [(0, 3), (1, 0), (4, 2), (9, 9), (10, 6)])
def test_direction_is_the_bfgs_inverse_hessian_product(count, head):
    rng = np.random.default_rng(count * 11 + head)
    mem, dim = 10, 30
    s = rng.normal(size=(mem, dim))
    y = s * rng.uniform(0.2, 3.0, dim) + 0.1 * rng.normal(size=(mem, dim))       # s·y > 0
    rho = 1.0 / (s * y).sum(axis=1)
    g = rng.normal(size=dim)
    out = np.empty(dim)
    _direction(g, (s, y, rho, np.empty(mem)), count, head, out)      # ring slots beyond count hold stale pairs
    order = [(head - j) % mem for j in range(count)][::-1]            # oldest first
    np.testing.assert_allclose(out, bfgs_product(g, s[order], y[order]), rtol=1e-9, atol=1e-12)


def softmax(z: np.ndarray, p_total: float) -> np.ndarray:
    e = np.exp(z - z.max())
    return p_total * e / e.sum()


def evaluate(ch: SimChannel, x: np.ndarray, p: np.ndarray, hh: np.ndarray, w: np.ndarray, pf: bool, joint: bool
             ) -> tuple[float, np.ndarray]:
    link = channel_link(ch)
    buf = _buffers(ch.L, ch.M, ch.K, link[0].shape[0])
    value = _value(x, p, joint, hh, w, link, pf, buf)
    grad = np.empty(x.size)
    _gradient(joint, hh, w, link, pf, buf, grad)
    return value, grad


@pytest.mark.parametrize("antennas, atoms", [(2, 4), (30, 36)])         # rows kept: 2 of 2 and 18 of 30
@pytest.mark.parametrize("joint", [True, False])
@pytest.mark.parametrize("objective", ["sum_rate", "proportional_fair"])
def test_value_and_gradient_match_the_objective_and_finite_differences(objective, joint, antennas, atoms):
    rng = np.random.default_rng(5 + joint)
    m, lk = antennas, 3 * atoms
    ch = SimChannel(SimConfig(layers=3, atoms_per_layer=atoms, antennas=m))
    q = np.zeros((1, m, 3))
    q[0, :, 0], q[0, :, 1], q[0, :, 2] = rng.uniform(-400, 400, m), rng.uniform(-200, 200, m), rng.uniform(50, 200, m)
    hh = np.ascontiguousarray(np.conj(ch.downlink(q))[0])
    w = rng.uniform(0.5, 2.0, m)
    th = rng.uniform(0, 2 * np.pi, lk)
    z = rng.normal(size=m)
    p_fixed = rng.uniform(0.2, 1.0, m) * ch.config.p_total / m
    x = np.concatenate([th, z]) if joint else th.copy()
    pf = objective == "proportional_fair"

    def f(xv: np.ndarray) -> float:
        p = softmax(xv[lk:], ch.config.p_total) if joint else p_fixed
        return float(ch.objective(xv[:lk].reshape(1, 3, atoms), p[None], q, w, objective)[0])

    value, grad = evaluate(ch, x, p_fixed, hh, w, pf, joint)
    np.testing.assert_allclose(value, f(x), rtol=1e-12)
    for i in [0, lk // 2 - 5, lk - 1] + ([lk, lk + 1, lk + m - 1] if joint else []):
        e = np.zeros_like(x)
        e[i] = 1e-6
        fd = (f(x + e) - f(x - e)) / 2e-6
        assert abs(grad[i] - fd) <= 1e-6 * max(1.0, abs(fd)), (i, grad[i], fd)


def test_softmax_stays_within_the_budget_under_numpys_sum():
    rng = np.random.default_rng(0)
    for m in (1, 3, 7, 10, 33, 100, 300):
        for p_total in (0.1, 1.0, 7.3):
            for _ in range(50):
                z = rng.normal(scale=rng.uniform(0.1, 30.0), size=m)
                out = np.empty(m)
                _softmax(z, p_total, out)
                assert np.all(out >= 0.0) and out.sum() <= p_total
                assert out.sum() >= p_total * (1.0 - 8.0 * m * np.finfo(float).eps)
                np.testing.assert_allclose(out, softmax(z, p_total), rtol=1e-12, atol=1e-300)


@pytest.mark.parametrize("antennas, atoms", [(1, 4), (2, 4), (10, 16), (100, 100), (16, 100)])
def test_antenna_basis_spans_the_first_layer_rows_to_rounding(antennas, atoms):
    ch = SimChannel(SimConfig(atoms_per_layer=atoms, antennas=antennas))
    basis, coef = ch.antenna_basis
    rows = ch.w1.T
    r = basis.shape[0]
    assert coef.shape == (antennas, r) and basis.shape == (r, atoms) and r <= antennas
    assert np.abs(coef @ basis - rows).max() <= 64 * np.finfo(float).eps * np.abs(rows).max()
    s = np.linalg.svd(rows, compute_uv=False)                      # r: the directions above ε of the largest
    assert r == antennas or r == np.count_nonzero(s > s[0] * np.finfo(float).eps)
    if r == antennas:
        np.testing.assert_array_equal(basis, ch._w1t)
        np.testing.assert_array_equal(coef, np.eye(antennas))
