"""ThrustController.hold + thrusts (the thrust vector once per held command) against a call every step, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from aam_mujoco.physics.control import AttitudeGains, ThrustController
from aam_mujoco.physics.vehicle import load_vehicle


def _states(rng: np.random.Generator, M: int, steps: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Random attitudes (rotations about a random axis, up to ~0.6 rad) and body rates."""
    out = []
    for _ in range(steps):
        axis = rng.normal(size=(M, 3))
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        angle = rng.uniform(0.0, 0.6, M)[:, None, None]
        K = np.zeros((M, 3, 3))
        K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -axis[:, 2], axis[:, 1], -axis[:, 0]
        K -= K.transpose(0, 2, 1)
        R = np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * (K @ K)
        out.append((R, rng.normal(0.0, 0.8, (M, 3))))
    return out


@pytest.mark.parametrize("integral", [0.0, 0.5])
def test_hold_then_thrusts_equals_a_call_every_step(integral: float) -> None:
    params = load_vehicle()[1]
    M = 4
    gains = AttitudeGains(integral_gain=integral)
    every, held = (ThrustController(params, M, gains=gains, dt=0.01) for _ in range(2))
    rng = np.random.default_rng(3)
    for command in range(6):
        accel = rng.normal(0.0, 2.0 if command % 2 else 8.0, (M, 3))    # the large ones saturate
        yaw = rng.uniform(-np.pi, np.pi, M)
        held.hold(accel, yaw)
        if command == 3:
            every.reset()
            held.reset()
        for R, W in _states(rng, M, 5):
            want = every(accel, yaw, R, W)
            got = held.thrusts(R, W)
            assert np.array_equal(got, want)
            assert np.array_equal(held.saturated, every.saturated)
    assert held.allocation_saturated == every.allocation_saturated > 0


def test_thrusts_needs_a_command() -> None:
    ctrl = ThrustController(load_vehicle()[1], 2, dt=0.01)
    with pytest.raises(RuntimeError, match="hold"):
        ctrl.thrusts(np.tile(np.eye(3), (2, 1, 1)), np.zeros((2, 3)))
