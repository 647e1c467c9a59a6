"""The eVTOL asset and vehicle.read_vehicle: mass properties, rotors, allocation, and asset errors."""

from __future__ import annotations

import re

import numpy as np
import pytest

from aam_mujoco.physics.vehicle import AssetError, load_vehicle, load_vehicle_spec, read_vehicle
from aam_mujoco.physics.world import WorldSpec, build
from aam_mujoco.util import paths

mujoco = pytest.importorskip("mujoco")   # after aam_mujoco, which chooses the GL backend first


@pytest.fixture(scope="module")
def standalone():
    return load_vehicle()


def _asset_text() -> str:
    return paths.asset("evtol.xml").read_text()


def test_mass_and_inertia_are_mujocos(standalone):
    model, p = standalone
    root = model.body("airframe").id
    assert p.mass == pytest.approx(model.body_subtreemass[root], rel=1e-12)
    # the composite tensor has MuJoCo's principal moments, and rotating it by body_iquat diagonalises it
    assert np.allclose(np.sort(np.linalg.eigvalsh(p.inertia_matrix)), np.sort(model.body_inertia[root]), rtol=1e-10)
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, model.body_iquat[root])
    rot = rot.reshape(3, 3)
    assert np.allclose(rot.T @ p.inertia_matrix @ rot, np.diag(model.body_inertia[root]), atol=1e-8)
    assert np.allclose(p.com, model.body_ipos[root], atol=1e-12)
    assert np.linalg.norm(p.com) < 1e-9          # the asset puts the CoM at the body origin


def test_mass_inertia_from_geoms_only():
    # no hand-written <inertial>: the compiler derives everything from the geoms
    assert "<inertial" not in re.sub(r"<!--.*?-->", "", _asset_text(), flags=re.S)
    spec = load_vehicle_spec()
    assert not spec.body("airframe").explicitinertial


def test_class_figures(standalone):
    """Checked against the class: VoloCity MTOM 900 kg, Volocopter 2X rotor span ~9.2 m, T/W ~2."""
    model, p = standalone
    assert 880.0 <= p.mass <= 920.0
    assert p.rotor_count >= 8
    assert 1.9 <= p.thrust_to_weight <= 2.1
    discs = [g for g in range(model.ngeom) if model.geom(g).name.startswith("disc")]
    radius = float(model.geom_size[discs[0], 0])
    span = 2.0 * (np.linalg.norm(p.rotor_positions[:, :2], axis=1).max() + radius)
    assert 8.5 <= span <= 9.5
    # radii of gyration of a ~9 m multirotor: about 1.5 m (roll/pitch) and 2 m (yaw)
    gyration = np.sqrt(p.inertia / p.mass)
    assert np.all((gyration > 1.0) & (gyration < 2.5))
    assert p.inertia[2] > max(p.inertia[0], p.inertia[1])
    assert 0.05 <= p.motor_time_constant <= 0.1
    assert p.drag_area > 0.0


def test_rotors_are_balanced(standalone):
    _, p = standalone
    assert np.allclose(p.rotor_axes, [0.0, 0.0, 1.0])
    assert np.all(np.abs(p.yaw_coefficients) > 0.0)
    assert p.yaw_coefficients.sum() == pytest.approx(0.0, abs=1e-12)
    assert np.allclose(p.rotor_positions[:, :2].sum(axis=0), 0.0, atol=1e-9)


def test_allocation_reproduces_feasible_wrenches(standalone):
    _, p = standalone
    A, Ainv = np.asarray(p.allocation), np.asarray(p.allocation_pinv)
    rng = np.random.default_rng(1)
    for _ in range(20):
        w = np.array([rng.uniform(0.5, 1.5) * p.weight, *rng.normal(0.0, 500.0, 3)])
        assert np.allclose(A @ Ainv @ w, w, rtol=1e-10, atol=1e-8)
    # the map itself from the geometry: F_z = sum T, tau = sum p x (T a) + c T a
    T = rng.uniform(p.thrust_min, p.thrust_max)
    torque = (np.cross(p.rotor_positions, p.rotor_axes) + p.yaw_coefficients[:, None] * p.rotor_axes).T @ T
    assert np.allclose(A @ T, [T @ p.rotor_axes[:, 2], *torque])


def test_allocation_matches_mujoco_actuator_forces():
    """Apply thrusts in a prefixed world, let MuJoCo compute qfrc_actuator, compare the wrench."""
    world = build(WorldSpec(positions=[[0.0, 0.0, 80.0], [60.0, 0.0, 80.0]], yaws=[0.3, -1.1],
                            rotor_model="actuators"))
    m, d = world.model, world.data
    p = read_vehicle(m, "evtol1/")
    rng = np.random.default_rng(2)
    quat = rng.normal(size=4)
    d.qpos[7:14][3:7] = quat / np.linalg.norm(quat)       # vehicle 1 in an arbitrary attitude
    thrusts = rng.uniform(p.thrust_min, p.thrust_max, (2, p.rotor_count))
    d.ctrl[:] = thrusts.ravel()
    d.act[:] = thrusts.ravel()                             # motor filters settled: force = act = ctrl
    mujoco.mj_forward(m, d)
    force_world = d.qfrc_actuator[6:9]                     # free joint: world-frame force at the body origin
    torque_body = d.qfrc_actuator[9:12]                    # ... and body-frame torque
    rot = d.xmat[world.vehicle_body_ids[1]].reshape(3, 3)
    force_body = rot.T @ force_world
    wrench = np.asarray(p.allocation) @ thrusts[1]
    assert np.allclose(force_body[:2], 0.0, atol=1e-8)
    assert force_body[2] == pytest.approx(wrench[0], rel=1e-12)
    assert np.allclose(torque_body, wrench[1:], rtol=1e-10, atol=1e-8)


def test_prefixed_read_equals_standalone(standalone):
    _, p = standalone
    world = build(WorldSpec(positions=[[0.0, 0.0, 50.0], [30.0, 0.0, 50.0], [60.0, 0.0, 50.0]],
                            rotor_model="actuators"))
    for i in range(3):
        q = read_vehicle(world.model, f"evtol{i}/")
        assert q.body == f"evtol{i}/airframe"
        assert q.actuators[0] == f"evtol{i}/rotor0"
        for name in ("inertia_matrix", "rotor_positions", "rotor_axes", "thrust_max", "yaw_coefficients",
                     "allocation"):
            assert np.allclose(getattr(q, name), getattr(p, name), atol=1e-10), name
        assert q.mass == p.mass and q.drag_area == p.drag_area


def test_params_are_read_only(standalone):
    _, p = standalone
    with pytest.raises(ValueError):
        p.thrust_max[0] = 0.0


# ---------------------------------------------------------------------------------------------------------- errors
def test_missing_asset_names_the_file(tmp_path):
    path = tmp_path / "nope.xml"
    with pytest.raises(AssetError, match=r"nope\.xml.*file not found"):
        load_vehicle(path)


def test_malformed_asset_names_the_file(tmp_path):
    path = tmp_path / "broken.xml"
    path.write_text("<mujoco><worldbody><body name='a'></worldbody>")
    with pytest.raises(AssetError, match=r"broken\.xml.*cannot parse"):
        load_vehicle(path)


def test_asset_without_rotors(tmp_path):
    path = tmp_path / "norotors.xml"
    path.write_text(re.sub(r"<actuator>.*</actuator>", "", _asset_text(), flags=re.S))
    with pytest.raises(AssetError, match=r"norotors\.xml.*no rotors"):
        load_vehicle(path)


def test_asset_without_drag_area(tmp_path):
    path = tmp_path / "nodrag.xml"
    path.write_text(re.sub(r"<custom>.*</custom>", "", _asset_text(), flags=re.S))
    with pytest.raises(AssetError, match=r"nodrag\.xml.*drag_area"):
        load_vehicle(path)


def test_asset_with_bad_gear(tmp_path):
    path = tmp_path / "gear.xml"
    path.write_text(_asset_text().replace('gear="0 0 1 0 0 -0.1"', 'gear="1 0 0 0 0 -0.1"', 1))
    with pytest.raises(AssetError, match=r"gear\.xml.*rotor0.*gear"):
        load_vehicle(path)


def test_asset_without_thrust_limits(tmp_path):
    path = tmp_path / "limits.xml"
    path.write_text(_asset_text().replace('ctrlrange="0 1103.5"', 'ctrlrange="0 1103.5" ctrllimited="false"'))
    with pytest.raises(AssetError, match=r"limits\.xml.*ctrlrange"):
        load_vehicle(path)


def test_asset_without_free_body(tmp_path):
    path = tmp_path / "fixed.xml"
    path.write_text(_asset_text().replace('<freejoint name="root"/>', ""))
    with pytest.raises(AssetError, match=r"fixed\.xml.*freejoint"):
        load_vehicle(path)


def test_wrong_prefix():
    world = build(WorldSpec(positions=[[0.0, 0.0, 50.0]]))
    with pytest.raises(AssetError, match=r"'evtol7/'"):
        read_vehicle(world.model, "evtol7/")


def test_world_with_missing_asset(tmp_path):
    with pytest.raises(AssetError, match=r"missing\.xml"):
        build(WorldSpec(positions=[[0.0, 0.0, 50.0]], asset=tmp_path / "missing.xml"))
