"""Compiled per-step kernels (numba) of the thrust controller, the rotor lag, the drag, the rotor commands and power.

At M <= 10 the per-step path was a chain of some 60 numpy ufunc calls whose per-call overhead (0.3-1 us each) cost
more than their arithmetic; each chain here is one compiled loop over the eVTOLs.  Every kernel performs the same
IEEE-754 operations, in the same order and association, as the numpy code it replaced, and reproduces numpy's
``maximum`` / ``minimum`` (:mod:`aam_mujoco.util.jit`: NaN propagates; on a tie the second operand), so the results
are the same to the bit (``tests/physics/test_kernels.py`` checks each kernel against the numpy expressions).  The
matrix products stay in numpy (BLAS fuses multiply-adds in an order of its own), between the kernels.

Compiled on first use and cached next to this module (``cache=True``); IEEE division (``error_model="numpy"``: x / 0
is inf or NaN, as in numpy, not an exception), no fast-math, no contraction into FMAs.

The per-step path they make up: docs/physics.md.
"""

from __future__ import annotations

import math

import numpy as np

from aam_mujoco.util.jit import compiled
from aam_mujoco.util.jit import nan_max as _max
from aam_mujoco.util.jit import nan_min as _min

__all__ = ["attitude_state", "within_limits", "clip_commands", "rotor_lag", "drag_forces", "thrust_vector",
           "rotor_power", "rotor_lag_power"]


@compiled(inline="always")
def _drag(vx: float, vy: float, vz: float, wx: float, wy: float, wz: float, k: float) -> tuple[float, float, float]:
    """Quadratic drag k |v - w| (v - w) of one body (k < 0 opposes the air velocity; k > 0 is a feed-forward)."""
    rx, ry, rz = vx - wx, vy - wy, vz - wz
    sp = np.hypot(np.hypot(rx, ry), rz) * k
    return rx * sp, ry * sp, rz * sp


@compiled(nogil=True)
def thrust_vector(accel: np.ndarray, velocities: np.ndarray, wind: np.ndarray, use_drag: bool,
                  extra: np.ndarray, use_extra: bool, yaw: np.ndarray, k: np.ndarray, track: bool,
                  saturated: np.ndarray, B: np.ndarray, n: np.ndarray, alpha: np.ndarray, nb: np.ndarray) -> None:
    """The saturated thrust vector and the desired heading of every eVTOL (``ThrustController.hold``).

    accel, velocities, wind, extra: (M,3); yaw: (M,); k: the constants [mass, weight, tan(max tilt), collective
    limit `cap`, cap^2 (1 + 1e-12), least vertical thrust, drag coefficient 1/2 rho C_d A, 1].  Writes B (M,2,3)
    rows b3_d and b1_c, n = |f|, alpha = b3_d . b1_c, nb = sqrt(1 - alpha^2), and, when `track`, saturated (the
    thrust vector's share).  `use_drag`: add the drag feed-forward for the air velocity velocities - wind; `use_extra`:
    add extra (the integral correction times the mass) before the weight.
    """
    mass, weight, tan, cap, cap2, fz_min, drag, one = k[0], k[1], k[2], k[3], k[4], k[5], k[6], k[7]
    for i in range(accel.shape[0]):
        fx = accel[i, 0] * mass
        fy = accel[i, 1] * mass
        fz = accel[i, 2] * mass
        if use_drag:
            dx, dy, dz = _drag(velocities[i, 0], velocities[i, 1], velocities[i, 2], wind[i, 0], wind[i, 1],
                               wind[i, 2], drag)
            fx = fx + dx
            fy = fy + dy
            fz = fz + dz
        if use_extra:
            fx = fx + extra[i, 0]
            fy = fy + extra[i, 1]
            fz = fz + extra[i, 2]
        fz = fz + weight
        if track:
            saturated[i] = fz > cap
        fz = _min(_max(fz, fz_min), cap)               # altitude first: the vertical part within its limits
        h = np.hypot(fx, fy)
        t1 = _min(fz * tan, math.sqrt(cap2 - fz * fz))  # the largest horizontal thrust allowed
        scale = t1 / _max(h, t1)
        fx = fx * scale
        fy = fy * scale
        if track and scale < 1.0:
            saturated[i] = True
        norm = np.hypot(_min(h, t1), fz)
        n[i] = norm
        b3x = fx / norm
        b3y = fy / norm
        B[i, 0, 0] = b3x
        B[i, 0, 1] = b3y
        B[i, 0, 2] = fz / norm
        c = math.cos(yaw[i])
        s = math.sin(yaw[i])
        B[i, 1, 0] = c
        B[i, 1, 1] = s
        a = b3y * s + b3x * c
        alpha[i] = a
        nb[i] = math.sqrt(one - a * a)


@compiled(nogil=True)
def attitude_state(V: np.ndarray, alpha: np.ndarray, nb: np.ndarray, n: np.ndarray, W: np.ndarray,
                   x: np.ndarray) -> None:
    """The controller's state products x (14,M) = [T, e', W, Wx, q] from V = [R^T b3_d; R^T b1_c] (M,2,3).

    e' = 2 e_R = (v3_y - v2_z, v1_z - v3_x, v2_x - v1_y) with v1 = R^T b1_d, v2 = v3 x v1; T = |f| (R e3 . b3_d);
    q = [Wx^2, Wy^2, Wz^2, Wx Wy, Wy Wz, Wz Wx] for the body rates W (M,3).
    """
    for i in range(V.shape[0]):
        v3x, v3y, v3z = V[i, 0, 0], V[i, 0, 1], V[i, 0, 2]
        a, q = alpha[i], nb[i]
        v1x = (V[i, 1, 0] - v3x * a) / q
        v1y = (V[i, 1, 1] - v3y * a) / q
        v1z = (V[i, 1, 2] - v3z * a) / q
        x[0, i] = n[i] * v3z
        x[1, i] = v3y - (v3x * v1y - v3y * v1x)
        x[2, i] = v1z - v3x
        x[3, i] = (v3y * v1z - v3z * v1y) - v1y
        wx, wy, wz = W[i, 0], W[i, 1], W[i, 2]
        x[4, i] = wx
        x[5, i] = wy
        x[6, i] = wz
        x[7, i] = wx
        x[8, i] = wx * wx
        x[9, i] = wy * wy
        x[10, i] = wz * wz
        x[11, i] = wx * wy
        x[12, i] = wy * wz
        x[13, i] = wz * wx


@compiled(nogil=True)
def within_limits(u: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
    """Whether lo <= u <= hi everywhere (M,R); a NaN is outside."""
    for i in range(u.shape[0]):
        for j in range(u.shape[1]):
            if not (u[i, j] >= lo[i, j] and u[i, j] <= hi[i, j]):
                return False
    return True


@compiled(nogil=True)
def clip_commands(thrusts: np.ndarray, lo: np.ndarray, hi: np.ndarray, out: np.ndarray) -> bool:
    """out = minimum(maximum(thrusts, lo), hi) (M,R), or, if any command is NaN, nothing written and True."""
    for i in range(out.shape[0]):
        for j in range(out.shape[1]):
            if thrusts[i, j] != thrusts[i, j]:
                return True
    for i in range(out.shape[0]):
        for j in range(out.shape[1]):
            out[i, j] = _min(_max(thrusts[i, j], lo[i, j]), hi[i, j])
    return False


@compiled(nogil=True)
def rotor_lag(thrusts: np.ndarray, commands: np.ndarray, gain: float) -> None:
    """Every rotor's first-order lag, one step: thrust += gain (command - thrust) (M,R), in place."""
    for i in range(thrusts.shape[0]):
        for j in range(thrusts.shape[1]):
            a = thrusts[i, j]
            thrusts[i, j] = a + (commands[i, j] - a) * gain


@compiled(nogil=True)
def drag_forces(velocities: np.ndarray, wind: np.ndarray, k: float, out: np.ndarray) -> None:
    """Quadratic drag k |v - w| (v - w) (M,3) into out (k < 0: opposing the air velocity)."""
    for i in range(velocities.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = _drag(velocities[i, 0], velocities[i, 1], velocities[i, 2], wind[i, 0],
                                                wind[i, 1], wind[i, 2], k)


@compiled(inline="always")
def _power_row(i: int, thrusts: np.ndarray, rot: np.ndarray, vel: np.ndarray, air: np.ndarray, pm: np.ndarray,
               st: np.ndarray, iterations: int) -> bool:
    """eVTOL i's row of `rotor_power`: writes st[i]; whether it crossed the reserve in this step."""
    R = thrusts.shape[1]
    c0, c1, c2, c3, c4, dt, limit = pm[R, 0], pm[R, 1], pm[R, 2], pm[R, 3], pm[R + 1, 0], pm[R + 1, 1], pm[R + 1, 2]
    ax = vel[i, 0] - air[i, 0]
    ay = vel[i, 1] - air[i, 1]
    az = vel[i, 2] - air[i, 2]
    bx = rot[i, 0, 0] * ax + rot[i, 1, 0] * ay + rot[i, 2, 0] * az
    by = rot[i, 0, 1] * ax + rot[i, 1, 1] * ay + rot[i, 2, 1] * az
    bz = rot[i, 0, 2] * ax + rot[i, 1, 2] * ay + rot[i, 2, 2] * az
    v2 = bx * bx + by * by + bz * bz
    induced = 0.0
    profile = 0.0
    useful = 0.0
    shaft = 0.0
    for j in range(R):
        t = max(thrusts[i, j], 0.0)
        vc = pm[j, 0] * bx + pm[j, 1] * by + pm[j, 2] * bz
        vt2 = max(v2 - vc * vc, 0.0)
        vci = max(vc, 0.0)                      # descent: the hover inflow (no vortex-ring model)
        vh2 = t * c0
        x = st[i, 8 + j]
        its = iterations
        if not x > 0.0:                         # cold: below the root (exact in hover), Newton climbs to it
            s0 = vci + math.sqrt(vh2)
            x = vh2 / max(math.sqrt(vt2 + s0 * s0), 1e-300)
            its = max(iterations, 6)
        for _ in range(its):                   # Newton on f = x s - vh2, f' = s + x u / s: one sqrt, one division
            u = vci + x
            s2 = vt2 + u * u
            s = math.sqrt(s2)
            x = x - s * (x * s - vh2) / max(s2 + x * u, 1e-300)
        st[i, 8 + j] = x
        pi = pm[j, 3] * t * x
        p0 = math.sqrt(t) * (c1 * t + c2 * vt2)
        pu = t * vc
        induced += pi
        profile += p0
        useful += pu
        shaft += max(pi + p0 + pu, 0.0)          # a windmilling rotor returns nothing to the battery
    p = shaft * c3
    st[i, 0] = p
    st[i, 1] = induced
    st[i, 2] = profile
    st[i, 3] = useful
    st[i, 4] = c4 * v2 * math.sqrt(v2)
    e = st[i, 5]
    st[i, 5] = e + p * dt
    if p > st[i, 6]:
        st[i, 6] = p
    st[i, 7] += dt
    return e <= limit < st[i, 5]


@compiled(nogil=True)
def rotor_power(thrusts: np.ndarray, rot: np.ndarray, vel: np.ndarray, air: np.ndarray, pm: np.ndarray,
                st: np.ndarray, iterations: int) -> int:
    """One physics step of every rotor's power by momentum theory and every eVTOL's energy; returns how many eVTOLs
    crossed the reserve in this step.

    thrusts (M,R) N; rot (M,3,3) body -> world; vel, air (M,3) velocity and air velocity, m/s. pm (R+2,4): rows
    0..R-1 each rotor's body thrust axis and kappa (induced factor times coaxial factor); row R [1/(2 rho A),
    P0_h / T_h^1.5, K P0_h / (tip_h^2 T_h^0.5), 1/eta]; row R+1 [1/2 rho C_d A, dt, reserve energy J, -]. st (M,8+R)
    in place: electrical power, induced, profile, T V_c (climb, parasite and acceleration), parasite D V, energy,
    peak power, time, then each rotor's induced velocity: the warm start of Glauert's relation (0: none, then at
    least 6 Newton steps), updated by `iterations` Newton steps.
    """
    crossed = 0
    for i in range(thrusts.shape[0]):
        if _power_row(i, thrusts, rot, vel, air, pm, st, iterations):
            crossed += 1
    return crossed


@compiled(nogil=True)
def rotor_lag_power(thrusts: np.ndarray, commands: np.ndarray, gain: float, rot: np.ndarray, vel: np.ndarray,
                    air: np.ndarray, pm: np.ndarray, st: np.ndarray, iterations: int) -> int:
    """`rotor_lag` then `rotor_power` of the lagged thrusts, eVTOL by eVTOL, in one call (the wrench model's step
    with the energy accounting on); returns how many eVTOLs crossed the reserve."""
    crossed = 0
    for i in range(thrusts.shape[0]):
        for j in range(thrusts.shape[1]):
            a = thrusts[i, j]
            thrusts[i, j] = a + (commands[i, j] - a) * gain
        if _power_row(i, thrusts, rot, vel, air, pm, st, iterations):
            crossed += 1
    return crossed
