"""world.World: scene, closed-loop flight with the controller, drag, obstacles, contacts, state, bad input."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from aam_mujoco.physics.control import AttitudeGains, ThrustController, position_hold_acceleration
from aam_mujoco.physics.vehicle import AIR_DENSITY
from aam_mujoco.physics.world import ContactEvent, ObstacleSpec, WorldSpec, build

mujoco = pytest.importorskip("mujoco")   # after aam_mujoco, which chooses the GL backend first

DT = 0.005


def _tilt_deg(rot: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(rot[:, 2, 2], -1.0, 1.0)))


def _fly(world, ctrl, target, seconds, *, v_max=None, guidance_every=10, record=None):
    """Outer PD loop (held for guidance_every steps) -> controller -> world; returns the max tilt flown."""
    V = world.views
    yaw = np.zeros(world.count)
    tilt = 0.0
    accel = None
    for k in range(int(round(seconds / world.timestep))):
        if k % guidance_every == 0:
            accel = position_hold_acceleration(V.positions, V.velocities, target, kp=1.0, kd=2.0, a_max=3.0,
                                               v_max=v_max)
        u = ctrl(accel, yaw, V.rotations, V.angular_velocities, velocities=V.velocities)
        assert np.all(u >= world.vehicle.thrust_min) and np.all(u <= world.vehicle.thrust_max)
        world.set_rotor_thrusts(u)
        world.step()
        tilt = max(tilt, float(_tilt_deg(V.rotations).max()))
        if record is not None:
            record.append(V.positions.copy())
    return tilt


@pytest.fixture(scope="module")
def scene():
    tube = np.column_stack([np.linspace(0.0, 2000.0, 101), 300.0 * np.sin(np.linspace(0.0, 3.0, 101)),
                            np.full(101, 120.0)])
    spec = WorldSpec(positions=[[0.0, 0.0, 120.0], [40.0, 0.0, 120.0], [80.0, 0.0, 120.0]],
                     velocities=[[30.0, 0.0, 0.0]] * 3,
                     obstacles=(ObstacleSpec(50.0, (600.0, 0.0, 120.0)),
                                ObstacleSpec(30.0, (900.0, 80.0, 130.0), velocity=(0.0, -5.0, 0.0), name="drone"),
                                ObstacleSpec(20.0, (1200.0, 0.0, 110.0), waypoints=((1200.0, 100.0, 110.0),),
                                             speed=10.0, appear_time=3.0)),
                     tube_points=tube, tube_radius=150.0, station=(-200.0, -300.0, 0.0))
    return build(spec)


# ------------------------------------------------------------------------------------------------------ the scene
def test_scene_contents(scene):
    m = scene.model
    names = {m.body(b).name for b in range(m.nbody)}
    assert {"evtol0/airframe", "evtol1/airframe", "evtol2/airframe", "obstacle0", "drone", "obstacle2"} <= names
    cams = {m.cam(c).name for c in range(m.ncam)}
    assert {"side", "top", "evtol0/chase", "evtol1/chase", "evtol2/chase"} <= cams
    assert m.opt.timestep == DT and m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert m.vis.global_.offwidth >= 1280 and m.vis.global_.offheight >= 720
    assert m.stat.extent > 2000.0
    assert m.vis.map.zfar * m.stat.extent > 3.0 * 2000.0 and m.vis.map.znear * m.stat.extent <= 1.0
    ground = m.geom("ground")
    assert ground.type[0] == mujoco.mjtGeom.mjGEOM_PLANE and ground.size[0] > 1000.0
    assert m.ntex >= 2 and any(m.light(i).type[0] == mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
                               for i in range(m.nlight))
    # visual-only parts: station and corridor tube do not collide; the tube is translucent
    for g in range(m.ngeom):
        name = m.geom(g).name
        if name.startswith(("station/", "corridor/")):
            assert m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0, name
        if name.startswith("corridor/"):
            assert m.geom_rgba[g, 3] == pytest.approx(0.12)
            assert m.geom_size[g, 0] == pytest.approx(150.0)
    assert any(m.geom(g).name.startswith("corridor/") for g in range(m.ngeom))
    assert scene.vehicle_body_ids.tolist() == [1, 2, 3]


def test_cameras_frame_the_scene(scene):
    """Every tube point and vehicle projects inside the side and top images (16:9, fovy 45)."""
    m, d = scene.model, scene.data
    pts = np.vstack([scene.spec.tube_points, scene.positions])
    for cam in ("side", "top"):
        c = m.cam(cam).id
        pos, rot = d.cam_xpos[c], d.cam_xmat[c].reshape(3, 3)
        local = (pts - pos) @ rot                                # camera frame: looks along -z
        assert np.all(local[:, 2] < 0.0), cam
        ty = math.tan(math.radians(m.cam_fovy[c]) / 2.0)
        assert np.all(np.abs(local[:, 1] / -local[:, 2]) <= ty), cam
        assert np.all(np.abs(local[:, 0] / -local[:, 2]) <= ty * 16.0 / 9.0), cam


def test_initial_state(scene):
    assert np.allclose(scene.positions, scene.spec.positions)
    assert np.allclose(scene.velocities, scene.spec.velocities)
    assert np.allclose(scene.rotations, np.eye(3))
    # motors start at the hover thrust
    assert np.allclose(scene.rotor_thrusts.sum(axis=1), scene.vehicle.weight)
    assert scene.obstacle_active.tolist() == [True, True, False]
    assert scene.obstacle_names == ("obstacle0", "drone", "obstacle2")


# ------------------------------------------------------------------------------------------- closed-loop flight
def test_hover_three_vehicles_holds_position():
    """2 m offset start; after the transient every eVTOL stays within 0.2 m of its hold point for 30 s."""
    hold = np.array([[0.0, 0.0, 60.0], [40.0, 0.0, 60.0], [80.0, 0.0, 60.0]])
    world = build(WorldSpec(positions=hold + np.array([2.0, -1.0, 1.0]) * np.sqrt(4.0 / 6.0)))
    assert np.allclose(np.linalg.norm(world.positions - hold, axis=1), 2.0)
    ctrl = ThrustController(world.vehicle, 3, dt=world.timestep)
    track: list[np.ndarray] = []
    tilt = _fly(world, ctrl, hold, 38.0, record=track)
    err = np.linalg.norm(np.array(track) - hold, axis=2)
    settle = int(8.0 / DT)
    assert err[settle:].max() < 0.2
    assert err[-1].max() < 0.01
    assert tilt < 35.0
    assert world.events == []


def test_horizontal_acceleration_step_is_tracked():
    """Command 2 m/s^2 forward; the acceleration measured from velocity differences is within 5 %."""
    world = build(WorldSpec(positions=[[0.0, 0.0, 80.0]]))
    ctrl = ThrustController(world.vehicle, 1, dt=world.timestep)
    V = world.views
    accel = np.array([[2.0, 0.0, 0.0]])
    vel = []
    for _ in range(int(6.0 / DT)):
        world.set_rotor_thrusts(ctrl(accel, np.zeros(1), V.rotations, V.angular_velocities, velocities=V.velocities))
        world.step()
        vel.append(V.velocities[0].copy())
    vel = np.array(vel)
    i0, i1 = int(2.5 / DT), int(6.0 / DT) - 1                       # window after the transient
    measured = (vel[i1] - vel[i0]) / ((i1 - i0) * DT)
    assert abs(measured[0] - 2.0) / 2.0 < 0.05
    assert abs(measured[1]) < 0.02 and abs(measured[2]) < 0.05        # no side slip, altitude held
    assert abs(world.positions[0, 2] - 80.0) < 0.5


def test_transit_500m_at_30ms():
    start, goal = np.array([[0.0, 0.0, 100.0]]), np.array([[500.0, 0.0, 100.0]])
    world = build(WorldSpec(positions=start))
    ctrl = ThrustController(world.vehicle, 1, dt=world.timestep)
    track: list[np.ndarray] = []
    tilt = _fly(world, ctrl, goal, 45.0, v_max=30.0, record=track)
    track = np.array(track)[:, 0]
    speed = np.linalg.norm(np.diff(track, axis=0), axis=1) / DT
    assert np.all(np.isfinite(track))
    assert 28.0 < speed.max() < 32.0                                  # it did cruise at 30 m/s
    assert np.linalg.norm(track[-1] - goal[0]) < 1.0
    assert tilt < 35.0
    assert np.abs(track[:, 2] - 100.0).max() < 2.0


def test_yaw_step_saturates_yaw_only():
    """A 90 deg heading change exceeds the rotors' yaw authority: yaw is rate-limited, position and level kept."""
    hold = np.array([[0.0, 0.0, 60.0]])
    world = build(WorldSpec(positions=hold))
    ctrl = ThrustController(world.vehicle, 1, dt=world.timestep)
    V = world.views
    heading = []
    for k in range(int(12.0 / DT)):
        if k % 10 == 0:
            accel = position_hold_acceleration(V.positions, V.velocities, hold)
        world.set_rotor_thrusts(ctrl(accel, np.array([math.pi / 2]), V.rotations, V.angular_velocities))
        world.step()
        heading.append(math.atan2(V.rotations[0, 1, 0], V.rotations[0, 0, 0]))
        assert np.linalg.norm(V.positions - hold) < 1e-3 and _tilt_deg(V.rotations)[0] < 0.1
    assert ctrl.allocation_saturated > 100
    assert np.degrees(max(heading)) < 100.0 and abs(np.degrees(heading[-1]) - 90.0) < 1.0


def test_integral_removes_the_offset_of_an_unknown_wind():
    """Wind the controller is not told about: the integral of the acceleration error removes the hold offset."""
    hold = np.array([[0.0, 0.0, 60.0]])
    offsets = {}
    for ki in (0.0, 0.8):
        world = build(WorldSpec(positions=hold, wind=(12.0, 0.0, 0.0)))
        ctrl = ThrustController(world.vehicle, 1, AttitudeGains(integral_gain=ki), dt=world.timestep)
        _fly(world, ctrl, hold, 25.0)
        offsets[ki] = float(np.linalg.norm(world.positions - hold))
    drag = 0.5 * AIR_DENSITY * world.vehicle.drag_area * 144.0 / world.vehicle.mass     # m/s^2, pushes +x
    assert offsets[0.0] == pytest.approx(drag / 1.0, rel=0.1)                         # PD offset = drag / kp
    assert offsets[0.8] < 0.1 * offsets[0.0]


# -------------------------------------------------------------------------------------------------- drag and wind
def test_quadratic_drag_matches_closed_form():
    """Level glide at hover thrust from 30 m/s: v(t) = v0 / (1 + k v0 t / m), k = 1/2 rho CdA."""
    world = build(WorldSpec(positions=[[0.0, 0.0, 200.0]], velocities=[[30.0, 0.0, 0.0]]))
    k = 0.5 * AIR_DENSITY * world.vehicle.drag_area
    world.step()
    f = world.data.xfrc_applied[world.vehicle_body_ids[0], :3]
    assert np.allclose(f, [-k * world.velocities[0, 0] ** 2, 0.0, 0.0], rtol=1e-3)
    world.step(int(10.0 / DT) - 1)
    v = 30.0 / (1.0 + k * 30.0 * world.time / world.vehicle.mass)
    assert world.velocities[0, 0] == pytest.approx(v, rel=2e-3)
    assert abs(world.positions[0, 2] - 200.0) < 1e-6


def test_wind_pushes_a_vehicle_at_rest():
    world = build(WorldSpec(positions=[[0.0, 0.0, 100.0], [50.0, 0.0, 100.0]]))
    world.set_wind(np.array([[0.0, 10.0, 0.0], [-5.0, 0.0, 0.0]]))
    world.step()
    k = 0.5 * AIR_DENSITY * world.vehicle.drag_area
    f = world.data.xfrc_applied[world.vehicle_body_ids, :3]
    assert np.allclose(f, [[0.0, k * 100.0, 0.0], [-k * 25.0, 0.0, 0.0]], rtol=1e-3)
    with pytest.raises(ValueError, match="wind must be finite"):
        world.set_wind([1.0, 2.0])


# ---------------------------------------------------------------------------------------------------- obstacles
def test_obstacle_motion_and_appearance():
    spec = WorldSpec(positions=[[0.0, 0.0, 100.0]],
                     obstacles=(ObstacleSpec(5.0, (100.0, 0.0, 50.0)),
                                ObstacleSpec(5.0, (200.0, 0.0, 50.0), velocity=(2.0, -1.0, 0.5)),
                                ObstacleSpec(5.0, (300.0, 0.0, 50.0), waypoints=((340.0, 0.0, 50.0),
                                                                                  (340.0, 30.0, 50.0)),
                                             speed=10.0, appear_time=2.0)))
    world = build(spec)
    g = [world.model.geom(n).id for n in ("obstacle0", "obstacle1", "obstacle2")]
    assert world.obstacle_active.tolist() == [True, True, False]
    assert world.model.geom_rgba[g[2], 3] == 0.0 and world.model.geom_contype[g[2]] == 0
    world.step(int(1.0 / DT))
    assert world.obstacle_active.tolist() == [True, True, False]
    world.step(int(1.0 / DT))                                    # t = 2 s
    assert world.obstacle_active.tolist() == [True, True, True]
    assert world.model.geom_rgba[g[2], 3] == 1.0 and world.model.geom_contype[g[2]] != 0
    world.step(int(4.5 / DT))                                    # t = 6.5 s
    t = world.time
    pos = world.obstacle_positions
    assert np.allclose(pos[0], [100.0, 0.0, 50.0])
    assert np.allclose(pos[1], [200.0 + 2.0 * t, -t, 50.0 + 0.5 * t])
    # loop 300 -> 340 (40 m) -> (340, 30) (30 m) -> back (50 m): at 65 m it is 25 m up the second leg
    assert np.allclose(pos[2], [340.0, 25.0, 50.0], atol=1e-9)
    world.step(int(6.0 / DT))                                    # t = 12.5 s: 125 m = one loop (120 m) + 5 m
    assert np.allclose(world.obstacle_positions[2], [305.0, 0.0, 50.0], atol=1e-9)
    assert np.allclose(world.obstacle_radii, [5.0, 5.0, 5.0])


def test_obstacles_touch_vehicles_only():
    """An obstacle sunk into the ground or overlapping another makes no contacts; a vehicle in it does."""
    world = build(WorldSpec(positions=[[0.0, 0.0, 100.0]],
                            obstacles=(ObstacleSpec(30.0, (300.0, 0.0, 10.0)), ObstacleSpec(30.0, (320.0, 0.0, 20.0)),
                                       ObstacleSpec(10.0, (0.0, 0.0, 104.0), name="cloud"))))
    assert [(e.time, e.vehicle, e.other) for e in world.events] == [(0.0, 0, "cloud")]   # spawned inside it
    world.step()
    assert world.data.ncon > 0 and world.touching == [(0, "cloud")] and len(world.events) == 1
    assert {(world.model.geom_bodyid[g1], world.model.geom_bodyid[g2]) for g1, g2 in world.data.contact.geom} <= {
        (world.vehicle_body_ids[0], world.model.body("cloud").id), (world.model.body("cloud").id,
                                                                    world.vehicle_body_ids[0])}


def test_hidden_obstacle_makes_no_contact_until_it_appears():
    world = build(WorldSpec(positions=[[0.0, 0.0, 100.0]],
                            obstacles=(ObstacleSpec(10.0, (0.0, 0.0, 100.0), appear_time=0.5, name="ghost"),)))
    world.step(int(0.5 / DT) - 1)
    assert world.events == []
    world.step(2)
    assert [(e.vehicle, e.other) for e in world.events] == [(0, "ghost")]
    assert world.events[0].time == pytest.approx(0.5)


# ----------------------------------------------------------------------------------------------------- contacts
def test_contact_events_once_per_new_pair():
    """A landing, a mid-air touch between two eVTOLs and a fall onto an obstacle; one event per new pair."""
    spec = WorldSpec(positions=[[0.0, 0.0, 1.52], [0.0, 40.0, 100.0], [10.5, 40.0, 100.0], [0.0, 80.0, 100.0]],
                     velocities=[[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 0.0]],
                     obstacles=(ObstacleSpec(20.0, (0.0, 80.0, 75.0), name="rock"),))
    world = build(spec)
    assert world.events == []
    thrust = np.repeat(world.rotor_thrusts[:1], 4, axis=0)            # hover trim ...
    thrust[0] *= 0.9                                                  # ... vehicle 0 settles onto the ground
    thrust[3] = 0.0                                                   # ... vehicle 3 drops onto the rock
    world.set_rotor_thrusts(thrust)
    in_contact = 0
    for _ in range(int(3.0 / DT)):
        world.step()
        in_contact += (0, "ground") in world.touching
    pairs = [(e.vehicle, e.other) for e in world.events]
    assert pairs.count((0, "ground")) == 1 and in_contact > 100         # touching for many steps: one event
    assert (1, "evtol2") in pairs and (2, "evtol1") not in pairs       # a vehicle pair is reported once
    assert (3, "rock") in pairs
    assert len(pairs) <= 6
    assert all(isinstance(e, ContactEvent) and e.time > 0.0 for e in world.events)
    assert all(e.other != f"evtol{e.vehicle}" for e in world.events)
    assert all(b.time >= a.time for a, b in zip(world.events, world.events[1:], strict=False))


# --------------------------------------------------------------------------------------- state, copies, determinism
def _random_flight(world, seed: int, steps: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    ctrl = ThrustController(world.vehicle, world.count, dt=world.timestep)
    V = world.views
    out = np.empty((steps, world.count, 3))
    accel = np.zeros((world.count, 3))
    for k in range(steps):
        if k % 20 == 0:
            accel = rng.normal(0.0, 1.5, (world.count, 3))
        world.set_rotor_thrusts(ctrl(accel, np.zeros(world.count), V.rotations, V.angular_velocities,
                                     velocities=V.velocities))
        world.step()
        out[k] = V.positions
    return out


def test_same_seed_bit_identical():
    spec = WorldSpec(positions=[[0.0, 0.0, 50.0], [30.0, 0.0, 50.0]], wind=(3.0, 1.0, 0.0),
                     obstacles=(ObstacleSpec(5.0, (100.0, 0.0, 50.0), velocity=(1.0, 0.0, 0.0)),))
    a = _random_flight(build(spec), 7, 600)
    b = _random_flight(build(spec), 7, 600)
    c = _random_flight(build(spec), 8, 600)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_get_set_state_and_copy_are_exact():
    spec = WorldSpec(positions=[[0.0, 0.0, 50.0], [30.0, 0.0, 50.0]],
                     obstacles=(ObstacleSpec(5.0, (60.0, 0.0, 50.0), velocity=(0.0, 1.0, 0.0), appear_time=1.0),))
    world = build(spec)
    clean = world.copy()
    _random_flight(world, 1, 300)
    state = world.get_state()
    ahead = _random_flight(world, 2, 300)
    # back to the saved state in the same world, and in a fresh copy: identical continuation
    world.set_state(state)
    assert world.obstacle_active.tolist() == [True]
    again = _random_flight(world, 2, 300)
    twin = world.copy(with_state=False)
    assert twin.time == 0.0 and np.array_equal(twin.get_state(), clean.get_state())
    twin.set_state(state)
    in_twin = _random_flight(twin, 2, 300)
    assert np.array_equal(ahead, again) and np.array_equal(ahead, in_twin)
    world.reset()
    assert world.time == 0.0 and np.array_equal(world.get_state(), clean.get_state()) and world.events == []
    assert world.obstacle_active.tolist() == [False]
    with pytest.raises(ValueError, match="state must be a finite array"):
        world.set_state(state[:-1])


def _restore_by_hand(world, state) -> None:
    """The sequence TwinFlight.restore used before World.restore_vehicle_state (static and constant-velocity movers)."""
    d, m = world.data, world.model
    d.time = state.time
    d.qpos[:] = state.qpos
    d.qvel[:] = state.qvel
    d.act[:] = state.act
    d.ctrl[:] = state.ctrl
    d.qacc_warmstart[:] = state.warmstart
    d.userdata[:] = state.rotors                    # the wrench model's rotor lag state and commands
    obs = world.spec.obstacles
    mocap = np.array([m.body_mocapid[m.body(name).id] for name in world.obstacle_names], dtype=int)
    if mocap.size:
        p0 = np.array([ob.position for ob in obs], dtype=float).reshape(-1, 3)
        v = np.array([ob.velocity for ob in obs], dtype=float).reshape(-1, 3)
        d.mocap_pos[mocap] = p0 + v * state.time
    world.set_state(world.get_state())


_RESTORE_OBSTACLES = (ObstacleSpec(5.0, (60.0, 0.0, 50.0), velocity=(0.0, 1.0, 0.0), appear_time=1.0),
                      ObstacleSpec(6.0, (150.0, 3.0, 52.0)))


def test_vehicle_state_capture_restore_is_exact():
    spec = WorldSpec(positions=[[0.0, 0.0, 50.0], [30.0, 0.0, 50.0]], wind=(2.0, -1.0, 0.0),
                     obstacles=_RESTORE_OBSTACLES + (ObstacleSpec(4.0, (80.0, 0.0, 50.0),
                                                                  waypoints=((80.0, 40.0, 50.0),), speed=5.0),))
    world = build(spec)
    _random_flight(world, 1, 300)
    state = world.vehicle_state()
    assert state.time == world.time and np.array_equal(state.qpos, world.data.qpos)
    assert not np.shares_memory(state.qpos, world.data.qpos) and not np.shares_memory(state.act, world.data.act)
    ahead = _random_flight(world, 2, 300)
    events = list(world.events)
    world.restore_vehicle_state(state)
    assert world.time == state.time and world.events == events          # events are left alone
    again = _random_flight(world, 2, 300)
    fresh = build(spec)
    fresh.restore_vehicle_state(state)
    in_fresh = _random_flight(fresh, 2, 300)
    assert np.array_equal(ahead, again) and np.array_equal(ahead, in_fresh)


@pytest.mark.parametrize("extra", ["none", "far", "touching"])
def test_restore_vehicle_state_equals_the_old_sequence(extra):
    """0 ulp against the hand-made sequence, in a world rebuilt with the same or with one more obstacle."""
    spec = WorldSpec(positions=[[0.0, 0.0, 50.0], [30.0, 0.0, 50.0]], obstacles=_RESTORE_OBSTACLES)
    source = build(spec)
    _random_flight(source, 3, 500)
    state = source.vehicle_state()
    assert source.touching == [] and source.obstacle_active.all()
    extra = {"none": (), "far": (ObstacleSpec(8.0, (500.0, 500.0, 80.0), velocity=(-3.0, 0.0, 0.0)),),
             "touching": (ObstacleSpec(2.0, tuple(state.qpos[7:10] + [0.0, 0.0, 1.0]), name="balloon"),)}[extra]
    rebuilt = WorldSpec(positions=spec.positions, obstacles=spec.obstacles + extra)
    by_hand, by_world = build(rebuilt), build(rebuilt)
    built = list(by_world.events)
    _restore_by_hand(by_hand, state)
    by_world.restore_vehicle_state(state)
    assert by_world.get_state().tobytes() == by_hand.get_state().tobytes()
    for name in ("qacc", "qfrc_constraint", "xpos", "xmat", "qacc_warmstart"):
        assert getattr(by_world.data, name).tobytes() == getattr(by_hand.data, name).tobytes(), name
    assert by_world.touching == by_hand.touching == ([(1, "balloon")] if extra and extra[0].name else [])
    assert by_world.events == by_hand.events == built            # the contacts present at restore raise none
    assert np.array_equal(by_world.obstacle_active, by_hand.obstacle_active)
    if extra and not extra[0].name:              # the new obstacle is where its motion puts it at state.time
        assert np.array_equal(by_world.obstacle_positions[-1], np.add(extra[0].position, -3.0 * np.array(
            [1.0, 0.0, 0.0]) * state.time))
    a, b = _random_flight(by_hand, 4, 300), _random_flight(by_world, 4, 300)
    assert a.tobytes() == b.tobytes()
    if not (extra and extra[0].name):
        source.restore_vehicle_state(state)
        assert np.array_equal(_random_flight(source, 4, 300), b)     # a far obstacle changes nothing


def test_restore_vehicle_state_refuses_bad_shapes():
    two = build(WorldSpec(positions=[[0.0, 0.0, 50.0], [30.0, 0.0, 50.0]]))
    three = build(WorldSpec(positions=[[0.0, 0.0, 50.0], [30.0, 0.0, 50.0], [60.0, 0.0, 50.0]]))
    before = three.get_state()
    with pytest.raises(ValueError, match=r"state\.qpos must be a finite array of shape \(21,\)"):
        three.restore_vehicle_state(two.vehicle_state())
    state = two.vehicle_state()
    with pytest.raises(ValueError, match=r"state\.rotors must be a finite array of shape \(64,\)"):
        two.restore_vehicle_state(dataclasses.replace(state, rotors=state.rotors[:-1]))
    old = build(WorldSpec(positions=[[0.0, 0.0, 50.0], [30.0, 0.0, 50.0]], rotor_model="actuators"))
    with pytest.raises(ValueError, match=r"state\.ctrl must be a finite array of shape \(32,\)"):
        old.restore_vehicle_state(dataclasses.replace(old.vehicle_state(), ctrl=state.ctrl[:-1]))
    with pytest.raises(ValueError, match=r"state\.act must be a finite array of shape \(32,\)"):
        old.restore_vehicle_state(state)                         # a wrench-model state in an actuator world
    with pytest.raises(ValueError, match=r"state\.warmstart"):
        two.restore_vehicle_state(dataclasses.replace(state, warmstart=state.warmstart * np.nan))
    with pytest.raises(ValueError, match=r"state\.time must be finite"):
        two.restore_vehicle_state(dataclasses.replace(state, time=math.inf))
    assert np.array_equal(three.get_state(), before)             # nothing was written


def test_set_time_moves_and_shows_the_obstacles():
    spec = WorldSpec(positions=[[0.0, 0.0, 50.0]],
                     obstacles=(ObstacleSpec(5.0, (100.0, 0.0, 50.0), velocity=(2.0, -1.0, 0.5)),
                                ObstacleSpec(5.0, (300.0, 0.0, 50.0), waypoints=((340.0, 0.0, 50.0),), speed=10.0,
                                             appear_time=5.0)))
    world = build(spec)
    world.set_time(7.5)
    assert world.time == 7.5
    assert np.array_equal(world.obstacle_positions[0], np.array([100.0, 0.0, 50.0]) + np.array([2.0, -1.0, 0.5]) * 7.5)
    assert np.allclose(world.obstacle_positions[1], [305.0, 0.0, 50.0], atol=1e-9)   # 75 m of the 80 m loop
    assert world.obstacle_active.tolist() == [True, True]
    world.set_time(2.0)
    assert world.obstacle_active.tolist() == [True, False]
    assert world.model.geom_rgba[world.model.geom("obstacle1").id, 3] == 0.0
    assert np.array_equal(world.obstacle_positions[0], np.array([100.0, 0.0, 50.0]) + np.array([2.0, -1.0, 0.5]) * 2.0)
    with pytest.raises(ValueError, match="finite time"):
        world.set_time(math.nan)


@pytest.mark.parametrize("t", [0.25, 3.0])
def test_set_time_is_writing_the_clock(t):
    """set_time(t) then flying is bit-identical to writing data.time (the clock wound back or forward)."""
    spec = WorldSpec(positions=[[0.0, 0.0, 50.0], [30.0, 0.0, 50.0]], obstacles=_RESTORE_OBSTACLES)
    a, b = build(spec), build(spec)
    _random_flight(a, 5, 200)
    _random_flight(b, 5, 200)
    a.data.time = t
    b.set_time(t)
    assert _random_flight(a, 6, 400).tobytes() == _random_flight(b, 6, 400).tobytes()
    assert a.get_state().tobytes() == b.get_state().tobytes() and a.events == b.events


def test_set_vehicle_states():
    world = build(WorldSpec(positions=[[0.0, 0.0, 50.0], [30.0, 0.0, 50.0]], yaws=[0.0, 1.0]))
    pos = np.array([[5.0, 5.0, 60.0], [40.0, 2.0, 70.0]])
    vel = np.array([[1.0, 2.0, 3.0], [0.0, -4.0, 0.0]])
    th = 0.4
    rot = np.array([[[math.cos(th), -math.sin(th), 0.0], [math.sin(th), math.cos(th), 0.0], [0.0, 0.0, 1.0]],
                    [[1.0, 0.0, 0.0], [0.0, math.cos(th), -math.sin(th)], [0.0, math.sin(th), math.cos(th)]]])
    world.set_vehicle_states(pos, vel, rot, np.array([[0.1, 0.0, 0.0], [0.0, 0.0, -0.2]]))
    assert np.allclose(world.positions, pos) and np.allclose(world.velocities, vel)
    assert np.allclose(world.rotations, rot, atol=1e-12)
    assert np.allclose(world.angular_velocities, [[0.1, 0.0, 0.0], [0.0, 0.0, -0.2]])
    # without rotations: level, heading kept, no rotation rate
    world.set_vehicle_states(pos, vel)
    r = world.rotations
    assert np.allclose(r[:, 2, 2], 1.0) and np.allclose(world.angular_velocities, 0.0)
    assert np.allclose(np.arctan2(r[:, 1, 0], r[:, 0, 0]), [th, 0.0], atol=1e-12)
    with pytest.raises(ValueError, match=r"positions must be a finite array of shape \(2, 3\)"):
        world.set_vehicle_states(pos[:1], vel)
    with pytest.raises(ValueError, match="velocities"):
        world.set_vehicle_states(pos, vel * np.nan)
    with pytest.raises(ValueError, match="proper rotation"):
        world.set_vehicle_states(pos, vel, 2.0 * rot)


def test_views_are_live_and_read_only_and_properties_copy(scene):
    V = scene.views
    with pytest.raises(ValueError):
        V.positions[0, 0] = 1.0
    p = scene.positions
    p[0, 0] = -1e6
    assert scene.positions[0, 0] != -1e6
    assert np.shares_memory(V.velocities, scene.data.qvel)


def test_thrust_commands_are_clipped():
    world = build(WorldSpec(positions=[[0.0, 0.0, 50.0]]))
    R = world.rotor_count
    cmd = np.linspace(-500.0, 3000.0, R)[None]
    world.set_rotor_thrusts(cmd)
    assert np.allclose(world.rotor_commands[0], np.clip(cmd[0], world.vehicle.thrust_min, world.vehicle.thrust_max))
    with pytest.raises(ValueError, match=r"thrusts must have shape \(1, 16\)"):
        world.set_rotor_thrusts(np.zeros(R))
    with pytest.raises(ValueError, match="NaN"):
        world.set_rotor_thrusts(np.full((1, R), np.nan))


# --------------------------------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("positions, match", [
    (np.zeros((0, 3)), r"shape \(M, 3\) with M >= 1"),
    (np.zeros((2, 2)), r"shape \(M, 3\)"),
    ([[0.0, 0.0, np.nan]], "finite; eVTOL 0"),
    ("abc", "positions must be"),
])
def test_bad_positions(positions, match):
    with pytest.raises(ValueError, match=match):
        WorldSpec(positions=positions)


def test_overlapping_vehicles():
    with pytest.raises(ValueError, match=r"eVTOLs 0 and 2 are 5\.00 m apart"):
        build(WorldSpec(positions=[[0.0, 0.0, 50.0], [100.0, 0.0, 50.0], [3.0, 4.0, 50.0]]))


@pytest.mark.parametrize("kwargs, match", [
    ({"radius": 0.0, "position": (0, 0, 0)}, "radius must be a finite number > 0"),
    ({"radius": -2.0, "position": (0, 0, 0)}, "radius"),
    ({"radius": 1.0, "position": (0, 0)}, "position must be 3 finite"),
    ({"radius": 1.0, "position": (0, 0, 0), "waypoints": ((1, 0, 0),)}, "speed must be > 0"),
    ({"radius": 1.0, "position": (0, 0, 0), "waypoints": ((1, 0, 0),), "speed": 1.0, "velocity": (1, 0, 0)},
     "either velocity"),
    ({"radius": 1.0, "position": (0, 0, 0), "appear_time": -1.0}, "appear_time"),
])
def test_bad_obstacles(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ObstacleSpec(**kwargs)


def test_bad_world_fields():
    pos = [[0.0, 0.0, 50.0]]
    with pytest.raises(ValueError, match="timestep"):
        WorldSpec(positions=pos, timestep=0.0)
    with pytest.raises(ValueError, match="velocities"):
        WorldSpec(positions=pos, velocities=[[1.0, 2.0]])
    with pytest.raises(ValueError, match="yaws"):
        WorldSpec(positions=pos, yaws=[0.0, 1.0])
    with pytest.raises(ValueError, match="tube_radius must be > 0"):
        WorldSpec(positions=pos, tube_points=[[0, 0, 0], [1, 0, 0]])
    with pytest.raises(ValueError, match="tube_points"):
        WorldSpec(positions=pos, tube_points=[[0, 0, 0]], tube_radius=1.0)
    with pytest.raises(ValueError, match="station"):
        WorldSpec(positions=pos, station=(0.0, np.inf, 0.0))
    with pytest.raises(ValueError, match="obstacles\\[0\\] must be an ObstacleSpec"):
        WorldSpec(positions=pos, obstacles=({"radius": 1.0},))
    with pytest.raises(ValueError, match="taken or reserved"):
        build(WorldSpec(positions=pos, obstacles=(ObstacleSpec(1.0, (50, 0, 0), name="a"),
                                                  ObstacleSpec(1.0, (80, 0, 0), name="a"))))
    with pytest.raises(ValueError, match="taken or reserved"):
        build(WorldSpec(positions=pos, obstacles=(ObstacleSpec(1.0, (50, 0, 0), name="ground"),)))
    world = build(WorldSpec(positions=pos))
    with pytest.raises(ValueError, match="n must be an integer >= 1"):
        world.step(0)


@pytest.mark.parametrize("rotor_model", ["wrench", "actuators"])
def test_rotor_commands_with_nan_are_refused_and_change_nothing(rotor_model):
    world = build(WorldSpec(positions=[[0.0, 0.0, 50.0], [30.0, 0.0, 50.0]], rotor_model=rotor_model))
    limits = world.vehicle.thrust_max
    world.set_rotor_thrusts(np.stack([limits * 0.4, limits * 2.0]))          # the second row clipped to the limits
    before = world.rotor_commands.copy()
    np.testing.assert_array_equal(before, np.stack([limits * 0.4, limits]))
    bad = np.stack([limits * 0.5, limits * 0.5])
    bad[1, 3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        world.set_rotor_thrusts(bad)
    np.testing.assert_array_equal(world.rotor_commands, before)
    with pytest.raises(ValueError, match="shape"):
        world.set_rotor_thrusts(limits)
    world.set_rotor_thrusts((limits * 0.5).reshape(1, -1).repeat(2, axis=0).tolist())   # nested lists are arrays
    np.testing.assert_array_equal(world.rotor_commands, np.stack([limits * 0.5] * 2))
