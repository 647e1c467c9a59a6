"""Barrier rows of the safety filter for large fleets: neighbour rows only where they can bind (numpy only).

:class:`aam_mujoco.safety.filter.SafetyFilter` builds a dense row set, one row per obstacle, per other eVTOL, ground and
wall for every eVTOL: (M, O + M + 2), quadratic in M, and everything after it (the check of the command, the QP's
slack ordering) runs over all of it. For a fleet the filter builds instead the compact set of :func:`compact`:

* obstacle rows as before (linear in M);
* neighbour rows only for the pairs whose row can bind somewhere in the input set. A row g·a ≥ b holds for every
  ‖a‖ ≤ a_max if and only if b ≤ −‖g‖ a_max. The QP's solution and every iterate of its fallback lie in that
  ball, so a row with b < −(1 + CULL_MARGIN) ‖g‖ a_max never binds, is never violated by a feasible candidate of
  the QP (whose ball test allows 1e-9) and never counts in the least violation: dropping it leaves the filtered
  accelerations unchanged (up to the summation order of rows that contribute exactly nothing). The test needs b and
  ‖g‖ of every pair, computed on (M, M) scalars; ‖g‖² = 1 + β² L²/d² (g = n + β v_t with n ⟂ v_t, |v_t| = L/d),
  padded by 1e-7 β‖Δv‖ for the rounding of L² = ‖Δv‖² d² − (Δp·Δv)². No distance alone bounds the pairs that can
  bind: far apart, W is dominated by L² (1/D² − 1/d²) and the row limits the tangential deceleration (g ≈ β v_t
  with ‖g‖ ≈ d/D), so the test is on every pair's b and ‖g‖, a dozen numpy calls on (M, M);
* the ground and corridor-wall rows (:func:`one_dimensional`) vectorised over the M eVTOLs.

The columns are [obstacles | the kept neighbours of each eVTOL, in index order, padded with void rows to the
largest count | ground | wall]: the wall is the last column in both layouts.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

__all__ = ["VOID_BOUND", "X_FLOOR", "CULL_MARGIN", "Sphere", "spherical", "one_dimensional", "one_dimensional_rows",
           "pair_gather", "neighbours", "Compact", "spheres_can_bind"]

VOID_BOUND = 1e30     # bound of a row that does not apply (never binds)
X_FLOOR = 1e-3        # m: floor of d − D in the barrier
CULL_MARGIN = 1e-6    # relative margin of the cull test b < −(1 + margin) ‖g‖ a_max


class Closest(Protocol):
    """The corridor's closest centreline points of M eVTOLs (see safety.Closest)."""

    offset: np.ndarray
    tangent: np.ndarray
    curvature: np.ndarray
    deviation: np.ndarray


class Sphere:
    """Barrier scalars of spherical threats (M, N) from relative positions and velocities (3, M, N), formulas of
    the module docstring of :mod:`aam_mujoco.safety.filter` (safe distance D, braking ā, share, γ)."""

    def __init__(self, rel: np.ndarray, dv: np.ndarray, safe: np.ndarray | float, abar: np.ndarray | float,
                 share: float, gamma: float) -> None:
        """Computes d, ḋ, L², h, b and the two coefficients of g = α Δp + β Δv (in place where it can: the same
        operations in the same order as SafetyFilter.rows and _finish)."""
        t = rel * rel
        d2 = t[0] + t[1]
        d2 += t[2]
        np.multiply(rel, dv, out=t)
        ddot = t[0] + t[1]
        ddot += t[2]                                                # Δp·Δv = d ḋ
        np.multiply(dv, dv, out=t)
        dv2 = t[0] + t[1]
        dv2 += t[2]
        L2 = dv2 * d2
        L2 -= ddot * ddot                                           # ‖Δp × Δv‖²
        np.maximum(L2, 0.0, out=L2)
        np.maximum(d2, 1e-18, out=d2)
        self.d2, self.dv2, self.L2 = d2, dv2, L2
        x = np.sqrt(d2)
        inv_d = np.divide(1.0, x)
        ddot *= inv_d
        c = L2 * inv_d
        c *= inv_d
        c *= inv_d                                                  # L²/d³: the line of sight turning
        safe = np.asarray(safe, dtype=float)
        inv_d2 = inv_d * inv_d
        q_ang = np.subtract(1.0 / safe**2, inv_d2)
        np.maximum(q_ang, 0.0, out=q_ang)
        two_abar = 2.0 * np.asarray(abar, dtype=float)
        x -= safe                                                   # x = d − D
        s = L2 * q_ang
        s += two_abar * x
        np.maximum(s, two_abar * X_FLOOR, out=s)
        np.sqrt(s, out=s)
        self.h = s + ddot
        b = np.multiply(-gamma, self.h)
        t1 = np.multiply(abar, ddot)
        t1 += c * ddot
        t1 /= s
        b -= t1
        b -= c
        if share != 1.0:
            b *= share
        self.b = b
        beta = q_ang * (x > 0.0)
        np.divide(1.0, inv_d2, out=inv_d2)                          # d² as 1/(1/d)²
        beta *= inv_d2
        beta /= s
        t1 = beta * ddot
        t1 *= inv_d
        self.alpha = np.subtract(inv_d, t1)
        self.beta, self.inv_d = beta, inv_d

    def norm_bound(self) -> np.ndarray:
        """An upper bound of ‖g‖: sqrt(1 + β² L²/d²) + 1e-7 |β| ‖Δv‖ (see the module docstring)."""
        bl = self.beta * self.inv_d
        n = bl * bl
        n *= self.L2
        n += 1.0
        np.sqrt(n, out=n)
        np.abs(self.beta, out=bl)
        bl *= 1e-7
        bl *= np.sqrt(self.dv2)
        n += bl
        return n


def spherical(rel: np.ndarray, dv: np.ndarray, void: np.ndarray | None, safe: np.ndarray | float,
              abar: np.ndarray | float, share: float, gamma: float,
              reach2: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows (g (3,M,N), b (M,N), h (M,N)) of spherical threats; void where `void` or beyond `reach2` (centre
    distance², (N,)): g = 0, b = −VOID_BOUND, h = +inf."""
    sp = Sphere(rel, dv, safe, abar, share, gamma)
    if reach2 is not None:
        far = sp.d2 > reach2
        void = far if void is None else void | far
    if void is None:
        return sp.alpha * rel + sp.beta * dv, sp.b, sp.h
    keep = ~void
    g = (sp.alpha * keep) * rel + (sp.beta * keep) * dv
    return g, np.where(void, -VOID_BOUND, sp.b), np.where(void, np.inf, sp.h)


def one_dimensional(q: np.ndarray, v: np.ndarray, cp: Closest, floor_z: float, radius: float
                    ) -> tuple[np.ndarray, ...]:
    """Distances, range rates and drifts of the ground and wall rows, and the wall's normal −ê, vectorised over
    the M eVTOLs: (d_ground, ḋ_ground, d_wall, ḋ_wall, c_wall (M,), n_wall (M,3)); the same operations in the
    same order as SafetyFilter's Python-float loop (see the module docstring of :mod:`aam_mujoco.safety.filter`)."""
    e = cp.deviation
    big = e > 1e-9
    inv_e = np.where(big, 1.0 / np.where(big, e, 1.0), 1e9)
    vx, vy, vz = v[:, 0], v[:, 1], v[:, 2]
    ox, oy, oz = cp.offset[:, 0], cp.offset[:, 1], cp.offset[:, 2]
    tx, ty, tz = cp.tangent[:, 0], cp.tangent[:, 1], cp.tangent[:, 2]
    kx, ky, kz = cp.curvature[:, 0], cp.curvature[:, 1], cp.curvature[:, 2]
    edot = (vx * ox + vy * oy + vz * oz) * inv_e
    vt = vx * tx + vy * ty + vz * tz
    ko = kx * ox + ky * oy + kz * oz
    corner = np.abs(tx * ox + ty * oy + tz * oz) * inv_e > 1e-6     # the closest point is a sharp corner
    sdot = np.where(corner, 0.0, vt / (1.0 - ko))
    vrel2 = vx * vx + vy * vy + vz * vz - 2.0 * sdot * vt + sdot * sdot
    c_wall = -(vrel2 - edot * edot) / np.maximum(e, 0.5 * radius) + sdot * sdot * ko * inv_e
    return q[:, 2] - floor_z, vz, radius - e, -edot, c_wall, -cp.offset * inv_e[:, None]


def one_dimensional_rows(q: np.ndarray, v: np.ndarray, cp: Closest, floor_z: float, radius: float, pad: float,
                         abar: float, gamma: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows (g (3,M,2), b (M,2), h (M,2)) of the ground (n = e_z, no drift) and the wall (D = pad for both)."""
    dg, ddg, dw, ddw, cw, nw = one_dimensional(q, v, cp, floor_z, radius)
    M = q.shape[0]
    d, dd, c = np.empty((M, 2)), np.empty((M, 2)), np.empty((M, 2))
    d[:, 0], d[:, 1] = dg, dw
    dd[:, 0], dd[:, 1] = ddg, ddw
    c[:, 0], c[:, 1] = 0.0, cw
    W = (2.0 * abar) * (d - pad)
    np.maximum(W, 2.0 * abar * X_FLOOR, out=W)
    s = np.sqrt(W)
    h = s + dd
    b = -gamma * h - abar * dd / s - c
    g = np.zeros((3, M, 2))
    g[2, :, 0] = 1.0
    g[:, :, 1] = nw.T
    return g, b, h


def pair_gather(count: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The unordered pairs (iu, ju) = np.triu_indices(count, 1) and their flat indices (6, P) into the rows of a
    component-major (6, count) [q | v] (what :func:`neighbours` gathers)."""
    iu, ju = np.triu_indices(count, 1)
    rows = count * np.arange(6)[:, None]
    return iu, ju, iu + rows, ju + rows


def neighbours(q: np.ndarray, v: np.ndarray, safe: float, abar: float, gamma: float, a_max: float,
               pairs: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The neighbour rows that can bind, compacted: (g (3,M,k), b (M,k), h (M,k)), k the largest count of kept
    neighbours of one eVTOL, each eVTOL's in index order, padded with void rows (reciprocal rows, share ½).

    The test runs once per unordered pair (`pairs`: :func:`pair_gather` (M)): d, ḋ, L, h and b of (i, j) and
    (j, i) are the same numbers and g_ji = −g_ij exactly (IEEE subtraction is antisymmetric)."""
    M = q.shape[0]
    iu, ju, gi, gj = pair_gather(M) if pairs is None else pairs
    qv = np.empty((6, M))
    qv[:3], qv[3:] = q.T, v.T
    flat = qv.reshape(-1)
    both = flat[gi]                                                 # (6,P): [Δp | Δv], one gather per side
    both -= flat[gj]
    rel, dv = both[:3], both[3:]
    sp = Sphere(rel, dv, safe, abar, 0.5, gamma)
    p = np.flatnonzero(sp.b > -(1.0 + CULL_MARGIN) * a_max * sp.norm_bound())
    if not p.size:
        return np.zeros((3, M, 0)), np.full((M, 0), -VOID_BOUND), np.full((M, 0), np.inf)
    i, j = iu[p], ju[p]
    half = sp.alpha[p] * rel[:, p] + sp.beta[p] * dv[:, p]
    ii, jj = np.concatenate([i, j]), np.concatenate([j, i])
    order = np.argsort(ii * M + jj)                                  # by eVTOL, then neighbour (unique keys)
    ii, src = ii[order], np.concatenate([p, p])[order]
    gk = np.concatenate([half, -half], axis=1)[:, order]
    counts = np.bincount(ii, minlength=M)
    k = int(counts.max())
    slot = np.arange(ii.size) - np.repeat(np.cumsum(counts) - counts, counts)
    g = np.zeros((3, M, k))
    b = np.full((M, k), -VOID_BOUND)
    h = np.full((M, k), np.inf)
    g[:, ii, slot] = gk
    b[ii, slot] = sp.b[src]
    h[ii, slot] = sp.h[src]
    return g, b, h


class Compact:
    """The compact row set of one flight's constants (see the module docstring): call with the state."""

    def __init__(self, obstacle_safe: np.ndarray, obstacle_reach2: np.ndarray, pair_safe: float, pad: float,
                 abar: float, gamma: float, a_max: float, floor_z: float, radius: float) -> None:
        """Obstacle safe distances and reach² (O,), the pair and ground/wall safe distances, the rates, a_max and
        the geometry."""
        self.obstacle_safe, self.obstacle_reach2 = obstacle_safe, obstacle_reach2
        self.pair_safe, self.pad, self.abar, self.gamma, self.a_max = pair_safe, pad, abar, gamma, a_max
        self.floor_z, self.radius = floor_z, radius
        self._pairs: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None

    def __call__(self, q: np.ndarray, v: np.ndarray, centres: np.ndarray, velocities: np.ndarray | None,
                 active: np.ndarray | None, closest: Closest) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                         np.ndarray]:
        """(g (3,M,K), b (M,K), h (M,K), kinds (K,)) for the state (arguments as in SafetyFilter.rows)."""
        O = self.obstacle_safe.size
        blocks = []
        if O:
            rel = q.T[:, :, None] - centres.T[:, None, :]
            dv = v.T[:, :, None] - (0.0 if velocities is None else velocities.T[:, None, :])
            dv = np.broadcast_to(dv, rel.shape)
            void = None if active is None else np.broadcast_to(~np.asarray(active, dtype=bool), (q.shape[0], O))
            blocks.append(spherical(rel, dv, void, self.obstacle_safe, self.abar, 1.0, self.gamma,
                                    self.obstacle_reach2))
        if self._pairs is None or self._pairs[0].size != q.shape[0] * (q.shape[0] - 1) // 2:
            self._pairs = pair_gather(q.shape[0])
        blocks.append(neighbours(q, v, self.pair_safe, 2.0 * self.abar, self.gamma, self.a_max, self._pairs))
        blocks.append(one_dimensional_rows(q, v, closest, self.floor_z, self.radius, self.pad, self.abar,
                                           self.gamma))
        k = blocks[-2][1].shape[1]
        kinds = np.array([0] * O + [1] * k + [2, 3])
        return (np.concatenate([x[0] for x in blocks], axis=2), np.concatenate([x[1] for x in blocks], axis=1),
                np.concatenate([x[2] for x in blocks], axis=1), kinds)


def _can_bind(qi: list[float], vi: list[float], ci: list[float], wi: list[float], safe: float, abar: float,
              share: float, gamma: float, a_max: float, reach2: float, near: float = -math.inf) -> bool:
    """Whether one spherical row (the formulas of Sphere, in Python floats) can bind on the ball ‖a‖ ≤ a_max, or
    its h is below `near`; False for a void one (centre beyond reach)."""
    rx, ry, rz = qi[0] - ci[0], qi[1] - ci[1], qi[2] - ci[2]
    ux, uy, uz = vi[0] - wi[0], vi[1] - wi[1], vi[2] - wi[2]
    d2 = rx * rx + ry * ry + rz * rz
    rd = rx * ux + ry * uy + rz * uz
    dv2 = ux * ux + uy * uy + uz * uz
    L2 = max(dv2 * d2 - rd * rd, 0.0)
    d2 = max(d2, 1e-18)
    if d2 > reach2:
        return False
    d = math.sqrt(d2)
    inv_d = 1.0 / d
    ddot = rd * inv_d
    c = L2 * inv_d * inv_d * inv_d
    q_ang = max(1.0 / (safe * safe) - inv_d * inv_d, 0.0)
    x = d - safe
    s = math.sqrt(max(2.0 * abar * x + L2 * q_ang, 2.0 * abar * X_FLOOR))
    b = share * (-gamma * (s + ddot) - (abar * ddot + c * ddot) / s - c)
    beta = q_ang * d2 / s if x > 0.0 else 0.0
    bl = beta * inv_d
    norm = math.sqrt(1.0 + bl * bl * L2) + 1e-7 * abs(beta) * math.sqrt(dv2)
    return b > -(1.0 + CULL_MARGIN) * a_max * norm or s + ddot < near


def spheres_can_bind(q: np.ndarray, v: np.ndarray, centres: np.ndarray, velocities: np.ndarray | None,
                     active: np.ndarray | None, obstacle_safe: np.ndarray, obstacle_reach2: np.ndarray,
                     pair_safe: float, abar: float, gamma: float, a_max: float, near: float = -math.inf) -> bool:
    """Whether any obstacle or neighbour row of a small fleet can bind on the ball (the cull test of the module
    docstring, in Python floats: for a few dozen rows cheaper than building them), or an obstacle row's h is below
    `near` (the escape check needs those rows); stops at the first."""
    qs, vs = q.tolist(), v.tolist()
    O = obstacle_safe.size
    if O:
        cs = centres.tolist()
        ws = [[0.0, 0.0, 0.0]] * O if velocities is None else velocities.tolist()
        on = [True] * O if active is None else np.asarray(active, dtype=bool).tolist()
        safes, reach = obstacle_safe.tolist(), obstacle_reach2.tolist()
        for qi, vi in zip(qs, vs, strict=True):
            for o in range(O):
                if on[o] and _can_bind(qi, vi, cs[o], ws[o], safes[o], abar, 1.0, gamma, a_max, reach[o], near):
                    return True
    for i in range(len(qs)):
        for j in range(i + 1, len(qs)):
            if _can_bind(qs[i], vs[i], qs[j], vs[j], pair_safe, 2.0 * abar, 0.5, gamma, a_max, math.inf):
                return True
    return False
