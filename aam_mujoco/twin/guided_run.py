"""One physical flight guided by the digital twin: the plan before entry, the syncs over the SIM air link, the
delivery of the plans (docs/twin.md)."""

from __future__ import annotations

import math
import time as _time
from pathlib import Path
from typing import Any

import numpy as np

from aam_mujoco.comm import associate
from aam_mujoco.comm.network import link_gains
from aam_mujoco.flight.retune import RetunePolicy
from aam_mujoco.flight.runner import FlightRecorder, RunResult, SlotPlan, VideoHook, fly_slots
from aam_mujoco.flight.step import DivergenceError, Flight
from aam_mujoco.guidance import geometry
from aam_mujoco.physics.world import ObstacleSpec
from aam_mujoco.scenario import TWIN_SCHEMES, Scenario
from aam_mujoco.twin.deduction import Deduction, DigitalTwin, digest, lane_trajectory
from aam_mujoco.twin.evtol_twin import TwinState
from aam_mujoco.twin.messages import FLOAT_BYTES, MESSAGES
from aam_mujoco.twin.sim_twin import lost_at_handover
from aam_mujoco.util.progress import Progress

__all__ = ["run_twin", "sync_every_for", "syncs_for"]


def syncs_for(sync_every: int, slots: int) -> list[int]:
    """Slot boundaries n = f_re, 2 f_re, ... < N where a `dt` run synchronises."""
    return list(range(int(sync_every), int(slots), int(sync_every)))


def sync_every_for(syncs: int, slots: int) -> int:
    """The f_re that gives `syncs` synchronisations in `slots` slots (ceil(N / (syncs + 1))); 0 syncs -> N."""
    if syncs <= 0:
        return int(slots)
    f = math.ceil(slots / (syncs + 1))
    if len(syncs_for(f, slots)) != syncs:
        raise ValueError(f"syncs: {syncs} synchronisations cannot be spaced evenly in {slots} slots")
    return f


def _check_sync_every(value: object, scheme: str, slots: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"sync_every: must be an integer in 1..{slots} (slots between synchronisations), "
                         f"got {value!r}")
    v = int(value)
    if scheme == "dt" and not 1 <= v <= slots:
        raise ValueError(f"sync_every: must be in 1..{slots} (the number of slots flown) for scheme 'dt', got {v}")
    if v < 1:
        raise ValueError(f"sync_every: must be an integer >= 1, got {v}")
    return v


class _TwinRun:
    """One physical flight guided by the digital twin (docs/twin.md)."""

    def __init__(self, scenario: Scenario, scheme: str, seed: int, sync_every: int, n_slots: int,
                 policy: RetunePolicy, min_rate: float) -> None:
        self.scenario, self.scheme, self.seed = scenario, scheme, seed
        self.sync_every, self.n = sync_every, n_slots
        self.min_rate = min_rate
        self.sense_range_m = scenario.safety.sense_range_m
        self.report_obstacles = scenario.twin.report_obstacles
        self.physical = Flight(scenario, seed=seed, disturbances=True)
        self.twin = DigitalTwin(scenario, seed, policy)
        self.sensor_rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5E25]))
        ch = self.twin.channel
        self.M, self.L, self.K = scenario.platoon.count, ch.L, ch.K
        self.S = len(scenario.sim.station_points)
        self.stations = self.twin.stations                      # None: one station
        self.station_serving = np.zeros((n_slots, self.M), dtype=int)   # the plan's station per eVTOL
        self.actual: np.ndarray | None = None                   # the stations the eVTOLs are associated with now
        self.previous: np.ndarray | None = None                 # ... and in the slot before
        self.lost_at_handover = 0
        self.station_p = np.zeros((n_slots, self.M))
        self.station_served = np.ones((n_slots, self.M), dtype=bool)
        self.planned_rates = np.zeros((n_slots, self.M))
        self.waiting: dict[int, tuple[Deduction, int]] = {}    # eVTOL -> (the plan its delivery waits with, sync slot)
        self.sync_delays: list[dict] = []
        self.station_theta = np.zeros((n_slots, self.L, self.K) if self.S == 1 else (n_slots, self.S, self.L, self.K))
        self.schedule = np.zeros((n_slots, self.M, 3))
        self.predicted = np.full((n_slots + 1, self.M, 3), np.nan)
        self.plan: Deduction | None = None
        self.initial_state: TwinState | None = None
        self.deductions: list[dict] = []
        self.syncs: list[dict] = []
        self.failures: list[dict] = []
        self.sync_s = 0.0
        self.recorder: FlightRecorder = FlightRecorder(self.physical)
        self.sync_slots: set[int] = set()
        self.charted_names = {ob.name for ob in self.twin.flight.charted}

    # ---- helpers -----------------------------------------------------------------------------------------------
    def _rates(self, theta: np.ndarray, p: np.ndarray, q: np.ndarray, served: np.ndarray,
               planned: np.ndarray | None = None) -> np.ndarray:
        """Rates (M,) at positions q (M, 3) of the served eVTOLs' streams (0 for the others); with several
        stations, each through its planned station (`planned` (M,)), 0 where it is associated with another."""
        if self.stations is not None:
            return self.stations.rates(theta, p, q, served, planned, self.actual)
        if served.all():
            return np.asarray(self.twin.channel.rates(theta[None], p[None], q[None]))[0]
        out = np.zeros(self.M)
        out[served] = self.twin.channel.rates(theta[None], p[served][None], q[served][None])[0]
        return out

    def _associate(self) -> None:
        """The physical stations associate the eVTOLs at their positions now (several stations)."""
        if self.stations is not None:
            self.previous = self.actual
            cfg = self.scenario.sim
            self.actual = associate(link_gains(self.stations.points, self.physical.positions, cfg), self.actual,
                                    cfg.handover_margin)

    def _lost(self, delivered: np.ndarray, n: int) -> list[int]:
        """The eVTOLs whose message at slot n was lost at a handover (several stations; counted)."""
        if self.stations is None:
            return []
        lost = lost_at_handover(delivered, self.station_serving[n], self.actual, self.previous)
        self.lost_at_handover += int(lost.sum())
        return np.flatnonzero(lost).tolist()

    def _install(self, d: Deduction, evtols: np.ndarray) -> None:
        """Station takes P, Ψ from slot d.start on; eVTOLs in `evtols` take the gain schedule; new prediction."""
        k = d.start
        if d.serving is not None:
            self.station_serving[k:] = d.serving
        self.station_p[k:] = d.p
        self.station_theta[k:] = d.theta
        self.station_served[k:] = d.served
        self.planned_rates[k:] = d.rates
        self.schedule[k:, evtols] = d.gains[:, evtols]
        self.predicted[k + 1:] = d.positions[1:]
        self.plan = d
        self.deductions.append(d.log(full_theta=self.L * self.K <= 256))

    def _detected(self, up: np.ndarray) -> tuple[np.ndarray, dict[str, ObstacleSpec]]:
        """Per eVTOL, how many uncharted obstacles it senses (present, surface within range); and, as twin specs,
        those sensed by the eVTOLs whose report gets through (`up`)."""
        w = self.physical.world
        counts = np.zeros(self.M, dtype=int)
        if not self.report_obstacles or not w.obstacle_radii.size:
            return counts, {}
        uncharted = np.array([name not in self.charted_names for name in w.obstacle_names])
        centres, radii = w.obstacle_positions, w.obstacle_radii
        clearance = geometry.obstacle_clearances(w.positions, centres, radii)
        sensed = (clearance <= self.sense_range_m) & (w.obstacle_active & uncharted)[None]   # (M, O)
        counts = sensed.sum(axis=1)
        rec = self.recorder.last_record
        if rec is not None and rec.obstacle_positions.shape[0] >= 2:
            vel = (rec.obstacle_positions[-1] - rec.obstacle_positions[-2]) / self.physical.guidance_dt
        else:
            vel = np.zeros_like(centres)
        sigma = self.scenario.disturbances.sensor_noise_m
        t = self.physical.time
        out = {}
        for o in np.flatnonzero(sensed[up].any(axis=0)):
            name = w.obstacle_names[o]
            c = centres[o] + (self.sensor_rng.normal(0.0, sigma, 3) if sigma > 0 else 0.0)
            u = vel[o]
            out[name] = ObstacleSpec(radius=float(radii[o]), position=tuple(c - u * t), velocity=tuple(u),
                                     name=name)
        return counts, out

    # ---- Alg. 5 before entry ----------------------------------------------------------------------------------
    def initial_plan(self) -> None:
        twin = self.twin
        state = self.initial_state = twin.flight.capture()
        gains0 = self.scenario.gains()
        guess = lane_trajectory(self.scenario, twin.flight.positions, self.n)
        self.predicted[0] = twin.flight.positions
        self._associate()
        try:
            d = twin.deduce(state, gains0, self.n, guess, serving0=self.actual)
        except DivergenceError as err:
            self.failures.append({"slot": 0, "stage": "deduction before entry", "message": str(err)})
            sol = twin.optimize_sim(guess[:-1], serving0=self.actual)   # the station still gets the centreline's
            if sol.serving is not None:
                self.station_serving[:] = sol.serving
            self.station_p[:] = sol.p
            self.station_theta[:] = sol.theta
            self.station_served[:] = sol.served
            self.schedule[:] = gains0
            self.predicted[1:] = guess[1:]
            return
        self._install(d, np.ones(self.M, dtype=bool))
        down = MESSAGES.gains_bytes(self.n) * self.M
        self.syncs.append({"slot": 0, "time_s": 0.0, "kind": "plan", "link": "pre-entry (flight plan)",
                           "report_delivered": None, "delivery_delivered": [True] * self.M,
                           "bytes_up_sent": 0, "bytes_up_delivered": 0, "bytes_down_sent": down,
                           "bytes_down_delivered": down,
                           "bytes_fibre": MESSAGES.fibre_bytes(self.n, self.M, self.L * self.S, self.K),
                           "reported_obstacles": [], "deduction_error_m": [0.0] * self.M, "deduction_ok": True})

    # ---- synchronisation at slot boundary n ---------------------------------------------------------------------
    def sync(self, n: int) -> None:
        t0 = _time.perf_counter()
        phys, twin = self.physical, self.twin
        q_true, v_true = phys.positions, phys.velocities
        error = np.linalg.norm(self.predicted[n] - q_true, axis=1)
        up_rates = self._rates(self.station_theta[n], self.station_p[n], q_true, self.station_served[n],
                               self.station_serving[n])
        up = up_rates > self.min_rate
        sigma = self.scenario.disturbances.sensor_noise_m
        q_rep = q_true + (self.sensor_rng.normal(0.0, sigma, q_true.shape) if sigma > 0 else 0.0)
        counts, detected = self._detected(up)
        sizes = np.array([MESSAGES.report_bytes(c) for c in counts])
        entry: dict[str, Any] = {"slot": n, "time_s": phys.time, "kind": "sync", "link": "SIM air link",
                                 "report_rates": up_rates, "report_delivered": up.tolist(),
                                 "bytes_up_sent": int(sizes.sum()), "bytes_up_delivered": int(sizes[up].sum()),
                                 "obstacles_sensed": counts, "reported_obstacles": sorted(detected),
                                 "deduction_error_m": error}
        if self.stations is not None:
            entry.update({"serving_station": self.actual.tolist(), "planned_station": self.station_serving[n].tolist(),
                          "report_lost_at_handover": self._lost(up, n)})
        # the twin restarts from its own prediction at n, with what was reported written in
        plan = self.plan
        f = twin.flight
        rebuilt = f.know(detected) if detected else False
        if plan is not None:
            f.restore(plan.states[n - plan.start])
            q_twin, v_twin = f.positions, f.velocities
            rot, omega = f.world.rotations, f.world.angular_velocities
        else:                                   # no prediction (the plan before entry failed): the lanes guess
            f.restore(self.initial_state.at(n, phys.time))
            q_twin, v_twin = self.predicted[n].copy(), self.scenario.initial_velocities()
            rot, omega = None, None
        q_twin[up], v_twin[up] = q_rep[up], v_true[up]
        f.world.set_vehicle_states(q_twin, v_twin, rot, omega)
        start = f.capture()
        gains0 = self.schedule[n - 1]
        guess = np.concatenate([q_twin[None], self.predicted[n + 1:]], axis=0)
        self.sync_s += _time.perf_counter() - t0
        try:
            d = twin.deduce(start, gains0, self.n, guess, self.station_theta[n:], self.station_p[n:],
                            self.planned_rates[max(0, n - self.scenario.sim.pf_window_slots):n], self.actual)
        except DivergenceError as err:
            self.failures.append({"slot": n, "stage": "deduction at sync", "message": str(err)})
            entry.update({"delivery_rates": None, "delivery_delivered": [False] * self.M, "bytes_down_sent": 0,
                          "bytes_down_delivered": 0, "bytes_fibre": 0, "deduction_ok": False,
                          "twin_rebuilt": rebuilt})
            self.syncs.append(entry)
            return
        t0 = _time.perf_counter()
        down_rates = self._rates(d.theta[0], d.p[0], q_true, d.served[0], None if d.serving is None else d.serving[0])
        down = down_rates > self.min_rate
        self._install(d, down)
        if self.stations is not None:
            entry["delivery_lost_at_handover"] = self._lost(down, n)
        for i in np.flatnonzero(~d.served[0]):        # unserved now: the delivery waits for its next served slot
            self.waiting[int(i)] = (d, n)
        entry["delivery_waiting"] = sorted(self.waiting)
        per = MESSAGES.gains_bytes(self.n - n)
        entry.update({"delivery_rates": down_rates, "delivery_delivered": down.tolist(),
                      "bytes_down_sent": per * self.M, "bytes_down_delivered": per * int(down.sum()),
                      "bytes_fibre": MESSAGES.fibre_bytes(self.n - n, self.M, self.L * self.S, self.K),
                      "deduction_ok": True,
                      "twin_rebuilt": rebuilt})
        self.syncs.append(entry)
        self.sync_s += _time.perf_counter() - t0

    # ---- the flight -----------------------------------------------------------------------------------------------
    def plan_slot(self, n: int, gains: np.ndarray) -> SlotPlan:
        """The slot loop's planner: a sync at the slot boundaries of `dt`, then the schedule and the plan's P, Ψ."""
        if n > 0:
            self._associate()
        if n in self.sync_slots:
            self.sync(n)
        phys = self.physical
        rates = self._rates(self.station_theta[n], self.station_p[n], phys.positions, self.station_served[n],
                            self.station_serving[n])
        self._deliver_waiting(n, rates)
        syncs = sum(1 for s in self.syncs if s["kind"] == "sync")
        served_now = self.station_served[n].copy()
        if self.stations is not None:
            served_now &= self.actual == self.station_serving[n]       # associated elsewhere: not served
        served = None if served_now.all() else served_now
        if self.stations is not None:
            return SlotPlan(self.schedule[n], rates, self.station_p[n].copy(), note=f"syncs {syncs}",
                            served=served, serving=self.actual.copy())
        return SlotPlan(self.schedule[n], rates, self.station_p[n].copy(), note=f"syncs {syncs}",
                        phases=self.station_theta[n].copy(), served=served)

    def _deliver_waiting(self, n: int, rates: np.ndarray) -> None:
        """Plans waiting for an unserved eVTOL go out in its first served slot (if the link then carries them)."""
        for i in [i for i in sorted(self.waiting) if self.station_served[n, i]]:
            d, at = self.waiting.pop(i)
            ok = bool(rates[i] > self.min_rate) and self.plan is d
            if ok:
                self.schedule[n:, i] = d.gains[n - d.start:, i]
            self.sync_delays.append({"evtol": i, "sync_slot": at, "slot": n, "delay_slots": n - at,
                                     "delivered": ok})

    def fly(self, video: str | Path | None, progress: bool) -> RunResult:
        wall0 = _time.perf_counter()
        phys = self.physical
        self.initial_plan()
        self.sync_slots = set(syncs_for(self.sync_every, self.n)) if self.scheme == "dt" else set()
        hook = VideoHook(phys, Path(video)) if video is not None else None
        bar = Progress(self.n, f"{self.scenario.name} [{self.scheme}]", unit="slot", enabled=progress)
        status, message = fly_slots(self.recorder, self.plan_slot, self.n, self.scenario.gains(), hook=hook, bar=bar)
        rec = self.recorder
        result = rec.result(self.scheme, self.seed, status, message, _time.perf_counter() - wall0)
        result.extra["twin"] = self._extra(np.asarray(rec.slot_positions), len(rec.rates), rec.rates)
        if status != "ok":
            raise DivergenceError(f"{self.scenario.name}: run diverged: {message}", result)
        return result

    def _extra(self, actual: np.ndarray, flown: int, rates: list[np.ndarray]) -> dict[str, Any]:
        n_act = actual.shape[0]
        pred = self.predicted[:n_act]
        err = np.linalg.norm(pred - actual, axis=2)
        in_flight = [s for s in self.syncs if s["kind"] == "sync"]
        reports_dropped = sum(self.M - sum(s["report_delivered"]) for s in in_flight)
        deliveries_dropped = sum(self.M - sum(s["delivery_delivered"]) for s in in_flight)
        twin = self.twin
        slots = {
            "power_w": self.station_p[:flown], "rates_bps_hz": np.asarray(rates).reshape(flown, self.M),
            "theta_digest": [digest(t) for t in self.station_theta[:flown]],
            "gains": self.schedule[:flown], "predicted_positions": pred, "actual_positions": actual,
            "deduction_error_m": err,
        }
        if self.L * self.K <= 256:
            slots["theta_rad"] = self.station_theta[:flown]
        timing = {"sim_s": twin.sim_s, "twin_flight_s": twin.twin_s, "physical_flight_s": self.recorder.flight_s,
                  "sync_s": self.sync_s}
        return {
            "scheme": self.scheme, "sync_every": self.sync_every if self.scheme == "dt" else None,
            "objective": twin.objective, "min_rate_bps_hz": self.min_rate, "policy": twin.policy.description,
            "max_iterations": twin.max_iterations, "trajectory_tol_m": twin.trajectory_tol_m,
            "eps_thr": twin.eps_thr, "sense_range_m": self.sense_range_m if self.report_obstacles else None,
            "messages": {"report_bytes_per_evtol": MESSAGES.report_bytes(0),
                         "obstacle_report_bytes": FLOAT_BYTES * MESSAGES.obstacle_floats,
                         "gains_bytes_per_evtol_per_slot": MESSAGES.gains_bytes(1),
                         "fibre_bytes_per_slot": MESSAGES.fibre_bytes(1, self.M, self.L * self.S, self.K)},
            "slots": slots, "syncs": self.syncs, "deductions": self.deductions, "failures": self.failures,
            "sync_delays": self.sync_delays,
            "totals": {"syncs": len(in_flight), "reports_dropped": reports_dropped,
                       "deliveries_dropped": deliveries_dropped,
                       "bytes_air_sent": sum(s["bytes_up_sent"] + s["bytes_down_sent"] for s in in_flight),
                       "bytes_air_delivered": sum(s["bytes_up_delivered"] + s["bytes_down_delivered"]
                                                  for s in in_flight),
                       "bytes_plan": sum(s["bytes_down_sent"] for s in self.syncs if s["kind"] == "plan"),
                       "bytes_fibre": sum(s["bytes_fibre"] for s in self.syncs),
                       "sync_delays": len(self.sync_delays),
                       "max_deduction_error_m": float(np.nanmax(err)) if err.size else 0.0,
                       "twin_rebuilds": twin.flight.rebuilds,
                       **({} if self.stations is None else {"syncs_lost_at_handover": self.lost_at_handover})},
            "timing": timing,
        }


def run_twin(scenario: Scenario, scheme: str | None = None, seed: int | None = None, sync_every: int | None = None,
             policy: object = None, policy_no_comm: object = None, slots: int | None = None,
             video: str | Path | None = None, progress: bool = False) -> RunResult:
    """Flies `scenario` guided by the digital twin (Alg. 5) and returns its RunResult (twin records in
    ``extra["twin"]``). Defaults: scheme and sync_every from ``scenario.twin`` (which also holds the deduction's
    settings; the SIM objective is ``scenario.sim.objective``); seed from the scenario; all slots. ``policy``
    deduces the gains of dt/predetermined, ``policy_no_comm`` those of no_comm (see retune.RetunePolicy; None:
    fixed initial gains). Raises ValueError for bad settings (naming the parameter) and DivergenceError (with the
    partial result) if the physical flight diverges; a diverging twin is recorded."""
    if not isinstance(scenario, Scenario):
        raise ValueError(f"scenario: must be a Scenario (scenario.load(...)), got {type(scenario).__name__}")
    if scenario.sim is None:
        raise ValueError("scenario: has no [sim] configuration (loaded with with_sim=False)")
    scheme = scenario.twin.scheme if scheme is None else scheme
    if scheme not in TWIN_SCHEMES:
        raise ValueError(f"scheme: must be one of {', '.join(repr(s) for s in TWIN_SCHEMES)}, got {scheme!r}")
    n_slots = scenario.time.slots if slots is None else slots
    if isinstance(n_slots, bool) or not isinstance(n_slots, (int, np.integer)) \
            or not 1 <= n_slots <= scenario.time.slots:
        raise ValueError(f"slots: must be an integer in 1..{scenario.time.slots}, got {slots!r}")
    n_slots = int(n_slots)
    f_re = _check_sync_every(scenario.twin.sync_every if sync_every is None else sync_every, scheme, n_slots)
    seed = scenario.seed if seed is None else seed
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed: must be an integer >= 0, got {seed!r}")
    chosen = RetunePolicy(policy_no_comm if scheme == "no_comm" else policy, scenario)
    run = _TwinRun(scenario, scheme, int(seed), f_re, n_slots, chosen, scenario.twin.min_rate_bps_hz)
    return run.fly(video, progress)
