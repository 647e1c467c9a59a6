"""The safety filter's per-eVTOL QP and its fallback (numpy only): min ‖a − a_cmd‖² over the halfspaces g·a ≥ b
within the ball ‖a‖ ≤ a_max, in closed form (``solve_qp``), and the least violation of infeasible rows
(``least_violation``). Derivation and use: docs/safety.md ("QP and fallback")."""

from __future__ import annotations

import itertools

import numpy as np
from numpy.typing import ArrayLike

from aam_mujoco.safety.kernel import VOID_BOUND as _BIG

__all__ = ["POOL_MAX", "solve_qp", "least_violation"]

_POOL = 3            # rows in the first candidate pool of solve_qp
POOL_MAX = 24        # most rows in one candidate pool (C(24,3) = 2024 triples); above it, constraint generation
_MAX_ROUNDS = 200    # pool solves per problem (constraint generation ends in a few; beyond: reported infeasible)
_CHUNK_ELEMENTS = 1 << 22   # most elements of one (problems, candidates, rows) array of _pool_solve


def _ball_least_squares(H: np.ndarray, r: np.ndarray, A: float) -> np.ndarray:
    """argmin ½aᵀHa − rᵀa over ‖a‖ ≤ A for R positive definite H (R,3,3): the trust-region step, its multiplier
    found by bisection on the secular equation."""
    lam, Q = np.linalg.eigh(H)
    c = np.einsum("rji,rj->ri", Q, r)
    def norm2(mu: np.ndarray) -> np.ndarray:
        return ((c / (lam + mu[:, None])) ** 2).sum(axis=1)
    lo = np.zeros(r.shape[0])
    hi = np.sqrt((c * c).sum(axis=1)) / A
    inside = norm2(lo) <= A * A
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        big = norm2(mid) > A * A
        lo, hi = np.where(big, mid, lo), np.where(big, hi, mid)
    mu = np.where(inside, 0.0, hi)
    return np.einsum("rij,rj->ri", Q, c / (lam + mu[:, None]))


def least_violation(a0: ArrayLike, G: ArrayLike, b: ArrayLike, a_max: float, weight: float = 1e-3,
                    iterations: int = 12) -> np.ndarray:
    """The fallback of infeasible rows: argmin Σ_k max(0, b̂_k − ĝ_k·a)² + weight ‖a − a0‖² over ‖a‖ ≤ a_max,
    the rows normalised (ĝ = g/‖g‖, b̂ = b/‖g‖; void rows never count), by an active-set (semismooth Newton)
    iteration that keeps the best iterate. The compromise of all threats at once: braking away from one threat
    after another chatters between them."""
    a0 = np.asarray(a0, dtype=float).reshape(-1, 3)
    G = np.asarray(G, dtype=float).reshape(a0.shape[0], -1, 3)
    b = np.asarray(b, dtype=float).reshape(a0.shape[0], -1)
    n = np.sqrt(_dot(G, G))
    live = (n > 1e-12) & (b > -0.5 * _BIG)
    Gh = np.where(live[..., None], G / np.where(live, n, 1.0)[..., None], 0.0)
    bh = np.where(live, b / np.where(live, n, 1.0), 0.0)
    eye = weight * np.eye(3)

    def cost(a: np.ndarray) -> np.ndarray:
        gap = np.maximum(bh - _dot(Gh, a[:, None, :]), 0.0)
        return (gap * gap).sum(axis=1) + weight * _dot(a - a0, a - a0)

    na = np.sqrt(_dot(a0, a0))
    a = a0 * np.minimum(1.0, a_max / np.maximum(na, 1e-300))[:, None]
    best, best_cost = a.copy(), cost(a)
    for _ in range(iterations):
        act = (_dot(Gh, a[:, None, :]) < bh) & live
        Ga = Gh * act[..., None]
        H = eye + np.einsum("rki,rkj->rij", Ga, Ga)
        r = weight * a0 + np.einsum("rki,rk->ri", Ga, bh)
        a = _ball_least_squares(H, r, a_max)
        c = cost(a)
        better = c < best_cost
        best[better], best_cost[better] = a[better], c[better]
    return best


# ---------------------------------------------------------------------------------------------------- the QP
_SUBSETS: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _subsets(p: int) -> tuple[np.ndarray, np.ndarray]:
    """Index tables (C2,2) and (C3,3) of the pairs and triples of p rows."""
    if p not in _SUBSETS:
        pairs = np.array(list(itertools.combinations(range(p), 2)), dtype=int).reshape(-1, 2)
        triples = np.array(list(itertools.combinations(range(p), 3)), dtype=int).reshape(-1, 3)
        _SUBSETS[p] = (pairs, triples)
    return _SUBSETS[p]


def _dot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return (x * y).sum(axis=-1)


def _cross(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """x × y over the last axis (np.cross costs ~50 numpy calls' worth on small arrays)."""
    x0, x1, x2 = x[..., 0], x[..., 1], x[..., 2]
    y0, y1, y2 = y[..., 0], y[..., 1], y[..., 2]
    return np.stack([x1 * y2 - x2 * y1, x2 * y0 - x0 * y2, x0 * y1 - x1 * y0], axis=-1)


def _affine_candidates(a0: np.ndarray, G: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Projections of a0 (R,3) onto every single, pair and triple of the rows G (R,P,3) = b (R,P), and validity."""
    pairs, triples = _subsets(G.shape[1])
    nn = _dot(G, G)
    slack = b - _dot(G, a0[:, None, :])
    one = a0[:, None, :] + (slack / np.where(nn > 0, nn, 1.0))[..., None] * G
    ok1 = nn > 1e-18
    gi, gj = G[:, pairs[:, 0]], G[:, pairs[:, 1]]
    nii, njj, nij = nn[:, pairs[:, 0]], nn[:, pairs[:, 1]], _dot(gi, gj)
    det = nii * njj - nij * nij
    ok2 = det > 1e-12 * nii * njj
    det = np.where(ok2, det, 1.0)
    si, sj = slack[:, pairs[:, 0]], slack[:, pairs[:, 1]]
    li, lj = (njj * si - nij * sj) / det, (nii * sj - nij * si) / det
    two = a0[:, None, :] + li[..., None] * gi + lj[..., None] * gj
    g1, g2, g3 = (G[:, triples[:, i]] for i in range(3))
    c23, c31, c12 = _cross(g2, g3), _cross(g3, g1), _cross(g1, g2)
    det3 = _dot(g1, c23)
    scale = np.sqrt(nn[:, triples[:, 0]] * nn[:, triples[:, 1]] * nn[:, triples[:, 2]])
    ok3 = np.abs(det3) > 1e-9 * scale
    det3 = np.where(ok3, det3, 1.0)
    b1, b2, b3 = (b[:, triples[:, i]] for i in range(3))
    three = (b1[..., None] * c23 + b2[..., None] * c31 + b3[..., None] * c12) / det3[..., None]
    return np.concatenate([a0[:, None, :], one, two, three], axis=1), np.concatenate(
        [np.ones((a0.shape[0], 1), dtype=bool), ok1, ok2, ok3], axis=1)


def _ball_candidates(a0: np.ndarray, G: np.ndarray, b: np.ndarray, A: float) -> tuple[np.ndarray, np.ndarray]:
    """Nearest points of a0 on the sphere ‖a‖ = A, on its circles with each row's plane (both ends of the
    diameter through a0's projection) and on its intersections with each pair of rows' lines; and validity."""
    pairs, _ = _subsets(G.shape[1])
    R = a0.shape[0]
    na = np.sqrt(_dot(a0, a0))
    ball = (A / np.where(na > 0, na, 1.0))[:, None] * a0
    okb = na > 0
    nn = _dot(G, G)
    inv = 1.0 / np.where(nn > 0, nn, 1.0)
    centre = (b * inv)[..., None] * G
    r2 = A * A - b * b * inv
    proj = a0[:, None, :] - (_dot(G, a0[:, None, :]) * inv)[..., None] * G       # a0 projected on g⊥
    u = proj                                                     # a0 − centre projected on the plane
    nu = np.sqrt(_dot(u, u))
    alt = _cross(G, np.where(np.abs(G[..., :1]) < 0.9 * np.sqrt(nn)[..., None], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]))
    u = np.where((nu > 1e-12)[..., None], u, alt)
    u = u / np.maximum(np.sqrt(_dot(u, u)), 1e-300)[..., None]
    rad = np.sqrt(np.maximum(r2, 0.0))[..., None] * u
    ok1 = (nn > 1e-18) & (r2 >= 0.0)
    gi, gj = G[:, pairs[:, 0]], G[:, pairs[:, 1]]
    nii, njj, nij = nn[:, pairs[:, 0]], nn[:, pairs[:, 1]], _dot(gi, gj)
    det = nii * njj - nij * nij
    ok2 = det > 1e-12 * nii * njj
    det = np.where(ok2, det, 1.0)
    bi, bj = b[:, pairs[:, 0]], b[:, pairs[:, 1]]
    x0 = ((njj * bi - nij * bj) / det)[..., None] * gi + ((nii * bj - nij * bi) / det)[..., None] * gj
    dirn = _cross(gi, gj)
    dirn = dirn / np.maximum(np.sqrt(_dot(dirn, dirn)), 1e-300)[..., None]
    t2 = A * A - _dot(x0, x0)
    ok2 = ok2 & (t2 >= 0.0)
    t = np.sqrt(np.maximum(t2, 0.0))[..., None] * dirn
    cands = np.concatenate([ball[:, None, :], centre + rad, centre - rad, x0 + t, x0 - t], axis=1)
    valid = np.concatenate([okb[:, None], ok1, ok1, ok2, ok2], axis=1)
    return cands, valid.reshape(R, -1)


def _pool_solve(a0: np.ndarray, G: np.ndarray, b: np.ndarray, A: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact QP over the rows G (R,P,3), b (R,P) and the ball: (solutions (R,3), feasible (R,))."""
    c1, v1 = _affine_candidates(a0, G, b)
    c2, v2 = _ball_candidates(a0, G, b, A)
    cands = np.concatenate([c1, c2], axis=1)
    valid = np.concatenate([v1, v2], axis=1) & np.isfinite(cands).all(axis=2)
    cands = np.where(valid[..., None], cands, 0.0)
    tol = 1e-9 * (1.0 + np.abs(b))
    rows_ok = (np.matmul(cands, np.swapaxes(G, 1, 2)) >= (b - tol)[:, None, :]).all(axis=2)
    ball_ok = _dot(cands, cands) <= A * A * (1.0 + 1e-9) + 1e-12
    feasible = valid & rows_ok & ball_ok
    dist = np.where(feasible, _dot(cands - a0[:, None, :], cands - a0[:, None, :]), np.inf)
    best = np.argmin(dist, axis=1)
    rows = np.arange(a0.shape[0])
    return cands[rows, best], np.isfinite(dist[rows, best])


def _pool_solve_chunked(a0: np.ndarray, G: np.ndarray, b: np.ndarray, A: float) -> tuple[np.ndarray, np.ndarray]:
    """_pool_solve over chunks of problems, so that its (R, candidates, P) arrays stay under _CHUNK_ELEMENTS."""
    P = G.shape[1]
    per = (1 + 3 * P + 3 * P * (P - 1) // 2 + P * (P - 1) * (P - 2) // 6) * max(P, 3) * 3
    step = max(1, _CHUNK_ELEMENTS // per)
    if a0.shape[0] <= step:
        return _pool_solve(a0, G, b, A)
    parts = [_pool_solve(a0[i:i + step], G[i:i + step], b[i:i + step], A) for i in range(0, a0.shape[0], step)]
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])


def _next_pool(gap: np.ndarray, pool: np.ndarray, tight: np.ndarray) -> np.ndarray:
    """The next working set (T, POOL_MAX) of constraint generation: the rows of `pool` tight at the last solution
    first, then the rows most violated there (gap (T,K) = g·a − b)."""
    key = gap.copy()
    np.put_along_axis(key, pool, np.where(tight, -np.inf, np.take_along_axis(gap, pool, axis=1)), axis=1)
    return np.argsort(key, axis=1, kind="stable")[:, :POOL_MAX]


def solve_qp(a0: ArrayLike, G: ArrayLike, b: ArrayLike, a_max: float) -> tuple[np.ndarray, np.ndarray]:
    """min ‖a − a0‖² s.t. G a ≥ b, ‖a‖ ≤ a_max, for R problems at once: a0 (R,3), G (R,K,3), b (R,K).

    Returns (a (R,3), feasible (R,) bool); an infeasible problem returns a0. Exact for any K (see docs/safety.md)."""
    a0 = np.asarray(a0, dtype=float).reshape(-1, 3)
    G = np.asarray(G, dtype=float).reshape(a0.shape[0], -1, 3)
    b = np.asarray(b, dtype=float).reshape(a0.shape[0], -1)
    R, K = b.shape
    out, ok = a0.copy(), np.zeros(R, dtype=bool)
    if K == 0:
        na = np.linalg.norm(a0, axis=1)
        return a0 * np.minimum(1.0, a_max / np.maximum(na, 1e-300))[:, None], np.ones(R, dtype=bool)
    slack = _dot(G, a0[:, None, :]) - b
    rows = np.arange(R)
    k = np.argmin(slack, axis=1)                                 # the most violated row: its projection first
    gk = G[rows, k]
    nk = _dot(gk, gk)
    one = a0 - (np.minimum(slack[rows, k], 0.0) / np.where(nk > 0, nk, 1.0))[:, None] * gk
    hit = (_dot(G, one[:, None, :]) >= b - 1e-9 * (1.0 + np.abs(b))).all(axis=1) & (
        _dot(one, one) <= a_max * a_max * (1.0 + 1e-9)) & ((nk > 0) | (slack[rows, k] >= 0.0))
    out[hit], ok[hit] = one[hit], True
    todo = np.flatnonzero(~hit)
    P = min(_POOL, K)
    pool = np.argsort(slack[todo], axis=1, kind="stable")[:, :P]
    for _ in range(_MAX_ROUNDS):
        if not todo.size:
            break
        Gt, bt = G[todo], b[todo]
        a, feas = _pool_solve_chunked(a0[todo], np.take_along_axis(Gt, pool[..., None], axis=1),
                                      np.take_along_axis(bt, pool, axis=1), a_max)
        gap = _dot(Gt, a[:, None, :]) - bt
        full = (gap >= -1e-9 * (1.0 + np.abs(bt))).all(axis=1)
        done = ~feas | full | (pool.shape[1] == K)
        out[todo[done & feas]] = a[done & feas]
        ok[todo[done & feas]] = True
        keep = ~done
        todo, gap, pool, bt = todo[keep], gap[keep], pool[keep], bt[keep]
        if 2 * P <= POOL_MAX or K <= POOL_MAX:                 # grow the pool of the rows most violated at a0
            P = min(2 * P, K)
            pool = np.argsort(slack[todo], axis=1, kind="stable")[:, :P]
        else:                                                    # constraint generation over POOL_MAX rows
            tight = np.take_along_axis(gap, pool, axis=1) <= 1e-7 * (1.0 + np.abs(np.take_along_axis(bt, pool, 1)))
            pool = _next_pool(gap, pool, tight)
    return out, ok
