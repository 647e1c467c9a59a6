"""Dryden turbulence per MIL-F-8785C / MIL-HDBK-1797 (JSBSim's ``ttMilspec``), advanced every physics step.

One set of u, v, w shaping filters per eVTOL, in whitened coordinates (unit stationary variance whatever the
altitude and airspeed), discretised exactly for the physics step (`first_order`, `second_order`: closed forms
of the matrix exponential and of the stationary noise covariance). Intensities and scale lengths
(`dryden_scales`): the low-altitude model below 1000 ft, the medium/high-altitude model (MIL-F-8785C Figure 7,
JSBSim's POE table) above 2000 ft, linear in altitude between. Frozen-field transport: the filters' time scale is
L / V with V the airspeed; the coefficients follow altitude and airspeed every `Dryden.REFRESH` physics steps.
The standard's formulas, the frame and the checks: docs/energy.md.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import partial

import numpy as np

from aam_mujoco.physics.kernels import _drag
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
def dryden_step(pos: np.ndarray, vel: np.ndarray, wind: np.ndarray, air: np.ndarray, xfrc: np.ndarray,
                zc: np.ndarray, noise: np.ndarray, table: np.ndarray, drag: float) -> bool:
    """One physics step of every eVTOL's filters; whether the block of normals is used up (draw the next one).

    zc (M,26): the whitened states [u, v1, v2, w1, w2], then the steps' 21 coefficients, recomputed from altitude
    and airspeed every table[2, 4] steps; noise (B,M,5) standard normals (float32); table (3,12): POE altitudes
    (ft), the high-altitude row (ft/s), [W20 m/s, dt s, the block row k, the refresh age, its period] (k and the
    age advanced here). Writes air = wind + turbulence (M,3), world frame (u along the horizontal airspeed, v to
    its left), and, when drag != 0, the drag of that air, drag |v - air| (v - air), into xfrc (M,3)."""
    ctl = table[2]
    k = int(ctl[2])
    refresh = ctl[3] == 0.0
    alts, row, w20, dt = table[0], table[1], ctl[0], ctl[1]
    z = zc[:, :5]
    coef = zc[:, 5:]
    for i in range(pos.shape[0]):
        if refresh:
            ax = vel[i, 0] - wind[i, 0]
            ay = vel[i, 1] - wind[i, 1]
            az = vel[i, 2] - wind[i, 2]
            V = max(math.sqrt(ax * ax + ay * ay + az * az), 1.0)
            s_u, s_v, s_w, L_u, L_v, L_w = _scales(pos[i, 2], w20, alts, row)
            coef[i, 0], coef[i, 1] = _first(V * dt / L_u)
            for o, L in ((2, L_v), (9, L_w)):
                p11, p12, p21, p22, l11, l21, l22 = _second(V * dt / L)
                coef[i, o], coef[i, o + 1], coef[i, o + 2], coef[i, o + 3] = p11, p12, p21, p22
                coef[i, o + 4], coef[i, o + 5], coef[i, o + 6] = l11, l21, l22
            coef[i, 16], coef[i, 17], coef[i, 18] = s_u, s_v, s_w
            h = math.sqrt(ax * ax + ay * ay)
            coef[i, 19], coef[i, 20] = (ax / h, ay / h) if h > 0.1 else (1.0, 0.0)
        c = coef[i]
        n = noise[k, i]
        z[i, 0] = c[0] * z[i, 0] + c[1] * n[0]
        for o, m in ((2, 1), (9, 3)):
            z1, z2 = z[i, m], z[i, m + 1]
            z[i, m] = c[o] * z1 + c[o + 1] * z2 + c[o + 4] * n[m]
            z[i, m + 1] = c[o + 2] * z1 + c[o + 3] * z2 + c[o + 5] * n[m] + c[o + 6] * n[m + 1]
        u = c[16] * z[i, 0]
        v = c[17] * (0.5 * z[i, 1] + 0.8660254037844386 * z[i, 2])
        w = c[18] * (0.5 * z[i, 3] + 0.8660254037844386 * z[i, 4])
        air[i, 0] = wind[i, 0] + (u * c[19] - v * c[20])
        air[i, 1] = wind[i, 1] + (u * c[20] + v * c[19])
        air[i, 2] = wind[i, 2] + w
        if drag != 0.0:
            xfrc[i, 0], xfrc[i, 1], xfrc[i, 2] = _drag(vel[i, 0], vel[i, 1], vel[i, 2], air[i, 0], air[i, 1],
                                                       air[i, 2], drag)
    ctl[3] = ctl[3] + 1.0 if ctl[3] + 1.0 < ctl[4] else 0.0
    if k + 1 < noise.shape[0]:
        ctl[2] = k + 1
        return False
    ctl[2] = 0.0
    return True


class Dryden:
    """The Dryden turbulence of M eVTOLs: whitened filter states, a seeded generator's normals drawn in blocks, the
    filters' coefficients refreshed from altitude and airspeed every `REFRESH` physics steps."""

    BLOCK = 2000
    """Physics steps of normals drawn at once (the stream is the same whatever the block); single precision (half
    the generator's time; 24 bits are far beyond what a turbulence sample needs)."""
    REFRESH = 10
    """Physics steps between two refreshes of the coefficients (0.05-0.1 s: the altitude and the airspeed change by
    under 1 m and 0.5 m/s; the step itself stays the exact one)."""

    def __init__(self, count: int, timestep: float, w20_mps: float, rng: np.random.Generator) -> None:
        self.count, self.dt, self.w20 = int(count), float(timestep), float(w20_mps)
        self.row = high_altitude_row(self.w20)
        self.rng = rng
        self._zc = np.zeros((self.count, 26))
        self.state, self.coef = self._zc[:, :5], self._zc[:, 5:]        # whitened states, step coefficients
        self._table = np.zeros((3, POE_ALTITUDES_FT.size))
        self._table[0], self._table[1] = POE_ALTITUDES_FT, self.row
        self._table[2, :5] = (self.w20, self.dt, 0.0, 0.0, self.REFRESH)  # block row, refresh age, its period
        self._none = np.zeros((self.count, 3))
        self.warm()
        self.noise = self.rng.standard_normal((self.BLOCK, self.count, 5), dtype=np.float32)

    def __getstate__(self) -> dict:
        """Pickling and deepcopy without the views of the packed array (rebuilt by __setstate__)."""
        return {k: v for k, v in self.__dict__.items() if k not in ("state", "coef")}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self.state, self.coef = self._zc[:, :5], self._zc[:, 5:]

    def bind(self, pos: np.ndarray, vel: np.ndarray, wind: np.ndarray, air: np.ndarray, drag: float,
             xfrc: np.ndarray) -> Callable[[], None]:
        """A call without arguments that does `step` on these arrays (bound once: the hot path's one dispatch)."""
        kernel = partial(dryden_step, pos, vel, wind, air, xfrc, self._zc, self.noise, self._table, drag)

        def step() -> None:
            if kernel():
                self.rng.standard_normal(dtype=np.float32, out=self.noise)
        return step

    def warm(self) -> None:
        """Start every filter from its stationary distribution (unit normals: the whitened coordinates)."""
        self.state[:] = self.rng.standard_normal(self.state.shape)
        self._table[2, 3] = 0.0

    def step(self, pos: np.ndarray, vel: np.ndarray, wind: np.ndarray, air: np.ndarray, drag: float = 0.0,
             xfrc: np.ndarray | None = None) -> None:
        """Advance one physics step: wind + turbulence into air (M,3) and, with `drag` != 0, its drag into xfrc."""
        if dryden_step(pos, vel, wind, air, self._none if xfrc is None else xfrc, self._zc, self.noise, self._table,
                       drag):
            self.rng.standard_normal(dtype=np.float32, out=self.noise)
