"""Contact bookkeeping of a world: which vehicle each geom belongs to, what a vehicle touched ("ground", an
obstacle's name, "evtol<j>"), the contact events and their closing speeds. Used by `physics.world.World`."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

__all__ = ["ContactEvent", "ContactIndex", "closing_speed"]


@dataclass(frozen=True)
class ContactEvent:
    """eVTOL ``vehicle`` started touching ``other`` ("ground", an obstacle's name, or "evtol<j>") at ``time``."""

    time: float
    vehicle: int
    other: str
    closing_speed: float = 0.0  # m/s at the first touch: approach speed along the line of centres (ground: −v_z)


class ContactIndex:
    """geom -> vehicle index (-1: none) and label (what a vehicle touched) of a model whose vehicles are the bodies
    `body_ids` (M,) (each with its subtree); `current` reads the pairs in contact from MjData."""

    def __init__(self, model: mujoco.MjModel, body_ids: np.ndarray) -> None:
        m = model
        M = body_ids.shape[0]
        geom_vehicle = np.full(m.ngeom, -1, dtype=int)
        body_vehicle = np.full(m.nbody, -1, dtype=int)
        roots = m.body_rootid
        for i, b in enumerate(body_ids):
            body_vehicle[roots == b] = i
        geom_vehicle[:] = body_vehicle[m.geom_bodyid]
        names: list[str] = [f"evtol{i}" for i in range(M)]
        label_id = np.empty(m.ngeom, dtype=np.int64)      # geom -> index into names (what a vehicle touched)
        for g in range(m.ngeom):
            if geom_vehicle[g] >= 0:
                label_id[g] = geom_vehicle[g]
                continue
            b = m.geom_bodyid[g]
            name = m.body(b).name if b > 0 else (m.geom(g).name or f"geom{g}")
            if name not in names:
                names.append(name)
            label_id[g] = names.index(name)
        self.geom_vehicle = geom_vehicle
        self.label_id = label_id
        self.labels = names

    def current(self, data: mujoco.MjData) -> set[tuple[int, str]]:
        """(vehicle, other) pairs in contact now; a vehicle's own geoms and vehicle-free contacts are left out."""
        n = data.ncon
        if n == 0:
            return set()
        geoms = data.contact.geom[:n]
        veh = self.geom_vehicle[geoms]                         # (n,2), -1: not a vehicle
        lab = self.label_id[geoms]
        keep = (veh[:, 0] != veh[:, 1]) & (np.maximum(veh[:, 0], veh[:, 1]) >= 0)
        if not keep.any():
            return set()
        veh, lab = veh[keep], lab[keep]
        first = np.where(veh[:, 0] >= 0, 0, 1)                 # the side that is a vehicle ...
        both = (veh[:, 0] >= 0) & (veh[:, 1] >= 0)
        first = np.where(both, np.argmin(veh, axis=1), first)  # ... the lower-numbered one for vehicle pairs
        rows = np.arange(veh.shape[0])
        L = len(self.labels)
        keys = np.unique(veh[rows, first] * L + lab[rows, 1 - first])
        return {(int(k // L), self.labels[int(k % L)]) for k in keys}


def closing_speed(positions: np.ndarray, velocities: np.ndarray, obstacle_names: list[str] | tuple[str, ...],
                  obstacle_positions: np.ndarray, obstacle_velocities: np.ndarray, vehicle: int, other: str) -> float:
    """Speed of approach (m/s, > 0 closing) of `vehicle` towards `other` along the line of centres (the ground:
    −v_z)."""
    q, v = positions, velocities
    if other.startswith("evtol") and other[5:].isdigit() and int(other[5:]) < q.shape[0]:
        c, w = q[int(other[5:])], v[int(other[5:])]
    elif other in obstacle_names:
        k = list(obstacle_names).index(other)
        c, w = obstacle_positions[k], obstacle_velocities[k]
    else:                                                       # the ground (or another static geom)
        return float(max(-v[vehicle, 2], 0.0))
    rel = q[vehicle] - c
    return float(-(rel @ (v[vehicle] - w)) / max(float(np.linalg.norm(rel)), 1e-9))
