"""Thrust controller for M eVTOLs: desired acceleration + yaw -> rotor thrusts (geometric control on SE(3)).

The thrust vector `m (a_des + g e3)` (plus the drag feed-forward and an optional integral of the acceleration error)
is saturated altitude first, the desired attitude follows from it and the heading, and the attitude error, the
torque law and the allocation give the rotor thrusts, with priority to the collective, then roll/pitch, then yaw.
Gains come from pole placement on the loop with the motor lag (`lag_aware_gains`).

The per-step path is compiled: two numba loops over the eVTOLs (`aam_mujoco.physics.kernels`: the thrust vector and
heading; the attitude error and the state products), two matrix products and a compiled check of the rotor limits,
in two halves, `ThrustController.hold` (once per command) and `ThrustController.thrusts` (every physics step).

The control law, the gain derivation and the integral action (Lee, Leok and McClamroch 2010): docs/physics.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from aam_mujoco.guidance.limits import MAX_TILT_RAD
from aam_mujoco.physics.kernels import attitude_state, thrust_vector, within_limits
from aam_mujoco.physics.vehicle import AIR_DENSITY, VehicleParams

__all__ = ["AttitudeGains", "ThrustController", "position_hold_acceleration", "lag_aware_gains"]

_minimum, _maximum = np.minimum, np.maximum


@dataclass(frozen=True)
class AttitudeGains:
    """Attitude-loop design targets and limits (SI units, radians)."""

    bandwidth: float = 4.0               # rad/s, closed-loop natural frequency of roll and pitch, lag included
    damping: float = 0.7                 # closed-loop damping ratio of roll and pitch
    yaw_bandwidth: float = 1.5           # rad/s
    yaw_damping: float = 0.8
    max_tilt: float = MAX_TILT_RAD        # limit on the commanded tilt of the thrust vector (guidance.limits)
    collective_fraction: float = 0.9     # collective limit as a share of the summed rotor limits (rest: torque)
    min_collective: float = 0.1          # lower limit of the vertical thrust, as a share of the weight
    integral_gain: float = 0.0           # 1/s, integral of the acceleration error (needs velocities); 0: off
    integral_limit: float = 2.0          # m/s^2, clamp of the integral correction on each axis

    def __post_init__(self) -> None:
        for name in ("bandwidth", "damping", "yaw_bandwidth", "yaw_damping", "integral_limit"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"AttitudeGains.{name} must be a finite number > 0, got {value!r}")
        if not (0.0 < self.max_tilt < math.radians(60.0)):
            raise ValueError(f"AttitudeGains.max_tilt must be in (0, 60 deg) (radians), got {self.max_tilt!r}")
        if not (0.0 < self.collective_fraction <= 1.0):
            raise ValueError(f"AttitudeGains.collective_fraction must be in (0, 1], got {self.collective_fraction!r}")
        if not (0.0 < self.min_collective < 1.0):
            raise ValueError(f"AttitudeGains.min_collective must be in (0, 1), got {self.min_collective!r}")
        if not (math.isfinite(self.integral_gain) and self.integral_gain >= 0.0):
            raise ValueError(f"AttitudeGains.integral_gain must be a finite number >= 0, got {self.integral_gain!r}")


def lag_aware_gains(bandwidth: float, damping: float, lag: float, name: str = "bandwidth") -> tuple[float, float]:
    """PD gains (k_p, k_d) per unit inertia placing the poles of the double integrator behind a first-order lag.

    The loop ``tau s^3 + s^2 + k_d s + k_p`` gets poles ``-p`` and ``w (-zeta +- j sqrt(1 - zeta^2))``.
    """
    if lag <= 0.0:
        return bandwidth * bandwidth, 2.0 * damping * bandwidth
    p = 1.0 / lag - 2.0 * damping * bandwidth
    if p <= 0.0:
        raise ValueError(f"AttitudeGains.{name}={bandwidth} with damping {damping} is too fast for the motor time "
                         f"constant {lag} s: need 2*damping*bandwidth < 1/time_constant = {1.0 / lag:.3g} rad/s")
    return lag * p * bandwidth * bandwidth, lag * (2.0 * damping * bandwidth * p + bandwidth * bandwidth)


def _gyroscopic_coefficients(inertia: np.ndarray) -> np.ndarray:
    """(6,3) C with W x (J W) = q @ C for q = [Wx^2, Wy^2, Wz^2, Wx Wy, Wy Wz, Wz Wx]."""
    eps = np.zeros((3, 3, 3))
    eps[0, 1, 2] = eps[1, 2, 0] = eps[2, 0, 1] = 1.0
    eps[0, 2, 1] = eps[2, 1, 0] = eps[1, 0, 2] = -1.0
    quad = np.einsum("ijk,kl->ijl", eps, inertia)          # component i = sum_jl quad[i,j,l] W_j W_l
    coeff = np.empty((6, 3))
    for row, (j, l) in enumerate(((0, 0), (1, 1), (2, 2), (0, 1), (1, 2), (2, 0))):
        coeff[row] = quad[:, j, l] if j == l else quad[:, j, l] + quad[:, l, j]
    return coeff


def _largest_feasible_step(base: np.ndarray, step: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Per row, the largest s in [0, 1] with lo <= base + s * step <= hi (rows: vehicles, columns: rotors)."""
    room = np.where(step > 0.0, hi - base, lo - base)
    ratio = np.full_like(room, np.inf)
    np.divide(room, step, out=ratio, where=step != 0.0)
    return np.minimum(np.maximum(ratio.min(axis=1), 0.0), 1.0)


class ThrustController:
    """Batched geometric thrust controller for ``count`` identical eVTOLs (the control law: docs/physics.md)."""

    def __init__(self, params: VehicleParams, count: int, gains: AttitudeGains = AttitudeGains(),
                 dt: float = 0.005) -> None:
        if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
            raise ValueError(f"count must be a positive integer (number of eVTOLs), got {count!r}")
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be a finite number > 0 (controller period, s), got {dt!r}")
        if not isinstance(gains, AttitudeGains):
            raise ValueError(f"gains must be an AttitudeGains, got {type(gains).__name__}")
        self.params = params
        self.count = M = int(count)
        self._shape = (M, 3)
        self._shape33 = (M, 3, 3)
        self.gains = gains
        self.dt = float(dt)
        R = params.rotor_count
        lag = params.motor_time_constant
        kp_rp, kd_rp = lag_aware_gains(gains.bandwidth, gains.damping, lag, "bandwidth")
        kp_y, kd_y = lag_aware_gains(gains.yaw_bandwidth, gains.yaw_damping, lag, "yaw_bandwidth")
        self.kp = np.array([kp_rp, kp_rp, kp_y])
        self.kd = np.array([kd_rp, kd_rp, kd_y])
        self.collective_limit = float(gains.collective_fraction * params.thrust_max.sum())
        """Largest collective thrust the thrust vector may ask for, N (the rest is headroom for torques)."""

        self._init_constants(params, gains, M, R)
        self._init_mixer(params, R)
        self._init_buffers(M, R)
        self._init_reference_model(gains, lag, M)
        self.allocation_saturated = 0
        """Number of calls so far in which a rotor limit bound (priority mixing was used)."""

    def __setstate__(self, state: dict) -> None:
        """Unpickling (and deepcopy): the matmul operand is a view of the state products again."""
        self.__dict__.update(state)
        self._x = self._xcm.T

    def _init_constants(self, params: VehicleParams, gains: AttitudeGains, M: int, R: int) -> None:
        """Scalars of the hot path as 0-d arrays, and the rotor limits."""
        # scalars as 0-d arrays: numpy converts a Python float on every call, which costs more than the operation
        c = {
            "mass": params.mass, "weight": params.mass * params.gravity, "tan": math.tan(gains.max_tilt),
            "cap": self.collective_limit, "cap2": self.collective_limit ** 2,
            "fz_min": gains.min_collective * params.mass * params.gravity,
            "drag": 0.5 * AIR_DENSITY * params.drag_area, "one": 1.0,
        }
        c["cap2"] *= 1.0 + 1e-12          # keeps sqrt(cap^2 - f_z^2) > 0, hence the horizontal limit, positive
        self._k = np.array([c[name] for name in ("mass", "weight", "tan", "cap", "cap2", "fz_min", "drag", "one")])
        self._lo = np.ascontiguousarray(np.broadcast_to(params.thrust_min, (M, R)))
        self._hi = np.ascontiguousarray(np.broadcast_to(params.thrust_max, (M, R)))


    def _init_mixer(self, params: VehicleParams, R: int) -> None:
        """The one matrix that turns the state products into rotor thrusts (torque law and allocation folded)."""
        # one matmul maps x = [T, e'(3), W(3), Wx, q(6)] (14 columns; e' = 2 e_R, q the products W_i W_j) to
        # [u_T | u_rp | u_y] (3R columns): torque law, gyroscopic term and allocation folded together
        J = np.asarray(params.inertia_matrix)
        pinv = np.asarray(params.allocation_pinv)
        torque = np.zeros((13, 3))
        torque[0:3] = -0.5 * (J * self.kp).T                 # e' -> tau   (J diag(kp) e_R, e_R = e'/2)
        torque[3:6] = -(J * self.kd).T                      # W  -> tau
        torque[7:13] = _gyroscopic_coefficients(J)          # q  -> W x J W  (row 6: the duplicate Wx, unused)
        big = np.zeros((14, 3 * R))
        big[0, :R] = pinv[:, 0]
        big[1:, R:2 * R] = torque[:, 0:2] @ pinv[:, 1:3].T
        big[1:, 2 * R:] = torque[:, 2:3] @ pinv[:, 3:4].T
        self._big = big
        self._big_sum = np.ascontiguousarray(big[:, :R] + big[:, R:2 * R] + big[:, 2 * R:])   # (14,R): u directly


    def _init_buffers(self, M: int, R: int) -> None:
        """Preallocated buffers of the hot path (which allocates only its result)."""
        self._B = np.zeros((M, 2, 3))                        # rows: b3_d, b1_c (world frame)
        self._V = np.zeros((M, 2, 3))                        # rows: R^T b3_d, R^T b1_c (body frame)
        self._n, self._alpha, self._nb = np.zeros(M), np.zeros(M), np.zeros(M)
        self._xcm = np.zeros((14, M))                        # the state products, component-major
        self._x = self._xcm.T                                # (M,14) view: the matmul's left operand
        self._u3 = np.zeros((M, 3 * R))
        self._wind = np.zeros((M, 3))                        # the wind of the last call (zero: still air)
        self._no_vectors = np.zeros((M, 3))                  # the kernel's operand when a term is off
        self._held = False                                   # whether a command has been computed
        self._sat_vector = np.zeros(M, dtype=bool)           # the thrust vector's share of `saturated`


    def _init_reference_model(self, gains: AttitudeGains, lag: float, M: int) -> None:
        """The integral state and the inner loop's reference model, discretised exactly."""
        # integral of the acceleration error (anti-windup: clamped, frozen while saturated)
        self._integral = np.zeros((M, 3))
        self._prev_v = np.zeros((M, 3))
        self._has_prev = False
        # reference model of the inner loop: what acceleration the commands should deliver.  Horizontally the
        # acceleration follows the tilt, which follows the desired tilt through the attitude loop designed above:
        # G(s) = p w^2 / ((s + p)(s^2 + 2 zeta w s + w^2)), discretised exactly (zero-order hold) per axis;
        # vertically it follows the collective through the motor lag.
        # One matmul advances the model and predicts: [s | a] (M,10) @ K (10,10) = [s_next | a_model * dt], with
        # s the 7 model states (3 for x, 3 for y, 1 for z) and a the command of this call.
        Ad, Bd, c0 = _reference_model(gains.bandwidth, gains.damping, lag, self.dt)
        zb = 1.0 - math.exp(-self.dt / lag) if lag > 0.0 else 1.0
        K = np.zeros((10, 10))
        for axis in range(2):
            blk = slice(3 * axis, 3 * axis + 3)
            K[blk, blk] = Ad.T
            K[7 + axis, blk] = Bd
            K[3 * axis, 7 + axis] = c0 * self.dt
        K[6, 6] = 1.0 - zb
        K[9, 6] = zb
        K[6, 9] = self.dt
        self._ref_K = K
        self._ref = [np.zeros((M, 10)), np.zeros((M, 10))]   # double buffer: [states | command] -> [next | pred]
        self._dv = np.zeros((M, 3))
        self._free = np.zeros((M, 1))                        # 1 where not saturated
        self._ki = np.array(float(gains.integral_gain))
        self._ilim = np.array(float(gains.integral_limit))
        self._nilim = np.array(-float(gains.integral_limit))
        self._saturated = np.zeros(M, dtype=bool)
        self._track = gains.integral_gain > 0.0

    # ------------------------------------------------------------------------------------------------------------
    @property
    def saturated(self) -> np.ndarray:
        """(M,) bool: thrust vector or allocation saturated in the last call (tracked when the integral is on)."""
        return self._saturated.copy()

    @property
    def integral(self) -> np.ndarray:
        """(M,3) current integral correction of the acceleration, m/s^2 (zero unless integral_gain > 0)."""
        return self._integral.copy()

    def reset(self) -> None:
        """Forget the integral state and the previous sample (call after teleporting vehicles)."""
        self._integral[:] = 0.0
        self._ref[0][:] = 0.0
        self._ref[1][:] = 0.0
        self._has_prev = False
        self._saturated[:] = False

    def __call__(self, accel: np.ndarray, yaw: np.ndarray, rotations: np.ndarray, angular_velocities: np.ndarray,
                 velocities: np.ndarray | None = None, wind: np.ndarray | None = None) -> np.ndarray:
        """Rotor thrusts (M,R) in newtons, within limits.

        accel: (M,3) desired acceleration, world frame, gravity excluded (the controller adds g);
        yaw: (M,) desired heading, rad; rotations: (M,3,3) body-to-world; angular_velocities: (M,3) body frame.
        velocities: optional (M,3) world velocities; when given, the aerodynamic drag for the air velocity
        ``velocities - wind`` (wind: (3,) or (M,3), default still air) is fed forward, and the integral acts.
        """
        self.hold(accel, yaw, velocities, wind)
        return self.thrusts(rotations, angular_velocities)

    def hold(self, accel: np.ndarray, yaw: np.ndarray, velocities: np.ndarray | None = None,
             wind: np.ndarray | None = None) -> None:
        """The first half of a call: the saturated thrust vector and the desired heading for `accel` and `yaw`
        (arguments as in ``__call__``), kept for `thrusts`.

        Without velocities the result depends on accel and yaw alone: a caller that holds its command over several
        physics steps calls this once and `thrusts` every step (the same numbers as calling the controller
        every step)."""
        if getattr(accel, "shape", None) != self._shape:
            accel = np.asarray(accel, dtype=float)
            if accel.shape != self._shape:
                raise ValueError(f"accel must have shape ({self.count}, 3), got {accel.shape}")
        drag = velocities is not None
        extra = self._no_vectors
        if drag:
            if getattr(velocities, "shape", None) != self._shape:
                velocities = np.asarray(velocities, dtype=float)
                if velocities.shape != self._shape:
                    raise ValueError(f"velocities must have shape ({self.count}, 3), got {velocities.shape}")
            self._wind[...] = 0.0 if wind is None else wind
            if self._track:
                self._integrate(accel, velocities)
                extra = self._integral * self.params.mass
        else:
            velocities = self._no_vectors
        if getattr(yaw, "shape", None) != (self.count,):
            yaw = np.broadcast_to(np.asarray(yaw, dtype=float), (self.count,))
        thrust_vector(accel, velocities, self._wind, drag, extra, drag and self._track, yaw, self._k, self._track,
                      self._sat_vector, self._B, self._n, self._alpha, self._nb)
        self._held = True

    def thrusts(self, rotations: np.ndarray, angular_velocities: np.ndarray) -> np.ndarray:
        """The second half of a call: rotor thrusts (M,R) for the command of the last `hold` (or call) and
        the attitude `rotations` (M,3,3), `angular_velocities` (M,3) (body frame)."""
        if not self._held:
            raise RuntimeError("ThrustController.thrusts needs a command: call hold(accel, yaw) first")
        if getattr(angular_velocities, "shape", None) != self._shape:
            angular_velocities = np.asarray(angular_velocities, dtype=float)
            if angular_velocities.shape != self._shape:
                raise ValueError(f"angular_velocities must have shape ({self.count}, 3), got "
                                 f"{angular_velocities.shape}")
        if getattr(rotations, "shape", None) != self._shape33:
            rotations = np.asarray(rotations, dtype=float)
            if rotations.shape != self._shape33:
                raise ValueError(f"rotations must have shape ({self.count}, 3, 3), got {rotations.shape}")
        if self._track:
            np.copyto(self._saturated, self._sat_vector)
        np.matmul(self._B, rotations, self._V)              # rows b^T R = (R^T b)^T
        attitude_state(self._V, self._alpha, self._nb, self._n, angular_velocities, self._xcm)
        # torque law and allocation in one product; priority mixing only where a rotor limit binds
        u = np.matmul(self._x, self._big_sum)
        if within_limits(u, self._lo, self._hi):
            return u
        u = self._prioritised()
        return _minimum(_maximum(u, self._lo), self._hi)

    # ------------------------------------------------------------------------------------------------------------
    def _prioritised(self) -> np.ndarray:
        """Collective first, then roll/pitch scaled to fit, then yaw scaled to fit."""
        u3 = self._u3
        np.matmul(self._x, self._big, u3)
        R = self.params.rotor_count
        uT, urp, uy = u3[:, :R], u3[:, R:2 * R], u3[:, 2 * R:]
        base = np.maximum(np.minimum(uT, self._hi), self._lo)
        k_rp = _largest_feasible_step(base, urp, self._lo, self._hi)
        base = base + k_rp[:, None] * urp
        k_y = _largest_feasible_step(base, uy, self._lo, self._hi)
        self._saturated |= (k_rp < 1.0) | (k_y < 1.0)
        self.allocation_saturated += 1
        return base + k_y[:, None] * uy

    def _integrate(self, accel: np.ndarray, velocities: np.ndarray) -> None:
        """Integral of (model - measured) acceleration over the last period, frozen where saturated.

        The commands pass through the reference model of the inner loop before they are compared with the
        acceleration measured from velocity differences, so the integral sees model mismatch and disturbances
        (unknown wind, mass error), not the loop's own lag; it converges to minus the disturbance.  The model
        starts at rest (trim: no acceleration delivered).
        """
        cur, nxt = self._ref
        np.copyto(cur[:, 7:10], accel)
        np.matmul(cur, self._ref_K, nxt)                    # nxt = [s_next | a_model dt] (prediction from s_prev)
        if self._has_prev:
            dv = self._dv
            np.subtract(velocities, self._prev_v, dv)        # measured acceleration * dt
            np.subtract(nxt[:, 7:10], dv, dv)                # (model - measured) * dt
            np.logical_not(self._saturated[:, None], out=self._free)
            np.multiply(dv, self._free, dv)
            np.multiply(dv, self._ki, dv)
            I = self._integral
            np.add(I, dv, I)
            np.minimum(I, self._ilim, out=I)
            np.maximum(I, self._nilim, out=I)
        self._ref = [nxt, cur]
        np.copyto(self._prev_v, velocities)
        self._has_prev = True


def _reference_model(bandwidth: float, damping: float, lag: float, dt: float) -> tuple[np.ndarray, np.ndarray,
                                                                                         float]:
    """Zero-order-hold discretisation (A_d (3,3), B_d (3,), output gain c) of p w^2 / ((s+p)(s^2+2 zeta w s+w^2)).

    Controllable canonical form x' = A x + b u, y = c x_0; with no motor lag the real pole is at infinity and the
    model is the second-order attitude response.
    """
    w, z = bandwidth, damping
    if lag > 0.0:
        p = 1.0 / lag - 2.0 * z * w
        c2, c1, c0 = p + 2.0 * z * w, 2.0 * z * w * p + w * w, p * w * w
        A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-c0, -c1, -c2]])
        b = np.array([0.0, 0.0, 1.0])
    else:
        c0 = w * w
        A = np.array([[0.0, 1.0, 0.0], [-c0, -2.0 * z * w, 0.0], [0.0, 0.0, -1.0]])
        b = np.array([0.0, 1.0, 0.0])
    aug = np.zeros((4, 4))
    aug[:3, :3] = A * dt
    aug[:3, 3] = b * dt
    expm = np.eye(4)
    term = np.eye(4)
    for k in range(1, 30):                     # ||aug|| < 1 for dt of a few ms: the series converges fast
        term = term @ aug / k
        expm = expm + term
    return expm[:3, :3], expm[:3, 3], c0


def position_hold_acceleration(pos: np.ndarray, vel: np.ndarray, target_pos: np.ndarray,
                               target_vel: np.ndarray | None = None, kp: float = 1.0, kd: float = 2.0,
                               a_max: float = 3.0, v_max: float | None = None) -> np.ndarray:
    """Outer PD loop: desired acceleration (M,3) that brings ``pos`` to ``target_pos``, norm-limited to ``a_max``.

    Without ``v_max``: ``a = kp (target - pos) + kd (target_vel - vel)``.  With ``v_max`` (a transit), the position
    error is turned into a closing velocity ``(kp/kd) e`` limited to ``min(v_max, sqrt(a_max |e|))`` (so the
    vehicle brakes at about a_max/2), and ``a = kd (target_vel + v_close - vel)``.
    """
    if not (kp > 0.0 and kd > 0.0 and a_max > 0.0):
        raise ValueError(f"kp, kd and a_max must be > 0, got kp={kp}, kd={kd}, a_max={a_max}")
    e = np.asarray(target_pos, dtype=float) - np.asarray(pos, dtype=float)
    tv = 0.0 if target_vel is None else np.asarray(target_vel, dtype=float)
    if v_max is None:
        a = kp * e + kd * (tv - np.asarray(vel, dtype=float))
    else:
        if not v_max > 0.0:
            raise ValueError(f"v_max must be > 0 (m/s), got {v_max}")
        dist = np.linalg.norm(e, axis=-1, keepdims=True)
        speed = (kp / kd) * dist
        limit = np.minimum(v_max, np.sqrt(a_max * dist))
        close = (kp / kd) * e * np.where(speed > limit, limit / np.maximum(speed, 1e-12), 1.0)
        a = kd * (tv + close - np.asarray(vel, dtype=float))
    norm = np.linalg.norm(a, axis=-1, keepdims=True)
    return a * np.minimum(1.0, a_max / np.maximum(norm, 1e-12))
