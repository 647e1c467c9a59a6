"""The headless world (WorldSpec.visual = False): the same masses, inertias and collision geoms as the rendering
world, so the same trajectories and contact events bit for bit; only the visual-only geoms and unused sites go."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from aam_mujoco.flight.step import Flight
from aam_mujoco.physics.scene import strip_visual, visual_only
from aam_mujoco.physics.vehicle import load_vehicle_spec
from aam_mujoco.physics.world import ObstacleSpec, WorldSpec, build
from aam_mujoco.util.paths import asset

mujoco = pytest.importorskip("mujoco")

_CONTACTS = WorldSpec(positions=[[0.0, 0.0, 1.52], [0.0, 40.0, 100.0], [10.5, 40.0, 100.0], [0.0, 80.0, 100.0]],
                      velocities=[[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 0.0]],
                      obstacles=(ObstacleSpec(20.0, (0.0, 80.0, 75.0), name="rock"),),
                      tube_points=[[0.0, 0.0, 100.0], [500.0, 0.0, 100.0]], tube_radius=60.0, timestep=0.005)


def _collision_geoms(model: mujoco.MjModel) -> list[tuple]:
    """Every geom that can touch something, in model order: name, body, type, size, pose, contact bits, friction."""
    rows = []
    for g in np.flatnonzero((model.geom_contype != 0) | (model.geom_conaffinity != 0)):
        rows.append((model.geom(g).name, int(model.geom_bodyid[g]), int(model.geom_type[g]),
                     model.geom_size[g].tolist(), model.geom_pos[g].tolist(), model.geom_quat[g].tolist(),
                     int(model.geom_contype[g]), int(model.geom_conaffinity[g]), model.geom_friction[g].tolist()))
    return rows


@pytest.mark.parametrize("rotor_model", ["wrench", "actuators"])
def test_headless_world_has_the_same_bodies_and_collision_geoms(rotor_model):
    """Masses, inertias, CoMs, dofs and the collision geoms equal exactly; fewer geoms, no sites for the wrench."""
    full = build(dataclasses.replace(_CONTACTS, rotor_model=rotor_model))
    bare = build(dataclasses.replace(_CONTACTS, rotor_model=rotor_model, visual=False))
    a, b = full.model, bare.model
    for name in ("body_mass", "body_inertia", "body_ipos", "body_iquat", "body_subtreemass", "dof_M0",
                 "dof_invweight0", "body_invweight0", "qpos0"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert a.stat.meaninertia == b.stat.meaninertia and a.stat.meanmass == b.stat.meanmass
    assert (a.nbody, a.nv, a.nu, a.na, a.nuserdata) == (b.nbody, b.nv, b.nu, b.na, b.nuserdata)
    assert _collision_geoms(a) == _collision_geoms(b)
    assert b.ngeom < a.ngeom
    assert not any(b.geom(g).name.startswith(("station/", "corridor/")) for g in range(b.ngeom))
    assert b.nsite == (0 if rotor_model == "wrench" else a.nsite)
    assert a.ncam == 2 + 4 and b.ncam == 2                            # side, top (+ a chase camera per vehicle)
    assert full.vehicle.rotor_count == bare.vehicle.rotor_count
    assert np.array_equal(full.vehicle.rotor_positions, bare.vehicle.rotor_positions)


def _contact_flight(world) -> tuple[np.ndarray, list]:
    """The landing, mid-air touch and fall onto a rock of test_world's contact test; (steps, nq + nv + nu) states."""
    thrust = np.repeat(world.rotor_thrusts[:1], 4, axis=0)
    thrust[0] *= 0.9
    thrust[3] = 0.0
    world.set_rotor_thrusts(thrust)
    d = world.data
    out = []
    for _ in range(int(2.5 / world.timestep)):
        world.step()
        out.append(np.concatenate([d.qpos, d.qvel, d.act, d.userdata]))
    return np.array(out), list(world.events)


@pytest.mark.parametrize("rotor_model", ["wrench", "actuators"])
def test_headless_world_flies_through_contacts_bit_for_bit(rotor_model):
    """With the ground, vehicle-vehicle and obstacle contacts: the same states every step and the same events."""
    spec = dataclasses.replace(_CONTACTS, rotor_model=rotor_model)
    states, events = _contact_flight(build(spec))
    states_h, events_h = _contact_flight(build(dataclasses.replace(spec, visual=False)))
    assert {(e.vehicle, e.other) for e in events} >= {(0, "ground"), (1, "evtol2"), (3, "rock")}
    assert events_h == events
    assert np.array_equal(states_h, states)


def test_headless_three_obstacles_flight_is_bit_identical(three):
    """The shipped scenario's flight (field, safety filter, controller, physics): the same qpos/qvel every slot."""
    runs = []
    for visual in (True, False):
        flight = Flight(three, visual=visual)
        d = flight.world.data
        states = []
        for _ in range(4):
            flight.fly_slot(three.gains())
            states.append(np.concatenate([d.qpos, d.qvel, d.userdata]))
        runs.append(np.array(states))
    assert np.array_equal(runs[0], runs[1])


def test_visual_only_is_what_neither_touches_nor_weighs():
    """In the shipped asset: the fuselage, canopy, stripe, lights and skid tips; not the mass blocks or the discs."""
    spec = load_vehicle_spec(asset("evtol.xml"))
    names = {g.name for g in spec.geoms if visual_only(g)}
    assert {"fuselage", "canopy", "stripe", "beacon"} <= names
    assert not names & {"battery", "payload", "cabin", "disc0", "arm0", "skid_left"}
    count = sum(visual_only(g) for g in spec.geoms)
    sites, cameras = len(spec.sites), len(spec.cameras)
    assert cameras == 1                                               # the chase camera
    assert strip_visual(spec, sites=True) == count + sites + cameras
    assert not any(visual_only(g) for g in spec.geoms) and len(spec.sites) == 0 and len(spec.cameras) == 0


def test_visual_must_be_a_bool():
    """WorldSpec.visual refuses anything but True or False."""
    with pytest.raises(ValueError, match="visual"):
        WorldSpec(positions=[[0.0, 0.0, 10.0]], visual="no")


def test_runner_builds_the_headless_world_unless_it_renders(three, monkeypatch):
    """runner.run without a video flies a headless world (no visual-only geoms, no sites)."""
    import aam_mujoco.flight.runner as runner

    built = []

    class Recording(Flight):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            built.append(self.world)

    monkeypatch.setattr(runner, "Flight", Recording)
    runner.run(three, slots=1, comm=False)
    assert len(built) == 1 and not built[0].spec.visual and built[0].model.nsite == 0
