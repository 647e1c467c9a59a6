"""The corridor's closest-point query as one compiled pass over the points (layer 0): `Corridor.closest` for fleets.

The same minimum over the straight pieces (rays at the ends) and the arcs as the vectorised query, point by point;
the sums differ from numpy's in the last bits only. See docs/corridor.md.
"""

from __future__ import annotations

import math

import numpy as np

from aam_mujoco.util.jit import compiled

__all__ = ["closest_rows"]


@compiled(nogil=True)
def closest_rows(q: np.ndarray, la: np.ndarray, lu: np.ndarray, llo: np.ndarray, lhi: np.ndarray, ls0: np.ndarray,
                 ac: np.ndarray, ae1: np.ndarray, ae2: np.ndarray, aphi: np.ndarray, as0: np.ndarray, rc: float,
                 s: np.ndarray, offset: np.ndarray, tangent: np.ndarray, curvature: np.ndarray) -> None:
    """Per point q[i]: the nearest piece (the first on a tie, a line before an arc), its arc length s, the offset
    q − p(s), the unit tangent and the curvature vector, into the output arrays."""
    for i in range(q.shape[0]):
        best, t_best, l_best = np.inf, 0.0, 0
        for line in range(la.shape[0]):
            rx, ry, rz = q[i, 0] - la[line, 0], q[i, 1] - la[line, 1], q[i, 2] - la[line, 2]
            t = min(max(rx * lu[line, 0] + ry * lu[line, 1] + rz * lu[line, 2], llo[line]), lhi[line])
            dx, dy, dz = rx - t * lu[line, 0], ry - t * lu[line, 1], rz - t * lu[line, 2]
            d2 = dx * dx + dy * dy + dz * dz
            if d2 < best:
                best, t_best, l_best = d2, t, line
                offset[i, 0], offset[i, 1], offset[i, 2] = dx, dy, dz
        s[i] = ls0[l_best] + t_best
        for k in range(3):
            tangent[i, k], curvature[i, k] = lu[l_best, k], 0.0
        for a in range(ac.shape[0]):
            rx, ry, rz = q[i, 0] - ac[a, 0], q[i, 1] - ac[a, 1], q[i, 2] - ac[a, 2]
            u = rx * ae1[a, 0] + ry * ae1[a, 1] + rz * ae1[a, 2]
            w = rx * ae2[a, 0] + ry * ae2[a, 1] + rz * ae2[a, 2]
            th = min(max(math.atan2(w, u), 0.0), aphi[a])
            c, sn = math.cos(th), math.sin(th)
            nx, ny, nz = c * ae1[a, 0] + sn * ae2[a, 0], c * ae1[a, 1] + sn * ae2[a, 1], c * ae1[a, 2] + sn * ae2[a, 2]
            dx, dy, dz = rx - rc * nx, ry - rc * ny, rz - rc * nz
            d2 = dx * dx + dy * dy + dz * dz
            if d2 < best:
                best = d2
                s[i] = as0[a] + rc * th
                offset[i, 0], offset[i, 1], offset[i, 2] = dx, dy, dz
                for k in range(3):
                    tangent[i, k] = -sn * ae1[a, k] + c * ae2[a, k]
                curvature[i, 0], curvature[i, 1], curvature[i, 2] = -nx / rc, -ny / rc, -nz / rc
