"""Alg. 5's deduction: the SIM twin optimises P, Ψ over a predicted trajectory, the eVTOL twin deduces and flies the
gains, until the trajectory settles (docs/twin.md)."""

from __future__ import annotations

import hashlib
import time as _time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from aam_mujoco.comm import SimChannel, optimize_joint
from aam_mujoco.flight.retune import RetunePolicy
from aam_mujoco.scenario import Scenario
from aam_mujoco.twin.evtol_twin import TwinFlight, TwinState
from aam_mujoco.twin.sim_twin import SimPlan, StationsTwin, schedule_slots

__all__ = ["Deduction", "DigitalTwin", "SimPlan", "digest", "lane_trajectory"]


def digest(theta: np.ndarray) -> dict[str, Any]:
    """A short fingerprint of phases: their SHA-256 and mean."""
    a = np.ascontiguousarray(theta, dtype=np.float64)
    return {"sha256": hashlib.sha256(a.tobytes()).hexdigest(), "mean_phase_rad": float(a.mean())}


@dataclass(frozen=True, eq=False)
class Deduction:
    """One run of Alg. 5 from slot `start` to the end: the plan and how it was reached."""

    start: int
    positions: np.ndarray        # (n+1, M, 3) predicted slot-boundary positions, slot start..N
    velocities: np.ndarray       # (n+1, M, 3)
    gains: np.ndarray            # (n, M, 3) gain schedule
    p: np.ndarray                # (n, M) W
    theta: np.ndarray            # (n, L, K) rad; (n, S, L, K) with S stations
    rates: np.ndarray            # (n, M) predicted rates on the predicted trajectory
    served: np.ndarray           # (n, M) bool: the eVTOLs the station serves (all, unless scheduled)
    iterations: int
    converged: bool
    changes: tuple[float, ...]   # max position change per iteration, m
    predicted_contacts: int
    states: tuple[TwinState, ...] = field(repr=False)   # (n+1) twin states at the slot boundaries
    serving: np.ndarray | None = None   # (n, M) each eVTOL's planned station (None: one station)

    def log(self, full_theta: bool = True) -> dict[str, Any]:
        """A record of the deduction: convergence, the plan (gains, P, Ψ or its digests, predicted positions)."""
        out = {"slot": self.start, "iterations": self.iterations, "converged": self.converged,
               "trajectory_change_m": list(self.changes),
               "predicted_sum_rate_bps_hz": float(self.rates.sum(axis=1).mean()),
               "predicted_contacts": self.predicted_contacts, "start_positions": self.positions[0],
               "positions": self.positions, "gains": self.gains, "p": self.p,
               "theta_digest": [digest(t) for t in self.theta]}
        if full_theta:
            out["theta"] = self.theta
        if self.serving is not None:
            out["serving_station"] = self.serving
        return out


def lane_trajectory(scenario: Scenario, start_positions: np.ndarray, slots: int) -> np.ndarray:
    """(slots+1, M, 3): each eVTOL's lane sampled at the slot times at cruise speed from its arc length now."""
    s0 = scenario.build_corridor().closest(start_positions).s
    step = scenario.fields.v_cruise * scenario.time.slot_s
    return scenario.lane_positions(np.stack([s0 + step * n for n in range(slots + 1)]))


class DigitalTwin:
    """The eVTOL twin and the SIM twin on the edge server, and Alg. 5 over them (settings: ``scenario.twin``; the
    SIM twin optimises the station's objective, ``scenario.sim.objective``)."""

    def __init__(self, scenario: Scenario, seed: int, policy: RetunePolicy) -> None:
        cfg = scenario.twin
        self.scenario = scenario
        self.objective = scenario.sim.objective
        self.max_iterations = cfg.max_iterations
        self.trajectory_tol_m = cfg.trajectory_tol_m
        self.eps_thr = cfg.eps_thr
        self.restarts = cfg.restarts
        self.rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x7717]))
        self.channel = SimChannel(scenario.sim)
        several = len(scenario.sim.station_points) > 1
        self.stations = StationsTwin(scenario.sim, self.rng, self.restarts, self.eps_thr, self.objective) \
            if several else None
        self.flight = TwinFlight(scenario, seed=seed)
        self.policy = policy
        self.sim_s = 0.0
        self.twin_s = 0.0

    # ---- the two twins -----------------------------------------------------------------------------------------
    def schedule(self, positions: np.ndarray, theta0: np.ndarray | None, history: np.ndarray | None) -> np.ndarray:
        """(n, M) served masks of the planned slots by the station's rule, its window seeded with `history`
        (earlier slots' served rates, (h, M)); the twin's served-rate estimate is the achievable rate."""
        return schedule_slots(self.channel, positions, theta0, history)

    def optimize_sim(self, positions: np.ndarray, theta0: np.ndarray | None = None, p0: np.ndarray | None = None,
                     history: np.ndarray | None = None, serving0: np.ndarray | None = None) -> SimPlan:
        """SIM twin: P, Ψ for the slots whose start positions are `positions` (n, M, 3), scheduled as the station
        schedules when the eVTOLs outnumber its antennas (p0: the streams' powers (n, A); others are ignored).
        With several stations: the multi-station plan (``StationsTwin.plan``), associated from `serving0` (M,)."""
        t0 = _time.perf_counter()
        q = np.asarray(positions, dtype=float)
        if self.stations is not None:
            plan = self.stations.plan(q, theta0, serving0)
            self.sim_s += _time.perf_counter() - t0
            return plan
        n, m = q.shape[:2]
        a = self.channel.M
        served = np.ones((n, m), dtype=bool) if m <= a else self.schedule(q, theta0, history)
        q_s = q[served].reshape(n, a, 3)
        if p0 is not None and np.shape(p0)[-1] != a:
            p0 = None
        common = {"objective": self.objective, "tol": self.eps_thr, "phase_method": self.channel.config.joint_method}
        if theta0 is None:
            sol = optimize_joint(self.channel, q_s, restarts=self.restarts, seed=int(self.rng.integers(2**31)),
                                 **common)
        else:
            sol = optimize_joint(self.channel, q_s, theta0=theta0, p0=p0, **common)
        self.sim_s += _time.perf_counter() - t0
        if m <= a:
            return SimPlan(p=sol.p, theta=sol.theta, rates=sol.rates, served=served, streams=sol.p)
        p, rates = np.zeros((n, m)), np.zeros((n, m))
        p[served], rates[served] = sol.p.ravel(), sol.rates.ravel()
        return SimPlan(p=p, theta=sol.theta, rates=rates, served=served, streams=sol.p)

    def fly(self, state: TwinState, gains0: np.ndarray, stop: int
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[TwinState], int]:
        """eVTOL twin: from `state`, deduce and fly slots state.slot..stop-1. Raises DivergenceError.

        Returns (positions (n+1,M,3), velocities (n+1,M,3), gains (n,M,3), states (n+1), predicted contacts)."""
        t0 = _time.perf_counter()
        f = self.flight
        try:
            f.restore(state)
            gains = np.asarray(gains0, dtype=float).copy()
            pos, vel, sched, states = [f.positions], [f.velocities], [], [state]
            for n in range(state.slot, stop):
                gains = self.policy(f, gains, n)
                sched.append(gains.copy())
                f.fly_slot(gains)
                pos.append(f.positions)
                vel.append(f.velocities)
                states.append(f.capture())
        finally:
            self.twin_s += _time.perf_counter() - t0
        m = f.count
        return (np.asarray(pos), np.asarray(vel), np.asarray(sched).reshape(-1, m, 3), states,
                len(f.world.events))

    # ---- Alg. 5 --------------------------------------------------------------------------------------------------
    def deduce(self, state: TwinState, gains0: np.ndarray, stop: int, guess: np.ndarray,
               theta0: np.ndarray | None = None, p0: np.ndarray | None = None,
               history: np.ndarray | None = None, serving0: np.ndarray | None = None) -> Deduction:
        """Alg. 5 from `state` (slot k) to slot `stop` with the initial trajectory `guess` (stop-k+1, M, 3);
        `history`: the served rates of the slots before k (the scheduler's window; None: none); `serving0`: the
        stations serving the eVTOLs at k (several stations; None: the strongest).

        Raises DivergenceError if the twin flight diverges."""
        q = np.asarray(guess, dtype=float)
        changes: list[float] = []
        converged = False
        for _ in range(self.max_iterations):
            sol = self.optimize_sim(q[:-1], theta0, p0, history, serving0)
            theta0, p0 = sol.theta, sol.streams
            q_new, v_new, sched, states, contacts = self.fly(state, gains0, stop)
            changes.append(float(np.max(np.linalg.norm(q_new - q, axis=2))))
            q = q_new
            if changes[-1] < self.trajectory_tol_m:
                converged = True
                break
        sol = self.optimize_sim(q[:-1], theta0, p0, history, serving0)      # P, Ψ of the delivered trajectory
        return Deduction(start=state.slot, positions=q, velocities=v_new, gains=sched, p=np.asarray(sol.p),
                         theta=np.asarray(sol.theta), rates=np.asarray(sol.rates), served=sol.served,
                         iterations=len(changes),
                         converged=converged, changes=tuple(changes), predicted_contacts=contacts,
                         states=tuple(states), serving=sol.serving)


