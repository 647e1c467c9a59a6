"""The arena is sized from the model: 2000 obstacles (MuJoCo's default arena overflows in mj_broadphase) build and
step; the size follows the broad phase's need, measured against MuJoCo itself."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from aam_mujoco import scenario as S
from aam_mujoco.flight.step import Flight
from aam_mujoco.physics import scene
from aam_mujoco.physics.scene import arena_bytes


def _with_obstacles(n: int) -> S.Scenario:
    base = S.load("no_obstacles")
    rng = np.random.default_rng(0)
    ys = rng.choice([-1.0, 1.0], n) * rng.uniform(60.0, 140.0, n)
    obs = tuple(S.ObstacleConfig(radius=5.0, position=(float(x), float(y), 100.0))
                for x, y in zip(np.linspace(-700.0, 700.0, n), ys, strict=True))
    return base.replace(obstacles=obs)


def test_two_thousand_obstacles_build_and_step() -> None:
    flight = Flight(_with_obstacles(2000), visual=False)
    model = flight.world.model
    assert model.nbody >= 2000
    assert model.narena == arena_bytes(model.nbody)
    for _ in range(3):
        flight.world.step()
    assert np.isfinite(flight.world.positions).all()


def test_default_arena_kept_for_small_worlds_and_overflows_unsized(monkeypatch) -> None:
    assert arena_bytes(7) is None and arena_bytes(1000) is None
    assert Flight(S.load("three_obstacles"), visual=False).world.model.narena < 2**24     # MuJoCo's default
    monkeypatch.setattr(scene, "_size_arena", lambda s: None)      # MuJoCo's default arena: the failure sized away
    with pytest.raises(mujoco.FatalError, match="mj_stackAlloc"):
        Flight(_with_obstacles(2000), visual=False)
