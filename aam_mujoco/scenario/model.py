"""The validated Scenario: every table, the cross-table checks, and the geometry built from them."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from aam_mujoco.guidance.corridor import Corridor
from aam_mujoco.guidance.fields import FieldParams
from aam_mujoco.guidance.limits import MAX_TILT_RAD, deliverable_acceleration
from aam_mujoco.safety.filter import SafetyConfig
from aam_mujoco.scenario.energy import EnergyConfig
from aam_mujoco.scenario.errors import _CEILING, GAIN_RANGE, ScenarioError, _check_int, check_field_bounds
from aam_mujoco.scenario.starts import check_start_geometry
from aam_mujoco.scenario.tables import (
    CorridorConfig,
    DisturbanceConfig,
    ObstacleConfig,
    PlatoonConfig,
    RenderConfig,
    TimeConfig,
    TwinConfig,
)

__all__ = ["Scenario"]

@dataclass(frozen=True)
class Scenario:
    """One validated scenario. Build the geometry with `build_corridor`, `entry_exit`, `lanes`."""

    name: str
    corridor: CorridorConfig
    description: str = ""
    seed: int = 0
    time: TimeConfig = field(default_factory=TimeConfig)
    platoon: PlatoonConfig = field(default_factory=PlatoonConfig)
    fields: FieldParams = field(default_factory=FieldParams)
    initial_gains: tuple[tuple[float, float, float], ...] = ((1.0, 1.0, 1.0),)
    obstacles: tuple[ObstacleConfig, ...] = ()
    sim: Any = None                     # aam_mujoco.comm.SimConfig (None when loaded with with_sim=False)
    sim_table: Mapping[str, object] = field(default_factory=lambda: MappingProxyType({}))
    disturbances: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    render: RenderConfig = field(default_factory=RenderConfig)
    twin: TwinConfig = field(default_factory=TwinConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    energy: EnergyConfig = field(default_factory=EnergyConfig)
    source: str = "<dict>"

    def __getstate__(self) -> dict[str, Any]:
        """Pickling (and deepcopy): the read-only ``sim_table`` travels as a plain dict."""
        return {**self.__dict__, "sim_table": dict(self.sim_table)}

    def __setstate__(self, state: dict[str, Any]) -> None:
        for key, value in state.items():
            object.__setattr__(self, key, MappingProxyType(value) if key == "sim_table" else value)

    def __post_init__(self) -> None:
        try:
            self._validate()
        except ValueError as exc:
            if isinstance(exc, ScenarioError):
                raise
            raise ScenarioError(f"{self.source}: {exc}") from None

    def _validate(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name: must be a non-empty string, got {self.name!r}")
        if not isinstance(self.description, str):
            raise ValueError(f"description: must be a string, got {self.description!r}")
        object.__setattr__(self, "seed", _check_int("seed", self.seed, ge=0, le=2**63 - 1))
        m = self.platoon.count
        rows = np.asarray(self.initial_gains, dtype=float) if _gain_shape_ok(self.initial_gains) else None
        if rows is None or rows.shape not in ((1, 3), (m, 3)):
            raise ValueError(f"fields.initial_gains: must be [k_tar, k_sep, k_com] or {m} such rows (one per "
                             f"eVTOL), got {self.initial_gains!r}")
        if not np.all(np.isfinite(rows)) or np.any(rows <= 0.0):
            raise ValueError(f"fields.initial_gains: gains must be finite and > 0, got {rows.tolist()}")
        if np.any(rows < GAIN_RANGE[0]) or np.any(rows > GAIN_RANGE[1]):
            raise ValueError(f"fields.initial_gains: gains must be in [{GAIN_RANGE[0]:g}, {GAIN_RANGE[1]:g}] (the "
                             f"retuning envelope), got {rows.tolist()}")
        object.__setattr__(self, "initial_gains", tuple(tuple(float(x) for x in r) for r in rows))
        if self.platoon.entry_speed > self.fields.v_max:
            raise ValueError(f"platoon.entry_speed: must be <= fields.v_max ({self.fields.v_max:g} m/s), "
                             f"got {self.platoon.entry_speed:g}")
        check_field_bounds(self.fields)
        for i, point in enumerate(self.corridor.points):
            height = point[2] - self.fields.floor_z
            if not 0.0 < height <= _CEILING:
                raise ValueError(f"corridor.points[{i}][2]: the centreline must lie above the ground "
                                 f"(fields.floor_z = {self.fields.floor_z:g} m) and at most {_CEILING:g} m above "
                                 f"it, got z = {point[2]:g}")
        self._validate_safety()
        if self.platoon.formation == "trail" and self.fields.target == "exit" and m > 1:
            raise ValueError('fields.target: a "trail" platoon (one column on the centreline) shares one exit point, '
                             'so the "exit" target would pull every member onto it; allowed with a trail: '
                             '"lookahead"')
        p = self.platoon
        check_start_geometry(self.build_corridor(), p.count, p.spacing, p.formation, p.arrival_radius,
                             self.fields.floor_z)
        entry, exit_ = self.entry_exit()
        seen: dict[str, int] = {}
        for i, ob in enumerate(self.obstacles):
            name = ob.name or f"obstacle{i}"
            if name in seen:
                raise ValueError(f"obstacles[{i}].name: {name!r} is the name of obstacles[{seen[name]}] too; allowed: "
                                 f"names unique among the obstacles (an unnamed one is 'obstacle<index>')")
            seen[name] = i
        for i, ob in enumerate(self.obstacles):
            if ob.appear_time > 0.0:
                continue                                   # absent at the start: it cannot swallow an entry point
            static = ob.velocity == (0.0, 0.0, 0.0) and not ob.waypoints
            pts_checked = (("entry", entry), ("exit", exit_)) if static else (("entry", entry),)
            centre = np.asarray(ob.position)
            limit = ob.radius + self.platoon.safety_separation
            for label, pts in pts_checked:
                dist = np.linalg.norm(pts - centre, axis=1)
                j = int(np.argmin(dist))
                if dist[j] <= limit:
                    raise ValueError(f"obstacles[{i}].position: the obstacle (radius {ob.radius:g} m) centred at "
                                     f"{list(ob.position)} is {dist[j]:.1f} m from the {label} point of eVTOL {j}; "
                                     f"allowed: more than radius + platoon.safety_separation = {limit:g} m")
        if self.sim is not None:
            antennas = getattr(self.sim, "antennas", m)
            if antennas > m:
                raise ValueError(f"[sim].antennas: must be <= platoon.count ({m}): one antenna serves one eVTOL a "
                                 f"slot (fewer antennas: [sim].scheduler picks who), got {antennas}")

    def _validate_safety(self) -> None:
        """a_max within what the tilt limit delivers; with the filter on, lanes outside the neighbour barrier."""
        deliverable = deliverable_acceleration()
        if self.fields.a_max > deliverable:
            raise ValueError(f"fields.a_max: must be <= {deliverable:.3f} m/s² (g sin of the thrust controller's "
                             f"{math.degrees(MAX_TILT_RAD):g}° tilt limit: every acceleration of that norm is "
                             f"deliverable), got {self.fields.a_max:g}")
        p, sf = self.platoon, self.safety
        barrier = p.safety_separation + sf.margin_m
        if sf.enabled and p.count > 1 and p.spacing <= barrier:
            raise ValueError(f"platoon.spacing: with [safety] enabled it must be > safety_separation + "
                             f"safety.margin_m = {barrier:g} m (the neighbour barrier's distance), got {p.spacing:g}")

    # ------------------------------------------------------------------ geometry
    def build_corridor(self) -> Corridor:
        """The scenario's `~aam_mujoco.guidance.corridor.Corridor`."""
        return self.corridor.build()

    def lanes(self) -> np.ndarray:
        """Lane offsets (M,2) of the platoon members in the corridor's cross-section frame."""
        return Corridor.lane_offsets(self.platoon.count, self.platoon.spacing, self.platoon.formation)

    def entry_exit(self) -> tuple[np.ndarray, np.ndarray]:
        """Entry f_m[0] and exit f_m[N] positions (M,3) each."""
        return self.build_corridor().entry_exit(self.platoon.count, self.platoon.spacing, self.platoon.formation)

    def entry_arc_lengths(self) -> np.ndarray:
        """(M,) arc length of each member's entry point (0 but for the rows of a "grid" and the column of a "trail")."""
        return Corridor.entry_arc_lengths(self.platoon.count, self.platoon.spacing, self.platoon.formation)

    def lane_positions(self, arc_lengths: ArrayLike) -> np.ndarray:
        """(N, M, 3): the members' lane points at arc lengths (N,) shared by all, or (N, M) one per member, m."""
        corridor = self.build_corridor()
        lanes = self.lanes()
        m = lanes.shape[0]
        s = np.asarray(arc_lengths, dtype=float)
        if s.ndim not in (1, 2) or (s.ndim == 2 and s.shape[1] != m):
            raise ValueError(f"arc_lengths must have shape (N,) or (N, {m}), got {s.shape}")
        rows = [np.broadcast_to(row, (m,)) for row in s]
        return np.stack([corridor.lane_points(row, lanes) for row in rows]).reshape(len(rows), m, 3)

    def initial_velocities(self) -> np.ndarray:
        """(M,3): entry_speed along the corridor's entry tangent."""
        t0 = self.build_corridor().tangent_at(np.zeros(1))[0]
        return np.tile(self.platoon.entry_speed * t0, (self.platoon.count, 1))

    def gains(self) -> np.ndarray:
        """Initial gains (M,3) (columns k_tar, k_sep, k_com)."""
        return np.broadcast_to(np.asarray(self.initial_gains), (self.platoon.count, 3)).copy()

    def obstacle_radii(self) -> np.ndarray:
        """(O,) obstacle radii."""
        return np.array([o.radius for o in self.obstacles], dtype=float)

    def obstacle_positions(self, t: float) -> np.ndarray:
        """(O,3) obstacle centres at time t."""
        return np.array([o.position_at(t) for o in self.obstacles], dtype=float).reshape(-1, 3)

    def obstacle_active(self, t: float) -> np.ndarray:
        """(O,) bool: obstacles present at time t."""
        return np.array([o.active_at(t) for o in self.obstacles], dtype=bool)

    def replace(self, **changes: Any) -> Scenario:
        """A copy with some fields replaced, validated again."""
        return dataclasses.replace(self, **changes)

    def with_appearing_obstacle(self, appear_time: float = 16.0, radius: float = 50.0) -> Scenario:
        """A copy with an obstacle that appears at `appear_time` ahead of the platoon (placement rule:
        `aam_mujoco.scenario.appearing`), validated again."""
        from aam_mujoco.scenario.appearing import appearing_obstacle

        active = self.obstacle_active(appear_time)
        extra = appearing_obstacle(self.build_corridor(), self.platoon.entry_speed, self.platoon.safety_separation,
                                   self.obstacle_positions(appear_time)[active], self.obstacle_radii()[active],
                                   self.source, appear_time=appear_time, radius=radius)
        return dataclasses.replace(self, obstacles=(*self.obstacles, extra))

    def with_sim(self, **changes: object) -> Scenario:
        """A copy whose ``[sim]`` table has some keys replaced (e.g. ``objective="sum_rate"``), validated again."""
        from aam_mujoco.comm import SimConfig

        table = {**self.sim_table, **changes}
        return dataclasses.replace(self, sim=SimConfig.from_scenario(table), sim_table=MappingProxyType(table))


def _gain_shape_ok(g: object) -> bool:
    try:
        arr = np.asarray(g, dtype=float)
    except (TypeError, ValueError):
        return False
    return arr.ndim == 2 and arr.shape[1] == 3

