"""The compiled L-BFGS of the SIM (comm/lbfgs.py): its direction against the dense BFGS inverse-Hessian update, its
value and gradient (phases, and powers through the softmax) against the channel's objective and central differences,
and its softmax within the budget under numpy's own sum."""

from __future__ import annotations

import numpy as np
import pytest

from aam_mujoco.comm import SimChannel, SimConfig
from aam_mujoco.comm.lbfgs import _buffers, _direction, _gradient, _softmax, _value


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
    link = (ch._w1t, ch._wt, ch._w, ch.config.noise, ch.config.p_total)
    buf = _buffers(ch.L, ch.M, ch.K)
    value = _value(x, p, joint, hh, w, link, pf, buf)
    grad = np.empty(x.size)
    _gradient(joint, hh, w, link, pf, buf, grad)
    return value, grad


@pytest.mark.parametrize("joint", [True, False])
@pytest.mark.parametrize("objective", ["sum_rate", "proportional_fair"])
def test_value_and_gradient_match_the_objective_and_finite_differences(objective, joint):
    rng = np.random.default_rng(5 + joint)
    ch = SimChannel(SimConfig(layers=3, atoms_per_layer=16, antennas=5))
    q = np.zeros((1, 5, 3))
    q[0, :, 0], q[0, :, 1], q[0, :, 2] = rng.uniform(-400, 400, 5), rng.uniform(-200, 200, 5), rng.uniform(50, 200, 5)
    hh = np.ascontiguousarray(np.conj(ch.downlink(q))[0])
    w = rng.uniform(0.5, 2.0, 5)
    th = rng.uniform(0, 2 * np.pi, 3 * 16)
    z = rng.normal(size=5)
    p_fixed = rng.uniform(0.2, 1.0, 5) * ch.config.p_total / 5
    x = np.concatenate([th, z]) if joint else th.copy()
    pf = objective == "proportional_fair"

    def f(xv: np.ndarray) -> float:
        p = softmax(xv[48:], ch.config.p_total) if joint else p_fixed
        return float(ch.objective(xv[:48].reshape(1, 3, 16), p[None], q, w, objective)[0])

    value, grad = evaluate(ch, x, p_fixed, hh, w, pf, joint)
    np.testing.assert_allclose(value, f(x), rtol=1e-12)
    for i in [0, 19, 47] + ([48, 50, 52] if joint else []):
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
