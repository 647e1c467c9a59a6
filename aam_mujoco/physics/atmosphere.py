"""Dryden turbulence per MIL-F-8785C / MIL-HDBK-1797 (JSBSim's ``ttMilspec``), advanced every physics step.

One set of u, v, w shaping filters per eVTOL, in whitened coordinates (unit stationary variance whatever the
altitude and airspeed), discretised exactly for the physics step (`first_order`, `second_order`: closed forms
of the matrix exponential and of the stationary noise covariance). Intensities and scale lengths
(`dryden_scales`): the low-altitude model below 1000 ft, the medium/high-altitude model (MIL-F-8785C Figure 7,
JSBSim's POE table) above 2000 ft, linear in altitude between. Frozen-field transport: the filters' time scale is
L / V with V the airspeed. The standard's formulas, the frame and the checks: docs/energy.md.
"""

from __future__ import annotations

import math

import numpy as np

from aam_mujoco.scenario.errors import TURBULENCE_LEVELS_KT
from aam_mujoco.util.jit import compiled

__all__ = ["FT", "KT", "LEVEL_WIND_20FT_KT", "LEVEL_ROWS", "POE_ALTITUDES_FT", "POE_TABLE_FTS", "MIN_AIRSPEED",
           "Dryden", "dryden_scales", "first_order", "second_order", "high_altitude_row"]

FT = 0.3048
"""Metres per foot."""
KT = 1852.0 / 3600.0
"""Metres per second per knot."""
MIN_AIRSPEED = 1.0
"""m/s: the transport speed below which the frozen field is advected at this speed (hover: no standstill)."""
LEVEL_WIND_20FT_KT = TURBULENCE_LEVELS_KT
"""MIL-F-8785C / MIL-HDBK-1797: the wind speed at 20 ft of each turbulence level, kt (the scenario's table)."""
LEVEL_ROWS = {"light": 2, "moderate": 3, "severe": 5}
"""Their rows of POE_TABLE_FTS: probability of exceedance 1e-2, 1e-3 and 1e-5."""
POE_ALTITUDES_FT = np.array([500.0, 1750.0, 3750.0, 7500.0, 15000.0, 25000.0, 35000.0, 45000.0, 55000.0, 65000.0,
                             75000.0, 80000.0])
POE_TABLE_FTS = np.array([
    [3.2, 2.2, 1.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],           # 1e-1
    [4.2, 3.6, 3.3, 1.6, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],           # 2e-2
    [6.6, 6.9, 7.4, 6.7, 4.6, 2.7, 0.4, 0.0, 0.0, 0.0, 0.0, 0.0],           # 1e-2 light
    [8.6, 9.6, 10.6, 10.1, 8.0, 6.6, 5.0, 4.2, 2.7, 0.0, 0.0, 0.0],         # 1e-3 moderate
    [11.8, 13.0, 16.0, 15.1, 11.6, 9.7, 8.1, 8.2, 7.9, 4.9, 3.2, 2.1],      # 1e-4
    [15.6, 17.6, 23.0, 23.6, 22.1, 20.0, 16.0, 15.1, 12.1, 7.9, 6.2, 5.1],  # 1e-5 severe
    [18.7, 21.5, 28.4, 30.2, 30.7, 31.0, 25.2, 23.1, 17.5, 10.7, 8.4, 7.2],  # 1e-6
])
"""MIL-F-8785C Figure 7: the medium/high-altitude intensity sigma (ft/s) against altitude, per exceedance row."""


def high_altitude_row(w20_mps: float) -> np.ndarray:
    """(12,) the high-altitude intensities (ft/s) for a 20 ft wind: a level's row, linear in W20 between levels
    (from zero at calm, held beyond severe)."""
    knots = [0.0, *LEVEL_WIND_20FT_KT.values()]
    rows = [np.zeros(POE_ALTITUDES_FT.size)] + [POE_TABLE_FTS[r] for r in LEVEL_ROWS.values()]
    w = min(w20_mps / KT, knots[-1])
    k = max(i for i in range(len(knots) - 1) if knots[i] <= w) if w < knots[-1] else len(knots) - 2
    f = (w - knots[k]) / (knots[k + 1] - knots[k])
    return np.ascontiguousarray((1.0 - f) * rows[k] + f * rows[k + 1])


@compiled(inline="always")
def _table(h_ft: float, alts: np.ndarray, row: np.ndarray) -> float:
    """The high-altitude intensity (m/s) at h_ft, linear between the table's altitudes, held beyond its ends."""
    a = min(max(h_ft, alts[0]), alts[-1])
    j = 0
    while j < alts.shape[0] - 2 and alts[j + 1] < a:
        j += 1
    return (row[j] + (row[j + 1] - row[j]) * (a - alts[j]) / (alts[j + 1] - alts[j])) * FT


@compiled(inline="always")
def _scales(h_m: float, w20_mps: float, alts: np.ndarray, row: np.ndarray) -> tuple[float, float, float, float,
                                                                                 float, float]:
    """(sigma_u, sigma_v, sigma_w in m/s; L_u, L_v, L_w in m) at altitude h_m (clamped to >= 10 ft)."""
    h = max(h_m / FT, 10.0)
    lo = min(h, 1000.0)
    s_w = 0.1 * w20_mps                          # the low-altitude model (MIL-F-8785C), at min(h, 1000 ft)
    k = 0.177 + 0.000823 * lo
    s_u = s_w / k ** 0.4
    L_u = lo / k ** 1.2 * FT
    L_w = lo * FT
    if h <= 1000.0:
        return s_u, s_u, s_w, L_u, L_u, L_w
    s_hi = _table(max(h, 2000.0), alts, row)     # the medium/high-altitude model, at max(h, 2000 ft)
    L_hi = 1750.0 * FT
    if h >= 2000.0:
        return s_hi, s_hi, s_hi, L_hi, L_hi, L_hi
    f = (h - 1000.0) / 1000.0                    # linear between 1000 ft and 2000 ft, as the standard does
    su, sw, lu, lw = s_u + f * (s_hi - s_u), s_w + f * (s_hi - s_w), L_u + f * (L_hi - L_u), L_w + f * (L_hi - L_w)
    return su, su, sw, lu, lu, lw


@compiled(nogil=True)
def _scales_py(h_m: float, w20_mps: float, alts: np.ndarray, row: np.ndarray) -> tuple[float, float, float, float,
                                                                                     float, float]:
    return _scales(h_m, w20_mps, alts, row)


def dryden_scales(h_m: float, w20_mps: float, row: np.ndarray | None = None) -> tuple[float, ...]:
    """(sigma_u, sigma_v, sigma_w, L_u, L_v, L_w) in m/s and m at altitude `h_m` for a 20 ft wind `w20_mps`;
    `row`: the high-altitude intensities (default `high_altitude_row(w20_mps)`)."""
    r = high_altitude_row(w20_mps) if row is None else np.ascontiguousarray(row, dtype=float)
    return tuple(float(x) for x in _scales_py(float(h_m), float(w20_mps), POE_ALTITUDES_FT, r))


@compiled(inline="always")
def _first(r: float) -> tuple[float, float]:
    """(a, b): z' = a z + b n is the exact step of the unit-variance first-order filter, r = V dt / L."""
    a = math.exp(-r)
    return a, math.sqrt(-math.expm1(-2.0 * r))


@compiled(inline="always")
def _second(r: float) -> tuple[float, float, float, float, float, float, float]:
    """Phi (4) and the Cholesky factor (l11, l21, l22) of the noise of the whitened (1 + sqrt3 s)/(1 + s)^2 filter."""
    e = math.exp(-r)
    e2 = e * e
    p11, p12, p21, p22 = e * (1.0 + r), e * r, -e * r, e * (1.0 - r)
    q11 = -math.expm1(-2.0 * r) - e2 * (2.0 * r + 2.0 * r * r)
    q21 = 2.0 * r * r * e2
    q22 = -math.expm1(-2.0 * r) + e2 * (2.0 * r - 2.0 * r * r)
    l11 = math.sqrt(max(q11, 0.0))
    l21 = q21 / l11 if l11 > 0.0 else 0.0
    l22 = math.sqrt(max(q22 - l21 * l21, 0.0))
    return p11, p12, p21, p22, l11, l21, l22


@compiled(nogil=True)
def _first_py(r: float) -> tuple[float, float]:
    return _first(r)


@compiled(nogil=True)
def _second_py(r: float) -> tuple[float, float, float, float, float, float, float]:
    return _second(r)


def first_order(r: float) -> tuple[float, float]:
    """(a, b) of the exact step of the whitened u filter, r = V dt / L_u."""
    return _first_py(float(r))


def second_order(r: float) -> tuple[np.ndarray, np.ndarray]:
    """(Phi (2,2), lower Cholesky factor of the step noise (2,2)) of the whitened v / w filter, r = V dt / L."""
    p11, p12, p21, p22, l11, l21, l22 = _second_py(float(r))
    return np.array([[p11, p12], [p21, p22]]), np.array([[l11, 0.0], [l21, l22]])


@compiled(nogil=True)
def dryden_step(pos: np.ndarray, vel: np.ndarray, wind: np.ndarray, w20: float, alts: np.ndarray, row: np.ndarray,
                dt: float, z: np.ndarray, noise: np.ndarray, air: np.ndarray) -> None:
    """One physics step of every eVTOL's filters: z (M,5) whitened states [u, v1, v2, w1, w2], noise (M,5) standard
    normals; writes air = wind + turbulence (M,3), world frame (u along the horizontal airspeed, v to its left)."""
    for i in range(pos.shape[0]):
        ax = vel[i, 0] - wind[i, 0]
        ay = vel[i, 1] - wind[i, 1]
        az = vel[i, 2] - wind[i, 2]
        V = max(math.sqrt(ax * ax + ay * ay + az * az), 1.0)
        s_u, s_v, s_w, L_u, L_v, L_w = _scales(pos[i, 2], w20, alts, row)
        a, b = _first(V * dt / L_u)
        z[i, 0] = a * z[i, 0] + b * noise[i, 0]
        for k, L in ((1, L_v), (3, L_w)):
            p11, p12, p21, p22, l11, l21, l22 = _second(V * dt / L)
            z1, z2 = z[i, k], z[i, k + 1]
            z[i, k] = p11 * z1 + p12 * z2 + l11 * noise[i, k]
            z[i, k + 1] = p21 * z1 + p22 * z2 + l21 * noise[i, k] + l22 * noise[i, k + 1]
        u = s_u * z[i, 0]
        v = s_v * (0.5 * z[i, 1] + 0.8660254037844386 * z[i, 2])
        w = s_w * (0.5 * z[i, 3] + 0.8660254037844386 * z[i, 4])
        h = math.sqrt(ax * ax + ay * ay)
        cx, cy = (ax / h, ay / h) if h > 0.1 else (1.0, 0.0)
        air[i, 0] = wind[i, 0] + u * cx - v * cy
        air[i, 1] = wind[i, 1] + u * cy + v * cx
        air[i, 2] = wind[i, 2] + w


class Dryden:
    """The Dryden turbulence of M eVTOLs: whitened filter states, a seeded generator's normals drawn in blocks."""

    BLOCK = 2000
    """Physics steps of normals drawn at once (the stream is the same whatever the block)."""

    def __init__(self, count: int, timestep: float, w20_mps: float, rng: np.random.Generator) -> None:
        self.count, self.dt, self.w20 = int(count), float(timestep), float(w20_mps)
        self.row = high_altitude_row(self.w20)
        self.rng = rng
        self.state = np.zeros((self.count, 5))
        self._noise = np.zeros((0, self.count, 5))
        self._next = 0
        self.warm()

    def warm(self) -> None:
        """Start every filter from its stationary distribution (unit normals: the whitened coordinates)."""
        self.state[:] = self.rng.standard_normal(self.state.shape)

    def step(self, pos: np.ndarray, vel: np.ndarray, wind: np.ndarray, air: np.ndarray) -> None:
        """Advance one physics step and write wind + turbulence into air (M,3)."""
        if self._next >= self._noise.shape[0]:
            self._noise = self.rng.standard_normal((self.BLOCK, self.count, 5))
            self._next = 0
        dryden_step(pos, vel, wind, self.w20, POE_ALTITUDES_FT, self.row, self.dt, self.state,
                    self._noise[self._next], air)
        self._next += 1
