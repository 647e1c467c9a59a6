"""Obstacle motion tables (numpy): centres and velocities of constant-velocity and waypoint movers at time t.

A constant-velocity mover is at position + velocity t; a waypoint mover loops along its path (position ->
waypoints -> position) at its speed, its velocity the speed along the current segment. Paths are padded to a common
vertex count for a vectorised lookup. Used by the physics world (mocap poses) and the safety filter (velocities).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["ObstacleMotion"]


class ObstacleMotion:
    """The moving obstacles of a sequence of obstacle specs (``position``, ``velocity``, ``path``, ``speed``)."""

    def __init__(self, obstacles: Sequence[Any]) -> None:
        """Builds the tables once; `obstacles` are world.ObstacleSpec-like (``path``: (P,3) loop vertices)."""
        O = len(obstacles)
        self.count = O
        self.p0 = np.array([ob.position for ob in obstacles], dtype=float).reshape(O, 3)
        vel = np.array([ob.velocity for ob in obstacles], dtype=float).reshape(O, 3)
        self.lin = np.flatnonzero(np.any(vel != 0.0, axis=1))
        self.lin_v = vel[self.lin]
        path_ids = [k for k, ob in enumerate(obstacles) if ob.path.shape[0] > 1 and ob.speed > 0.0]
        self.wp = np.array(path_ids, dtype=int)
        if path_ids:
            K = max(obstacles[k].path.shape[0] for k in path_ids) + 1
            verts = np.zeros((len(path_ids), K, 3))
            cum = np.full((len(path_ids), K), np.inf)
            for row, k in enumerate(path_ids):
                loop = np.vstack([obstacles[k].path, obstacles[k].path[:1]])
                verts[row, : loop.shape[0]] = loop
                verts[row, loop.shape[0]:] = loop[-1]
                seg = np.linalg.norm(np.diff(loop, axis=0), axis=1)
                cum[row, : loop.shape[0]] = np.concatenate([[0.0], np.cumsum(seg)])
            self.wp_verts = verts
            self.wp_cum = cum
            self.wp_len = np.array([cum[r][np.isfinite(cum[r])][-1] for r in range(len(path_ids))])
            self.wp_speed = np.array([obstacles[k].speed for k in path_ids])
        self.moving = bool(self.lin.size or self.wp.size)

    def _segments(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(segment start, segment end, fraction along it) of every waypoint mover at time t."""
        s = np.mod(self.wp_speed * t, self.wp_len)                        # arc length along each loop
        seg = np.clip((self.wp_cum <= s[:, None]).sum(axis=1) - 1, 0, self.wp_cum.shape[1] - 2)
        rows = np.arange(self.wp.size)
        a, b = self.wp_verts[rows, seg], self.wp_verts[rows, seg + 1]
        c0, c1 = self.wp_cum[rows, seg], self.wp_cum[rows, seg + 1]
        span = np.where(np.isfinite(c1) & (c1 > c0), c1 - c0, 1.0)
        return a, b, np.clip((s - c0) / span, 0.0, 1.0)

    def write_positions(self, t: float, out: np.ndarray, rows: np.ndarray) -> None:
        """Writes the movers' centres at time t into ``out[rows[k]]`` (k: obstacle index); static ones untouched."""
        if self.lin.size:
            out[rows[self.lin]] = self.p0[self.lin] + self.lin_v * t
        if self.wp.size:
            a, b, frac = self._segments(t)
            out[rows[self.wp]] = a + frac[:, None] * (b - a)

    def velocities(self, t: float) -> np.ndarray:
        """(O,3) obstacle velocities at time t, m/s (0 for static ones)."""
        v = np.zeros((self.count, 3))
        if self.lin.size:
            v[self.lin] = self.lin_v
        if self.wp.size:
            a, b, _ = self._segments(t)
            d = b - a
            n = np.linalg.norm(d, axis=1)
            v[self.wp] = d * (self.wp_speed / np.where(n > 0, n, 1.0))[:, None]
        return v
