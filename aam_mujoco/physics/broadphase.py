"""A conservative broad phase at a low rate: skip MuJoCo's collision detection while no contact is possible.

`ContactGate` bounds, from positions and speeds, the time `h` during which no collision geom of an eVTOL can reach
another eVTOL, the ground or an obstacle, and disables contacts (`mjDSBL_CONTACT`) for the steps inside it. While
contacts are disabled MuJoCo finds none, which is what it would have found: the gate changes no number (the tests
check trajectories and contact events bit for bit). The O(M^2) check runs once per h (0.1-1 s in cruise).

The bound (gap, closing motion, the cap) in detail: docs/physics.md.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import mujoco
import numpy as np

from aam_mujoco.guidance.sweep import sweep_min_sq
from aam_mujoco.physics.scene import ObstacleSpec
from aam_mujoco.physics.vehicle import VehicleParams

__all__ = ["ContactGate"]

_MARGIN = 0.5          # m, kept clear beyond the bounding spheres
_MAX_HORIZON = 1.0     # s
_PDIST_FROM = 16       # eVTOLs from which pdist gives the pair distances (M = 3: 18 -> 42 us, 100: 350 -> 70)
_SWEEP_FROM = 64       # eVTOLs from which the sort-and-sweep does (M = 1000: pdist 2.5 ms a check)


class ContactGate:
    """Disables MuJoCo's collision detection for as long as no contact is possible (the bound: docs/physics.md)."""

    def __init__(self, model: mujoco.MjModel, radius: float, max_accel: float, floor: float,
                 obstacle_radii: np.ndarray, obstacle_speeds: np.ndarray, obstacle_mocap: np.ndarray) -> None:
        self.model = model
        self.radius = float(radius)
        self.max_accel = 2.0 * float(max_accel)
        self.floor = float(floor)
        self._obs_r = np.asarray(obstacle_radii, dtype=float)
        self._obs_v = float(np.max(obstacle_speeds)) if len(obstacle_speeds) else 0.0
        self._obs_mocap = np.asarray(obstacle_mocap, dtype=int)
        self._flag = int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        self._base = int(model.opt.disableflags) & ~self._flag
        self.until = -math.inf
        """Simulated time of the last step start the current decision covers (-inf: decide at the next step)."""
        self.clear = False
        """Whether contacts are disabled now (none is possible until ``until`` + one step)."""
        self.blocks = 1
        """The vehicles' consecutive blocks of equal size (`World.set_collision_groups`): vehicles of different
        blocks never touch, so only the pairs within a block bound the gap."""

    @classmethod
    def for_world(cls, model: mujoco.MjModel, vehicle: VehicleParams, obstacles: Sequence[ObstacleSpec],
                  radii: np.ndarray, mocap: np.ndarray) -> ContactGate:
        """The gate of a World: its vehicles' bounding radius and thrust, its ground plane and obstacles."""
        ground = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "ground")
        floor = float(model.geom_pos[ground, 2]) if ground >= 0 else -math.inf
        speeds = np.array([max(math.hypot(*ob.velocity), ob.speed) for ob in obstacles])
        accel = float(vehicle.thrust_max.sum()) / vehicle.mass + vehicle.gravity
        return cls(model, vehicle.bounding_radius + float(np.linalg.norm(vehicle.com)), accel, floor, radii, speeds,
                   mocap)

    def invalidate(self) -> None:
        """Forget the decision (after a teleport, a restore, a clock change) and enable contacts."""
        self.until = -math.inf
        self.clear = False
        self.model.opt.disableflags = self._base

    def gap(self, positions: np.ndarray, mocap_pos: np.ndarray) -> float:
        """The smallest clearance between bounding spheres, the ground and the obstacles, m."""
        r = self.radius
        gap = float(positions[:, 2].min()) - r - self.floor
        M = positions.shape[0]
        if self.blocks > 1:
            n = self.blocks
            q = positions.reshape(n, M // n, 3)
            if M // n > 1:
                diff = q[:, :, None, :] - q[:, None, :, :]
                d2 = np.einsum("nijk,nijk->nij", diff, diff)
                d2[:, np.arange(M // n), np.arange(M // n)] = np.inf
                gap = min(gap, math.sqrt(float(d2.min())) - 2.0 * r)
        elif M >= _SWEEP_FROM:
            gap = min(gap, math.sqrt(sweep_min_sq(positions)) - 2.0 * r)
        elif M >= _PDIST_FROM:
            from scipy.spatial.distance import pdist  # not at import: the world's layer stays light

            gap = min(gap, float(pdist(positions).min()) - 2.0 * r)    # the pairs once, in C (no (M, M, 3))
        elif M > 1:                                                     # a few numpy calls beat pdist's wrapper
            diff = positions[:, None, :] - positions[None, :, :]
            d2 = np.einsum("ijk,ijk->ij", diff, diff)
            np.fill_diagonal(d2, np.inf)
            gap = min(gap, math.sqrt(float(d2.min())) - 2.0 * r)
        if self._obs_r.size:
            c = mocap_pos[self._obs_mocap]
            dist = np.linalg.norm(positions[:, None, :] - c[None, :, :], axis=2) - self._obs_r - r
            gap = min(gap, float(dist.min()))
        return gap - _MARGIN

    def update(self, time: float, timestep: float, positions: np.ndarray, velocities: np.ndarray,
               mocap_pos: np.ndarray) -> None:
        """Decide for the steps from ``time`` on: contacts off until ``until`` if none is possible, else on (for the
        next 4 steps, then decide again)."""
        gap = self.gap(positions, mocap_pos)
        v = 2.0 * math.sqrt(float(np.einsum("ij,ij->i", velocities, velocities).max())) + self._obs_v
        a = self.max_accel
        h = (-v + math.sqrt(v * v + 4.0 * a * gap)) / (2.0 * a) if gap > 0.0 else 0.0
        h = min(h, _MAX_HORIZON)
        self.clear = h >= 2.0 * timestep
        if self.clear:
            self.until = time + h - timestep          # the collision of the last step it covers is before time + h
            self.model.opt.disableflags = self._base | self._flag
        else:
            self.until = time + 3.5 * timestep
            self.model.opt.disableflags = self._base

    def cover(self, time: float, timestep: float, steps: int) -> None:
        """Contacts stay disabled for ``steps`` steps from ``time`` only if the decision covers them all."""
        if self.clear and time + (steps - 1) * timestep > self.until:
            self.invalidate()
