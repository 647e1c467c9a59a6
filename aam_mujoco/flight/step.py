"""One platoon's flight in MuJoCo: the one guidance step (composite field -> safety filter -> thrust controller ->
mj_step).

`Flight` is what the scenario runner, the gymnasium and dm_control environments and the digital twin share: it builds
the world of a scenario (`physics.scenario_world`), holds the guidance and control loops at their own rates, bounds
the state (divergence) and flies one slot at a time with the gains it is given. At each guidance step it draws the
gusts, senses the state, makes the one neighbour-pair query, asks the field (or an agent) for the command and the
safety filter for the closest safe acceleration, and holds both while the controller turns them into rotor thrusts at
every physics step. The dm_control tasks call `guidance_update` and `actuate` from their sub-step hook, so that both
fly the same code. See docs/physics.md (rates, the loop) and docs/safety.md (the filter).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from aam_mujoco.guidance import fields
from aam_mujoco.guidance.corridor import CorridorPoint
from aam_mujoco.guidance.geometry import TREE_FROM, Neighbourhood, all_pairs, neighbour_pairs, neighbourhood
from aam_mujoco.physics.atmosphere import Dryden
from aam_mujoco.physics.control import ThrustController
from aam_mujoco.physics.scenario_world import RandomSource, entry_states, world_spec
from aam_mujoco.physics.world import World, build
from aam_mujoco.safety.filter import SafetyFilter
from aam_mujoco.scenario import Scenario
from aam_mujoco.util.scratch import Scratch

GRAVITY = 9.81


class DivergenceError(RuntimeError):
    """The flight left the numerically sane envelope (NaN, or far out of bounds); `result` keeps what was flown."""

    def __init__(self, message: str, result: object | None = None) -> None:
        super().__init__(message)
        self.result = result


@dataclass(frozen=True)
class SlotRecord:
    """What one slot produced: S samples, one after each guidance period (S = G), or after each physics step
    (S = G k, ``fly_slot(every_step=True)``); commands and filter activity are held between guidance updates."""

    times: np.ndarray  # (S,)
    positions: np.ndarray  # (S, M, 3)
    velocities: np.ndarray  # (S, M, 3)
    accelerations: np.ndarray  # (S, M, 3) commanded to the controller (the field's, after the safety filter)
    thrusts: np.ndarray  # (S, M, R) rotor thrusts commanded
    obstacle_positions: np.ndarray  # (S, O, 3)
    obstacle_active: np.ndarray  # (S, O)
    corrections: np.ndarray  # (S, M) ‖a − a_cmd‖ of the safety filter, m/s² (0 when it is off)
    fallbacks: np.ndarray  # (S, M) bool: the filter's barriers conflicted and its fallback flew
    attitudes: np.ndarray  # (S, M, 4) unit quaternions (w, x, y, z), body -> world
    angular_rates: np.ndarray  # (S, M, 3) rad/s, body frame
    commanded: np.ndarray  # (S, M, 3) the field's acceleration before the safety filter, m/s²
    electric_power: np.ndarray  # (S, M) electrical power of the last physics step, W (NaN: energy accounting off)
    electric_energy: np.ndarray  # (S, M) electrical energy drawn since the start, J (NaN: accounting off)


class Flight:
    """The MuJoCo flight of a scenario's platoon, advanced one slot δ at a time with gains held fixed in a slot."""

    def __init__(self, scenario: Scenario, *, seed: int | None = None, disturbances: bool = True,
                 entry_jitter_m: float = 0.0, rng: RandomSource | None = None, world: World | None = None,
                 safety: bool | None = None, visual: bool = True) -> None:
        """`entry_jitter_m` shifts each entry point by a uniform offset across the corridor (for learning); `rng`
        (default: a Generator seeded with `seed`) draws it, the gusts and the sensor noise. `world`: fly this world
        (built from the same scenario, e.g. a dm_control physics copy) instead of building one. `safety`: the
        safety filter on or off (default: the scenario's ``[safety] enabled``). `visual=False` builds the headless world
        (no visual-only geoms, see :mod:`aam_mujoco.physics.scene`) for a flight that is not rendered: the same
        dynamics."""
        self.scenario = scenario
        self.disturbances = disturbances
        self.seed = scenario.seed if seed is None else seed
        self.rng: RandomSource = np.random.default_rng(self.seed) if rng is None else rng
        self.corridor = scenario.build_corridor()
        self.count = scenario.platoon.count
        self.lanes = scenario.lanes()
        self.entries, velocities, yaws = entry_states(scenario, self.rng, entry_jitter_m)
        _, self.exits = scenario.entry_exit()
        self.spec = world_spec(scenario, self.entries, velocities, yaws, disturbances=disturbances, visual=visual,
                               corridor=self.corridor)
        self.world: World = build(self.spec) if world is None else world
        self._init_loops(yaws, safety)

    def _init_loops(self, yaws: np.ndarray, safety: bool | None = None) -> None:
        """What the constructor sets after the world: the controller, the guidance clock, the held command, the
        safety filter's switch, the neighbour pairs and the turbulence (BatchFlight's too)."""
        t, scenario = self.scenario.time, self.scenario
        self.controller = ThrustController(self.world.vehicle, self.count, dt=t.physics_dt)
        self.field_params = scenario.fields
        self.steps_per_guidance = t.steps_per_guidance
        self.guidance_dt = t.guidance_step_s
        self.guidance_per_slot = t.guidance_per_slot
        self.slot = 0
        self._gust = np.zeros((self.count, 3))
        self._steady_wind = np.asarray(self.spec.wind, dtype=float)
        self._out_of_bounds = 5.0 * self.corridor.radius + 500.0
        self._accel = np.zeros((self.count, 3))
        self._commanded = self._accel                # the field's acceleration before the safety filter
        self._yaw = yaws.copy()
        self._held_by: ThrustController | None = None  # the controller holding (_accel, _yaw), None: not held
        self.safety_enabled = scenario.safety.enabled if safety is None else bool(safety)
        self._filter: SafetyFilter | None = None
        self._filter_world: World | None = None
        self._v_last: np.ndarray | None = None       # velocities at the last guidance update (for the filter)
        self._every = self._all_pairs()             # every neighbour pair (what an infinite pair radius asks for)
        self._sweep = Scratch()                 # the neighbour query's arrays, reused every guidance step
        self._attach_turbulence()

    def _all_pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """Every pair (i, j), i < j, of eVTOLs that may interact (all of them here)."""
        return all_pairs(self.count)

    def _attach_turbulence(self) -> None:
        """Dryden turbulence on the world when the scenario asks for it, from a child stream of `rng` (spawned,
        so that the gusts, the jitter and the sensor noise keep their draws); none otherwise."""
        d = self.scenario.disturbances
        if not (self.disturbances and d.turbulence == "dryden"):
            self.world.set_turbulence(None)
            return
        rng = self.rng
        child = rng.spawn(1)[0] if isinstance(rng, np.random.Generator) else np.random.default_rng(
            int(rng.randint(2**31)))
        self.world.set_turbulence(Dryden(self.count, self.world.timestep, d.wind_20ft, child))
    @property
    def safety_filter(self) -> SafetyFilter | None:
        """The safety filter of the current world (None when off); rebuilt when the world is (the twin's charts)."""
        if not self.safety_enabled:
            return None
        if self._filter_world is not self.world:
            sc, w = self.scenario, self.world
            self._filter = SafetyFilter(self.count, w.obstacle_radii, a_max=sc.fields.a_max, config=sc.safety,
                                        separation_m=sc.platoon.safety_separation,
                                        body_radius_m=w.vehicle.bounding_radius, floor_z=sc.fields.floor_z,
                                        corridor_radius=self.corridor.radius)
            self._filter_world = w
        return self._filter

    # ---- state -------------------------------------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Simulated time, s."""
        return self.world.time

    @property
    def positions(self) -> np.ndarray:
        """(M,3) positions, m."""
        return self.world.positions

    @property
    def velocities(self) -> np.ndarray:
        """(M,3) world-frame velocities, m/s."""
        return self.world.velocities

    @property
    def accelerations(self) -> np.ndarray:
        """(M,3) the desired accelerations held since the last guidance update, m/s²."""
        return self._accel.copy()

    def reported_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities as the eVTOLs report them (with the scenario's sensor noise, if any)."""
        q, v = self.positions, self.velocities
        sigma = self.scenario.disturbances.sensor_noise_m if self.disturbances else 0.0
        if sigma > 0:
            q = q + self.rng.normal(0.0, sigma, q.shape)
        return q, v

    def sync_to(self, positions: np.ndarray, velocities: np.ndarray, time: float | None = None) -> None:
        """Restarts the vehicles (level, at rest in rotation) from reported positions and velocities."""
        self.world.set_vehicle_states(positions, velocities)
        if time is not None:
            self.world.set_time(time)
        self.controller.reset()
        self._v_last = None

    def start_episode(self, rng: RandomSource, entry_jitter_m: float) -> None:
        """Restarts the platoon at entry (see `entry_states`), drawing from `rng` from now on; the world's clock and
        contact events are the caller's (a dm_control reset has set them)."""
        self.rng = rng
        positions, velocities, yaws = entry_states(self.scenario, rng, entry_jitter_m)
        self.world.set_vehicle_states(positions, velocities)
        self.controller.reset()
        self._v_last = None
        self.slot = 0
        self._accel[:] = 0.0
        self._yaw[:] = yaws
        self._held_by = None
        self._gust[:] = 0.0
        self.world.set_wind(self._steady_wind)
        self._attach_turbulence()
        if self.world.energy is not None:
            self.world.energy.reset()

    # ---- the guidance step -------------------------------------------------------------------------------------
    def _update_wind(self) -> None:
        d = self.scenario.disturbances
        if not self.disturbances or d.gust_std <= 0:
            return
        decay = np.exp(-self.guidance_dt / d.gust_tau_s)
        self._gust = decay * self._gust + d.gust_std * np.sqrt(1.0 - decay**2) * self.rng.standard_normal(
            self._gust.shape)
        self.world.set_wind(self._steady_wind + self._gust)

    def _sense(self) -> tuple[np.ndarray, np.ndarray, CorridorPoint]:
        """Gusts for the coming guidance period, then the state and its closest centreline points."""
        self._update_wind()
        q = self.world.positions
        v = self.world.velocities
        return q, v, self.corridor.closest(q, compiled=self.count >= TREE_FROM)  # once per guidance period

    def _command(self, q: np.ndarray, v: np.ndarray, cp: CorridorPoint, gains: np.ndarray | None,
                 accel: np.ndarray | None) -> None:
        """Holds the field's acceleration for `gains` (or the given `accel`), through the safety filter, and the
        corridor's heading."""
        world = self.world
        centres, active = world.obstacle_positions, world.obstacle_active
        sf = self.safety_filter
        measured = None if self._v_last is None else (v - self._v_last) / self.guidance_dt
        radius = sf.pair_radius(v, measured) if sf is not None else 0.0
        near = self._neighbourhood(q, radius)                       # the step's one neighbour structure
        if accel is None:
            accel = fields.acceleration(q, v, gains, self.corridor, self.field_params, centres,
                                        world.obstacle_radii, lanes=self.lanes, active=active, closest=cp,
                                        pairs=self._field_pairs(q, near), tree=near)
        self._commanded = accel
        if sf is not None:
            pairs = neighbour_pairs(q, radius, self._every, near)   # the filter's pairs
            accel = sf(accel, q, v, centres, world.obstacle_velocities if world.obstacle_active.size else None,
                       active, cp, measured, pairs)
        self._v_last = v.copy()
        self._accel = accel
        self._yaw = np.arctan2(cp.tangent[:, 1], cp.tangent[:, 0])
        self._held_by = None

    def _neighbourhood(self, q: np.ndarray, radius: float) -> Neighbourhood | None:
        """From TREE_FROM eVTOLs, the pairs within the filter's pair radius and the field's d_sep (None below)."""
        if self.count < TREE_FROM:
            return None
        d_sep = self.field_params.d_sep
        return neighbourhood(q, max(radius, d_sep) if np.isfinite(radius) else d_sep, self._sweep)

    def _field_pairs(self, q: np.ndarray, near: Neighbourhood | None) -> tuple[np.ndarray, np.ndarray] | None:
        """The field's candidate pairs: those of `near` within d_sep (with the same hair as `close_pairs`)."""
        if near is None:
            return None
        return near.within(q, self.field_params.d_sep) if near.radius > self.field_params.d_sep else (near.first,
                                                                                                   near.second)

    def guidance_update(self, gains: np.ndarray | None = None, accel: np.ndarray | None = None) -> CorridorPoint:
        """One guidance update: gusts, then the field's acceleration for `gains` (M,3), or the desired `accel`
        (M,3) itself, and the heading, held until the next update; returns the sensed closest points."""
        if (gains is None) == (accel is None):
            raise ValueError("guidance_update needs exactly one of gains (M,3) or accel (M,3)")
        q, v, cp = self._sense()
        self._command(q, v, cp, gains, None if accel is None else np.asarray(accel, dtype=float))
        return cp

    def actuate(self) -> np.ndarray:
        """The controller's rotor thrusts (M,R) for the held command, applied for the next physics step."""
        world, ctrl = self.world, self.controller
        if self._held_by is not ctrl:                        # the thrust vector once per command (no velocities:
            ctrl.hold(self._accel, self._yaw)                # it depends on the command alone)
            self._held_by = ctrl
        views = world.views                                  # live read-only views: the controller only reads them
        thrusts = ctrl.thrusts(views.rotations, views.angular_velocities)
        world.set_rotor_thrusts(thrusts)
        return thrusts

    def problem(self, q: np.ndarray, v: np.ndarray, deviation: np.ndarray) -> str | None:
        """Why the state is not sane (non-finite, or beyond the divergence bound from the centreline), or None."""
        if not (np.isfinite(q).all() and np.isfinite(v).all()):
            return f"state became non-finite at t = {self.time:.2f} s"
        far = np.flatnonzero(deviation > self._out_of_bounds)
        if far.size:
            m = int(far[0])
            return (f"eVTOL {m} is {deviation[m]:.0f} m from the centreline at t = {self.time:.2f} s "
                    f"(bound {self._out_of_bounds:.0f} m)")
        return None

    def _raise_if_diverged(self, q: np.ndarray, v: np.ndarray, dev: np.ndarray, n: int, *series: np.ndarray
                           ) -> None:
        """Raises DivergenceError with the first `n` guidance samples of the slot when the state is not sane."""
        problem = self.problem(q, v, dev)
        if problem is not None:
            raise DivergenceError(problem, SlotRecord(*(s[:n] for s in series)))

    def _slot_arrays(self, samples: int) -> tuple[np.ndarray, ...]:
        """Preallocated arrays of one slot's SlotRecord fields for `samples` samples."""
        S, M = samples, self.count
        R = self.world.vehicle.rotor_positions.shape[0]
        O = len(self.spec.obstacles)
        return (np.empty(S), np.empty((S, M, 3)), np.empty((S, M, 3)), np.empty((S, M, 3)), np.empty((S, M, R)),
                np.empty((S, O, 3)), np.empty((S, O), dtype=bool), np.zeros((S, M)), np.zeros((S, M), dtype=bool),
                np.empty((S, M, 4)), np.empty((S, M, 3)), np.empty((S, M, 3)), np.full((S, M), np.nan),
                np.full((S, M), np.nan))

    def _sample(self, rec: tuple[np.ndarray, ...], s: int, thrusts: np.ndarray, correction: np.ndarray | None,
                fallback: np.ndarray | None) -> None:
        """Writes sample `s` of the state and the held command into the slot's arrays (no allocation)."""
        world, views = self.world, self.world.views
        rec[0][s] = world.time
        rec[1][s] = views.positions
        rec[2][s] = views.velocities
        rec[3][s] = self._accel
        rec[4][s] = thrusts
        rec[5][s] = world.obstacle_positions
        rec[6][s] = world.obstacle_active
        if correction is not None:
            rec[7][s] = correction
            rec[8][s] = fallback
        rec[9][s] = views.quaternions
        rec[10][s] = views.angular_velocities
        rec[11][s] = self._commanded
        meter = world.energy
        if meter is not None:
            rec[12][s] = meter.power
            rec[13][s] = meter.energy

    def fly_slot(self, gains: np.ndarray, on_guidance: Callable[[int], None] | None = None, *,
                 every_step: bool = False) -> SlotRecord:
        """Flies one slot with `gains` (M,3) held fixed; raises DivergenceError if the flight blows up.

        `on_guidance(g)` is called after each guidance period g (the renderer draws frames there). `every_step`:
        sample after every physics step (the record's ``--record-rate physics``), not after each guidance period."""
        gains = np.asarray(gains, dtype=float)
        if gains.shape != (self.count, 3):
            raise ValueError(f"gains must have shape ({self.count}, 3), got {gains.shape}")
        G, k = self.guidance_per_slot, self.steps_per_guidance
        per = k if every_step else 1                      # samples per guidance period
        world = self.world
        rec = self._slot_arrays(G * per)
        for g in range(G):
            q, v, cp = self._sense()
            if g > 0:
                self._raise_if_diverged(q, v, cp.deviation, g * per, *rec)
            self._command(q, v, cp, gains, None)
            sf = self._filter if self.safety_enabled else None
            corr, fall = (sf.last_correction, sf.last_fallback) if sf is not None else (None, None)
            for j in range(k):
                thrusts = self.actuate()
                world.step()
                if every_step:
                    self._sample(rec, g * k + j, thrusts, corr, fall)
            if not every_step:
                self._sample(rec, g, thrusts, corr, fall)
            if on_guidance is not None:
                on_guidance(g)
        q, v = self.positions, world.velocities
        self._raise_if_diverged(q, v, self.corridor.deviation(q), G * per, *rec)
        self.slot += 1
        return SlotRecord(*rec)
