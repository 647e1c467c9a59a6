"""The safety filter's one compiled kernel (numba): for every eVTOL the predicted state, the barrier rows of the
obstacles, the neighbours, the ground and the corridor wall, the cull of rows that cannot bind on the ball
‖a‖ ≤ a_max, and whether the command already holds every row.

One function per formula of docs/safety.md: :func:`predict` (the predictor), :func:`sphere_row` (an obstacle or
neighbour row), :func:`wall_geometry` (the wall's distance, range rate and drift), :func:`line_row` (the ground and
wall rows' W → h → b), :func:`can_bind` (the cull test); :func:`barrier_rows` assembles them. Compiled on first use
and cached (see :mod:`aam_mujoco.util.jit`).
"""

from __future__ import annotations

import math

import numpy as np

from aam_mujoco.util.jit import compiled, nan_max

__all__ = ["spreads", "VOID_BOUND", "X_FLOOR", "CULL_MARGIN", "OBSTACLE", "NEIGHBOUR", "GROUND", "WALL", "predict",
           "sphere_row", "wall_geometry", "line_row", "can_bind", "barrier_rows"]

VOID_BOUND = 1e30     # bound of a row that does not apply (b = −VOID_BOUND: never binds)
X_FLOOR = 1e-3        # m: floor of d − D in the radicand W
CULL_MARGIN = 1e-6    # relative margin of the cull test b ≤ −(1 + margin) ‖g‖ a_max
OBSTACLE, NEIGHBOUR, GROUND, WALL = 0, 1, 2, 3   # row kinds


@compiled(nogil=True)
def predict(q: np.ndarray, v: np.ndarray, accel: np.ndarray, centres: np.ndarray, velocities: np.ndarray,
            offset: np.ndarray, tangent: np.ndarray, tau: float, q_out: np.ndarray, v_out: np.ndarray,
            c_out: np.ndarray, offset_out: np.ndarray, deviation_out: np.ndarray) -> None:
    """The state τ (s) ahead, into the *_out arrays: eVTOLs (M,3) at their measured `accel`, q + vτ + ½aτ², v + aτ;
    obstacles (O,3) at their `velocities`; the corridor offset (M,3) moved across the (unchanged) tangent."""
    half = 0.5 * tau * tau
    for i in range(q.shape[0]):
        sx = v[i, 0] * tau + half * accel[i, 0]
        sy = v[i, 1] * tau + half * accel[i, 1]
        sz = v[i, 2] * tau + half * accel[i, 2]
        q_out[i, 0], q_out[i, 1], q_out[i, 2] = q[i, 0] + sx, q[i, 1] + sy, q[i, 2] + sz
        for k in range(3):
            v_out[i, k] = v[i, k] + tau * accel[i, k]
        tx, ty, tz = tangent[i, 0], tangent[i, 1], tangent[i, 2]
        dot = sx * tx + sy * ty + sz * tz
        ox = offset[i, 0] + sx - dot * tx
        oy = offset[i, 1] + sy - dot * ty
        oz = offset[i, 2] + sz - dot * tz
        offset_out[i, 0], offset_out[i, 1], offset_out[i, 2] = ox, oy, oz
        deviation_out[i] = math.sqrt(ox * ox + oy * oy + oz * oz)
    for o in range(centres.shape[0]):
        for k in range(3):
            c_out[o, k] = centres[o, k] + tau * velocities[o, k]


@compiled(inline="always")
def sphere_row(rx: float, ry: float, rz: float, ux: float, uy: float, uz: float, safe: float, inv_safe2: float,
               abar: float, share: float, gamma: float) -> tuple[float, float, float, float, float, float, float]:
    """One spherical threat's row g·a ≥ b from the relative position r and velocity u (m, m/s), the safe
    distance D, 1/D², the braking ā and the share: (h, b, gx, gy, gz, centre distance², ‖g‖ bound)."""
    d2 = (rx * rx + ry * ry) + rz * rz
    rd = (rx * ux + ry * uy) + rz * uz                        # Δp·Δv = d ḋ
    dv2 = (ux * ux + uy * uy) + uz * uz
    L2 = nan_max(dv2 * d2 - rd * rd, 0.0)                     # ‖Δp × Δv‖²
    d2 = nan_max(d2, 1e-18)
    d = math.sqrt(d2)
    inv_d = 1.0 / d
    ddot = rd * inv_d
    c = L2 * inv_d * inv_d * inv_d                            # L²/d³: the line of sight turning
    q_ang = nan_max(inv_safe2 - inv_d * inv_d, 0.0)
    two_abar = 2.0 * abar
    x = d - safe
    s = math.sqrt(nan_max(two_abar * x + L2 * q_ang, two_abar * X_FLOOR))
    h = s + ddot
    b = share * (-gamma * h - (abar * ddot + c * ddot) / s - c)
    beta = q_ang * (1.0 if x > 0.0 else 0.0) * (1.0 / (inv_d * inv_d)) / s
    alpha = inv_d - beta * ddot * inv_d
    bl = beta * inv_d
    norm = math.sqrt(bl * bl * L2 + 1.0) + abs(beta) * 1e-7 * math.sqrt(dv2)
    return h, b, alpha * rx + beta * ux, alpha * ry + beta * uy, alpha * rz + beta * uz, d2, norm


@compiled(inline="always")
def wall_geometry(vx: float, vy: float, vz: float, ox: float, oy: float, oz: float, tx: float, ty: float,
                  tz: float, kx: float, ky: float, kz: float, e: float, radius: float
                  ) -> tuple[float, float, float, float, float, float]:
    """The corridor wall seen from velocity v, offset o = q − p, tangent t, curvature vector k and deviation e:
    (d = R − e, ḋ = −ė, drift c, the normal −ê)."""
    inv_e = 1.0 / e if e > 1e-9 else 1e9
    edot = (vx * ox + vy * oy + vz * oz) * inv_e
    vt = vx * tx + vy * ty + vz * tz
    ko = kx * ox + ky * oy + kz * oz
    along = (tx * ox + ty * oy + tz * oz) * inv_e
    sdot = 0.0 if abs(along) > 1e-6 else vt / (1.0 - ko)     # 0 where the closest point is a sharp corner
    vrel2 = vx * vx + vy * vy + vz * vz - 2.0 * sdot * vt + sdot * sdot
    c = -(vrel2 - edot * edot) / nan_max(e, 0.5 * radius) + sdot * sdot * ko * inv_e
    return radius - e, -edot, c, -ox * inv_e, -oy * inv_e, -oz * inv_e


@compiled(inline="always")
def line_row(d: float, ddot: float, c: float, safe: float, abar: float, gamma: float) -> tuple[float, float]:
    """A one-dimensional row (ground, wall: d̈ = n·a + c) from its distance d, range rate ḋ and drift c: (h, b)."""
    two_abar = 2.0 * abar
    s = math.sqrt(nan_max(two_abar * (d - safe), two_abar * X_FLOOR))
    h = s + ddot
    return h, -gamma * h - abar * ddot / s - c


@compiled(inline="always")
def can_bind(b: float, norm: float, a_max: float) -> bool:
    """Whether a row g·a ≥ b with ‖g‖ ≤ norm can be violated somewhere in the ball ‖a‖ ≤ a_max."""
    return b > -(1.0 + CULL_MARGIN) * a_max * norm


@compiled(inline="always")
def _put(e: int, kind: int, index: int, h: float, b: float, gx: float, gy: float, gz: float, G: np.ndarray,
         B: np.ndarray, H: np.ndarray, kinds: np.ndarray, idx: np.ndarray, count: np.ndarray) -> None:
    """Appends one row to eVTOL e's rows."""
    k = count[e]
    G[e, k, 0], G[e, k, 1], G[e, k, 2] = gx, gy, gz
    B[e, k], H[e, k], kinds[e, k], idx[e, k] = b, h, kind, index
    count[e] = k + 1


@compiled(nogil=True)
def barrier_rows(accel: np.ndarray, q: np.ndarray, v: np.ndarray, centres: np.ndarray, active: np.ndarray,
                 obstacle_safe: np.ndarray, obstacle_reach2: np.ndarray, offset: np.ndarray, tangent: np.ndarray,
                 curvature: np.ndarray, deviation: np.ndarray, pair_i: np.ndarray, pair_j: np.ndarray,
                 k: np.ndarray, cull: bool, G: np.ndarray, B: np.ndarray, H: np.ndarray, kinds: np.ndarray,
                 idx: np.ndarray, count: np.ndarray, holds: np.ndarray, near: np.ndarray) -> int:
    """Every eVTOL's rows at the (already predicted) state q, v (M,3), obstacle `centres` moving at
    `centres[:, 3:]` (O,6), present where `active` (O,), closest points (offset, tangent, curvature (M,3),
    deviation (M,)), neighbour pairs (pair_i < pair_j, lexicographic) and the constants
    k = [D_pair, D_ground/wall, ā, γ, a_max, floor_z, R, near-ground h, near-obstacle h, near-obstacle count].

    Writes, per eVTOL e, count[e] rows [obstacles | neighbours | ground | wall] in index order (culled where they
    cannot bind, when `cull`) into G (M,K,3), B, H (h), kinds, idx (obstacle or neighbour index, −1), holds[e]
    (the command accel[e] holds every row and the ball) and near[e] (ground h or two obstacle h below their
    thresholds: the escape check's candidates); pads every eVTOL's rows with void rows up to the returned K."""
    pair_safe, pad, abar, gamma, a_max = k[0], k[1], k[2], k[3], k[4]
    floor_z, radius, near_ground, near_obstacle, near_count = k[5], k[6], k[7], k[8], k[9]
    M, O = q.shape[0], centres.shape[0]
    inv_pair2 = 1.0 / (pair_safe * pair_safe)
    for e in range(M):
        count[e] = 0
        close = 0
        for o in range(O):
            if not active[o]:
                continue
            safe = obstacle_safe[o]
            h, b, gx, gy, gz, d2, norm = sphere_row(
                q[e, 0] - centres[o, 0], q[e, 1] - centres[o, 1], q[e, 2] - centres[o, 2], v[e, 0] - centres[o, 3],
                v[e, 1] - centres[o, 4], v[e, 2] - centres[o, 5], safe, 1.0 / (safe * safe), abar, 1.0, gamma)
            if d2 > obstacle_reach2[o]:
                continue                                     # beyond the sensing range: void
            if h < near_obstacle:
                close += 1
            if not cull or can_bind(b, norm, a_max):
                _put(e, OBSTACLE, o, h, b, gx, gy, gz, G, B, H, kinds, idx, count)
        near[e] = close >= near_count
    for p in range(pair_i.shape[0]):                         # each unordered pair once: g_ji = −g_ij exactly
        i, j = pair_i[p], pair_j[p]
        h, b, gx, gy, gz, d2, norm = sphere_row(
            q[i, 0] - q[j, 0], q[i, 1] - q[j, 1], q[i, 2] - q[j, 2], v[i, 0] - v[j, 0], v[i, 1] - v[j, 1],
            v[i, 2] - v[j, 2], pair_safe, inv_pair2, 2.0 * abar, 0.5, gamma)
        if not cull or can_bind(b, norm, a_max):
            _put(i, NEIGHBOUR, j, h, b, gx, gy, gz, G, B, H, kinds, idx, count)
            _put(j, NEIGHBOUR, i, h, b, -gx, -gy, -gz, G, B, H, kinds, idx, count)
    K = 0
    lim = a_max * a_max * (1.0 + 1e-12)
    for e in range(M):
        h, b = line_row(q[e, 2] - floor_z, v[e, 2], 0.0, pad, abar, gamma)
        near[e] = near[e] or h < near_ground
        if not cull or can_bind(b, 1.0, a_max):
            _put(e, GROUND, -1, h, b, 0.0, 0.0, 1.0, G, B, H, kinds, idx, count)
        d, ddot, c, nx, ny, nz = wall_geometry(
            v[e, 0], v[e, 1], v[e, 2], offset[e, 0], offset[e, 1], offset[e, 2], tangent[e, 0], tangent[e, 1],
            tangent[e, 2], curvature[e, 0], curvature[e, 1], curvature[e, 2], deviation[e], radius)
        h, b = line_row(d, ddot, c, pad, abar, gamma)
        if not cull or can_bind(b, math.sqrt((nx * nx + ny * ny) + nz * nz), a_max):
            _put(e, WALL, -1, h, b, nx, ny, nz, G, B, H, kinds, idx, count)
        ax, ay, az = accel[e, 0], accel[e, 1], accel[e, 2]
        ok = (ax * ax + ay * ay) + az * az <= lim
        for r in range(count[e]):
            if ok and (G[e, r, 0] * ax + G[e, r, 1] * ay) + G[e, r, 2] * az < B[e, r]:
                ok = False
        holds[e] = ok
        K = max(K, count[e])
    for e in range(M):
        for r in range(count[e], K):
            G[e, r, 0], G[e, r, 1], G[e, r, 2] = 0.0, 0.0, 0.0
            B[e, r], H[e, r], kinds[e, r], idx[e, r] = -VOID_BOUND, np.inf, -1, -1
    return K


@compiled(nogil=True)
def spreads(v: np.ndarray, measured: np.ndarray, tau: float) -> tuple[float, float]:
    """(‖ptp(v + τ a)‖, ‖ptp(v τ + ½ τ² a)‖): the spreads over the eVTOLs (M,3) of the predicted velocities and of
    the prediction's displacements, per axis then the norm (the fleet's bound V and the largest change of a pair's
    distance by the prediction; a = `measured`, empty for none)."""
    lo_v, hi_v, lo_s, hi_s = np.full(3, np.inf), np.full(3, -np.inf), np.full(3, np.inf), np.full(3, -np.inf)
    half = 0.5 * tau * tau
    for i in range(v.shape[0]):
        for k in range(3):
            a = measured[i, k] if measured.shape[0] else 0.0
            vp, sh = v[i, k] + tau * a, v[i, k] * tau + half * a
            lo_v[k], hi_v[k] = min(lo_v[k], vp), max(hi_v[k], vp)
            lo_s[k], hi_s[k] = min(lo_s[k], sh), max(hi_s[k], sh)
    dv, ds = hi_v - lo_v, hi_s - lo_s
    return (math.sqrt((dv[0] * dv[0] + dv[1] * dv[1]) + dv[2] * dv[2]),
            math.sqrt((ds[0] * ds[0] + ds[1] * ds[1]) + ds[2] * ds[2]))
