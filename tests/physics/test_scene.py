"""scene._add_vehicles' replicated groups of 10 against the plain composition, one frame per vehicle attached
straight into the world: the same compiled model, array for array and name for name."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from aam_mujoco.physics import scene
from aam_mujoco.physics.world import ObstacleSpec, WorldSpec, build

mujoco = pytest.importorskip("mujoco")


def _one_frame_each(s, spec, asset, params):
    """The reference: a copy of the asset per vehicle, attached at its pose with the prefix "evtol<i>/"."""
    child = asset.copy()
    if not spec.visual:
        scene.strip_visual(child, sites=spec.rotor_model == "wrench")
    root = child.body(params.body)
    root.pos = [0.0, 0.0, 0.0]
    root.quat = [1.0, 0.0, 0.0, 0.0]
    for geom in child.geoms:
        if geom.contype or geom.conaffinity:
            geom.conaffinity = geom.conaffinity | 2
    for i in range(spec.count):
        frame = s.worldbody.add_frame(pos=spec.positions[i].tolist(),
                                      quat=[math.cos(0.5 * spec.yaws[i]), 0.0, 0.0, math.sin(0.5 * spec.yaws[i])])
        s.attach(child.copy(), frame=frame, prefix=scene.vehicle_prefix(i))


def _arrays(model: mujoco.MjModel) -> dict[str, np.ndarray]:
    return {n: getattr(model, n) for n in dir(model) if not n.startswith("_")
            and isinstance(getattr(model, n, None), np.ndarray)}


def _names(model: mujoco.MjModel) -> list[str]:
    out = []
    for kind, count in ((mujoco.mjtObj.mjOBJ_BODY, model.nbody), (mujoco.mjtObj.mjOBJ_GEOM, model.ngeom),
                        (mujoco.mjtObj.mjOBJ_JOINT, model.njnt), (mujoco.mjtObj.mjOBJ_CAMERA, model.ncam),
                        (mujoco.mjtObj.mjOBJ_SITE, model.nsite), (mujoco.mjtObj.mjOBJ_ACTUATOR, model.nu)):
        out += [mujoco.mj_id2name(model, kind, i) or "" for i in range(count)]
    return out


@pytest.mark.parametrize("count,rotor_model,visual", [(1, "wrench", True), (12, "wrench", False),
                                                      (23, "actuators", True), (10, "actuators", False)])
def test_replicated_groups_compile_to_the_plain_composition(count, rotor_model, visual, monkeypatch):
    """M = 1, 10, 12, 23 (one group, a partial second, a partial third), both rotor models, both worlds."""
    rng = np.random.default_rng(count)
    spec = WorldSpec(positions=np.column_stack([40.0 * np.arange(count), rng.uniform(-5, 5, count),
                                                rng.uniform(50, 150, count)]),
                     yaws=rng.uniform(-3.0, 3.0, count), rotor_model=rotor_model, visual=visual,
                     obstacles=(ObstacleSpec(10.0, (0.0, 300.0, 100.0)),),
                     tube_points=[[0.0, 0.0, 100.0], [800.0, 0.0, 100.0]], tube_radius=60.0)
    fast = build(spec).model
    monkeypatch.setattr(scene, "_add_vehicles", _one_frame_each)
    plain = build(dataclasses.replace(spec)).model
    a, b = _arrays(fast), _arrays(plain)
    assert a.keys() == b.keys()
    for name in a:
        assert np.array_equal(a[name], b[name], equal_nan=True), name
    assert _names(fast) == _names(plain)
    assert mujoco.mj_id2name(fast, mujoco.mjtObj.mjOBJ_BODY, count) == f"evtol{count - 1}/airframe"


def test_groups_of_100_compile_to_the_groups_of_10(monkeypatch):
    """M = 215 (100 in groups of 10, a full group of 100, a partial one ending in a partial 10): every model array
    and name equals the composition in groups of 10 alone (itself checked against the plain one above)."""
    count = 215
    rng = np.random.default_rng(5)
    spec = WorldSpec(positions=np.column_stack([40.0 * (np.arange(count) % 10), 40.0 * (np.arange(count) // 10),
                                                rng.uniform(50, 150, count)]),
                     yaws=rng.uniform(-3.0, 3.0, count), rotor_model="wrench", visual=False,
                     tube_points=[[0.0, 0.0, 100.0], [800.0, 0.0, 100.0]], tube_radius=60.0)
    fast = build(spec).model
    monkeypatch.setattr(scene, "_FLAT_UP_TO", 10**6)
    tens = build(dataclasses.replace(spec)).model
    a, b = _arrays(fast), _arrays(tens)
    assert a.keys() == b.keys() and (fast.nbody, fast.ngeom, fast.nu) == (tens.nbody, tens.ngeom, tens.nu)
    for name in a:
        assert np.array_equal(a[name], b[name], equal_nan=True), name
    assert _names(fast) == _names(tens)
