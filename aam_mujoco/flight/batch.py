"""N copies of a scenario's platoon in one MuJoCo world that never interact: the batched vector env's flight.

`BatchFlight` is a `Flight` of N·M eVTOLs: the same guidance step and slot loop, vectorised over every eVTOL, with
what makes the copies independent: MuJoCo's collision bits keep the platoons apart (``WorldSpec.platoons``; copies
30 apart share a bit and fly `spacing` apart, see `offsets`), the field and the safety filter see only the pairs
within a copy, and each copy has its own seeded generator (entry jitter, gusts, sensor noise). Copy k flies as a
`Flight` of the scenario with its seed does (tests/flight/test_batch.py). A copy restarts alone (`restart`).
Obstacles must be static (moving or appearing ones follow the world's clock, which the copies share).
"""

from __future__ import annotations

import math

import numpy as np

from aam_mujoco.flight.step import Flight
from aam_mujoco.guidance import fields
from aam_mujoco.guidance.corridor import CorridorPoint
from aam_mujoco.guidance.geometry import all_pairs
from aam_mujoco.physics import platoons
from aam_mujoco.physics.platoons import GROUP_BITS
from aam_mujoco.physics.scenario_world import entry_states, world_spec
from aam_mujoco.physics.scene import ObstacleSpec
from aam_mujoco.physics.world import build
from aam_mujoco.scenario import Scenario

__all__ = ["BatchFlight", "check_batchable", "offsets", "spacing"]



def check_batchable(scenario: Scenario, disturbances: bool) -> None:
    """ValueError naming what the batched world does not fly yet (with disturbances on): an obstacle that moves or
    appears, Dryden turbulence."""
    if not disturbances:
        return
    if getattr(scenario.disturbances, "turbulence", "gusts") == "dryden":
        raise ValueError(f"scenario: {scenario.source}: [disturbances] turbulence = 'dryden'; the batched env flies "
                         f"'gusts' only (or disturbances=False)")
    for i, ob in enumerate(scenario.obstacles):
        if ob.waypoints or any(abs(c) > 0 for c in ob.velocity) or ob.appear_time > 0:
            raise ValueError(f"scenario: {scenario.source}: obstacle {ob.name or i} moves or appears in flight; the "
                             f"batched env flies static obstacles only (or disturbances=False)")


def spacing(scenario: Scenario) -> float:
    """Lateral (y) distance, m, between copies that share a collision bit: beyond the corridor's extent, twice the
    divergence bound and the obstacles, rounded up to a power of two (so that the shift is exact)."""
    corridor = scenario.build_corridor()
    y = corridor.sample(max(2, int(corridor.length / 20.0) + 1))[:, 1]
    reach = 2.0 * (5.0 * corridor.radius + 500.0) + 2.0 * max([ob.radius for ob in scenario.obstacles] + [0.0])
    return float(2.0 ** math.ceil(math.log2(float(np.ptp(y)) + reach + 100.0)))


def offsets(copies: int, count: int, step_m: float) -> np.ndarray:
    """(copies * count, 3) world offset of each eVTOL of each copy: 0 for the first 30 copies, then `step_m` in y
    per 30 copies (copies sharing a collision bit fly that far apart)."""
    shift = np.zeros((copies, 3))
    shift[:, 1] = (np.arange(copies) // GROUP_BITS) * step_m
    return np.repeat(shift, count, axis=0)


class BatchFlight(Flight):
    """`copies` platoons of `scenario` in one world, copy k seeded with ``seeds[k]`` (see the module docstring)."""

    def __init__(self, scenario: Scenario, seeds: list[int], *, disturbances: bool = True,
                 entry_jitter_m: float = 0.0) -> None:
        check_batchable(scenario, disturbances)
        n, m = len(seeds), scenario.platoon.count
        self.copies, self.members = n, m
        self.scenario, self.disturbances = scenario, disturbances
        self.seed = int(seeds[0])
        self.rngs = [np.random.default_rng(int(s)) for s in seeds]
        self.rng = self.rngs[0]
        self.corridor = scenario.build_corridor()
        self.count = n * m
        self.lanes = np.tile(scenario.lanes(), (n, 1))
        self.entry_jitter_m = float(entry_jitter_m)
        starts = [entry_states(scenario, rng, entry_jitter_m) for rng in self.rngs]
        self.entries = np.concatenate([s[0] for s in starts])
        velocities, yaws = np.concatenate([s[1] for s in starts]), np.concatenate([s[2] for s in starts])
        self.exits = np.tile(scenario.entry_exit()[1], (n, 1))
        self.spacing_m = spacing(scenario)
        self.offsets = offsets(n, m, self.spacing_m)
        base = world_spec(scenario, self.entries + self.offsets, velocities, yaws, disturbances=disturbances,
                          visual=False, corridor=self.corridor)
        self.spec = _batched_spec(base, n, self.spacing_m)
        self.obstacle_names_local = _local_names(base, n)
        self.world = build(self.spec)
        self._init_loops(yaws)

    def _init_loops(self, yaws: np.ndarray, safety: bool | None = None) -> None:
        """Flight's, for N·M eVTOLs, with the pairs within each copy."""
        super()._init_loops(yaws, safety)
        n = self.copies
        self._pair_copy = np.repeat(np.arange(n), self._every[0].size // n)
        self._fresh = np.ones(n, dtype=bool)      # copies whose next guidance update has no previous velocity

    def _all_pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """Every pair within each copy (copies never interact)."""
        n, m = self.copies, self.members
        i, j = all_pairs(m)
        base = np.arange(n)[:, None] * m
        return (base + i).reshape(-1), (base + j).reshape(-1)

    # ---- state in each copy's own frame ------------------------------------------------------------------------
    @property
    def positions(self) -> np.ndarray:
        """(N·M, 3) positions in each copy's own frame (the scenario's), m."""
        return self.world.positions - self.offsets

    def reported_state(self, which: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities as reported, each copy's sensor noise from its own generator; `which` (N,) bool:
        the copies that report (the others' rows come without noise and draw nothing)."""
        q, v = self.positions, self.velocities
        sigma = self.scenario.disturbances.sensor_noise_m if self.disturbances else 0.0
        if sigma > 0:
            m = self.members
            for k in range(self.copies) if which is None else np.flatnonzero(which):
                q[k * m:(k + 1) * m] += self.rngs[k].normal(0.0, sigma, (m, 3))
        return q, v

    def restart(self, copy: int, seed: int) -> None:
        """Copy `copy` back at entry (its jitter drawn from a generator seeded with `seed`), the others untouched."""
        m = self.members
        rows = np.arange(copy * m, (copy + 1) * m)
        self.rngs[copy] = rng = np.random.default_rng(int(seed))
        q, v, yaws = entry_states(self.scenario, rng, self.entry_jitter_m)
        self.entries[rows] = q
        platoons.restart_vehicles(self.world, rows, q + self.offsets[rows], v, yaws)
        self._accel[rows] = 0.0
        self._yaw[rows] = yaws
        self._gust[rows] = 0.0
        self._held_by = None
        self._fresh[copy] = True
        if self.disturbances:
            wind = self.world.wind
            wind[rows] = self._steady_wind
            self.world.set_wind(wind)

    # ---- the guidance step, per copy -----------------------------------------------------------------------------
    def _update_wind(self) -> None:
        d = self.scenario.disturbances
        if not self.disturbances or d.gust_std <= 0:
            return
        decay = np.exp(-self.guidance_dt / d.gust_tau_s)
        draws = np.concatenate([rng.standard_normal((self.members, 3)) for rng in self.rngs])
        self._gust = decay * self._gust + d.gust_std * np.sqrt(1.0 - decay**2) * draws
        self.world.set_wind(self._steady_wind + self._gust)

    def _sense(self) -> tuple[np.ndarray, np.ndarray, CorridorPoint]:
        self._update_wind()
        q = self.positions
        v = self.world.velocities
        return q, v, self.corridor.closest(q)

    def _pairs(self, sf, v: np.ndarray, q: np.ndarray, measured: np.ndarray | None) -> tuple[np.ndarray, ...]:
        """The filter's pairs: within each copy, those within that copy's own pair radius (`neighbour_pairs`)."""
        m = self.members
        vv = v.reshape(self.copies, m, 3)
        mm = None if measured is None else measured.reshape(self.copies, m, 3)
        vp = vv if mm is None or sf.config.lag_s <= 0.0 else vv + sf.config.lag_s * mm
        same = (vp[:, 1:] == vp[:, :1]).all(axis=(1, 2))       # pair_radius is finite only for such copies
        radius = np.full(self.copies, np.inf)
        for k in np.flatnonzero(same):
            radius[k] = sf.pair_radius(vv[k], None if mm is None else mm[k])
        i, j = self._every
        r = radius[self._pair_copy]
        finite = np.isfinite(r)
        if not finite.any():
            return i, j
        d = q[i] - q[j]
        keep = ~finite | (np.einsum("pk,pk->p", d, d) <= (r * (1.0 + 1e-9) + 1e-9) ** 2)
        return i[keep], j[keep]

    def _command(self, q: np.ndarray, v: np.ndarray, cp: CorridorPoint, gains: np.ndarray | None,
                 accel: np.ndarray | None) -> None:
        """Flight's command for every copy: the field and the filter over each copy's own pairs; a copy without a
        previous velocity (just started) is filtered as a fresh Flight is, without the measured acceleration."""
        world = self.world
        centres, active = self._obstacles()
        if accel is None:
            accel = fields.acceleration(q, v, gains, self.corridor, self.field_params, centres,
                                        world.obstacle_radii[: len(centres)], lanes=self.lanes, active=active,
                                        closest=cp, pairs=self._every, only_pairs=True)
        self._commanded = accel
        sf = self.safety_filter
        if sf is not None:
            out = None
            groups = [(self._fresh, None)]
            if self._v_last is not None and not self._fresh.all():
                groups.append((~self._fresh, (v - self._v_last) / self.guidance_dt))
            corr, fall = np.zeros(self.count), np.zeros(self.count, dtype=bool)
            for which, measured in groups:
                if not which.any():
                    continue
                a = sf(accel, q, v, centres, world.obstacle_velocities[: len(centres)] if active.size else None,
                       active, cp, measured, self._pairs(sf, v, q, measured))
                rows = np.repeat(which, self.members)
                out = a if out is None else np.where(rows[:, None], a, out)
                corr[rows], fall[rows] = sf.last_correction[rows], sf.last_fallback[rows]
            sf.last_correction[:], sf.last_fallback[:] = corr, fall
            accel = out
        self._fresh[:] = False
        self._v_last = v.copy()
        self._accel = accel
        self._yaw = np.arctan2(cp.tangent[:, 1], cp.tangent[:, 0])
        self._held_by = None

    def _obstacles(self) -> tuple[np.ndarray, np.ndarray]:
        """The scenario's obstacles (those of the first 30 copies: every copy's, in its own frame)."""
        o = len(self.spec.obstacles) // self._obstacle_sets
        return self.world.obstacle_positions[:o], self.world.obstacle_active[:o]

    @property
    def _obstacle_sets(self) -> int:
        return math.ceil(self.copies / GROUP_BITS)

    @property
    def safety_filter(self):
        """The safety filter over every eVTOL (the scenario's obstacles: each copy sees its own)."""
        if not self.safety_enabled:
            return None
        if self._filter_world is not self.world:
            from aam_mujoco.safety.filter import SafetyFilter

            sc, w = self.scenario, self.world
            o = len(self.spec.obstacles) // self._obstacle_sets
            self._filter = SafetyFilter(self.count, w.obstacle_radii[:o], a_max=sc.fields.a_max, config=sc.safety,
                                        separation_m=sc.platoon.safety_separation,
                                        body_radius_m=w.vehicle.bounding_radius, floor_z=sc.fields.floor_z,
                                        corridor_radius=self.corridor.radius)
            self._filter_world = w
        return self._filter


def _batched_spec(base, copies: int, step_m: float):
    """`base` (the N·M vehicles) with one set of the obstacles per 30 copies, shifted as the copies are."""
    import dataclasses

    sets = math.ceil(copies / GROUP_BITS)
    obstacles = []
    for s in range(sets):
        dy = s * step_m
        for k, ob in enumerate(base.obstacles):
            name = ob.name or f"obstacle{k}"
            obstacles.append(ObstacleSpec(radius=ob.radius, position=(ob.position[0], ob.position[1] + dy,
                                                                      ob.position[2]),
                                          name=name if s == 0 else f"{name}_{s}"))
    return dataclasses.replace(base, obstacles=tuple(obstacles), platoons=copies)


def _local_names(base, copies: int) -> dict[str, str]:
    """World obstacle name -> the scenario's (the copies' obstacle sets beyond the first carry a suffix)."""
    names = [ob.name or f"obstacle{k}" for k, ob in enumerate(base.obstacles)]
    return {f"{name}_{s}": name for s in range(1, math.ceil(copies / GROUP_BITS)) for name in names}
