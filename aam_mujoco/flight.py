"""One platoon's flight in MuJoCo, slot by slot: composite field -> thrust controller -> mj_step.

`Flight` is what the scenario runner, the gymnasium and dm_control environments and the digital twin share: it
builds the world of a scenario (with or without the disturbances a twin cannot know), holds the guidance and
control loops at their own rates, and flies one slot at a time with the gains it is given. MuJoCo integrates the
forces; nothing is teleported.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from . import fields
from .control import ThrustController
from .scenario import Scenario
from .world import ObstacleSpec, World, WorldSpec, build

GRAVITY = 9.81


class DivergenceError(RuntimeError):
    """The flight left the numerically sane envelope (NaN, or far out of bounds); `result` keeps what was flown."""

    def __init__(self, message: str, result: object | None = None) -> None:
        super().__init__(message)
        self.result = result


@dataclass(frozen=True)
class SlotRecord:
    """What one slot produced, sampled at the guidance rate: G samples after each guidance period."""

    times: np.ndarray  # (G,)
    positions: np.ndarray  # (G, M, 3)
    velocities: np.ndarray  # (G, M, 3)
    accelerations: np.ndarray  # (G, M, 3) commanded by the field
    thrusts: np.ndarray  # (G, M, R) rotor thrusts commanded
    obstacle_positions: np.ndarray  # (G, O, 3)
    obstacle_active: np.ndarray  # (G, O)


def obstacle_specs(scenario: Scenario, disturbances: bool = True) -> tuple[ObstacleSpec, ...]:
    """The scenario's obstacles as world specs; without disturbances only the static, always-present ones."""
    specs = []
    for i, ob in enumerate(scenario.obstacles):
        moving = bool(ob.waypoints) or any(abs(c) > 0 for c in ob.velocity)
        if not disturbances and (moving or ob.appear_time > 0):
            continue
        specs.append(ObstacleSpec(radius=ob.radius, position=tuple(ob.position), velocity=tuple(ob.velocity),
                                  waypoints=tuple(tuple(w) for w in ob.waypoints), speed=ob.speed,
                                  appear_time=ob.appear_time, name=f"obstacle{i}"))
    return tuple(specs)


class Flight:
    """The MuJoCo flight of a scenario's platoon, advanced one slot δ at a time with gains held fixed in a slot."""

    def __init__(self, scenario: Scenario, *, seed: int | None = None, disturbances: bool = True,
                 entry_jitter_m: float = 0.0) -> None:
        """`entry_jitter_m` shifts each entry point by a seeded uniform offset across the corridor (for learning)."""
        self.scenario = scenario
        self.disturbances = disturbances
        self.seed = scenario.seed if seed is None else seed
        self.rng = np.random.default_rng(self.seed)
        self.corridor = scenario.build_corridor()
        t = scenario.time
        self.count = scenario.platoon.count
        self.lanes = scenario.lanes()
        self.entries, self.exits = scenario.entry_exit()
        tangent = self.corridor.tangent_at(np.zeros(self.count))
        if entry_jitter_m > 0:
            jitter = self.rng.uniform(-entry_jitter_m, entry_jitter_m, (self.count, 3))
            jitter -= (jitter * tangent).sum(axis=1, keepdims=True) * tangent  # stay in the entry plane
            self.entries = self.entries + jitter
        yaws = np.arctan2(tangent[:, 1], tangent[:, 0])
        self.spec = WorldSpec(
            positions=self.entries,
            velocities=tangent * scenario.platoon.entry_speed,
            yaws=yaws,
            timestep=t.physics_dt,
            obstacles=obstacle_specs(scenario, disturbances),
            tube_points=self.corridor.sample(max(2, int(self.corridor.length / 20.0) + 1)),
            tube_radius=self.corridor.radius,
            station=tuple(scenario.sim.station),
            wind=tuple(scenario.disturbances.wind) if disturbances else (0.0, 0.0, 0.0),
        )
        self.world: World = build(self.spec)
        self.controller = ThrustController(self.world.vehicle, self.count, dt=t.physics_dt)
        self.params = scenario.fields
        self.steps_per_guidance = max(1, round(1.0 / (t.guidance_hz * t.physics_dt)))
        self.guidance_dt = self.steps_per_guidance * t.physics_dt
        self.guidance_per_slot = max(1, round(t.slot_s / self.guidance_dt))
        self.slot = 0
        self._gust = np.zeros((self.count, 3))
        self._steady_wind = np.asarray(self.spec.wind, dtype=float)
        self._out_of_bounds = 5.0 * self.corridor.radius + 500.0

    # ---- state -------------------------------------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Simulated time, s."""
        return float(self.world.data.time)

    @property
    def positions(self) -> np.ndarray:
        """(M,3) positions, m."""
        return self.world.positions.copy()

    @property
    def velocities(self) -> np.ndarray:
        """(M,3) world-frame velocities, m/s."""
        return self.world.velocities.copy()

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
            self.world.data.time = time
        self.controller.reset()

    # ---- flying ------------------------------------------------------------------------------------------------
    def _update_wind(self) -> None:
        d = self.scenario.disturbances
        if not self.disturbances or d.gust_std <= 0:
            return
        decay = np.exp(-self.guidance_dt / d.gust_tau_s)
        self._gust = decay * self._gust + d.gust_std * np.sqrt(1.0 - decay**2) * self.rng.standard_normal(
            self._gust.shape)
        self.world.set_wind(self._steady_wind + self._gust)

    def _problem(self, q: np.ndarray, v: np.ndarray, dev: np.ndarray) -> str | None:
        if not (np.isfinite(q).all() and np.isfinite(v).all()):
            return f"state became non-finite at t = {self.time:.2f} s"
        far = np.flatnonzero(dev > self._out_of_bounds)
        if far.size:
            m = int(far[0])
            return (f"eVTOL {m} is {dev[m]:.0f} m from the centreline at t = {self.time:.2f} s "
                    f"(bound {self._out_of_bounds:.0f} m)")
        return None

    def _raise_if_diverged(self, q: np.ndarray, v: np.ndarray, dev: np.ndarray, n: int, *series: np.ndarray
                           ) -> None:
        """Raises DivergenceError with the first `n` guidance samples of the slot when the state is not sane."""
        problem = self._problem(q, v, dev)
        if problem is not None:
            raise DivergenceError(problem, SlotRecord(*(s[:n] for s in series)))

    def fly_slot(self, gains: np.ndarray, on_guidance: Callable[[int], None] | None = None) -> SlotRecord:
        """Flies one slot with `gains` (M,3) held fixed; raises DivergenceError if the flight blows up.

        `on_guidance(g)` is called after each guidance period g (the renderer draws frames there)."""
        gains = np.asarray(gains, dtype=float)
        if gains.shape != (self.count, 3):
            raise ValueError(f"gains must have shape ({self.count}, 3), got {gains.shape}")
        G, M = self.guidance_per_slot, self.count
        world = self.world
        R = world.vehicle.rotor_positions.shape[0]
        O = len(self.spec.obstacles)
        rec_t = np.empty(G)
        rec_q = np.empty((G, M, 3))
        rec_v = np.empty((G, M, 3))
        rec_a = np.empty((G, M, 3))
        rec_u = np.empty((G, M, R))
        rec_op = np.empty((G, O, 3))
        rec_oa = np.empty((G, O), dtype=bool)
        corridor = self.corridor
        for g in range(G):
            self._update_wind()
            q = world.positions
            v = world.velocities
            cp = corridor.closest(q)  # once per guidance period: fields, heading and the divergence check use it
            if g > 0:
                self._raise_if_diverged(q, v, cp.deviation, g, rec_t, rec_q, rec_v, rec_a, rec_u, rec_op, rec_oa)
            accel = fields.acceleration(q, v, gains, corridor, self.params, world.obstacle_positions,
                                        world.obstacle_radii, lanes=self.lanes, active=world.obstacle_active,
                                        closest=cp)
            yaw = np.arctan2(cp.tangent[:, 1], cp.tangent[:, 0])
            for _ in range(self.steps_per_guidance):
                thrusts = self.controller(accel, yaw, world.rotations, world.angular_velocities)
                world.set_rotor_thrusts(thrusts)
                world.step()
            rec_t[g] = world.data.time
            rec_q[g] = world.positions
            rec_v[g] = world.velocities
            rec_a[g] = accel
            rec_u[g] = thrusts
            rec_op[g] = world.obstacle_positions
            rec_oa[g] = world.obstacle_active
            if on_guidance is not None:
                on_guidance(g)
        q, v = world.positions, world.velocities
        self._raise_if_diverged(q, v, corridor.deviation(q), G, rec_t, rec_q, rec_v, rec_a, rec_u, rec_op, rec_oa)
        self.slot += 1
        return SlotRecord(rec_t, rec_q, rec_v, rec_a, rec_u, rec_op, rec_oa)
