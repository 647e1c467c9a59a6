"""physics.broadphase.ContactGate at fleet size (its sort-and-sweep gap from _SWEEP_FROM eVTOLs): the gap against a
brute force over every pair, and a fleet flight whose contacts and bytes equal those of the same flight with the gate
switched off."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from aam_mujoco.physics import broadphase
from aam_mujoco.physics.world import ObstacleSpec, WorldSpec, build
from tests.helpers.gate import assert_gate_is_exact


def brute_gap(gate: broadphase.ContactGate, q: np.ndarray, centres: np.ndarray) -> float:
    r = gate.radius
    i, j = np.triu_indices(q.shape[0], 1)
    pair = float(np.sqrt(((q[i] - q[j]) ** 2).sum(axis=1)).min()) - 2.0 * r
    obstacle = float((np.linalg.norm(q[:, None] - centres[None], axis=2) - gate._obs_r - r).min())
    return min(float(q[:, 2].min()) - r - gate.floor, pair, obstacle) - broadphase._MARGIN


@pytest.mark.parametrize("m", [63, 64, 300])
def test_gap_equals_the_brute_force(m: int) -> None:
    model = mujoco.MjModel.from_xml_string("<mujoco/>")
    gate = broadphase.ContactGate(model, 4.5, 12.0, 0.0, np.array([6.0, 9.0]), np.zeros(2), np.array([0, 1]))
    rng = np.random.default_rng(m)
    centres = rng.uniform(-500.0, 500.0, (2, 3))
    for q in (rng.uniform(-400.0, 400.0, (m, 3)),
              np.column_stack([np.arange(m) * 30.0, np.zeros(m), np.full(m, 80.0)])[::-1].copy()):
        assert gate.gap(q, centres) == pytest.approx(brute_gap(gate, q, centres), rel=1e-12, abs=1e-9)


def test_fleet_gate_changes_no_number(monkeypatch) -> None:
    """70 eVTOLs (the sweep's gap): two of them sink onto an obstacle; the same bytes and contact events as the
    flight without the gate."""
    grid = [[30.0 * (k % 10), 30.0 * (k // 10), 80.0] for k in range(70)]

    def flight() -> tuple[bytes, list, int]:
        spec = WorldSpec(positions=grid, timestep=0.01, obstacles=(ObstacleSpec(6.0, (0.0, 0.0, 62.0)),),
                         visual=False)
        world = build(spec)
        thrust = np.full((70, world.vehicle.rotor_count), 0.55 * float(world.vehicle.thrust_max[0]))
        thrust[0] = 0.3 * float(world.vehicle.thrust_max[0])       # vehicle 0 sinks onto the obstacle
        skipped = 0
        for _ in range(400):
            world.set_rotor_thrusts(thrust)
            world.step()
            skipped += world._gate.clear
        return world.get_state().tobytes(), list(world.events), skipped

    assert_gate_is_exact(flight, monkeypatch, min_skipped=50)
