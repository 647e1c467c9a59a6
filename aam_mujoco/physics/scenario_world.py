"""A scenario's world: its obstacles as specs, the platoon's entry states and the `WorldSpec` built from them.

The one place where a `Scenario` becomes a world description; `flight.step.Flight` and the replay of a saved run
(`viz.replay`) both build their world from it.
"""

from __future__ import annotations

import numpy as np

from aam_mujoco.guidance.corridor import Corridor
from aam_mujoco.physics.scene import ObstacleSpec, WorldSpec
from aam_mujoco.scenario import Scenario

__all__ = ["RandomSource", "entry_states", "obstacle_specs", "world_spec"]

RandomSource = np.random.Generator | np.random.RandomState
"""Where the entry jitter, gusts and sensor noise are drawn from: a numpy Generator, or dm_control's RandomState."""


def obstacle_specs(scenario: Scenario, disturbances: bool = True) -> tuple[ObstacleSpec, ...]:
    """The scenario's obstacles as world specs, named as in the scenario (else ``obstacle<i>``, i its index there);
    without disturbances only the static, always-present ones."""
    specs = []
    for i, ob in enumerate(scenario.obstacles):
        moving = bool(ob.waypoints) or any(abs(c) > 0 for c in ob.velocity)
        if not disturbances and (moving or ob.appear_time > 0):
            continue
        specs.append(ObstacleSpec(radius=ob.radius, position=tuple(ob.position), velocity=tuple(ob.velocity),
                                  waypoints=tuple(tuple(w) for w in ob.waypoints), speed=ob.speed,
                                  appear_time=ob.appear_time, name=ob.name or f"obstacle{i}"))
    return tuple(specs)


def entry_states(scenario: Scenario, rng: RandomSource, entry_jitter_m: float = 0.0
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(positions, velocities, yaws) at entry: the lanes' entry points shifted across the corridor by a uniform offset
    of up to `entry_jitter_m` (drawn from `rng` when > 0), at the entry speed along the entry tangent."""
    corridor = scenario.build_corridor()
    count = scenario.platoon.count
    entries, _ = scenario.entry_exit()
    tangent = corridor.tangent_at(scenario.entry_arc_lengths())
    if entry_jitter_m > 0:
        jitter = rng.uniform(-entry_jitter_m, entry_jitter_m, (count, 3))
        jitter -= (jitter * tangent).sum(axis=1, keepdims=True) * tangent  # stay in the entry plane
        entries = entries + jitter
    yaws = np.arctan2(tangent[:, 1], tangent[:, 0])
    return entries, tangent * scenario.platoon.entry_speed, yaws


def world_spec(scenario: Scenario, positions: np.ndarray, velocities: np.ndarray, yaws: np.ndarray, *,
               disturbances: bool = True, visual: bool = True, corridor: Corridor | None = None) -> WorldSpec:
    """The world of `scenario` with its platoon at (M,3) `positions`, (M,3) `velocities` (m/s) and (M,) `yaws` (rad);
    without disturbances no wind and only the static obstacles; `visual=False` the headless world."""
    t = scenario.time
    corridor = scenario.build_corridor() if corridor is None else corridor
    return WorldSpec(
        positions=positions,
        velocities=velocities,
        yaws=yaws,
        timestep=t.physics_dt,
        obstacles=obstacle_specs(scenario, disturbances),
        tube_points=corridor.sample(max(2, int(corridor.length / 20.0) + 1)),
        tube_radius=corridor.radius,
        station=tuple(scenario.sim.station),
        more_stations=tuple(scenario.sim.station_points[1:]),
        wind=tuple(scenario.disturbances.wind) if disturbances else (0.0, 0.0, 0.0),
        rotor_model=t.rotor_model,
        rotor_lag=t.rotor_lag,
        visual=visual,
        energy=scenario.energy if scenario.energy.enabled else None,
    )
