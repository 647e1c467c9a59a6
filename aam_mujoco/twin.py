"""Digital twin (Alg. 5): the SIM twin and the eVTOL twin deduce P, Ψ and the field gains; sync every f_re slots.

Two worlds fly the same scenario. The *physical* world is ``Flight(scenario, disturbances=True)``: steady wind,
gusts, obstacles that move or appear without warning and sensor noise on what the eVTOLs report. The *eVTOL twin*
(:class:`TwinFlight`) is the clean copy ``Flight(scenario, disturbances=False)`` (no wind, no gusts, only the
charted obstacles: static and present from the start) to which the obstacles the eVTOLs have reported are added.
The *SIM twin* is the ``comm`` optimiser (Alg. 2 + Alg. 3 by block-coordinate ascent, ``optimize_joint``).

Alg. 5 (:meth:`DigitalTwin.deduce`), from slot k to the end N:

1. Q ← initial trajectory: the lanes of the platoon sampled at the slot times at cruise speed (the corridor
   centreline, before entry), or the previous prediction (at a sync).
2. repeat up to ``max_iterations`` (t_max) times: the SIM twin optimises P[k..N-1], Ψ[k..N-1] over Q, warm-started
   from the previous iteration, until the per-round gain of g is below ε_thr (``eps_thr``); the eVTOL twin then
   restarts from the synchronised state and deduces the gains slot by slot (observation ``observe(twin, gains, n)``
   -> policy actions -> ``clip(gains + ACTION_DELTAS[a], GAIN_MIN, GAIN_MAX)``, exactly as the gym environment),
   flying each slot, which gives the next Q (slot-boundary positions) and the gain schedule; stop once Q moves by
   less than ``trajectory_tol_m`` (max over slots and eVTOLs).
3. a last warm SIM solve on the final Q, so that the delivered P, Ψ belong to the delivered trajectory.

The gain deduction is a policy on observations: a DQN (``GainPolicy``, or a checkpoint path), any callable
``obs (M, obs_dim) -> actions (M,)``, or, with none, the fixed initial gains ("CPF without DQN": the schedule is
the scenario's ``initial_gains`` for every slot). The policies see no rates (the observation holds none): the SIM
reaches the flight only through the rate term of the reward a DQN was trained on, so the loop of step 2 settles at
its second pass (the second flight reproduces the first exactly); the check is kept, as Alg. 5 has it.

Schemes (``run_twin``):

* ``dt``: Alg. 5 before entry, then a synchronisation at every slot boundary n = f_re, 2 f_re, ... < N.
* ``predetermined``: Alg. 5 once before entry, no synchronisation (a static, pre-optimised plan).
* ``no_comm``: as ``predetermined`` (the paper's "without Comm" scheme has no DT sync), with the gains deduced by
  ``policy_no_comm``, a policy trained without the rate term (fixed gains when none is given: the fixed CPF
  ignores rates by construction). The SIM is still optimised over the predicted trajectory, so rates are reported.

Delivery. The plan made before entry is loaded before the platoon enters (reliably: it is the flight plan). In
flight, a synchronisation at slot boundary n goes over the SIM air link: eVTOL m's report reaches the station only
if its rate in slot n under the P, Ψ the station is using then (the plan in force), at the true positions, exceeds
``min_rate_bps_hz`` (uplink = downlink rate, reciprocity); a dropped report leaves the twin on its own predicted
state for that eVTOL. The new P, Ψ reach the station by fibre (always) and are used from slot n on; the new gain
schedule reaches eVTOL m only if its rate in slot n under the *new* P, Ψ exceeds the threshold; otherwise the eVTOL
keeps the schedule it has (its last delivered gains). The station learns each delivery's outcome (link-layer
acknowledgement, not counted), so the twin restarts every eVTOL from the gains it really flies.

Messages (float32 throughout, :class:`MessageSizes`): report = position + velocity, 6 floats = 24 bytes per eVTOL,
plus 7 floats = 28 bytes (centre, velocity, radius) per obstacle it detected that the twin's chart lacks (eVTOLs
sense obstacles within ``sense_range_m`` of their surface; moving ones are modelled by the twin as constant-velocity
movers from the reported centre and velocity); down the air link only the gains, 3 floats = 12 bytes per eVTOL per
remaining slot (the paper's argument: the SIM parameters go to the station by fibre, (M + L K) floats per slot).

Synchronisation detail: the twin restarts from its own predicted full state at slot n (attitude, motor states) with
the reported positions and velocities written in, and its controller reset (``Flight`` drives the controller
without velocity feedback, so it holds no state between calls). Reports carry sensor noise
(``disturbances.sensor_noise_m``, also on the reported obstacle centres) drawn from the twin's own seeded generator,
not from ``Flight.reported_state``: the physical flight's generator also draws the gusts, and sharing it would make
the gust realisation depend on how often a scheme syncs (the schemes are compared on identical disturbances).

Objective (errata 11): ``objective="sum_rate"`` (the paper) gives, in most geometries, all the power to one eVTOL and
~0 rate to the others, whose links then drop every sync; ``"proportional_fair"`` keeps every link up.

A twin flight that diverges (``DivergenceError``) aborts that deduction: the station and the eVTOLs keep the plan in
force (their last good parameters and gains) and the failure is recorded in ``extra["twin"]["failures"]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import math
import sys
import time as _time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .comm import OBJECTIVES, JointResult, SimChannel, optimize_joint
from .envs.corridor_env import ACTION_DELTAS, GAIN_MAX, GAIN_MIN, N_ACTIONS, CorridorFieldsEnv, observe
from .flight import DivergenceError, Flight, SlotRecord
from .runner import RunResult, SlotProgress, VideoHook, assemble_result
from .scenario import TWIN_SCHEMES, DisturbanceConfig, Scenario
from .world import ObstacleSpec, build

__all__ = [
    "SCHEMES", "OBJECTIVES", "MessageSizes", "MESSAGES", "GainDeducer", "LaneRecoveryRule", "TwinFlight",
    "TwinState", "Deduction", "DigitalTwin", "lane_trajectory", "run_twin", "syncs_for", "sync_every_for",
    "compare_schemes", "format_comparison", "COMPARE_DISTURBANCES", "main",
]

SCHEMES = TWIN_SCHEMES
FLOAT_BYTES = 4  # float32


@dataclass(frozen=True)
class MessageSizes:
    """Sizes of the synchronisation messages, bytes (float32 fields)."""

    state_floats: int = 6          # report: position (3) + velocity (3)
    obstacle_floats: int = 7       # per detected obstacle: centre (3) + velocity (3) + radius (1)
    gain_floats: int = 3           # per eVTOL per slot: k_tar, k_sep, k_com

    def report_bytes(self, obstacles: int = 0) -> int:
        """One eVTOL's report with `obstacles` detected obstacles."""
        return FLOAT_BYTES * (self.state_floats + self.obstacle_floats * int(obstacles))

    def gains_bytes(self, slots: int) -> int:
        """One eVTOL's gain schedule for `slots` remaining slots (the only air-link download)."""
        return FLOAT_BYTES * self.gain_floats * int(slots)

    def fibre_bytes(self, slots: int, count: int, layers: int, atoms: int) -> int:
        """P (M floats) and Ψ (L K phases) per remaining slot, station <- edge server, by fibre."""
        return FLOAT_BYTES * (int(count) + int(layers) * int(atoms)) * int(slots)


MESSAGES = MessageSizes()

COMPARE_DISTURBANCES = DisturbanceConfig(wind=(0.0, 2.0, 0.0), gust_std=3.0, gust_tau_s=5.0, sensor_noise_m=1.0)
"""What `compare_schemes` adds to the shipped (disturbance-free) scenarios: a 2 m/s crosswind (+y), gusts of
3 m/s std with a 5 s time constant (per eVTOL, Ornstein-Uhlenbeck) and 1 m of position noise on the reports."""


# ---------------------------------------------------------------------------------------------------- gain policies
@dataclass(frozen=True)
class LaneRecoveryRule:
    """A transparent rule-based gain policy (``obs -> actions``), a stand-in for a trained DQN.

    Per eVTOL: raise k_tar one step while it is more than ``engage_m`` off its lane, lower it one step back towards
    ``base`` once it is within ``release_m``; k_sep and k_com are left alone. The lane error comes from the
    observation's target offset: the target lies ``lookahead_m`` ahead on the lane, so on a straight leg
    ‖target − q‖² = lookahead² + error²."""

    lookahead_m: float = 40.0
    engage_m: float = 10.0
    release_m: float = 5.0
    base: float = 1.0
    gains_column: int = -5  # obs[:, gains_column] = k_tar − 1 (the gains sit before progress and slot fraction)

    def __post_init__(self) -> None:
        for name in ("lookahead_m", "engage_m", "release_m", "base"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"LaneRecoveryRule.{name}: must be a finite number > 0, got {v!r}")
        if self.release_m > self.engage_m:
            raise ValueError(f"LaneRecoveryRule.release_m: must be <= engage_m ({self.engage_m:g}), "
                             f"got {self.release_m:g}")

    @classmethod
    def for_scenario(cls, scenario: Scenario, **kwargs: float) -> LaneRecoveryRule:
        """The rule with the scenario's look-ahead distance."""
        return cls(lookahead_m=scenario.fields.lookahead_m, **kwargs)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=float)
        t2 = np.einsum("mk,mk->m", obs[:, 0:3], obs[:, 0:3])
        error = self.lookahead_m * np.sqrt(np.maximum(t2 - 1.0, 0.0))
        k_tar = obs[:, self.gains_column] + 1.0
        choice = np.ones(obs.shape[0], dtype=np.int64)            # 1: hold
        choice[error > self.engage_m] = 2                         # 2: + step
        choice[(error < self.release_m) & (k_tar > self.base + 1e-9)] = 0
        return 9 * choice + 3 * 1 + 1                            # k_sep, k_com: hold


class GainDeducer:
    """The eVTOL twin's gain deduction: a policy on observations, or the fixed initial gains.

    ``policy``: None (fixed initial gains, "CPF without DQN"), a checkpoint path (``GainPolicy.from_checkpoint``
    with the environment's layout), a ``GainPolicy`` or any callable ``obs (M, obs_dim) -> actions (M,)`` in
    0..26. Gains are updated as the gym environment does: clip(gains + ACTION_DELTAS[actions], GAIN_MIN, GAIN_MAX).
    """

    def __init__(self, policy: object, scenario: Scenario) -> None:
        self.count = scenario.platoon.count
        if policy is None:
            self.policy: Callable[[np.ndarray], np.ndarray] | None = None
            self.description = "fixed initial gains (CPF without DQN)"
        elif isinstance(policy, (str, Path)):
            from .learn import GainPolicy

            path = Path(policy)
            if not path.is_file():
                raise ValueError(f"policy: checkpoint {str(path)!r} does not exist")
            layout = CorridorFieldsEnv(scenario).metadata_layout()
            self.policy = GainPolicy.from_checkpoint(path, expected_layout=layout)
            self.description = f"DQN checkpoint {path}"
        elif callable(policy):
            self.policy = policy  # type: ignore[assignment]
            self.description = f"policy {type(policy).__name__}"
        else:
            raise ValueError(f"policy: must be None, a checkpoint path, a GainPolicy or a callable obs -> actions, "
                             f"got {type(policy).__name__}")

    def __call__(self, flight: Flight, gains: np.ndarray, slot: int) -> np.ndarray:
        """The gains (M,3) for `slot`, from the flight's state at its start and the current `gains`."""
        if self.policy is None:
            return gains
        actions = np.asarray(self.policy(observe(flight, gains, slot)))
        if actions.shape != (self.count,) or not np.issubdtype(actions.dtype, np.integer):
            raise ValueError(f"policy: must return ({self.count},) integer actions, got {actions.dtype} "
                             f"{actions.shape}")
        if actions.min() < 0 or actions.max() >= N_ACTIONS:
            raise ValueError(f"policy: actions must lie in 0..{N_ACTIONS - 1}, got {actions.tolist()}")
        return np.clip(gains + ACTION_DELTAS[actions], GAIN_MIN, GAIN_MAX)


# ---------------------------------------------------------------------------------------------------- eVTOL twin
@dataclass(frozen=True, eq=False)
class TwinState:
    """The twin's integration state at a slot boundary (vehicle dofs, motor states, time, slot index)."""

    time: float
    slot: int
    qpos: np.ndarray
    qvel: np.ndarray
    act: np.ndarray
    ctrl: np.ndarray
    warmstart: np.ndarray


class TwinFlight(Flight):
    """The eVTOL twin: ``Flight(scenario, disturbances=False)`` plus the obstacles the eVTOLs have reported."""

    def __init__(self, scenario: Scenario, *, seed: int | None = None) -> None:
        super().__init__(scenario, seed=seed, disturbances=False)
        self.charted: tuple[ObstacleSpec, ...] = self.spec.obstacles
        self.reported: dict[str, ObstacleSpec] = {}
        self.rebuilds = 0
        self._index_obstacles()

    def _index_obstacles(self) -> None:
        m = self.world.model
        self._mocap = np.array([m.body_mocapid[m.body(ob.name).id] for ob in self.spec.obstacles], dtype=int)
        self._ob_p0 = np.array([ob.position for ob in self.spec.obstacles], dtype=float).reshape(-1, 3)
        self._ob_v = np.array([ob.velocity for ob in self.spec.obstacles], dtype=float).reshape(-1, 3)

    def know(self, reported: dict[str, ObstacleSpec]) -> bool:
        """Adds/updates reported obstacles (by name); rebuilds the world when the chart changed. True if rebuilt."""
        merged = {**self.reported, **reported}
        if merged == self.reported:
            return False
        self.reported = merged
        self.spec = dataclasses.replace(self.spec, obstacles=self.charted + tuple(merged.values()))
        self.world = build(self.spec)
        self.rebuilds += 1
        self._index_obstacles()
        return True

    def capture(self) -> TwinState:
        """The current state."""
        d = self.world.data
        return TwinState(float(d.time), int(self.slot), d.qpos.copy(), d.qvel.copy(), d.act.copy(), d.ctrl.copy(),
                         d.qacc_warmstart.copy())

    def restore(self, state: TwinState) -> None:
        """Puts the twin in `state` (valid across a rebuild: obstacles are mocap bodies, the dofs are the vehicles')."""
        w = self.world
        d = w.data
        d.time = state.time
        d.qpos[:] = state.qpos
        d.qvel[:] = state.qvel
        d.act[:] = state.act
        d.ctrl[:] = state.ctrl
        d.qacc_warmstart[:] = state.warmstart
        if self._mocap.size:                    # static and constant-velocity obstacles at this time
            d.mocap_pos[self._mocap] = self._ob_p0 + self._ob_v * state.time
        w.set_state(w.get_state())              # obstacle presence, mj_forward, contacts
        w.events.clear()
        self.controller.reset()
        self.slot = state.slot


@dataclass(frozen=True, eq=False)
class Deduction:
    """One run of Alg. 5 from slot `start` to the end: the plan and how it was reached."""

    start: int
    positions: np.ndarray        # (n+1, M, 3) predicted slot-boundary positions, slot start..N
    velocities: np.ndarray       # (n+1, M, 3)
    gains: np.ndarray            # (n, M, 3) gain schedule
    p: np.ndarray                # (n, M) W
    theta: np.ndarray            # (n, L, K) rad
    rates: np.ndarray            # (n, M) predicted rates on the predicted trajectory
    iterations: int
    converged: bool
    changes: tuple[float, ...]   # max position change per iteration, m
    predicted_contacts: int
    states: tuple[TwinState, ...] = field(repr=False)   # (n+1) twin states at the slot boundaries

    def log(self, full_theta: bool = True) -> dict[str, Any]:
        """A record of the deduction: convergence, the plan (gains, P, Ψ or its digests, predicted positions)."""
        out = {"slot": self.start, "iterations": self.iterations, "converged": self.converged,
               "trajectory_change_m": list(self.changes),
               "predicted_sum_rate_bps_hz": float(self.rates.sum(axis=1).mean()),
               "predicted_contacts": self.predicted_contacts, "start_positions": self.positions[0],
               "positions": self.positions, "gains": self.gains, "p": self.p,
               "theta_digest": [_digest(t) for t in self.theta]}
        if full_theta:
            out["theta"] = self.theta
        return out


def lane_trajectory(scenario: Scenario, start_positions: np.ndarray, slots: int) -> np.ndarray:
    """(slots+1, M, 3): each eVTOL's lane sampled at the slot times at cruise speed from its arc length now."""
    corridor = scenario.build_corridor()
    lanes = scenario.lanes()
    s0 = corridor.closest(start_positions).s
    step = scenario.fields.v_cruise * scenario.time.slot_s
    m = scenario.platoon.count
    return np.stack([corridor.lane_points(s0 + step * n, lanes) for n in range(slots + 1)]).reshape(slots + 1, m, 3)


class DigitalTwin:
    """The eVTOL twin and the SIM twin on the edge server, and Alg. 5 over them."""

    def __init__(self, scenario: Scenario, seed: int, policy: object = None, *, objective: str = "sum_rate",
                 max_iterations: int = 3, trajectory_tol_m: float = 1.0, eps_thr: float = 1e-6,
                 restarts: int = 3) -> None:
        if objective not in OBJECTIVES:
            raise ValueError(f"objective: must be one of {', '.join(repr(o) for o in OBJECTIVES)}, got {objective!r}")
        if isinstance(max_iterations, bool) or not isinstance(max_iterations, (int, np.integer)) \
                or max_iterations < 1:
            raise ValueError(f"max_iterations: must be an integer >= 1, got {max_iterations!r}")
        if not (math.isfinite(trajectory_tol_m) and trajectory_tol_m > 0):
            raise ValueError(f"trajectory_tol_m: must be a finite number > 0 (m), got {trajectory_tol_m!r}")
        if not (math.isfinite(eps_thr) and eps_thr > 0):
            raise ValueError(f"eps_thr: must be a finite number > 0, got {eps_thr!r}")
        self.scenario = scenario
        self.objective = objective
        self.max_iterations = int(max_iterations)
        self.trajectory_tol_m = float(trajectory_tol_m)
        self.eps_thr = float(eps_thr)
        self.restarts = int(restarts)
        self.rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x7717]))
        self.channel = SimChannel(scenario.sim)
        self.flight = TwinFlight(scenario, seed=seed)
        self.deducer = GainDeducer(policy, scenario)
        self.sim_s = 0.0
        self.twin_s = 0.0

    # ---- the two twins -----------------------------------------------------------------------------------------
    def optimise_sim(self, positions: np.ndarray, theta0: np.ndarray | None = None,
                     p0: np.ndarray | None = None) -> JointResult:
        """SIM twin: P, Ψ for the slots whose start positions are `positions` (n, M, 3)."""
        t0 = _time.perf_counter()
        if theta0 is None:
            sol = optimize_joint(self.channel, positions, objective=self.objective, restarts=self.restarts,
                                 seed=int(self.rng.integers(2**31)), tol=self.eps_thr)
        else:
            sol = optimize_joint(self.channel, positions, theta0=theta0, p0=p0, objective=self.objective,
                                 tol=self.eps_thr)
        self.sim_s += _time.perf_counter() - t0
        return sol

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
                gains = self.deducer(f, gains, n)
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
               theta0: np.ndarray | None = None, p0: np.ndarray | None = None) -> Deduction:
        """Alg. 5 from `state` (slot k) to slot `stop` with the initial trajectory `guess` (stop-k+1, M, 3).

        Raises DivergenceError if the twin flight diverges."""
        q = np.asarray(guess, dtype=float)
        changes: list[float] = []
        converged = False
        for _ in range(self.max_iterations):
            sol = self.optimise_sim(q[:-1], theta0, p0)
            theta0, p0 = sol.theta, sol.p
            q_new, v_new, sched, states, contacts = self.fly(state, gains0, stop)
            changes.append(float(np.max(np.linalg.norm(q_new - q, axis=2))))
            q = q_new
            if changes[-1] < self.trajectory_tol_m:
                converged = True
                break
        sol = self.optimise_sim(q[:-1], theta0, p0)      # P, Ψ of the delivered trajectory
        return Deduction(start=state.slot, positions=q, velocities=v_new, gains=sched, p=np.asarray(sol.p),
                         theta=np.asarray(sol.theta), rates=np.asarray(sol.rates), iterations=len(changes),
                         converged=converged, changes=tuple(changes), predicted_contacts=contacts,
                         states=tuple(states))


# ---------------------------------------------------------------------------------------------------- the run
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


def _digest(theta: np.ndarray) -> dict[str, Any]:
    a = np.ascontiguousarray(theta, dtype=np.float64)
    return {"sha256": hashlib.sha256(a.tobytes()).hexdigest(), "mean_phase_rad": float(a.mean())}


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
    """One physical flight guided by the digital twin (see the module docstring)."""

    def __init__(self, scenario: Scenario, scheme: str, seed: int, sync_every: int, n_slots: int, policy: object,
                 objective: str, max_iterations: int, trajectory_tol_m: float, eps_thr: float,
                 sense_range_m: float, report_obstacles: bool, min_rate: float, restarts: int) -> None:
        self.scenario, self.scheme, self.seed = scenario, scheme, seed
        self.sync_every, self.n = sync_every, n_slots
        self.min_rate = min_rate
        self.sense_range_m = sense_range_m
        self.report_obstacles = report_obstacles
        self.physical = Flight(scenario, seed=seed, disturbances=True)
        self.twin = DigitalTwin(scenario, seed, policy, objective=objective, max_iterations=max_iterations,
                                trajectory_tol_m=trajectory_tol_m, eps_thr=eps_thr, restarts=restarts)
        self.sensor_rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5E25]))
        ch = self.twin.channel
        self.M, self.L, self.K = ch.M, ch.L, ch.K
        self.station_p = np.zeros((n_slots, self.M))
        self.station_theta = np.zeros((n_slots, self.L, self.K))
        self.schedule = np.zeros((n_slots, self.M, 3))
        self.predicted = np.full((n_slots + 1, self.M, 3), np.nan)
        self.plan: Deduction | None = None
        self.initial_state: TwinState | None = None
        self.deductions: list[dict] = []
        self.syncs: list[dict] = []
        self.failures: list[dict] = []
        self.physical_s = 0.0
        self.sync_s = 0.0
        self.last_record: SlotRecord | None = None
        self.charted_names = {ob.name for ob in self.twin.flight.charted}

    # ---- helpers -----------------------------------------------------------------------------------------------
    def _rates(self, theta: np.ndarray, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        return np.asarray(self.twin.channel.rates(theta[None], p[None], q[None]))[0]

    def _install(self, d: Deduction, evtols: np.ndarray) -> None:
        """Station takes P, Ψ from slot d.start on; eVTOLs in `evtols` take the gain schedule; new prediction."""
        k = d.start
        self.station_p[k:] = d.p
        self.station_theta[k:] = d.theta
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
        clearance = np.linalg.norm(w.positions[:, None, :] - centres[None], axis=2) - radii[None]
        sensed = (clearance <= self.sense_range_m) & (w.obstacle_active & uncharted)[None]   # (M, O)
        counts = sensed.sum(axis=1)
        rec = self.last_record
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
        try:
            d = twin.deduce(state, gains0, self.n, guess)
        except DivergenceError as err:
            self.failures.append({"slot": 0, "stage": "deduction before entry", "message": str(err)})
            sol = twin.optimise_sim(guess[:-1])                    # the station still gets the centreline's P, Ψ
            self.station_p[:] = sol.p
            self.station_theta[:] = sol.theta
            self.schedule[:] = gains0
            self.predicted[1:] = guess[1:]
            return
        self._install(d, np.ones(self.M, dtype=bool))
        down = MESSAGES.gains_bytes(self.n) * self.M
        self.syncs.append({"slot": 0, "time_s": 0.0, "kind": "plan", "link": "pre-entry (flight plan)",
                           "report_delivered": None, "delivery_delivered": [True] * self.M,
                           "bytes_up_sent": 0, "bytes_up_delivered": 0, "bytes_down_sent": down,
                           "bytes_down_delivered": down,
                           "bytes_fibre": MESSAGES.fibre_bytes(self.n, self.M, self.L, self.K),
                           "reported_obstacles": [], "deduction_error_m": [0.0] * self.M, "deduction_ok": True})

    # ---- synchronisation at slot boundary n ---------------------------------------------------------------------
    def sync(self, n: int) -> None:
        t0 = _time.perf_counter()
        phys, twin = self.physical, self.twin
        q_true, v_true = phys.positions, phys.velocities
        error = np.linalg.norm(self.predicted[n] - q_true, axis=1)
        up_rates = self._rates(self.station_theta[n], self.station_p[n], q_true)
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
        # the twin restarts from its own prediction at n, with what was reported written in
        plan = self.plan
        f = twin.flight
        rebuilt = f.know(detected) if detected else False
        if plan is not None:
            f.restore(plan.states[n - plan.start])
            q_twin, v_twin = f.positions, f.velocities
            rot, omega = f.world.rotations, f.world.angular_velocities
        else:                                   # no prediction (the plan before entry failed): the lanes guess
            f.restore(dataclasses.replace(self.initial_state, time=phys.time, slot=n))
            q_twin, v_twin = self.predicted[n].copy(), self.scenario.initial_velocities()
            rot, omega = None, None
        q_twin[up], v_twin[up] = q_rep[up], v_true[up]
        f.world.set_vehicle_states(q_twin, v_twin, rot, omega)
        start = f.capture()
        gains0 = self.schedule[n - 1]
        guess = np.concatenate([q_twin[None], self.predicted[n + 1:]], axis=0)
        self.sync_s += _time.perf_counter() - t0
        try:
            d = twin.deduce(start, gains0, self.n, guess, self.station_theta[n:], self.station_p[n:])
        except DivergenceError as err:
            self.failures.append({"slot": n, "stage": "deduction at sync", "message": str(err)})
            entry.update({"delivery_rates": None, "delivery_delivered": [False] * self.M, "bytes_down_sent": 0,
                          "bytes_down_delivered": 0, "bytes_fibre": 0, "deduction_ok": False,
                          "twin_rebuilt": rebuilt})
            self.syncs.append(entry)
            return
        t0 = _time.perf_counter()
        down_rates = self._rates(d.theta[0], d.p[0], q_true)
        down = down_rates > self.min_rate
        self._install(d, down)
        per = MESSAGES.gains_bytes(self.n - n)
        entry.update({"delivery_rates": down_rates, "delivery_delivered": down.tolist(),
                      "bytes_down_sent": per * self.M, "bytes_down_delivered": per * int(down.sum()),
                      "bytes_fibre": MESSAGES.fibre_bytes(self.n - n, self.M, self.L, self.K), "deduction_ok": True,
                      "twin_rebuilt": rebuilt})
        self.syncs.append(entry)
        self.sync_s += _time.perf_counter() - t0

    # ---- the flight -----------------------------------------------------------------------------------------------
    def fly(self, video: str | Path | None, progress: bool) -> RunResult:
        wall0 = _time.perf_counter()
        phys = self.physical
        self.initial_plan()
        sync_slots = set(syncs_for(self.sync_every, self.n)) if self.scheme == "dt" else set()
        hook = VideoHook(phys, Path(video)) if video is not None else None
        bar = SlotProgress(self.n, f"{self.scenario.name} [{self.scheme}]", progress)
        records: list[SlotRecord] = []
        slot_q = [phys.positions]
        gain_hist, rate_hist, power_hist = [], [], []
        status, message = "ok", ""
        completed = False
        try:
            for n in range(self.n):
                if n in sync_slots:
                    self.sync(n)
                gains = self.schedule[n]
                rates = self._rates(self.station_theta[n], self.station_p[n], phys.positions)
                rate_hist.append(rates)
                power_hist.append(self.station_p[n].copy())
                gain_hist.append(gains.copy())
                if hook is not None:
                    hook.slot, hook.rate = n, float(rates.sum())
                t0 = _time.perf_counter()
                try:
                    rec = phys.fly_slot(gains, hook)
                except DivergenceError as err:
                    records.append(err.result)
                    status, message = "diverged", str(err)
                    break
                finally:
                    self.physical_s += _time.perf_counter() - t0
                records.append(rec)
                self.last_record = rec
                slot_q.append(phys.positions)
                bar.update(n + 1, f"syncs {sum(1 for s in self.syncs if s['kind'] == 'sync')}")
            completed = True
        finally:
            bar.close()
            if hook is not None:
                hook.close(ok=completed and status == "ok")
        result = assemble_result(self.scenario, phys, self.scheme, self.seed, records, slot_q, gain_hist, rate_hist,
                           power_hist, status, message, _time.perf_counter() - wall0)
        result.extra["twin"] = self._extra(np.asarray(slot_q), len(rate_hist), rate_hist)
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
            "theta_digest": [_digest(t) for t in self.station_theta[:flown]],
            "gains": self.schedule[:flown], "predicted_positions": pred, "actual_positions": actual,
            "deduction_error_m": err,
        }
        if self.L * self.K <= 256:
            slots["theta_rad"] = self.station_theta[:flown]
        timing = {"sim_s": twin.sim_s, "twin_flight_s": twin.twin_s, "physical_flight_s": self.physical_s,
                  "sync_s": self.sync_s}
        return {
            "scheme": self.scheme, "sync_every": self.sync_every if self.scheme == "dt" else None,
            "objective": twin.objective, "min_rate_bps_hz": self.min_rate, "policy": twin.deducer.description,
            "max_iterations": twin.max_iterations, "trajectory_tol_m": twin.trajectory_tol_m,
            "eps_thr": twin.eps_thr, "sense_range_m": self.sense_range_m if self.report_obstacles else None,
            "messages": {"report_bytes_per_evtol": MESSAGES.report_bytes(0),
                         "obstacle_report_bytes": FLOAT_BYTES * MESSAGES.obstacle_floats,
                         "gains_bytes_per_evtol_per_slot": MESSAGES.gains_bytes(1),
                         "fibre_bytes_per_slot": MESSAGES.fibre_bytes(1, self.M, self.L, self.K)},
            "slots": slots, "syncs": self.syncs, "deductions": self.deductions, "failures": self.failures,
            "totals": {"syncs": len(in_flight), "reports_dropped": reports_dropped,
                       "deliveries_dropped": deliveries_dropped,
                       "bytes_air_sent": sum(s["bytes_up_sent"] + s["bytes_down_sent"] for s in in_flight),
                       "bytes_air_delivered": sum(s["bytes_up_delivered"] + s["bytes_down_delivered"]
                                                  for s in in_flight),
                       "bytes_plan": sum(s["bytes_down_sent"] for s in self.syncs if s["kind"] == "plan"),
                       "bytes_fibre": sum(s["bytes_fibre"] for s in self.syncs),
                       "max_deduction_error_m": float(np.nanmax(err)) if err.size else 0.0,
                       "twin_rebuilds": twin.flight.rebuilds},
            "timing": timing,
        }


def run_twin(scenario: Scenario, scheme: str | None = None, seed: int | None = None, sync_every: int | None = None,
             policy: object = None, policy_no_comm: object = None, slots: int | None = None,
             video: str | Path | None = None, progress: bool = False, objective: str = "sum_rate",
             max_iterations: int = 3, *, trajectory_tol_m: float = 1.0, eps_thr: float = 1e-6,
             sense_range_m: float = 400.0, report_obstacles: bool = True, min_rate_bps_hz: float | None = None,
             restarts: int = 3) -> RunResult:
    """Flies `scenario` guided by the digital twin (Alg. 5) and returns its RunResult (twin records in
    ``extra["twin"]``). Defaults: scheme, sync_every and min_rate_bps_hz from ``scenario.twin``; seed from the
    scenario; all slots. ``policy`` deduces the gains of dt/predetermined, ``policy_no_comm`` those of no_comm (see
    GainDeducer; None: fixed initial gains). Raises ValueError for bad settings (naming the parameter) and
    DivergenceError (with the partial result) if the physical flight diverges; a diverging twin is recorded."""
    if not isinstance(scenario, Scenario):
        raise ValueError(f"scenario: must be a Scenario (scenario.load(...)), got {type(scenario).__name__}")
    if scenario.sim is None:
        raise ValueError("scenario: has no [sim] configuration (loaded with with_sim=False)")
    scheme = scenario.twin.scheme if scheme is None else scheme
    if scheme not in SCHEMES:
        raise ValueError(f"scheme: must be one of {', '.join(repr(s) for s in SCHEMES)}, got {scheme!r}")
    if objective not in OBJECTIVES:
        raise ValueError(f"objective: must be one of {', '.join(repr(o) for o in OBJECTIVES)}, got {objective!r}")
    n_slots = scenario.time.slots if slots is None else slots
    if isinstance(n_slots, bool) or not isinstance(n_slots, (int, np.integer)) \
            or not 1 <= n_slots <= scenario.time.slots:
        raise ValueError(f"slots: must be an integer in 1..{scenario.time.slots}, got {slots!r}")
    n_slots = int(n_slots)
    f_re = _check_sync_every(scenario.twin.sync_every if sync_every is None else sync_every, scheme, n_slots)
    seed = scenario.seed if seed is None else seed
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed: must be an integer >= 0, got {seed!r}")
    min_rate = scenario.twin.min_rate_bps_hz if min_rate_bps_hz is None else float(min_rate_bps_hz)
    if not (math.isfinite(min_rate) and min_rate >= 0):
        raise ValueError(f"min_rate_bps_hz: must be a finite number >= 0, got {min_rate_bps_hz!r}")
    if not (math.isfinite(sense_range_m) and sense_range_m >= 0):
        raise ValueError(f"sense_range_m: must be a finite number >= 0 (m), got {sense_range_m!r}")
    chosen = policy_no_comm if scheme == "no_comm" else policy
    run = _TwinRun(scenario, scheme, int(seed), f_re, n_slots, chosen, objective, max_iterations, trajectory_tol_m,
                   eps_thr, sense_range_m, report_obstacles, min_rate, restarts)
    return run.fly(video, progress)


# ---------------------------------------------------------------------------------------------------- comparison
def _stats(values: Sequence[float]) -> dict[str, float]:
    a = np.asarray(values, dtype=float)
    return {"mean": float(a.mean()), "std": float(a.std(ddof=1)) if a.size > 1 else 0.0,
            "min": float(a.min()), "max": float(a.max()), "n": int(a.size)}


def _auto_policy(name: str, suffix: str) -> Path | None:
    from .paths import assets_dir

    path = assets_dir() / "policies" / f"{name}{suffix}.pt"
    return path if path.is_file() else None


def compare_schemes(scenarios: Sequence[str | Scenario] = ("three_obstacles", "five_obstacles"),
                    seeds: Sequence[int] = tuple(range(10)), *,
                    disturbances: DisturbanceConfig | None = COMPARE_DISTURBANCES, policy: object = "auto",
                    policy_no_comm: object = "auto", objective: str = "sum_rate", sync_every: int = 10,
                    sync_counts: Sequence[int] = (0, 2, 4), sync_scenario: str | Scenario = "three_obstacles",
                    slots: int | None = None, progress: bool = False) -> dict[str, Any]:
    """dt / predetermined / no_comm on each scenario over `seeds` (sum rate, mean deviation, link statistics),
    and the mean deviation against the number of syncs on `sync_scenario`. ``policy="auto"``: the checkpoint
    assets/policies/<scenario>.pt (and <scenario>_no_comm.pt) if it exists, else fixed gains; "rule": the
    LaneRecoveryRule for both. `disturbances` replace the scenarios' (None: keep them)."""
    from .scenario import load

    def prepared(sc: str | Scenario) -> Scenario:
        s = sc if isinstance(sc, Scenario) else load(sc)
        return s.replace(disturbances=disturbances) if disturbances is not None else s

    def policies(sc: Scenario) -> tuple[object, object, str]:
        if policy == "rule":
            rule = LaneRecoveryRule.for_scenario(sc)
            return rule, rule, "LaneRecoveryRule (rule-based stand-in for the DQN, both schemes)"
        p = _auto_policy(sc.name, "") if policy == "auto" else policy
        pn = _auto_policy(sc.name, "_no_comm") if policy_no_comm == "auto" else policy_no_comm
        desc = f"dt/predetermined: {p or 'fixed initial gains'}; no_comm: {pn or 'fixed initial gains'}"
        return p, pn, desc

    cache: dict[tuple, dict[str, Any]] = {}

    def one(sc: Scenario, scheme: str, seed: int, f_re: int, p: object, pn: object) -> dict[str, Any]:
        key = (sc.name, scheme, seed, f_re if scheme == "dt" else None)
        if key not in cache:
            cache[key] = fresh(sc, scheme, seed, f_re, p, pn)
        return cache[key]

    def fresh(sc: Scenario, scheme: str, seed: int, f_re: int, p: object, pn: object) -> dict[str, Any]:
        r = run_twin(sc, scheme, seed=seed, sync_every=f_re, policy=p, policy_no_comm=pn, slots=slots,
                     objective=objective)
        t = r.extra["twin"]["totals"]
        return {"sum_rate": r.metrics["sum_rate_bps_hz"], "deviation": r.metrics["mean_deviation_m"],
                "collisions": r.metrics["collisions"], "syncs": t["syncs"],
                "reports_dropped": t["reports_dropped"], "deliveries_dropped": t["deliveries_dropped"]}

    out: dict[str, Any] = {"seeds": list(seeds), "objective": objective, "sync_every": sync_every,
                           "disturbances": dataclasses.asdict(disturbances) if disturbances is not None else None,
                           "schemes": [], "sync_sweep": [], "policies": {}}
    t_start = _time.perf_counter()
    for sc_in in scenarios:
        sc = prepared(sc_in)
        p, pn, desc = policies(sc)
        out["policies"][sc.name] = desc
        for scheme in SCHEMES:
            runs = [one(sc, scheme, s, sync_every, p, pn) for s in seeds]
            if progress:
                print(f"  {sc.name} {scheme}: done ({_time.perf_counter() - t_start:.0f} s)", file=sys.stderr)
            out["schemes"].append({"scenario": sc.name, "scheme": scheme, "runs": runs,
                                   **{k: _stats([r[k] for r in runs]) for k in ("sum_rate", "deviation")},
                                   "collisions": sum(r["collisions"] for r in runs),
                                   "reports_dropped": sum(r["reports_dropped"] for r in runs),
                                   "deliveries_dropped": sum(r["deliveries_dropped"] for r in runs)})
    out["paired"] = []
    for name in dict.fromkeys(r["scenario"] for r in out["schemes"]):
        rows = {r["scheme"]: r["runs"] for r in out["schemes"] if r["scenario"] == name}
        for other in ("predetermined", "no_comm"):
            out["paired"].append({"scenario": name, "pair": f"dt - {other}", **{
                k: _stats([a[k] - b[k] for a, b in zip(rows["dt"], rows[other], strict=True)])
                for k in ("sum_rate", "deviation")}})
    sc = prepared(sync_scenario)
    p, pn, desc = policies(sc)
    out["policies"].setdefault(sc.name, desc)
    n_slots = sc.time.slots if slots is None else slots
    for k in sync_counts:
        f_re = sync_every_for(k, n_slots)
        scheme = "dt" if k > 0 else "predetermined"
        runs = [one(sc, scheme, s, f_re, p, pn) for s in seeds]
        if progress:
            print(f"  {sc.name} {k} syncs: done ({_time.perf_counter() - t_start:.0f} s)", file=sys.stderr)
        out["sync_sweep"].append({"scenario": sc.name, "syncs": int(k), "sync_every": f_re if k > 0 else None,
                                  "runs": runs, **{m: _stats([r[m] for r in runs]) for m in ("sum_rate", "deviation")}})
    out["wall_s"] = _time.perf_counter() - t_start
    return out


def format_comparison(result: dict[str, Any]) -> str:
    """The comparison as text tables (mean ± sample std over the seeds, [min, max])."""
    def cell(s: dict[str, float], digits: int) -> str:
        return f"{s['mean']:.{digits}f} ± {s['std']:.{digits}f} [{s['min']:.{digits}f}, {s['max']:.{digits}f}]"

    lines = [f"seeds: {len(result['seeds'])} ({result['seeds'][0]}..{result['seeds'][-1]}), SIM objective "
             f"{result['objective']}, dt sync_every {result['sync_every']}",
             f"disturbances: {result['disturbances']}"]
    for name, desc in result["policies"].items():
        lines.append(f"gains on {name}: {desc}")
    lines.append("")
    head = f"{'scenario':<16} {'scheme':<14} {'sum rate (bit/s/Hz)':<34} {'mean deviation (m)':<34} " \
           f"{'coll.':>5} {'rep.drop':>8} {'del.drop':>8}"
    lines += [head, "-" * len(head)]
    for row in result["schemes"]:
        lines.append(f"{row['scenario']:<16} {row['scheme']:<14} {cell(row['sum_rate'], 3):<34} "
                     f"{cell(row['deviation'], 2):<34} {row['collisions']:>5} {row['reports_dropped']:>8} "
                     f"{row['deliveries_dropped']:>8}")
    lines.append("")
    head = f"{'scenario':<16} {'paired difference':<24} {'Δ sum rate (bit/s/Hz)':<34} {'Δ mean deviation (m)':<34}"
    lines += [head, "-" * len(head)]
    for row in result["paired"]:
        lines.append(f"{row['scenario']:<16} {row['pair']:<24} {cell(row['sum_rate'], 4):<34} "
                     f"{cell(row['deviation'], 3):<34}")
    lines.append("")
    head = f"{'scenario':<16} {'syncs':>5} {'f_re':>5} {'sum rate (bit/s/Hz)':<34} {'mean deviation (m)':<34}"
    lines += [head, "-" * len(head)]
    for row in result["sync_sweep"]:
        f_re = "-" if row["sync_every"] is None else str(row["sync_every"])
        lines.append(f"{row['scenario']:<16} {row['syncs']:>5} {f_re:>5} {cell(row['sum_rate'], 3):<34} "
                     f"{cell(row['deviation'], 2):<34}")
    lines.append(f"\nwall time {result['wall_s']:.0f} s")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m aam_mujoco.twin --compare [options]``: the dt / predetermined / no_comm comparison."""
    ap = argparse.ArgumentParser(prog="python -m aam_mujoco.twin", description=main.__doc__)
    ap.add_argument("--compare", action="store_true", help="run the scheme comparison (the only action)")
    ap.add_argument("--scenarios", nargs="+", default=["three_obstacles", "five_obstacles"])
    ap.add_argument("--seeds", type=int, default=10, help="number of seeds (0..n-1)")
    ap.add_argument("--policy", default="auto", help="auto | rule | fixed | PATH to a DQN checkpoint")
    ap.add_argument("--policy-no-comm", default="auto", help="auto | fixed | PATH (used by no_comm)")
    ap.add_argument("--objective", default="sum_rate", choices=OBJECTIVES)
    ap.add_argument("--sync-every", type=int, default=10)
    ap.add_argument("--slots", type=int, default=None)
    ap.add_argument("--no-disturbances", action="store_true", help="keep the scenarios' own disturbances")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the tables")
    args = ap.parse_args(argv)
    if not args.compare:
        ap.error("nothing to do: pass --compare")
    pol: object = None if args.policy == "fixed" else args.policy
    pol_nc: object = None if args.policy_no_comm == "fixed" else args.policy_no_comm
    res = compare_schemes(args.scenarios, tuple(range(args.seeds)),
                          disturbances=None if args.no_disturbances else COMPARE_DISTURBANCES, policy=pol,
                          policy_no_comm=pol_nc, objective=args.objective, sync_every=args.sync_every,
                          slots=args.slots, progress=not args.json)
    if args.json:
        from .io import to_jsonable

        print(json.dumps(to_jsonable(res)))
    else:
        print(format_comparison(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
