"""The QP's bounded pool: above POOL_MAX rows, constraint generation gives the optimum that brute force over every
triple of rows gives (the unbounded pool), that SLSQP finds and that the KKT conditions certify; memory per problem
does not grow with the cube of the rows."""

from __future__ import annotations

import numpy as np
import pytest

from aam_mujoco.safety import qp
from aam_mujoco.safety.qp import POOL_MAX, solve_qp
from tests.safety.test_filter import A_MAX, kkt_holds, slsqp


def feasible_problems(rng: np.random.Generator, n: int, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n problems of k rows that a point inside the ball holds and that the command a0 violates in many rows."""
    x = rng.normal(size=(n, 3))
    x *= (rng.uniform(0.0, 0.8, n) * A_MAX / np.linalg.norm(x, axis=1))[:, None]
    a0 = rng.normal(size=(n, 3))
    a0 *= (rng.uniform(0.3, 1.4, n) * A_MAX / np.linalg.norm(a0, axis=1))[:, None]
    G = rng.normal(size=(n, k, 3)) * rng.uniform(0.3, 2.0, (n, k, 1))
    b = np.einsum("nkj,nj->nk", G, x) - rng.exponential(0.6, (n, k))
    return a0, G, b


@pytest.mark.parametrize("k", [POOL_MAX + 1, 40])
def test_bounded_pool_equals_brute_force_over_all_triples(k: int) -> None:
    rng = np.random.default_rng(k)
    a0, G, b = feasible_problems(rng, 60, k)
    a, ok = solve_qp(a0, G, b, A_MAX)
    brute, brute_ok = qp._pool_solve(a0, G, b, A_MAX)          # every single, pair and triple of the k rows
    assert ok.all() and brute_ok.all()
    np.testing.assert_allclose(a, brute, atol=1e-9)


@pytest.mark.parametrize("k", [100, 400])
def test_many_rows_meet_kkt_and_slsqp(k: int) -> None:
    rng = np.random.default_rng(k)
    a0, G, b = feasible_problems(rng, 12, k)
    a, ok = solve_qp(a0, G, b, A_MAX)
    assert ok.all()
    for i in range(len(a0)):
        assert kkt_holds(a[i], a0[i], G[i], b[i]), i
        ref = slsqp(a0[i], G[i], b[i])
        if ref is not None:
            np.testing.assert_allclose(a[i], ref, atol=1e-5)


def test_infeasible_with_many_rows_is_reported() -> None:
    rng = np.random.default_rng(3)
    a0, G, b = feasible_problems(rng, 5, 80)
    b[:, 50] = 2.0 * A_MAX * np.linalg.norm(G[:, 50], axis=1)      # a row no point of the ball holds
    a, ok = solve_qp(a0, G, b, A_MAX)
    assert not ok.any()
    np.testing.assert_array_equal(a, a0)


def test_pool_arrays_stay_bounded(monkeypatch) -> None:
    """The candidate pools _pool_solve sees never exceed POOL_MAX rows nor the chunk budget, whatever K."""
    seen: list[tuple[int, int]] = []
    real = qp._pool_solve

    def spy(a0, G, b, A):
        seen.append(G.shape[:2])
        return real(a0, G, b, A)

    monkeypatch.setattr(qp, "_pool_solve", spy)
    rng = np.random.default_rng(5)
    a0, G, b = feasible_problems(rng, 300, 600)
    solve_qp(a0, G, b, A_MAX)
    assert seen and max(p for _, p in seen) <= POOL_MAX
    triples = POOL_MAX * (POOL_MAX - 1) * (POOL_MAX - 2) // 6
    assert max(r * triples * POOL_MAX for r, p in seen if p == POOL_MAX) <= qp._CHUNK_ELEMENTS
