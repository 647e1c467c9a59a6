"""control.ThrustController against an independent textbook implementation, limits, priorities, anti-windup."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aam_mujoco.physics.control import (
    AttitudeGains,
    ThrustController,
    _gyroscopic_coefficients,
    lag_aware_gains,
    position_hold_acceleration,
)
from aam_mujoco.physics.vehicle import AIR_DENSITY, load_vehicle


@pytest.fixture(scope="module")
def params():
    return load_vehicle()[1]


def _rotations(rng: np.random.Generator, n: int, scale: float) -> np.ndarray:
    """Random rotation matrices exp([w]x) with |w| ~ scale (Rodrigues)."""
    w = rng.normal(0.0, scale, (n, 3))
    th = np.linalg.norm(w, axis=1)[:, None, None]
    k = w / np.linalg.norm(w, axis=1, keepdims=True)
    K = np.zeros((n, 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    K = K - K.transpose(0, 2, 1)
    return np.eye(3) + np.sin(th) * K + (1.0 - np.cos(th)) * K @ K


def _textbook(p, ctrl, a, yaw, R, W):
    """Lee, Leok & McClamroch: [T, tau] from the thrust vector, written out directly (no saturation)."""
    J = np.asarray(p.inertia_matrix)
    f = p.mass * (a + [0.0, 0.0, p.gravity])
    b3 = f / np.linalg.norm(f, axis=1, keepdims=True)
    b1c = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=1)
    b2 = np.cross(b3, b1c)
    b2 /= np.linalg.norm(b2, axis=1, keepdims=True)
    b1 = np.cross(b2, b3)
    Rd = np.stack([b1, b2, b3], axis=2)
    E = np.einsum("nji,njk->nik", Rd, R) - np.einsum("nji,njk->nik", R, Rd)
    eR = 0.5 * np.stack([E[:, 2, 1], E[:, 0, 2], E[:, 1, 0]], axis=1)
    tau = -(eR * ctrl.kp) @ J.T - (W * ctrl.kd) @ J.T + np.cross(W, W @ J.T)
    T = np.einsum("ni,ni->n", f, R[:, :, 2])
    return np.column_stack([T, tau])


def test_lag_aware_gains_place_the_poles():
    for w, z, tau in ((4.0, 0.7, 0.08), (1.5, 0.8, 0.08), (6.0, 0.9, 0.05)):
        kp, kd = lag_aware_gains(w, z, tau)
        roots = np.roots([tau, 1.0, kd, kp])
        p = 1.0 / tau - 2.0 * z * w
        expected = np.array([-p, w * (-z + 1j * math.sqrt(1 - z * z)), w * (-z - 1j * math.sqrt(1 - z * z))])
        assert np.allclose(np.sort_complex(roots), np.sort_complex(expected), atol=1e-8)
    assert lag_aware_gains(3.0, 0.5, 0.0) == (9.0, 3.0)
    with pytest.raises(ValueError, match="too fast for the motor time constant"):
        lag_aware_gains(10.0, 0.7, 0.08)


def test_gyroscopic_coefficients():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(3, 3))
    J = A @ A.T + 3.0 * np.eye(3)
    C = _gyroscopic_coefficients(J)
    W = rng.normal(size=(50, 3))
    q = np.column_stack([W * W, W * np.roll(W, -1, axis=1)])
    assert np.allclose(q @ C, np.cross(W, W @ J.T), atol=1e-12)


def test_wrench_equals_textbook_controller(params):
    rng = np.random.default_rng(4)
    M = 40
    R = _rotations(rng, M, 0.05)
    W = rng.normal(0.0, 0.05, (M, 3))
    a = rng.normal(0.0, 0.5, (M, 3))
    yaw = np.arctan2(R[:, 1, 0], R[:, 0, 0]) + rng.normal(0.0, 0.005, M)
    probe = ThrustController(params, M)
    demand = _textbook(params, probe, a, yaw, R, W)
    plain = demand @ np.asarray(params.allocation_pinv).T
    ok = np.all((plain >= params.thrust_min) & (plain <= params.thrust_max), axis=1)
    assert ok.sum() >= 10
    ctrl = ThrustController(params, int(ok.sum()))
    u = ctrl(a[ok], yaw[ok], R[ok], W[ok])
    assert ctrl.allocation_saturated == 0           # inside the rotor limits: plain A^+ allocation
    wrench = u @ np.asarray(params.allocation).T
    assert np.allclose(wrench, demand[ok], rtol=1e-9, atol=1e-6)


def test_batched_equals_single(params):
    rng = np.random.default_rng(5)
    M = 4
    R = _rotations(rng, M, 0.3)
    W = rng.normal(0.0, 0.3, (M, 3))
    a = rng.normal(0.0, 4.0, (M, 3))
    v = rng.normal(0.0, 20.0, (M, 3))
    yaw = rng.uniform(-math.pi, math.pi, M)
    batched = ThrustController(params, M)(a, yaw, R, W, velocities=v, wind=np.array([3.0, -2.0, 0.0]))
    for i in range(M):
        single = ThrustController(params, 1)(a[i:i + 1], yaw[i:i + 1], R[i:i + 1], W[i:i + 1],
                                            velocities=v[i:i + 1], wind=np.array([3.0, -2.0, 0.0]))
        assert np.allclose(single, batched[i:i + 1], rtol=1e-12, atol=1e-9)


def test_drag_feed_forward(params):
    """With velocities, the collective grows by the drag the vehicle will meet: F = 1/2 rho CdA |v - w| (v - w)."""
    ctrl = ThrustController(params, 1)
    R, W, yaw = np.eye(3)[None], np.zeros((1, 3)), np.zeros(1)
    a = np.zeros((1, 3))
    climb = np.array([[0.0, 0.0, 10.0]])
    still = ctrl(a, yaw, R, W) @ np.asarray(params.allocation).T
    moving = ctrl(a, yaw, R, W, velocities=climb) @ np.asarray(params.allocation).T
    headwind = ctrl(a, yaw, R, W, velocities=climb, wind=np.array([0.0, 0.0, 10.0])) @ np.asarray(
        params.allocation).T
    assert still[0, 0] == pytest.approx(params.weight)
    assert moving[0, 0] - still[0, 0] == pytest.approx(0.5 * AIR_DENSITY * params.drag_area * 100.0, rel=1e-9)
    assert headwind[0, 0] == pytest.approx(still[0, 0])


def test_thrusts_never_leave_limits(params):
    rng = np.random.default_rng(6)
    M = 64
    ctrl = ThrustController(params, M, AttitudeGains(integral_gain=0.5))
    for _ in range(30):
        R = _rotations(rng, M, 1.5)
        W = rng.normal(0.0, 3.0, (M, 3))
        a = rng.normal(0.0, 30.0, (M, 3))
        yaw = rng.uniform(-10.0, 10.0, M)
        v = rng.normal(0.0, 60.0, (M, 3))
        u = ctrl(a, yaw, R, W, velocities=v)
        assert u.shape == (M, params.rotor_count)
        assert np.all(np.isfinite(u))
        assert np.all(u >= params.thrust_min) and np.all(u <= params.thrust_max)


def test_altitude_first_tilt_and_collective_limits(params):
    """A huge horizontal demand keeps the vertical thrust and tilts by at most max_tilt."""
    gains = AttitudeGains(max_tilt=math.radians(30.0))
    ctrl = ThrustController(params, 1, gains)
    R, W, yaw = np.eye(3)[None], np.zeros((1, 3)), np.zeros(1)
    wrench = ctrl(np.array([[50.0, 0.0, 0.0]]), yaw, R, W) @ np.asarray(params.allocation).T
    assert wrench[0, 0] == pytest.approx(params.weight, rel=1e-9)          # T = f . e3: vertical kept
    assert wrench[0, 2] > 0.0 and abs(wrench[0, 1]) < 1e-6                 # pitch nose-down towards +x
    # the desired attitude it drives to is 30 deg: at that attitude the attitude error (and pitch torque) vanishes
    th = gains.max_tilt
    R30 = np.array([[[math.cos(th), 0.0, math.sin(th)], [0.0, 1.0, 0.0], [-math.sin(th), 0.0, math.cos(th)]]])
    w30 = ctrl(np.array([[50.0, 0.0, 0.0]]), yaw, R30, W) @ np.asarray(params.allocation).T
    assert abs(w30[0, 2]) < 1e-6
    assert w30[0, 0] == pytest.approx(params.weight / math.cos(th), rel=1e-9)
    # a vertical demand beyond the collective limit is capped
    up = ctrl(np.array([[0.0, 0.0, 40.0]]), yaw, R, W) @ np.asarray(params.allocation).T
    assert up[0, 0] == pytest.approx(ctrl.collective_limit, rel=1e-9)
    # a dive beyond free fall keeps a minimum collective
    down = ctrl(np.array([[0.0, 0.0, -40.0]]), yaw, R, W) @ np.asarray(params.allocation).T
    assert down[0, 0] == pytest.approx(gains.min_collective * params.weight, rel=1e-9)


def test_norm_limit_shrinks_horizontal_first(params):
    """Near the collective limit the horizontal part shrinks so that |f| stays within the limit."""
    ctrl = ThrustController(params, 1)
    th = math.radians(10.0)
    R = np.array([[[math.cos(th), 0.0, math.sin(th)], [0.0, 1.0, 0.0], [-math.sin(th), 0.0, math.cos(th)]]])
    fz = 0.97 * ctrl.collective_limit
    az = fz / params.mass - params.gravity
    T = (ctrl(np.array([[30.0, 0.0, az]]), np.zeros(1), R, np.zeros((1, 3))) @ np.asarray(params.allocation).T)[0, 0]
    fx = math.sqrt(ctrl.collective_limit ** 2 - fz ** 2)
    assert T == pytest.approx(fx * math.sin(th) + fz * math.cos(th), rel=1e-6)


def test_allocation_priority_keeps_collective_and_roll_pitch(params):
    """A yaw demand that cannot be met is scaled down; collective and roll/pitch torques are delivered exactly."""
    ctrl = ThrustController(params, 1)
    R = np.eye(3)[None]
    W = np.array([[0.3, -0.2, 0.0]])
    a = np.zeros((1, 3))
    yaw = np.array([1.5])                                  # 86 deg heading error: far more yaw than the rotors have
    demand = _textbook(params, ctrl, a, yaw, R, W)[0]
    u = ctrl(a, yaw, R, W)
    got = (u @ np.asarray(params.allocation).T)[0]
    assert ctrl.allocation_saturated == 1
    assert np.allclose(got[:3], demand[:3], rtol=1e-9, atol=1e-6)
    assert 0.0 < got[3] / demand[3] < 1.0
    assert np.isclose(u, params.thrust_max).any() or np.isclose(u, params.thrust_min).any()
    # roll/pitch demand too big as well: collective kept, roll/pitch scaled with its direction kept, no yaw left
    W = np.array([[6.0, -4.0, 0.0]])
    demand = _textbook(params, ctrl, a, yaw, R, W)[0]
    got = (ctrl(a, yaw, R, W) @ np.asarray(params.allocation).T)[0]
    assert got[0] == pytest.approx(demand[0], rel=1e-9)
    k = got[1] / demand[1]
    assert 0.0 < k < 1.0 and got[2] / demand[2] == pytest.approx(k, rel=1e-9)


def test_integral_is_clamped_and_frozen_while_saturated(params):
    gains = AttitudeGains(integral_gain=2.0, integral_limit=0.5)
    ctrl = ThrustController(params, 2, gains, dt=0.01)
    R, W, yaw = np.repeat(np.eye(3)[None], 2, axis=0), np.zeros((2, 3)), np.zeros(2)
    v = np.zeros((2, 3))
    # vehicle 0: feasible demand never achieved (v stays 0) -> integral grows to the clamp;
    # vehicle 1: demand above the collective limit (saturated) -> no integration
    a = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 40.0]])
    for _ in range(200):
        ctrl(a, yaw, R, W, velocities=v)
    I = ctrl.integral
    assert np.allclose(I[0], [0.5, 0.0, 0.0])
    assert np.allclose(I[1], 0.0)
    assert ctrl.saturated.tolist() == [False, True]
    ctrl.reset()
    assert np.allclose(ctrl.integral, 0.0)


def test_position_hold_acceleration():
    pos = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    vel = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0]])
    tgt = np.array([[0.5, 0.0, 0.0], [1000.0, 0.0, 0.0]])
    a = position_hold_acceleration(pos, vel, tgt, kp=1.0, kd=2.0, a_max=3.0)
    assert np.allclose(a[0], [0.5, -2.0, 0.0])                       # kp e + kd (0 - v), inside the limit
    assert np.linalg.norm(a[1]) == pytest.approx(3.0)               # norm-limited
    # with v_max: closing speed limited; at cruise the vehicle is not asked to go faster
    a = position_hold_acceleration(pos[1:], np.array([[30.0, 0.0, 0.0]]), tgt[1:], kp=1.0, kd=2.0, a_max=3.0,
                                   v_max=30.0)
    assert np.allclose(a, 0.0, atol=1e-12)
    with pytest.raises(ValueError, match="kp, kd and a_max"):
        position_hold_acceleration(pos, vel, tgt, kp=-1.0)


def test_bad_inputs(params):
    for count in (0, -3, 2.5, True):
        with pytest.raises(ValueError, match="count must be a positive integer"):
            ThrustController(params, count)
    with pytest.raises(ValueError, match="dt must be"):
        ThrustController(params, 1, dt=0.0)
    with pytest.raises(ValueError, match="bandwidth=.*too fast"):
        ThrustController(params, 1, AttitudeGains(bandwidth=12.0))
    with pytest.raises(ValueError, match="max_tilt"):
        AttitudeGains(max_tilt=2.0)
    with pytest.raises(ValueError, match="damping"):
        AttitudeGains(damping=0.0)
    with pytest.raises(ValueError, match="collective_fraction"):
        AttitudeGains(collective_fraction=1.5)
    ctrl = ThrustController(params, 2)
    eye = np.repeat(np.eye(3)[None], 2, axis=0)
    with pytest.raises(ValueError, match=r"accel must have shape \(2, 3\)"):
        ctrl(np.zeros((3, 3)), np.zeros(2), eye, np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"rotations must have shape \(2, 3, 3\)"):
        ctrl(np.zeros((2, 3)), np.zeros(2), eye[:1], np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"angular_velocities must have shape \(2, 3\)"):
        ctrl(np.zeros((2, 3)), np.zeros(2), eye, np.zeros(3))
    # plain lists are accepted
    u = ctrl([[0.0, 0.0, 0.0]] * 2, [0.0, 0.0], eye.tolist(), [[0.0, 0.0, 0.0]] * 2)
    assert np.allclose(u.sum(axis=1), params.weight)
