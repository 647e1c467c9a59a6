"""Safety filter (layer 0): the acceleration closest to the command that keeps every control barrier satisfied.

Per guidance step, :func:`aam_mujoco.safety.kernel.barrier_rows` (compiled) predicts the state ``lag_s`` ahead,
builds every eVTOL's obstacle, neighbour, ground and corridor-wall rows g·a ≥ b, culls those that cannot bind on the
ball ‖a‖ ≤ a_max and says whether the command holds them all; only the eVTOLs whose command does not hold go to the
exact QP (:func:`aam_mujoco.safety.qp.solve_qp`), its fallbacks (the QP without the wall row, then
:func:`aam_mujoco.safety.qp.least_violation`), and the eVTOLs the QP changed, or that are near the ground or two
obstacles, to the escape check (:mod:`aam_mujoco.safety.escape`). Neighbour pairs come from
:func:`aam_mujoco.guidance.geometry.neighbour_pairs` within :meth:`SafetyFilter.pair_radius` (the flight makes
that query once per guidance step and passes the pairs in; without them the filter makes it itself).

The barriers, their derivation, the predictor, the cull and the references: docs/safety.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from aam_mujoco.guidance.geometry import all_pairs, neighbour_pairs
from aam_mujoco.safety import kernel
from aam_mujoco.safety.escape import Threats, escape
from aam_mujoco.safety.kernel import CULL_MARGIN, VOID_BOUND, WALL
from aam_mujoco.safety.qp import least_violation, solve_qp
from aam_mujoco.util.checks import check_num

__all__ = ["SafetyConfig", "Closest", "Rows", "SafetyFilter", "solve_qp", "least_violation", "ROW_KINDS",
           "predict", "PredictedClosest", "FINITE_RADIUS_FROM", "NEAR_GROUND_H", "NEAR_OBSTACLE_H",
           "NEAR_OBSTACLE_COUNT"]

ROW_KINDS = ("obstacle", "evtol", "ground", "wall")   # Rows.kinds indexes this (−1: a void row)
NEAR_GROUND_H = 10.0  # m/s: an eVTOL whose ground barrier h is below this gets the escape check every step
NEAR_OBSTACLE_H = 5.0  # m/s: ... and one with NEAR_OBSTACLE_COUNT obstacle barriers h below this
FINITE_RADIUS_FROM = 64  # eVTOLs from which the pair radius is finite while the velocities differ (docs/safety.md)
NEAR_OBSTACLE_COUNT = 2  # (one sphere alone cannot trap a command that holds its row: braking away escapes it)


@dataclass(frozen=True)
class SafetyConfig:
    """The scenario's [safety] table: on/off, the margin (m), the two barrier rates, the obstacle sensing range (m,
    from an obstacle's surface; the twin's reports use it too) and the predictor horizon (s, the thrust loop's
    response time: see "Actuation lag" in docs/safety.md)."""

    enabled: bool = True
    margin_m: float = 5.0
    brake_fraction: float = 0.7       # ā = brake_fraction · a_max, the deceleration the barriers reserve
    gamma_per_s: float = 1.0          # γ of ḣ ≥ −γ h, 1/s
    sense_range_m: float = 400.0
    lag_s: float = 0.5                # predictor horizon τ: the rows are taken at the state τ ahead (0: now)
    escape_horizon_s: float = 8.0     # look-ahead of the escape check (safety_escape), s (0: no check)

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ValueError(f"enabled: must be true or false, got {self.enabled!r}")
        # bounds: a 1 km margin or a 50 km sensing range is no longer one corridor's; γ above 100/s is beyond the
        # 20 Hz guidance rate that samples the barrier
        object.__setattr__(self, "margin_m", check_num("margin_m", self.margin_m, ge=0.0, le=1000.0))
        object.__setattr__(self, "brake_fraction", check_num("brake_fraction", self.brake_fraction, gt=0.0, le=1.0))
        object.__setattr__(self, "gamma_per_s", check_num("gamma_per_s", self.gamma_per_s, gt=0.0, le=100.0))
        object.__setattr__(self, "sense_range_m", check_num("sense_range_m", self.sense_range_m, ge=0.0,
                                                            le=50_000.0))
        # beyond 5 s the straight-line prediction no longer describes a manoeuvring eVTOL
        object.__setattr__(self, "lag_s", check_num("lag_s", self.lag_s, ge=0.0, le=5.0))
        # beyond 30 s constant-acceleration manoeuvres leave any corridor's scale
        object.__setattr__(self, "escape_horizon_s", check_num("escape_horizon_s", self.escape_horizon_s,
                                                               ge=0.0, le=30.0))


class Closest(Protocol):
    """The corridor's closest centreline points of M eVTOLs (corridor.CorridorPoint has these)."""

    offset: np.ndarray      # (M,3) q − p
    tangent: np.ndarray     # (M,3)
    curvature: np.ndarray   # (M,3) curvature vector (0 on straight pieces)
    deviation: np.ndarray   # (M,) ‖offset‖


@dataclass(frozen=True)
class PredictedClosest:
    """Closest centreline points of the predicted positions, to first order (see docs/safety.md)."""

    offset: np.ndarray
    tangent: np.ndarray
    curvature: np.ndarray
    deviation: np.ndarray


@dataclass(frozen=True)
class Rows:
    """Barrier rows g·a ≥ b of M eVTOLs at the predicted state: each eVTOL's count[e] rows [obstacles | neighbours |
    ground | wall] in index order (those that cannot bind culled, unless asked not to), then void rows."""

    normals: np.ndarray   # (M,K,3) g (0 for a void row)
    bounds: np.ndarray    # (M,K) b (−VOID_BOUND for a void row)
    values: np.ndarray    # (M,K) h (+inf for a void row)
    kinds: np.ndarray     # (M,K) index into ROW_KINDS (−1: void)
    index: np.ndarray     # (M,K) the obstacle's or the neighbour's index (−1: ground, wall, void)
    count: np.ndarray     # (M,) rows of each eVTOL
    holds: np.ndarray     # (M,) bool: the command holds every row and ‖a‖ ≤ a_max
    near: np.ndarray      # (M,) bool: ground h or two obstacle h below the escape check's thresholds


def predict(q: np.ndarray, v: np.ndarray, accel: np.ndarray, centres: np.ndarray, velocities: np.ndarray | None,
            closest: Closest, tau: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, PredictedClosest]:
    """The state τ (s) ahead (:func:`aam_mujoco.safety.kernel.predict`): eVTOLs (M,3) at their measured
    acceleration `accel` (M,3), obstacles (O,3) at constant velocity, the closest points moved to first order."""
    q, v, accel = (np.ascontiguousarray(x, dtype=float) for x in (q, v, accel))
    centres = np.ascontiguousarray(centres, dtype=float).reshape(-1, 3)
    w = np.zeros_like(centres) if velocities is None else np.ascontiguousarray(velocities, dtype=float)
    out = [np.empty_like(q), np.empty_like(q), np.empty_like(centres), np.empty_like(q), np.empty(q.shape[0])]
    kernel.predict(q, v, accel, centres, w, np.ascontiguousarray(closest.offset, dtype=float),
                   np.ascontiguousarray(closest.tangent, dtype=float), float(tau), *out)
    return out[0], out[1], out[2], PredictedClosest(out[3], closest.tangent, closest.curvature, out[4])


def _f64(x: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=np.float64)


def _i64(x: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=np.int64)


class SafetyFilter:
    """Filters commanded accelerations (M,3) of M eVTOLs; keeps counts of its activity since the last reset."""

    def __init__(self, count: int, obstacle_radii: ArrayLike, *, a_max: float, config: SafetyConfig,
                 separation_m: float, body_radius_m: float, floor_z: float, corridor_radius: float) -> None:
        """Constants of one flight: M, the obstacle radii (O,), the bound, the [safety] table and the geometry."""
        r = np.asarray(obstacle_radii, dtype=float).reshape(-1)
        M, O = int(count), r.size
        self.count, self.a_max, self.config = M, float(a_max), config
        self.corridor_radius, self.floor_z = float(corridor_radius), float(floor_z)
        self.abar = config.brake_fraction * self.a_max
        pad = body_radius_m + config.margin_m
        self.pair_safe, self.pad = float(separation_m + config.margin_m), float(pad)
        self.obstacle_safe = r + pad
        self._reach2 = (r + config.sense_range_m) ** 2              # centre distance² of the sensing range
        self._k = np.array([self.pair_safe, pad, self.abar, config.gamma_per_s, self.a_max, self.floor_z,
                            self.corridor_radius, NEAR_GROUND_H, NEAR_OBSTACLE_H, NEAR_OBSTACLE_COUNT])
        K = O + M + 1
        self._G, self._B, self._H = np.zeros((M, K, 3)), np.zeros((M, K)), np.zeros((M, K))
        self._kinds, self._index = np.zeros((M, K), dtype=np.int64), np.zeros((M, K), dtype=np.int64)
        self._count = np.zeros(M, dtype=np.int64)
        self._holds, self._near = np.zeros(M, dtype=np.bool_), np.zeros(M, dtype=np.bool_)
        self._obstacles = np.zeros((O, 6))                          # predicted centres | velocities
        self._all_present = np.ones(O, dtype=np.bool_)
        self._qp, self._vp, self._off, self._dev = np.empty((M, 3)), np.empty((M, 3)), np.empty((M, 3)), np.empty(M)
        self._none = np.zeros((O, 3))
        self._every = all_pairs(M)
        self.reset_counts()

    def reset_counts(self) -> None:
        """Zeroes the activity counts."""
        self.calls = 0            # eVTOL-steps filtered
        self.active = 0           # eVTOL-steps whose command was changed
        self.fallbacks = 0        # eVTOL-steps whose rows conflicted
        self.correction_sum = 0.0  # Σ ‖a − a_cmd‖, m/s²
        self.escapes = 0          # eVTOL-steps whose command failed the escape check (counted in fallbacks too)
        self.pairs_examined = 0   # neighbour pairs whose rows were formed (the kernel's pair work, not timed)
        self.last_correction = np.zeros(self.count)
        self.last_fallback = np.zeros(self.count, dtype=bool)

    def _tau(self, measured: np.ndarray | None) -> float:
        return self.config.lag_s if measured is not None and self.config.lag_s > 0.0 else 0.0

    def pair_radius(self, v: np.ndarray, measured: np.ndarray | None = None) -> float:
        """Centre distance (m) of the positions now within which the neighbour rows at the predicted state are
        formed (docs/safety.md, "Neighbour pairs"). Exact (every row that can bind) when every predicted velocity
        is the same; else infinite below FINITE_RADIUS_FROM eVTOLs, and from it the radius beyond which no row can
        bind through the pair's closing (for relative speeds up to the fleet's bound V), no pair can close to D
        within the escape horizon at V, and h > 0 with margin (a far row's miss-distance term is left out)."""
        tau, v = self._tau(measured), np.asarray(v, dtype=float)
        if self.count < 2:
            return math.inf
        if self.count >= FINITE_RADIUS_FROM:                            # a fleet: both spreads in one pass
            speed, shift = kernel.spreads(_f64(v), np.zeros((0, 3)) if tau == 0.0 else _f64(measured), tau)
        else:
            vp = v if tau == 0.0 else v + tau * measured
            speed = float(np.linalg.norm(np.ptp(vp, axis=0)))          # V >= every pair's relative speed
            if speed > 0.0:
                return math.inf                                         # a small fleet: every pair, exact
            shift = 0.0 if tau == 0.0 else float(np.linalg.norm(np.ptp(
                v * tau + (0.5 * tau * tau) * np.asarray(measured, dtype=float), axis=0)))
        reach = self._radial_reach(speed)
        if speed > 0.0:
            reach = max(reach, self.pair_safe + speed * max(self.config.escape_horizon_s, self.config.lag_s))
        return reach + shift if tau > 0.0 else reach                    # + the pairs' largest change of distance

    def _radial_reach(self, speed: float) -> float:
        """The distance d beyond which a pair row (share ½, braking 2ā) with no tangential motion and |ḋ| ≤ V =
        `speed` has b ≤ −(1 + CULL_MARGIN) a_max (it cannot bind on the ball): γ s − V (2ā + V²/D)/s ≥ γ V + A at
        s = sqrt(4ā (d − D)), A = (1 + CULL_MARGIN) a_max / ½."""
        share, abar2, gamma, D = 0.5, 2.0 * self.abar, self.config.gamma_per_s, self.pair_safe
        A = (1.0 + CULL_MARGIN) * self.a_max / share
        if speed == 0.0:
            return D + (A / gamma) ** 2 / (2.0 * abar2)
        lin = gamma * speed + A
        x = (lin + math.sqrt(lin * lin + 4.0 * gamma * speed * (abar2 + speed * speed / D))) / (2.0 * gamma)
        return D + (x * (1.0 + 1e-6)) ** 2 / (2.0 * abar2)

    def _rows(self, accel: np.ndarray, q: np.ndarray, v: np.ndarray, centres: np.ndarray,
              velocities: np.ndarray | None, active: np.ndarray | None, closest: Closest,
              measured: np.ndarray | None, pairs: tuple[np.ndarray, np.ndarray] | None,
              cull: bool) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
        """Runs the kernel into the buffers: (K, predicted q, v (M,3) and obstacle centres (O,3)); counts the pairs
        examined (``pairs_examined``)."""
        O = self._obstacles.shape[0]
        q, v = _f64(q), _f64(v)
        centres = _f64(centres).reshape(-1, 3)
        w = self._none if velocities is None or O == 0 else _f64(velocities)
        off, tan, dev = _f64(closest.offset), _f64(closest.tangent), _f64(closest.deviation)
        if pairs is None:
            pairs = neighbour_pairs(q, self.pair_radius(v, measured), self._every)
        self.pairs_examined += int(np.size(pairs[0]))
        tau = self._tau(measured)
        if tau > 0.0:
            kernel.predict(q, v, _f64(measured), centres, w, off, tan, tau, self._qp, self._vp, self._obstacles[:, :3],
                           self._off, self._dev)
            q, v, off, dev = self._qp, self._vp, self._off, self._dev
        else:
            self._obstacles[:, :3] = centres
        self._obstacles[:, 3:] = w
        present = self._all_present if active is None else np.ascontiguousarray(active, dtype=np.bool_)
        K = kernel.barrier_rows(_f64(accel), q, v, self._obstacles, present, self.obstacle_safe, self._reach2, off,
                                tan, _f64(closest.curvature), dev, _i64(pairs[0]), _i64(pairs[1]),
                                self._k, cull, self._G, self._B, self._H, self._kinds, self._index, self._count,
                                self._holds, self._near)
        return K, q, v, self._obstacles[:, :3]

    def rows(self, q: np.ndarray, v: np.ndarray, centres: np.ndarray, velocities: np.ndarray | None,
             active: np.ndarray | None, closest: Closest, measured: np.ndarray | None = None,
             pairs: tuple[np.ndarray, np.ndarray] | None = None, *, accel: np.ndarray | None = None,
             cull: bool = True) -> Rows:
        """The barrier rows (copies) for positions q, velocities v (M,3), obstacle centres (O,3) moving at
        `velocities` (O,3; None: static), present where `active` (O,), the corridor's closest points, the measured
        accelerations (M,3; None: no prediction), the neighbour pairs (i < j) and the command `accel` (M,3)."""
        a = np.zeros((self.count, 3)) if accel is None else accel
        K, *_ = self._rows(a, q, v, centres, velocities, active, closest, measured, pairs, cull)
        return Rows(normals=self._G[:, :K].copy(), bounds=self._B[:, :K].copy(), values=self._H[:, :K].copy(),
                    kinds=self._kinds[:, :K].copy(), index=self._index[:, :K].copy(), count=self._count.copy(),
                    holds=self._holds.copy(), near=self._near.copy())

    def __call__(self, accel: np.ndarray, q: np.ndarray, v: np.ndarray, centres: np.ndarray,
                 velocities: np.ndarray | None, active: np.ndarray | None, closest: Closest,
                 measured: np.ndarray | None = None, pairs: tuple[np.ndarray, np.ndarray] | None = None
                 ) -> np.ndarray:
        """The filtered accelerations (M,3) for the commanded `accel` (M,3) (arguments as in `rows`). With the
        eVTOLs' `measured` accelerations (M,3) and ``lag_s`` > 0 the rows are taken at the predicted state."""
        accel = _f64(accel)
        K, qp, vp, cp = self._rows(accel, q, v, centres, velocities, active, closest, measured, pairs, True)
        self.calls += self.count
        self.last_correction[:] = 0.0
        self.last_fallback[:] = False
        out = accel.copy()
        need = np.flatnonzero(~self._holds)
        if need.size:
            self._solve(accel, out, need, K)
        if self.config.escape_horizon_s > 0.0:
            candidates = np.flatnonzero((self.last_correction > 0.0) | self.last_fallback | self._near)
            if candidates.size:
                self._escape(accel, out, candidates, qp, vp, cp, velocities, active)
        return out

    def _solve(self, accel: np.ndarray, out: np.ndarray, need: np.ndarray, K: int) -> None:
        """The QP of the eVTOLs `need` whose command fails a row or the ball, with its fallbacks; the counts."""
        G, b = self._G[need, :K], self._B[need, :K]
        a, ok = solve_qp(accel[need], G, b, self.a_max)
        if not ok.all():
            bad = np.flatnonzero(~ok)
            idx = need[bad]
            self.fallbacks += bad.size
            self.last_fallback[idx] = True
            b2 = b[bad]
            b2[self._kinds[idx, :K] == WALL] = -VOID_BOUND          # the wall is a rule: dropped first
            a2, ok2 = solve_qp(accel[idx], G[bad], b2, self.a_max)
            a[bad] = np.where(ok2[:, None], a2, least_violation(accel[idx], G[bad], b2, self.a_max))
        out[need] = a
        corr = np.sqrt(((a - accel[need]) ** 2).sum(axis=1))
        self.last_correction[need] = corr
        self.active += int(np.count_nonzero(corr > 0.0))
        self.correction_sum += float(corr.sum())

    def _escape(self, accel: np.ndarray, out: np.ndarray, candidates: np.ndarray, q: np.ndarray, v: np.ndarray,
                centres: np.ndarray, velocities: np.ndarray | None, active: np.ndarray | None) -> None:
        """The escape check (:mod:`aam_mujoco.safety.escape`) of the `candidates` at the predicted state q, v (M,3)
        and obstacle centres (O,3); those that fail it fly their best backup manoeuvre (in `out`), counted as
        fallbacks."""
        O = self.obstacle_safe.size
        present = np.ones(O, dtype=bool) if active is None else np.asarray(active, dtype=bool)
        threats = Threats(centres=centres[present], velocities=(self._none if velocities is None else velocities)[
            present], safe=self.obstacle_safe[present], positions=q, evtol_velocities=v, separation=self.pair_safe,
            floor_z=self.floor_z, ground_pad=self.pad)
        idx = escape(out, q, v, candidates, threats, a_max=self.a_max, horizon_s=self.config.escape_horizon_s)
        if idx.size == 0:
            return
        self.escapes += idx.size
        self.fallbacks += int(np.count_nonzero(~self.last_fallback[idx]))
        self.last_fallback[idx] = True
        corr = np.sqrt(((out[idx] - accel[idx]) ** 2).sum(axis=1))
        self.active += int(np.count_nonzero((corr > 0.0) & (self.last_correction[idx] == 0.0)))
        self.correction_sum += float(corr.sum() - self.last_correction[idx].sum())
        self.last_correction[idx] = corr
