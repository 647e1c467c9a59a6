"""Several platoons in one World that never touch (``WorldSpec.platoons``, the batched vector env's world).

Platoon k's vehicles get MuJoCo collision bit k mod GROUP_BITS (contype and conaffinity), the obstacles bit
GROUP_BITS, the ground every platoon bit: vehicles of two platoons never collide, each touches the ground and the
obstacles as alone. Platoons GROUP_BITS apart share a bit and must fly apart in space (`flight.batch` shifts them).
A platoon restarts alone (`restart_vehicles`).
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

World = Any   # aam_mujoco.physics.world.World (not imported: the world imports this module)

__all__ = ["GROUP_BITS", "restart_vehicles", "set_collision_groups"]

GROUP_BITS = 30
"""Platoons a world keeps apart by collision bits alone (bit 30 marks the obstacles)."""


def set_collision_groups(world: World, groups: np.ndarray, blocks: int) -> None:
    """Vehicles of different groups (M,) ints in 0..29 never touch; every group touches the ground and the
    obstacles. The vehicles come in `blocks` consecutive blocks of equal size: only pairs within a block bound the
    contact gate's gap."""
    g = np.asarray(groups)
    if g.shape != (world.count,) or g.min() < 0 or g.max() >= GROUP_BITS:
        raise ValueError(f"groups must be {world.count} integers in 0..{GROUP_BITS - 1}, got {g!r}")
    m, obstacle_bit = world.model, 1 << GROUP_BITS
    veh = world._geom_vehicle >= 0
    solid = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
    own = (1 << g[world._geom_vehicle[veh]]).astype(m.geom_contype.dtype)
    m.geom_contype[veh] = np.where(solid[veh], own, 0)
    m.geom_conaffinity[veh] = np.where(solid[veh], own | obstacle_bit, 0)
    if world._obs_geoms.size:
        world._obs_contype = np.where(world._obs_contype != 0, obstacle_bit, 0)
        world._set_active(world._obs_active)
    ground = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "ground")
    if ground >= 0:
        m.geom_contype[ground] = m.geom_conaffinity[ground] = (1 << GROUP_BITS) - 1
    world._gate.blocks = int(blocks)


def restart_vehicles(world: World, rows: np.ndarray, positions: np.ndarray, velocities: np.ndarray,
                     yaws: np.ndarray) -> None:
    """Vehicles `rows` (k,) level at (k,3) `positions` and `velocities`, headings `yaws` (k,), at rest in rotation
    with the motors at hover thrust, as a fresh world starts them; the others are untouched."""
    rows = np.asarray(rows, dtype=int)
    w = world
    w._gate.invalidate()
    w._pos[rows] = positions
    w._vel[rows] = velocities
    half = 0.5 * np.asarray(yaws, dtype=float)
    w._quat[rows] = np.stack([np.cos(half), np.zeros_like(half), np.zeros_like(half), np.sin(half)], axis=1)
    w._angvel[rows] = 0.0
    if w.energy is not None:
        w.energy.reset_rows(rows)
    w._ctrl[rows] = w._hover
    if w._lagged:
        w._act[rows] = w._hover
    mujoco.mj_forward(w.model, w.data)
    w._touching = w._current_contacts()
