"""The one check of a platoon's start and end geometry, for every formation (a scenario file, `Scenario.replace`
and the environments' ``count`` / ``spacing`` / ``formation`` keywords all pass through it): ValueError naming
``platoon.count``, ``platoon.spacing`` or ``platoon.formation`` and what is allowed. Rules: docs/scenarios.md
("Start geometry")."""

from __future__ import annotations

import numpy as np

from aam_mujoco.guidance.corridor import GRID_ROW, Corridor

__all__ = ["check_start_geometry"]


def _what(count: int, formation: str, spacing: float) -> str:
    return f"a {formation} of {count} eVTOLs {spacing:g} m apart"


def check_start_geometry(corridor: Corridor, count: int, spacing: float, formation: str, arrival_radius: float,
                         floor_z: float) -> None:
    """Refuses (ValueError) a corridor no longer than arrival_radius (m), and starts outside the radius, below the
    floor (m), at or past the exit less arrival_radius, or, in a trail, a tail longer than the corridor."""
    L = corridor.length
    if not L > arrival_radius:
        raise ValueError(f"platoon.arrival_radius: the corridor's centreline ({L:.3g} m) must be longer than the "
                         f"arrival radius ({arrival_radius:g} m), else every eVTOL arrives where it starts")
    s = Corridor.entry_arc_lengths(count, spacing, formation)
    key = "count" if count > 1 and spacing > 0.0 else "formation"
    if formation == "trail" and -s.min() > L:
        raise ValueError(f"platoon.{key}: {_what(count, formation, spacing)} starts its last member "
                         f"(count - 1) * spacing = {-s.min():g} m behind the entry; allowed: at most the corridor's "
                         f"length, {L:g} m (fewer eVTOLs or a smaller platoon.spacing)")
    if s.max() >= L - arrival_radius:
        rows = -(-count // GRID_ROW)
        raise ValueError(f"platoon.{key}: {_what(count, formation, spacing)} ({rows} rows) starts its first row "
                         f"{s.max():g} m along the corridor, within platoon.arrival_radius of the exit (length "
                         f"{L:g} m); allowed: (rows - 1) * spacing < {L - arrival_radius:g} m (fewer eVTOLs, a "
                         f"smaller spacing or a longer corridor)")
    entry, exit_ = corridor.entry_exit(count, spacing, formation)
    for label, pts in (("entry", entry), ("exit", exit_)):
        dev = corridor.deviation(pts)
        worst = int(np.argmax(dev))
        if dev[worst] > corridor.radius:
            raise ValueError(f"platoon.spacing: the {label} point of eVTOL {worst} lies {dev[worst]:.1f} m from "
                             f"the centreline, outside the corridor radius {corridor.radius:g} m; allowed: a "
                             f"{formation} of {count} whose members fit inside the radius (smaller spacing, or a "
                             f"larger corridor.radius)")
    low = int(np.argmin(entry[:, 2]))
    if entry[low, 2] <= floor_z:
        raise ValueError(f"platoon.{key}: eVTOL {low} of {_what(count, formation, spacing)} starts at z = "
                         f"{entry[low, 2]:.1f} m, below the ground (fields.floor_z = {floor_z:g} m) on the entry "
                         f"ray extended behind the entry; allowed: every start above the ground")
