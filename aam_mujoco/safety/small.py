"""The safety filter's quick verdict for small fleets, in Python floats (numpy only at the boundary).

At M = 3 the filter's numpy work is a fixed cost of about a hundred calls on arrays of a dozen numbers, and on most
guidance steps it changes nothing: the command holds every obstacle, neighbour, ground and wall row at the predicted
state and its bound. :class:`SmallFleet` decides exactly that (``verdict``), and which eVTOLs are near enough the
ground or two obstacles for the escape check, with the same operations in the same order as
:func:`aam_mujoco.safety.filter.predict`, ``SafetyFilter.rows``, ``_finish``, ``_one_dimensional_rows``,
``_ground_and_wall`` and ``apply`` (so the same bits: the filter then returns the command unchanged, checking those
eVTOLs for an escape); when it does not pass, the filter takes its numpy path.
"""

from __future__ import annotations

import math

import numpy as np

from aam_mujoco.safety.rows import X_FLOOR, Closest

__all__ = ["SmallFleet", "one_dimensional_floats"]


def one_dimensional_floats(z: float, v: list[float], o: list[float], t: list[float], k: list[float], e: float,
                           floor_z: float, radius: float) -> tuple[float, float, float, float, float, float, float,
                                                                   float]:
    """One eVTOL's ground and wall rows (see safety's module docstring) from its height z, velocity v, offset o,
    tangent t, curvature vector k and deviation e: (d_ground, ḋ_ground, n_wall x, y, z, d_wall, ḋ_wall, c_wall)."""
    vx, vy, vz = v
    ox, oy, oz = o
    tx, ty, tz = t
    inv_e = 1.0 / e if e > 1e-9 else 1e9
    edot = (vx * ox + vy * oy + vz * oz) * inv_e
    vt = vx * tx + vy * ty + vz * tz
    ko = k[0] * ox + k[1] * oy + k[2] * oz
    along = (tx * ox + ty * oy + tz * oz) * inv_e
    corner = along > 1e-6 or along < -1e-6                    # the closest point is a sharp corner
    sdot = 0.0 if corner else vt / (1.0 - ko)
    vrel2 = vx * vx + vy * vy + vz * vz - 2.0 * sdot * vt + sdot * sdot
    half = 0.5 * radius
    c_wall = -(vrel2 - edot * edot) / (half if half > e else e) + sdot * sdot * ko * inv_e
    return z - floor_z, vz, -ox * inv_e, -oy * inv_e, -oz * inv_e, radius - e, -edot, c_wall


def _predicted(q: np.ndarray, v: np.ndarray, accel: np.ndarray | None, centres: np.ndarray,
               velocities: np.ndarray | None, closest: Closest, tau: float) -> tuple[list, list, list, list, list,
                                                                                     list]:
    """(positions, velocities, obstacle centres, offsets, deviations) τ ahead as lists, as safety.predict, and the
    (unchanged) tangents."""
    qs, vs, offs, cs, ts = q.tolist(), v.tolist(), closest.offset.tolist(), centres.tolist(), closest.tangent.tolist()
    if accel is None:
        return qs, vs, cs, offs, closest.deviation.tolist(), ts
    half = 0.5 * tau * tau
    qn, vn, on, en = [], [], [], []
    for (qx, qy, qz), (vx, vy, vz), (ax, ay, az), (ox, oy, oz), (tx, ty, tz) in zip(
            qs, vs, accel.tolist(), offs, ts, strict=True):
        sx, sy, sz = vx * tau + half * ax, vy * tau + half * ay, vz * tau + half * az
        qn.append((qx + sx, qy + sy, qz + sz))
        vn.append((vx + tau * ax, vy + tau * ay, vz + tau * az))
        dot = sx * tx + sy * ty + sz * tz
        ox, oy, oz = ox + sx - dot * tx, oy + sy - dot * ty, oz + sz - dot * tz
        on.append((ox, oy, oz))
        en.append(math.sqrt(ox * ox + oy * oy + oz * oz))
    if velocities is not None:
        cs = [(cx + tau * wx, cy + tau * wy, cz + tau * wz) for (cx, cy, cz), (wx, wy, wz) in zip(
            cs, velocities.tolist(), strict=True)]
    return qn, vn, cs, on, en, ts


def _spheres_hold(a: list[float], q: list[float], v: list[float], threats: list, gamma: float,
                  near: float = -math.inf) -> int | None:
    """None if the command a of the eVTOL at q moving at v fails the spherical row of a threat (centre, velocity,
    column constants (D, 1/D², ā, 2ā, share, reach², the floor 2ā X_FLOOR of W), and the command of the other
    eVTOL of a pair or None), else how many threats have h below `near`: the operations of SafetyFilter.rows,
    _finish and apply, in order. A pair's row seen from the other eVTOL has the same scalars and the opposite g
    (to the bit: every term changes sign), so it is checked here as -g·a_other ≥ b."""
    ax, ay, az = a
    qx, qy, qz = q
    vx, vy, vz = v
    close = 0
    for (cx, cy, cz), (wx, wy, wz), (safe, inv_safe2, abar, two_abar, share, reach2, w_floor), other in threats:
        rx, ry, rz = qx - cx, qy - cy, qz - cz
        ux, uy, uz = vx - wx, vy - wy, vz - wz
        d2 = rx * rx + ry * ry + rz * rz
        rd = rx * ux + ry * uy + rz * uz
        L2 = (ux * ux + uy * uy + uz * uz) * d2 - rd * rd
        if L2 < 0.0:
            L2 = 0.0
        if d2 < 1e-18:
            d2 = 1e-18
        if d2 > reach2:
            continue                                                  # void: never binds
        d = math.sqrt(d2)
        inv_d = 1.0 / d
        ddot = rd * inv_d
        c = L2 * inv_d * inv_d * inv_d
        q_ang = inv_safe2 - inv_d * inv_d
        if q_ang < 0.0:                                               # (max() costs more than the test)
            q_ang = 0.0
        x = d - safe
        W = two_abar * x + L2 * q_ang
        if W < w_floor:
            W = w_floor
        s = math.sqrt(W)
        h = s + ddot
        if h < near:
            close += 1
        b = share * (-gamma * h - (abar * ddot + c * ddot) / s - c)
        beta = q_ang * (x > 0.0) * (1.0 / (inv_d * inv_d)) / s
        alpha = inv_d - beta * ddot * inv_d
        gx, gy, gz = alpha * rx + beta * ux, alpha * ry + beta * uy, alpha * rz + beta * uz
        if gx * ax + gy * ay + gz * az < b:
            return None
        if other is not None and -(gx * other[0] + gy * other[1] + gz * other[2]) < b:
            return None
    return close


class SmallFleet:
    """The quick verdict of one small fleet's filter: the per-column constants of SafetyFilter (O obstacle
    columns, then M neighbour columns, then ground and wall), its bound, γ, predictor horizon and geometry."""

    def __init__(self, *, safe: np.ndarray, inv_safe2: np.ndarray, abar: np.ndarray, reach2: np.ndarray,
                 share: np.ndarray, a_max: float, gamma: float, lag_s: float, floor_z: float, radius: float,
                 near_ground_h: float, near_obstacle_h: float, near_obstacle_count: int) -> None:
        """Column constants (O + M + 2: D, 1/D² and reach² of the O + M sphere columns, ā and share of all), a_max,
        γ, τ, the floor, the corridor radius and the escape check's thresholds: ground h, obstacle h and how many
        obstacles below it."""
        S = inv_safe2.size
        two_abar = 2.0 * abar
        self.columns = [tuple(float(x) for x in col) for col in zip(
            safe[:S], inv_safe2, abar[:S], two_abar[:S], share[:S], reach2[:S], two_abar[:S] * X_FLOOR, strict=True)]
        self.ground = (float(safe[S]), float(abar[S]), float(two_abar[S]))
        self.wall = (float(safe[S + 1]), float(abar[S + 1]), float(two_abar[S + 1]))
        self.a_max, self.gamma, self.lag_s = a_max, gamma, lag_s
        self.floor_z, self.radius, self.near_ground_h = floor_z, radius, near_ground_h
        self.near_obstacle_h, self.near_obstacle_count = near_obstacle_h, near_obstacle_count

    def _ground_and_wall_hold(self, accel: list, zs: list, vs: list, offs: list, ts: list, ks: list,
                              es: list) -> list[bool] | None:
        """None if a command fails its ground or wall row or its bound, else whether each eVTOL's ground barrier h is
        below the check's threshold (the rows as SafetyFilter._ground_and_wall: share 1, no drift term c ḋ)."""
        lim = self.a_max * self.a_max * (1.0 + 1e-12)
        gamma, floor_z, radius, near = self.gamma, self.floor_z, self.radius, self.near_ground_h
        (g_safe, g_abar, g_two), (w_safe, w_abar, w_two) = self.ground, self.wall
        g_floor, w_floor = g_two * X_FLOOR, w_two * X_FLOOR
        low = []
        for a, z, vi, o, t, k, e in zip(accel, zs, vs, offs, ts, ks, es, strict=True):
            dg, ddg, nx, ny, nz, dw, ddw, cw = one_dimensional_floats(z, vi, o, t, k, e, floor_z, radius)
            W = g_two * (dg - g_safe)
            s = math.sqrt(g_floor if g_floor > W else W)
            h = s + ddg
            if a[2] < -gamma * h - (g_abar * ddg) / s:                    # the ground row's drift c is 0
                return None
            W = w_two * (dw - w_safe)
            s = math.sqrt(w_floor if w_floor > W else W)
            if nx * a[0] + ny * a[1] + nz * a[2] < -gamma * (s + ddw) - (w_abar * ddw) / s - cw \
                    or a[0] * a[0] + a[1] * a[1] + a[2] * a[2] > lim:
                return None
            low.append(h < near)
        return low

    def verdict(self, accel: np.ndarray, q: np.ndarray, v: np.ndarray, centres: np.ndarray,
                velocities: np.ndarray | None, active: np.ndarray | None, closest: Closest,
                measured: np.ndarray | None) -> list[int] | None:
        """None when SafetyFilter.__call__ (same arguments) needs its rows; else the command holds every row at the
        predicted state, is returned unchanged, and the list holds the eVTOLs the escape check must see (ground or
        obstacle barriers h below their thresholds; usually none)."""
        tau = self.lag_s if measured is not None and self.lag_s > 0.0 else 0.0
        qs, vs, cs, offs, es, ts = _predicted(q, v, measured if tau > 0.0 else None, centres, velocities, closest,
                                              tau)
        cmd = accel.tolist()
        low = self._ground_and_wall_hold(cmd, [p[2] for p in qs], vs, offs, ts, closest.curvature.tolist(), es)
        if low is None:
            return None
        O = len(cs)
        ws = [(0.0, 0.0, 0.0)] * O if velocities is None else velocities.tolist()
        on = [True] * O if active is None else np.asarray(active, dtype=bool).tolist()
        threats = [(c, w, self.columns[o], None) for o, (c, w) in enumerate(zip(cs, ws, strict=True)) if on[o]]
        pairs = [(qs[j], vs[j], self.columns[O + j], cmd[j]) for j in range(len(qs))]
        near = []
        for i, (qi, vi, a) in enumerate(zip(qs, vs, cmd, strict=True)):
            close = _spheres_hold(a, qi, vi, threats, self.gamma, self.near_obstacle_h)
            if close is None or _spheres_hold(a, qi, vi, pairs[i + 1:], self.gamma) is None:   # each pair once
                return None
            if close >= self.near_obstacle_count or low[i]:
                near.append(i)
        return near
