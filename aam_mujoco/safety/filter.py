"""Safety filter: the acceleration closest to the command that keeps every control barrier satisfied (numpy only).

Barriers (braking-distance control barrier functions; relative degree two folded into one)
------------------------------------------------------------------------------------------
For a threat at distance d with range rate ḋ, safe distance D, relative velocity Δv and relative angular momentum
L = ‖Δp × Δv‖ (Δp the relative position), braking straight away at ā conserves L and gives
d̈ = ā + L²/d³, whose energy ½ḋ² + L²/(2d²) − ā d shows that the approach stops before D if and only if

    h = sqrt(2 ā (d − D) + L² (1/D² − 1/d²)) + ḋ ≥ 0.

This is the braking-distance barrier of Wang, Ames & Egerstedt (2017) (L = 0 gives their
h = sqrt(2 ā (d − D)) + ḋ) with the line of sight's turning added: an eVTOL that will pass a sphere is not made
to brake as if it flew at its centre. The condition ḣ ≥ −γ h (Ames et al. 2017, 2019: a class-K function γ·h) is
linear in the acceleration, g·a ≥ b with g = n + (1/D² − 1/d²) d² v_t / sqrt(W) (n the unit normal away from the
threat, v_t the tangential relative velocity, W the radicand) and b = −γh − (ā ḋ + ḋ L²/d³)/sqrt(W) − L²/d³.
Because h already contains ḋ, one condition handles the relative degree two of a distance (the exponential and
high-order CBFs of Nguyen & Sreenath 2016 and Xiao & Belta 2019 chain two class-K conditions instead); the braking
form is chosen because it accounts for the bounded deceleration: at h = 0 it asks for g·a ≥ ā, which a = ā n
meets, so the set h ≥ 0 is invariant with ‖a‖ ≤ ā ≤ a_max. The two barrier rates are the deceleration reserved
for braking, ā = brake_fraction · a_max (the rest absorbs the thrust loop's lag, gusts and the 20 Hz hold), and
γ = gamma_per_s. W is floored at 2ā·1 mm, so a state that has entered the margin asks for more than a_max and
reaches the fallback. The one-dimensional rows (ground, wall) have L = 0 and their own drift c in d̈ = n·a + c.

Rows, one per threat and eVTOL i (each a halfspace g·a ≥ b in a_i):

* obstacle o (present, surface within ``sense_range_m``): d = ‖q_i − c_o‖, relative velocity v_i − w_o (the
  obstacle's own velocity; its acceleration is taken as zero), D = R_o + body radius + margin, ā;
* other eVTOL j (reciprocal, Wang et al. 2017): the same with D = safety_separation + margin and the relative
  braking of both vehicles, 2ā; the condition on n·(a_i − a_j) is split, each eVTOL taking half of it;
* ground: d = z − floor_z, D = body radius + margin, c = 0;
* corridor wall: d = R − e (e: deviation from the closest centreline point p(s), ê the outward unit offset),
  D = body radius + margin, n = −ê, c = −(‖v − ṡ t‖² − ė²)/max(e, R/2) + ṡ² κ·ê with ṡ = v·t/(1 − κ·(q − p)) (κ:
  the centreline's curvature vector; ṡ = 0 where the closest point is a sharp corner). The floor R/2 on e keeps
  the turning of ê near the centreline (harmless there) from reading as a threat.

Actuation lag (predictor)
-------------------------
The thrust loop does not deliver a commanded acceleration at once: a lateral step reaches 63 % of its value after
about 0.57 s (rotor lag 0.08 s, attitude loop and the 20 Hz hold). A barrier enforced on the state now is then
enforced too late, and against a crossing mover the lag alone lets h go negative. As in predictor-feedback CBFs
for input delay (Molnar, Kiss, Ames & Orosz, "Safety-critical control with input delay in dynamic environment",
IEEE T-CST 2023), the rows are taken at the state predicted ``lag_s`` = τ ahead: each eVTOL at its measured
acceleration (the velocity difference over the last guidance period), q + v τ + ½ a τ², v + a τ; each obstacle
at its velocity; the corridor's closest point moved to first order (the offset plus the displacement across the
tangent). τ = 0 turns the prediction off.

QP and fallback
---------------
Per eVTOL: min ‖a − a_cmd‖² s.t. the rows and ‖a‖ ≤ a_max (the scenario refuses an a_max the tilt limit cannot
deliver, so the ball is the whole input set). ``solve_qp`` solves it exactly in closed form: in three dimensions the
optimum is the projection of a_cmd onto the affine set of at most three active halfspaces, or onto such a set
intersected with the sphere ‖a‖ = a_max; it enumerates those candidates for a pool of the rows with the least
slack at a_cmd, keeps the nearest feasible one and verifies it on every row, doubling the pool until it holds
(the whole set at worst), vectorised over the eVTOLs that need it. A command that satisfies every row is returned
unchanged. When the rows conflict (no feasible point), the fallback is, first, the QP without the corridor-wall
row (the wall is a rule, the others are things to hit); if that is still infeasible, the least violation of those
rows (``least_violation``: the sum of the squared normalised violations, within the ball) — a compromise between
the threats; braking at a_max away from the most urgent one alone chattered between two threats and hit one.
Both count as fallbacks.

Escape check
------------
The rows are conditions on the acceleration now; together they can lead into a state from which no acceleration
keeps all of them (a sphere descending onto an eVTOL near the ground, a vehicle walled in by several spheres). For
each eVTOL whose command the QP changed, or that is near the ground (ground h below ``NEAR_GROUND_H``) or near a
pair of obstacles (two barriers h below ``NEAR_OBSTACLE_H``: a command can hold every row and still lead into a trap
of several spheres; one sphere alone cannot trap a command that holds its row, since braking away escapes it),
:mod:`aam_mujoco.safety.escape` checks over ``escape_horizon_s`` that after the filtered command at least one backup
manoeuvre (a new velocity reached at a_max and held: hover, the current speed or half of it in one of 26 directions,
or the current velocity turned by a_max for 2 or 4 s) keeps the obstacles and the ground clear; if none does, the
eVTOL steers at a_max for the backup that stays clear longest, and it counts as a fallback (``escapes`` counts them
apart). A backup-set barrier in the sense of Gurriet et al. (ICCPS 2018), with a finite set of backups.

Cost
----
For small fleets (at most ``GATE_ROWS`` obstacle and pair rows) :mod:`aam_mujoco.safety.small` first decides in
Python floats, with the same operations in the same order, whether the command holds every row at the predicted
state: then it is returned unchanged (the same bits) without a numpy row set, and only the eVTOLs near the ground or
two obstacles get the escape check; that is most guidance steps. Otherwise the gate
(``safety_rows.spheres_can_bind``) builds only the ground and wall rows when no sphere row can bind on the ball,
else the dense rows.

References: A. D. Ames, S. Coogan, M. Egerstedt, G. Notomista, K. Sreenath, P. Tabuada, "Control Barrier Functions:
Theory and Applications", ECC 2019; L. Wang, A. D. Ames, M. Egerstedt, "Safety Barrier Certificates for
Collisions-Free Multirobot Systems", IEEE T-RO 33(3), 2017; Q. Nguyen, K. Sreenath, "Exponential Control Barrier
Functions for Enforcing High Relative-Degree Safety-Critical Constraints", ACC 2016; W. Xiao, C. Belta, "Control
Barrier Functions for Systems with High Relative Degree", CDC 2019.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from aam_mujoco.safety.escape import Threats, escape
from aam_mujoco.safety.qp import least_violation, solve_qp
from aam_mujoco.safety.rows import VOID_BOUND as _BIG  # bound of a row that does not apply (never binds)
from aam_mujoco.safety.rows import X_FLOOR as _X_FLOOR
from aam_mujoco.safety.rows import Compact, one_dimensional, spheres_can_bind
from aam_mujoco.safety.small import SmallFleet, one_dimensional_floats
from aam_mujoco.util.checks import check_num

__all__ = ["GRAVITY", "MAX_TILT_RAD", "deliverable_acceleration", "SafetyConfig", "Closest", "Rows", "SafetyFilter",
           "solve_qp", "ROW_KINDS", "predict", "PredictedClosest", "least_violation"]

GRAVITY = 9.81
MAX_TILT_RAD = math.radians(30.0)
"""The thrust controller's tilt limit (control.AttitudeGains.max_tilt defaults to it)."""
ROW_KINDS = ("obstacle", "evtol", "ground", "wall")
COMPACT_FROM = 40    # fleets of at least this many eVTOLs get the compact row set (safety_rows; measured crossover)
VECTOR_1D_FROM = 20  # ... and the ground and wall rows vectorised (the Python-float loop is cheaper below)
NEAR_GROUND_H = 10.0  # m/s: an eVTOL whose ground barrier h is below this gets the escape check every step
NEAR_OBSTACLE_H = 5.0  # m/s: ... and one with NEAR_OBSTACLE_COUNT obstacle barriers h below this
NEAR_OBSTACLE_COUNT = 2  # (one sphere alone cannot trap a command that holds its row: braking away escapes it)
GATE_ROWS = 48       # small fleets with at most this many obstacle and pair rows first try the Python-float gate


def deliverable_acceleration(max_tilt: float = MAX_TILT_RAD, gravity: float = GRAVITY) -> float:
    """Largest a_max whose whole ball ‖a‖ ≤ a_max keeps the thrust vector a + g e_z in the tilt cone: g sin(tilt)."""
    return gravity * math.sin(max_tilt)


@dataclass(frozen=True)
class SafetyConfig:
    """The scenario's [safety] table: on/off, the margin (m), the two barrier rates, the obstacle sensing range (m,
    from an obstacle's surface; the twin's reports use it too) and the predictor horizon (s, the thrust loop's
    response time: see "Actuation lag" in the module docstring)."""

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


def d2_over(inv_d: np.ndarray) -> np.ndarray:
    """d² from 1/d."""
    return 1.0 / (inv_d * inv_d)


@dataclass(frozen=True)
class Rows:
    """Barrier rows of M eVTOLs: g·a ≥ b. Dense (SafetyFilter.rows): K = O obstacles + M eVTOLs (own row void)
    + ground + wall; compact (safety_rows.Compact): O + the neighbours that can bind + ground + wall. The wall is
    the last row of both."""

    g: np.ndarray         # (3,M,K) g, component first (0 for a void row)
    bounds: np.ndarray    # (M,K) b (−1e30 for a void row)
    values: np.ndarray    # (M,K) h (+inf for a void row)
    kinds: np.ndarray     # (K,) index into ROW_KINDS

    @property
    def normals(self) -> np.ndarray:
        """(M,K,3) g."""
        return np.moveaxis(self.g, 0, -1)


@dataclass(frozen=True)
class PredictedClosest:
    """Closest centreline points of the predicted positions, to first order: the offset moved by the displacement's
    part across the (unchanged) tangent."""

    offset: np.ndarray
    tangent: np.ndarray
    curvature: np.ndarray
    deviation: np.ndarray


def predict(q: np.ndarray, v: np.ndarray, accel: np.ndarray, centres: np.ndarray, velocities: np.ndarray | None,
            closest: Closest, tau: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, PredictedClosest]:
    """The state τ ahead: eVTOLs at their measured acceleration `accel` (M,3), obstacles at constant velocity."""
    shift = v * tau + (0.5 * tau * tau) * accel
    q_next = q + shift
    v_next = v + tau * accel
    c_next = centres if velocities is None else centres + tau * velocities
    t = closest.tangent
    offset = closest.offset + shift - (shift * t).sum(axis=1, keepdims=True) * t
    deviation = np.sqrt((offset * offset).sum(axis=1))
    return q_next, v_next, c_next, PredictedClosest(offset, t, closest.curvature, deviation)


class SafetyFilter:
    """Filters commanded accelerations (M,3) of M eVTOLs; keeps counts of its activity since the last reset."""

    def __init__(self, count: int, obstacle_radii: ArrayLike, *, a_max: float, config: SafetyConfig,
                 separation_m: float, body_radius_m: float, floor_z: float, corridor_radius: float) -> None:
        """Constants of one flight: M, the obstacle radii (O,), the bound, the [safety] table and the geometry."""
        r = np.asarray(obstacle_radii, dtype=float).reshape(-1)
        M, O = int(count), r.size
        self.count, self.a_max, self.config = M, float(a_max), config
        self.corridor_radius, self.floor_z = float(corridor_radius), float(floor_z)
        abar = config.brake_fraction * self.a_max
        pad = body_radius_m + config.margin_m
        S = self._S = O + M
        safe = np.concatenate([r + pad, np.full(M, separation_m + config.margin_m)])
        self._safe = np.concatenate([safe, [pad, pad]])
        self._inv_safe2 = 1.0 / safe**2
        self._abar = np.concatenate([np.full(O, abar), np.full(M, 2.0 * abar), [abar, abar]])
        self._two_abar = 2.0 * self._abar
        self._share = np.concatenate([np.ones(O), np.full(M, 0.5), [1.0, 1.0]])
        self._reach2 = np.concatenate([r + config.sense_range_m, np.full(M, np.inf)]) ** 2   # centre distance²
        self._own = np.zeros((M, S), dtype=bool)
        self._own[np.arange(M), O + np.arange(M)] = True
        self._ctr = np.zeros((3, S))
        self._vel = np.zeros((3, S))
        self._d = np.empty((M, S + 2))
        self._dd = np.empty((M, S + 2))
        self._c = np.zeros((M, S + 2))
        self._w1 = np.zeros((M, S + 2))          # L² (1/D² − 1/d²): the angular-momentum part of W
        self._g = np.zeros((3, M, S + 2))
        self._void = np.zeros((M, S + 2), dtype=bool)
        self.kinds = np.array([0] * O + [1] * M + [2, 3])
        self._wall = S + 1        # the wall row's column in the rows handed to _fallback (set by apply)
        self._compact = Compact(safe[:O], self._reach2[:O], separation_m + config.margin_m, pad, abar,
                                config.gamma_per_s, self.a_max, self.floor_z, self.corridor_radius)
        small = O * M + M * (M - 1) // 2 <= GATE_ROWS and M < VECTOR_1D_FROM
        self._small = None if not small else SmallFleet(
            safe=self._safe, inv_safe2=self._inv_safe2, abar=self._abar, reach2=self._reach2, share=self._share,
            a_max=self.a_max, gamma=config.gamma_per_s, lag_s=config.lag_s, floor_z=self.floor_z,
            radius=self.corridor_radius, near_ground_h=NEAR_GROUND_H,
            near_obstacle_h=NEAR_OBSTACLE_H, near_obstacle_count=NEAR_OBSTACLE_COUNT)
        self.reset_counts()

    def reset_counts(self) -> None:
        """Zeroes the activity counts."""
        self.calls = 0            # eVTOL-steps filtered
        self.active = 0           # eVTOL-steps whose command was changed
        self.fallbacks = 0        # eVTOL-steps whose rows conflicted
        self.correction_sum = 0.0  # Σ ‖a − a_cmd‖, m/s²
        self.escapes = 0          # eVTOL-steps whose command failed the escape check (counted in fallbacks too)
        self.last_correction = np.zeros(self.count)
        self.last_fallback = np.zeros(self.count, dtype=bool)

    def rows(self, q: np.ndarray, v: np.ndarray, centres: np.ndarray, velocities: np.ndarray | None,
             active: np.ndarray | None, closest: Closest) -> Rows:
        """The barrier rows for positions q (M,3), velocities v (M,3), obstacle centres (O,3) moving at
        `velocities` (O,3; None: static) and present where `active` (O,), and the corridor's closest points
        (a corridor.CorridorPoint: offset q − p, tangent and curvature vector (M,3), deviation (M,))."""
        S, O = self._S, self._S - self.count
        ctr, vel = self._ctr, self._vel
        ctr[:, :O] = centres.T
        ctr[:, O:] = q.T
        if velocities is None:
            vel[:, :O] = 0.0
        else:
            vel[:, :O] = velocities.T
        vel[:, O:] = v.T
        rel = q.T[:, :, None] - ctr[:, None, :]                     # (3,M,S)
        dv = v.T[:, :, None] - vel[:, None, :]
        t = rel * rel
        d2 = t[0] + t[1] + t[2]
        np.multiply(rel, dv, out=t)
        rd = t[0] + t[1] + t[2]                                      # Δp·Δv = d ḋ
        np.multiply(dv, dv, out=t)
        L2 = (t[0] + t[1] + t[2]) * d2 - rd * rd                    # ‖Δp × Δv‖²
        np.maximum(L2, 0.0, out=L2)
        np.maximum(d2, 1e-18, out=d2)
        d = np.sqrt(d2)
        inv_d = 1.0 / d
        ddot = rd * inv_d
        self._d[:, :S] = d
        self._dd[:, :S] = ddot
        self._c[:, :S] = L2 * inv_d * inv_d * inv_d                  # L²/d³: the line of sight turning
        q_ang = np.maximum(self._inv_safe2 - inv_d * inv_d, 0.0)
        self._w1[:, :S] = L2 * q_ang
        void = self._void
        np.greater(d2, self._reach2, out=void[:, :S])
        void[:, :S] |= self._own
        if active is not None and O:
            void[:, :O] |= ~np.asarray(active, dtype=bool)[None, :]
        self._one_dimensional_rows(q, v, closest)
        return self._finish(void, rel, dv, inv_d, ddot, q_ang)

    def _one_dimensional_rows(self, q: np.ndarray, v: np.ndarray, cp: Closest) -> None:
        """Rows K−2 (ground: d = z − floor_z, n = e_z) and K−1 (corridor wall: d = R − e, n = −ê; see the module
        docstring), in Python floats below VECTOR_1D_FROM eVTOLs (cheaper than two dozen numpy calls on (M,)
        arrays), vectorised from there (safety_rows.one_dimensional: the same operations)."""
        R, S = self.corridor_radius, self._S
        w = S + 1
        D, DD, C = self._d, self._dd, self._c
        gx, gy, gz = self._g[0], self._g[1], self._g[2]
        if self.count >= VECTOR_1D_FROM:
            D[:, S], DD[:, S], D[:, w], DD[:, w], C[:, w], n_wall = one_dimensional(q, v, cp, self.floor_z, R)
            gz[:, S] = 1.0
            gx[:, w], gy[:, w], gz[:, w] = n_wall.T
            return
        zs, vs, offs = q[:, 2].tolist(), v.tolist(), cp.offset.tolist()
        ts, ks, es = cp.tangent.tolist(), cp.curvature.tolist(), cp.deviation.tolist()
        for m in range(self.count):
            D[m, S], DD[m, S], gx[m, w], gy[m, w], gz[m, w], D[m, w], DD[m, w], C[m, w] = one_dimensional_floats(
                zs[m], vs[m], offs[m], ts[m], ks[m], es[m], self.floor_z, R)
            gz[m, S] = 1.0

    def _finish(self, void: np.ndarray, rel: np.ndarray, dv: np.ndarray, inv_d: np.ndarray, ddot: np.ndarray,
                q_ang: np.ndarray) -> Rows:
        """h, g and b of every row from its distance, range rate and drifts; void rows never bind."""
        S = self._S
        x = self._d - self._safe
        W = self._two_abar * x + self._w1
        np.maximum(W, self._two_abar * _X_FLOOR, out=W)
        s = np.sqrt(W)
        h = s + self._dd
        b = self._share * (-self.config.gamma_per_s * h - (self._abar * self._dd + self._c * self._dd * (
            self.kinds < 2)) / s - self._c)
        keep = ~void[:, :S]
        beta = q_ang * (x[:, :S] > 0.0) * d2_over(inv_d) / s[:, :S]
        alpha = (inv_d - beta * ddot * inv_d) * keep
        beta *= keep
        g = self._g.copy()
        g[:, :, :S] = alpha * rel + beta * dv                    # n + (1/D² − 1/d²) d² v_t / s; 0 when void
        return Rows(g=g, bounds=np.where(void, -_BIG, b), values=np.where(void, np.inf, h), kinds=self.kinds)

    def __call__(self, accel: np.ndarray, q: np.ndarray, v: np.ndarray, centres: np.ndarray,
                 velocities: np.ndarray | None, active: np.ndarray | None, closest: Closest,
                 measured: np.ndarray | None = None) -> np.ndarray:
        """The filtered accelerations (M,3) for the commanded `accel` (M,3) (arguments as in `rows`). With the
        eVTOLs' `measured` accelerations (M,3) and ``lag_s`` > 0 the rows are taken at the predicted state."""
        accel = np.asarray(accel, dtype=float)
        near = None if self._small is None else self._small.verdict(accel, q, v, centres, velocities, active,
                                                                      closest, measured)
        if measured is not None and self.config.lag_s > 0.0 and (near is None or near):
            q, v, centres, closest = predict(q, v, measured, centres, velocities, closest, self.config.lag_s)
        if near is not None:                       # every row holds: the command, checked for an escape if near
            self.calls += self.count
            self.last_correction[:] = 0.0
            self.last_fallback[:] = False
            out = accel.copy()
            if near and self.config.escape_horizon_s > 0.0:
                self._escape(accel, out, np.array(near), q, v, centres, velocities, active)
            return out
        if self.count >= COMPACT_FROM:
            rows = self.compact_rows(q, v, centres, velocities, active, closest)
        elif self._small is not None and not spheres_can_bind(
                q, v, centres, velocities, active, self._compact.obstacle_safe, self._compact.obstacle_reach2,
                self._compact.pair_safe, self._compact.abar, self.config.gamma_per_s, self.a_max, NEAR_OBSTACLE_H):
            rows = self._ground_and_wall(q, v, closest)
        else:
            rows = self.rows(q, v, centres, velocities, active, closest)
        out = self.apply(accel, rows)
        if self.config.escape_horizon_s > 0.0:
            low = (rows.values[:, rows.kinds == 2] < NEAR_GROUND_H).any(axis=1)
            low |= (rows.values[:, rows.kinds == 0] < NEAR_OBSTACLE_H).sum(axis=1) >= NEAR_OBSTACLE_COUNT
            candidates = np.flatnonzero((self.last_correction > 0.0) | self.last_fallback | low)
            if candidates.size:
                self._escape(accel, out, candidates, q, v, centres, velocities, active)
        return out

    def _escape(self, accel: np.ndarray, out: np.ndarray, candidates: np.ndarray, q: np.ndarray, v: np.ndarray,
                centres: np.ndarray, velocities: np.ndarray | None, active: np.ndarray | None) -> None:
        """The escape check (:mod:`aam_mujoco.safety.escape`) of the `candidates`: the eVTOLs whose command `accel`
        the QP changed into `out`, or whose ground barrier h is below ``NEAR_GROUND_H`` (near the ground a threat
        from above leaves no room below), or ``NEAR_OBSTACLE_COUNT`` of whose obstacle barriers are below
        ``NEAR_OBSTACLE_H`` (several spheres can wall an eVTOL in); those that fail it fly their best backup
        manoeuvre (in `out`), counted as fallbacks. Every row set (dense, compact, gated) has the ground row and
        every obstacle row that can bind or is below ``NEAR_OBSTACLE_H``, and the quick verdict computes the same
        h, so the check sees the same candidates whichever was built."""
        O = self._S - self.count
        present = np.ones(O, dtype=bool) if active is None else np.asarray(active, dtype=bool)
        threats = Threats(centres=np.asarray(centres, dtype=float).reshape(-1, 3)[present],
                          velocities=(np.zeros((O, 3)) if velocities is None else velocities)[present],
                          safe=self._safe[:O][present], positions=q, evtol_velocities=v,
                          separation=float(self._safe[O]), floor_z=self.floor_z, ground_pad=float(self._safe[self._S]))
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

    def _ground_and_wall(self, q: np.ndarray, v: np.ndarray, closest: Closest) -> Rows:
        """Only the ground and wall rows, for a small fleet none of whose obstacle and neighbour rows can bind on
        the ball (safety_rows.spheres_can_bind; dropping them leaves the filtered accelerations unchanged): the
        operations of `rows` and `_finish` on the last two columns only."""
        self._one_dimensional_rows(q, v, closest)
        S = self._S
        dd, c = self._dd[:, S:], self._c[:, S:]
        W = self._two_abar[S:] * (self._d[:, S:] - self._safe[S:]) + self._w1[:, S:]
        np.maximum(W, self._two_abar[S:] * _X_FLOOR, out=W)
        s = np.sqrt(W)
        h = s + dd
        b = self._share[S:] * (-self.config.gamma_per_s * h - (self._abar[S:] * dd + c * dd * (
            self.kinds[S:] < 2)) / s - c)
        return Rows(g=self._g[:, :, S:].copy(), bounds=b, values=h, kinds=self.kinds[S:])

    def compact_rows(self, q: np.ndarray, v: np.ndarray, centres: np.ndarray, velocities: np.ndarray | None,
                     active: np.ndarray | None, closest: Closest) -> Rows:
        """The rows of `rows` less the neighbour rows that cannot bind for any ‖a‖ ≤ a_max (safety_rows): the
        same filtered accelerations, at a cost linear in M but for a dozen numpy calls on (M, M) scalars."""
        g, b, h, kinds = self._compact(q, v, centres, velocities, active, closest)
        return Rows(g=g, bounds=b, values=h, kinds=kinds)

    def apply(self, accel: np.ndarray, rows: Rows) -> np.ndarray:
        """The filtered accelerations (M,3) for `accel` under `rows`; updates the activity counts."""
        accel = np.asarray(accel, dtype=float)
        g, b = rows.g, rows.bounds
        ga = g[0] * accel[:, :1]
        ga += g[1] * accel[:, 1:2]
        ga += g[2] * accel[:, 2:]
        self.calls += self.count
        self.last_correction[:] = 0.0
        self.last_fallback[:] = False
        viol = (ga < b).any(axis=1)
        viol |= (accel * accel).sum(axis=1) > self.a_max * self.a_max * (1.0 + 1e-12)
        if not viol.any():
            return accel.copy()
        need = np.flatnonzero(viol)
        out = accel.copy()
        G = rows.normals[need]
        a, ok = solve_qp(accel[need], G, b[need], self.a_max)
        self._wall = b.shape[1] - 1                                # the wall is the last row (dense or compact)
        if not ok.all():
            self._fallback(a, ok, need, accel, G, rows)
        out[need] = a
        corr = np.sqrt(((a - accel[need]) ** 2).sum(axis=1))
        self.last_correction[need] = corr
        self.active += int(np.count_nonzero(corr > 0.0))
        self.correction_sum += float(corr.sum())
        return out

    def _fallback(self, a: np.ndarray, ok: np.ndarray, need: np.ndarray, accel: np.ndarray, G: np.ndarray,
                  rows: Rows) -> None:
        """Conflicting rows: the QP without the wall row, else the least violation of the rows without it."""
        bad = np.flatnonzero(~ok)
        idx = need[bad]
        self.fallbacks += bad.size
        self.last_fallback[idx] = True
        b = rows.bounds[idx].copy()
        b[:, self._wall] = -_BIG
        a2, ok2 = solve_qp(accel[idx], G[bad], b, self.a_max)
        a[bad] = np.where(ok2[:, None], a2, least_violation(accel[idx], G[bad], b, self.a_max))
