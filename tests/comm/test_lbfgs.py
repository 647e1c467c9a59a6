"""The batched L-BFGS (comm/lbfgs.py): its compact-form direction against the textbook two-loop recursion, and the
ascent on a concave quadratic against its closed-form maximiser."""

from __future__ import annotations

import numpy as np

from aam_mujoco.comm.lbfgs import lbfgs_ascent, two_loop


def recursion(g: np.ndarray, s: np.ndarray, y: np.ndarray, count: int) -> np.ndarray:
    """Nocedal and Wright, Algorithm 7.4, one slot, pairs newest first, H0 = (s·y / y·y of the newest) I."""
    q, alpha = g.copy(), []
    for j in range(count):
        alpha.append(s[j] @ q / (s[j] @ y[j]))
        q -= alpha[-1] * y[j]
    r = q * (s[0] @ y[0] / (y[0] @ y[0]) if count else 1.0)
    for j in range(count - 1, -1, -1):
        r += s[j] * (alpha[j] - y[j] @ r / (s[j] @ y[j]))
    return r


def test_direction_is_the_two_loop_recursion():
    rng = np.random.default_rng(4)
    n, mem, dim = 5, 10, 40
    s = rng.normal(size=(n, mem, dim))
    y = s * rng.uniform(0.2, 3.0, dim) + 0.1 * rng.normal(size=(n, mem, dim))     # s·y > 0
    g = rng.normal(size=(n, dim))
    count = np.array([0, 1, 4, 9, 10])                  # pairs beyond count hold stale data that must not count
    d = two_loop(g, s, y, count)
    for k in range(n):
        np.testing.assert_allclose(d[k], recursion(g[k], s[k], y[k], int(count[k])), rtol=1e-10, atol=1e-12)


def test_ascent_reaches_the_maximiser_of_a_concave_quadratic():
    rng = np.random.default_rng(8)
    n, dim = 3, 12
    a = rng.normal(size=(n, dim, dim))
    hess = -(a @ a.transpose(0, 2, 1) + 0.5 * np.eye(dim))                       # negative definite
    b = rng.normal(size=(n, dim))
    best = -np.linalg.solve(hess, b[:, :, None])[:, :, 0]

    def fg(x, rows):
        hx = np.matmul(hess[rows], x[:, :, None])[:, :, 0]
        return 0.5 * (x * hx).sum(axis=1) + (b[rows] * x).sum(axis=1), hx + b[rows]

    x, value, history, iters = lbfgs_ascent(fg, np.zeros((n, dim)), lambda v: v, max_iter=500, tol=1e-15,
                                            patience=3)
    np.testing.assert_allclose(x, best, rtol=1e-6, atol=1e-8)
    assert np.all(np.diff(history, axis=0) >= 0.0) and np.all(iters < 500)
