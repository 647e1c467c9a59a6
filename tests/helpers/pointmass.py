"""Point-mass double integrator flown by the composite field: a stand-in for the MuJoCo vehicle in layer-0 tests.

The guidance (``fields.acceleration``) runs every ``1/guidance_hz``; its command is held for one guidance period and
the vehicle's acceleration follows it through a first-order lag ``lag_s`` (the ~0.1-0.3 s response of a 900 kg
multirotor's thrust loop). Each hold period is integrated exactly (closed form of the lagged double integrator).
Contacts: a vehicle sphere of ``vehicle_radius`` touching an obstacle or another vehicle creates one event per new
contact pair, as the physics world does.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from aam_mujoco.analysis import metrics
from aam_mujoco.guidance import fields
from aam_mujoco.scenario import Scenario


class Contact(NamedTuple):
    time: float
    vehicle: int
    other: str


@dataclass
class Flight:
    times: np.ndarray                  # (T,)
    positions: np.ndarray              # (T,M,3)
    velocities: np.ndarray             # (T,M,3)
    commands: np.ndarray               # (T,M,3) commanded accelerations
    obstacle_positions: np.ndarray     # (T,O,3)
    obstacle_active: np.ndarray        # (T,O)
    events: list[Contact]
    exits: np.ndarray                  # (M,3)
    metrics: dict[str, Any] = field(default_factory=dict)


GainSchedule = Callable[[int, np.ndarray], np.ndarray]   # (slot, current gains) -> new gains (M,3)


def fly(scenario: Scenario, gains: np.ndarray | GainSchedule | None = None, *, lag_s: float = 0.2,
        params: fields.FieldParams | None = None, vehicle_radius: float = 4.0, duration_s: float | None = None,
        sensor_noise_m: float = 0.0, seed: int = 0) -> Flight:
    """Fly the scenario to the end; ``gains``: fixed (M,3), or a schedule called at each slot start."""
    corridor = scenario.build_corridor()
    params = scenario.fields if params is None else params
    entry, exits = scenario.entry_exit()
    lanes = scenario.lanes()
    m = scenario.platoon.count
    q = entry.copy()
    v = scenario.initial_velocities()
    a = np.zeros((m, 3))
    g = scenario.gains() if gains is None or callable(gains) else np.broadcast_to(np.asarray(gains, float), (m, 3))
    schedule = gains if callable(gains) else None
    radii = scenario.obstacle_radii()
    h = scenario.time.guidance_dt
    duration = scenario.time.duration_s if duration_s is None else duration_s
    steps = int(round(duration / h))
    per_slot = max(int(round(scenario.time.slot_s / h)), 1)
    decay = np.exp(-h / lag_s) if lag_s > 0 else 0.0
    rng = np.random.default_rng(seed)
    o = len(radii)
    times = np.arange(steps + 1) * h
    pos = np.empty((steps + 1, m, 3))
    vel = np.empty((steps + 1, m, 3))
    cmd = np.zeros((steps + 1, m, 3))
    obs_pos = np.empty((steps + 1, o, 3))
    obs_act = np.empty((steps + 1, o), dtype=bool)
    events: list[Contact] = []
    touching: set[tuple[int, str]] = set()
    for k in range(steps + 1):
        t = times[k]
        centres = scenario.obstacle_positions(t)
        active = scenario.obstacle_active(t)
        pos[k], vel[k], obs_pos[k], obs_act[k] = q, v, centres, active
        _contacts(t, q, centres, radii, active, vehicle_radius, touching, events)
        if k == steps:
            break
        if schedule is not None and k % per_slot == 0:
            g = np.asarray(schedule(k // per_slot, np.array(g)), dtype=float).reshape(m, 3)
        q_meas = q + rng.normal(0.0, sensor_noise_m, q.shape) if sensor_noise_m > 0 else q
        u = fields.acceleration(q_meas, v, g, corridor, params, centres, radii, lanes=lanes, active=active)
        cmd[k] = u
        # exact integration of q'' = a, a' = (u - a)/lag over one hold period
        if lag_s > 0:
            e = a - u
            q = q + v * h + 0.5 * u * h * h + e * lag_s * (h - lag_s * (1.0 - decay))
            v = v + u * h + e * lag_s * (1.0 - decay)
            a = u + e * decay
        else:
            q = q + v * h + 0.5 * u * h * h
            v = v + u * h
            a = u
    flight = Flight(times, pos, vel, cmd, obs_pos, obs_act, events, exits)
    flight.metrics = metrics.flight_metrics(times, pos, corridor, exits, obs_pos, radii, obs_act, events, h,
                                            arrival_radius=scenario.platoon.arrival_radius)
    return flight


def _contacts(t: float, q: np.ndarray, centres: np.ndarray, radii: np.ndarray, active: np.ndarray,
              vehicle_radius: float, touching: set[tuple[int, str]], events: list[Contact]) -> None:
    now: set[tuple[int, str]] = set()
    if len(radii):
        d = np.linalg.norm(q[:, None, :] - centres[None], axis=2) - radii[None] - vehicle_radius
        for i, j in zip(*np.nonzero((d < 0) & active[None]), strict=True):
            now.add((int(i), f"obstacle{j}"))
    dd = np.linalg.norm(q[:, None, :] - q[None], axis=2)
    for i, j in zip(*np.nonzero(np.triu(dd < 2 * vehicle_radius, k=1)), strict=True):
        now.add((int(i), f"evtol{j}"))
    for pair in sorted(now - touching):
        events.append(Contact(t, pair[0], pair[1]))
    touching.clear()
    touching.update(now)


def summary(flight: Flight) -> str:
    """One line of the key metrics."""
    mt = flight.metrics
    arr = ", ".join("-" if a is None else f"{a:.1f}" for a in mt["arrival_time_s"])
    clear = mt["min_obstacle_clearance_m"]
    return (f"sep {mt['min_separation_m']:.1f} m, clearance {'-' if clear is None else f'{clear:.1f}'} m, "
            f"max dev {mt['max_deviation_m']:.1f} m, outside {mt['time_outside_corridor_s']:.2f} s, "
            f"arrivals [{arr}] s, vmax {mt['max_speed_mps']:.1f}, collisions {mt['collisions']}")
