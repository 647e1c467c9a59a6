"""Domain `corridor`: the platoon of M eVTOLs of a shipped scenario flying its air corridor.

Tasks, one per scenario (`no_obstacles`, `three_obstacles`, `five_obstacles`, `curved`), each in two forms:
`<scenario>` (the action is each eVTOL's desired acceleration, M*3 values in [-1, 1] scaled by `fields.a_max`, flown
through `Flight.guidance_update(accel=...)`, so the safety filter turns it into the closest safe one; `comm=False` by
default) and `<scenario>_fields` (the paper's agent: continuous adjustments of the field gains k_tar, k_sep, k_com,
one control step per slot; `comm=True` by default, the ATCo station serving the platoon after every slot).

Observations: one row per eVTOL (corridor position, centreline offset, velocity, attitude, angular velocity, target
offset, neighbours, the nearest obstacles; the SIM rate with `comm`, the gains in the `_fields` tasks). Reward in
[0, 1]: corridor keeping x spacing x clearance x (progress, and rate with `comm`), from `rewards.tolerance`.
Termination: discount 0 on a contact, a non-finite or runaway state, and on arrival; the time limit is a truncation.

Every observation's layout and scale, the reward terms' tolerances and the cameras: docs/rl.md.
"""

from __future__ import annotations

import dataclasses
from collections import OrderedDict

import numpy as np
from dm_control.utils import containers, rewards

from aam_mujoco.comm import Station, StationNetwork, make_station
from aam_mujoco.envs.suite.common import FlightPhysics, FlightTask, bounded_action_spec, check_action, make_environment
from aam_mujoco.flight.retune import NEAREST_OBSTACLES, NO_OBSTACLE_CLEARANCE, apply_adjustments
from aam_mujoco.flight.step import Flight
from aam_mujoco.guidance import fields, geometry
from aam_mujoco.guidance.corridor import Corridor, CorridorPoint
from aam_mujoco.scenario import Scenario, load

__all__ = ["SUITE", "Physics", "CorridorFlight", "CONTROLS", "RATE_REFERENCE", "RATE_WEIGHT", "SCENARIOS",
           "make_physics", "no_obstacles", "three_obstacles", "five_obstacles", "curved", "no_obstacles_fields",
           "three_obstacles_fields", "five_obstacles_fields", "curved_fields"]

SUITE = containers.TaggedTasks()

CONTROLS = ("accel", "fields")
SCENARIOS = ("no_obstacles", "three_obstacles", "five_obstacles", "curved")
RATE_REFERENCE = 4.0     # bit/s/Hz: sum rate that earns the full rate term; the SIM rate observation's scale
RATE_WEIGHT = 0.25       # share of the rate term in the performance part of the reward (comm only)
ENTRY_JITTER_M = 10.0
_FAR = 1e6                     # m: stands for "none" (no neighbour, no obstacle) in the reward terms
_TIME_EPS = 1e-9


class Physics(FlightPhysics):
    """Physics of the corridor domain: the platoon's World plus the scenario's corridor geometry."""

    _scenario: Scenario
    _flight: Flight
    _corridor: Corridor
    _lanes: np.ndarray
    _entries: np.ndarray
    _steps_per_guidance: int

    @property
    def scenario(self) -> Scenario:
        """The scenario flown."""
        return self._scenario

    @property
    def flight(self) -> Flight:
        """The platoon's flight over this physics' world: the guidance step, gusts and entry states."""
        return self._flight

    def _after_build(self) -> None:
        """A copy flies its own world: give it a Flight of its own (fresh controller) over that world."""
        if self._flight.world is not self.world:
            self._flight = Flight(self._scenario, seed=self._scenario.seed, world=self.world)
            self._extras = {**self._extras, "flight": self._flight}

    @property
    def corridor(self) -> Corridor:
        """The scenario's corridor."""
        return self._corridor

    @property
    def lanes(self) -> np.ndarray:
        """(M,2) lane offsets of the platoon members in the corridor's cross-section."""
        return self._lanes.copy()

    @property
    def entries(self) -> np.ndarray:
        """(M,3) the scenario's entry points (before the episode's jitter)."""
        return self._entries.copy()

    @property
    def steps_per_guidance(self) -> int:
        """Physics steps per guidance (field) update."""
        return int(self._steps_per_guidance)

    @property
    def guidance_dt(self) -> float:
        """Guidance period, s."""
        return self._steps_per_guidance * self.timestep()

    def closest(self) -> CorridorPoint:
        """Closest centreline points of the eVTOLs."""
        return self._corridor.closest(self.world.positions)

    def deviations(self) -> np.ndarray:
        """(M,) distances from the centreline, m."""
        return self.closest().deviation

    def progress(self) -> np.ndarray:
        """(M,) arc-length position / corridor length (0 at the entry plane, 1 at the exit plane)."""
        return self.closest().s / self._corridor.length

    def along_track_speeds(self, closest: CorridorPoint | None = None) -> np.ndarray:
        """(M,) velocity component along the corridor's tangent, m/s."""
        cp = self.closest() if closest is None else closest
        return np.einsum("ij,ij->i", self.world.velocities, cp.tangent)

    def corridor_coordinates(self, closest: CorridorPoint | None = None) -> np.ndarray:
        """(M,3): s / length, lateral offset / radius, vertical offset / radius (cross-section frame)."""
        cp = self.closest() if closest is None else closest
        _, h, w = self._corridor.frame_at(cp.s)
        R = self._corridor.radius
        return np.stack([cp.s / self._corridor.length, np.einsum("ij,ij->i", cp.offset, h) / R,
                         np.einsum("ij,ij->i", cp.offset, w) / R], axis=1)

    def neighbour_offsets(self) -> np.ndarray:
        """(M, M-1, 3): position of every other eVTOL minus this one's, in index order, m."""
        q = self.world.positions
        return q[geometry.other_indices(q.shape[0])] - q[:, None, :]

    def separations(self) -> np.ndarray:
        """(M,) distance to the nearest other eVTOL, m (inf for a platoon of one)."""
        return geometry.nearest_separations(self.world.positions)

    def obstacle_clearances(self) -> np.ndarray:
        """(M,) distance to the surface of the nearest present obstacle, m (inf when none is present)."""
        w = self.world
        return geometry.nearest_clearances(w.positions, w.obstacle_positions, w.obstacle_radii, w.obstacle_active)

    def nearest_obstacles(self, k: int = NEAREST_OBSTACLES) -> np.ndarray:
        """(M, k, 4): the k nearest present obstacles, centre offset / radius and clearance / radius each
        (clipped to [-1, 5]); missing ones read as offset 0, clearance 5."""
        w = self.world
        return geometry.nearest_obstacles(w.positions, w.obstacle_positions, w.obstacle_radii, w.obstacle_active, k,
                                          self._corridor.radius, NO_OBSTACLE_CLEARANCE)

    def target_points(self, closest: CorridorPoint | None = None) -> np.ndarray:
        """(M,3) the field's targets (look-ahead points on the members' lanes, or the exits)."""
        return fields.target_points(self.world.positions, self._corridor, self._scenario.fields, lanes=self._lanes,
                                    closest=closest)

    def all_arrived(self) -> bool:
        """Whether every eVTOL has passed the exit plane."""
        return bool(np.all(self.closest().s >= self._corridor.length))


def make_physics(scenario: Scenario) -> Physics:
    """The platoon's world of ``scenario`` (as `aam_mujoco.flight.step.Flight` builds it) wrapped as Physics."""
    flight = Flight(scenario, seed=scenario.seed)
    return Physics.from_world(flight.world, scenario=scenario, flight=flight, corridor=flight.corridor,
                              lanes=flight.lanes, entries=flight.entries, steps_per_guidance=flight.steps_per_guidance)


class CorridorFlight(FlightTask):
    """The platoon in its corridor; ``control`` is "accel" or "fields" (see the module docstring)."""

    def __init__(self, scenario: Scenario, control: str = "accel", comm: bool | None = None,
                 entry_jitter_m: float | None = None, random: object = None) -> None:
        if not isinstance(scenario, Scenario):
            raise ValueError(f"scenario must be an aam_mujoco.scenario.Scenario, got {type(scenario).__name__}")
        if control not in CONTROLS:
            raise ValueError(f"control must be one of {', '.join(repr(c) for c in CONTROLS)}, got {control!r}")
        comm = control == "fields" if comm is None else comm
        if not isinstance(comm, bool):
            raise ValueError(f"comm must be True or False, got {comm!r}")
        if comm and scenario.sim is None:
            raise ValueError("comm=True needs the scenario's [sim] table (load the scenario with with_sim=True)")
        limit = scenario.platoon.spacing / 4.0
        if entry_jitter_m is None:
            entry_jitter_m = min(ENTRY_JITTER_M, limit)
        if isinstance(entry_jitter_m, bool) or not (isinstance(entry_jitter_m, (int, float))
                                                    and 0.0 <= entry_jitter_m <= limit):
            raise ValueError(f"entry_jitter_m must be a number in [0, platoon.spacing / 4 = {limit:g}] m, got "
                             f"{entry_jitter_m!r}")
        self.scenario = scenario
        self.control = control
        self.comm = comm
        self.entry_jitter_m = float(entry_jitter_m)
        M = scenario.platoon.count
        self.count = M
        self._a_max = scenario.fields.a_max
        self._gains = scenario.gains()
        self._substeps = 0
        self._station: Station | StationNetwork | None = None
        self._rates = np.zeros(M)
        self._next_serve = np.inf
        super().__init__(random=random)

    @property
    def control_timestep(self) -> float:
        """Seconds per control step: the guidance period (accel) or one slot (fields)."""
        t = self.scenario.time
        if self.control == "fields":
            return t.slot_s
        return t.guidance_step_s

    @property
    def gains(self) -> np.ndarray:
        """(M,3) the field gains now (k_tar, k_sep, k_com)."""
        return self._gains.copy()

    @property
    def rates(self) -> np.ndarray:
        """(M,) the SIM rates of the current slot, bit/s/Hz (zeros without comm)."""
        return self._rates.copy()

    # ---- the episode ---------------------------------------------------------------------------------------
    def initialize_episode(self, physics: Physics) -> None:
        """Entry state from ``self.random`` (`flight.entry_states`); gains, controller, gusts and station afresh."""
        rnd = self.random
        physics.flight.start_episode(rnd, self.entry_jitter_m)
        self._gains = self.scenario.gains()
        self._substeps = 0
        if self.comm:
            self._station = make_station(self.scenario.sim, int(rnd.randint(2**31 - 1)))
            self._serve(physics)
            self._next_serve = self.scenario.time.slot_s
        else:
            self._rates = np.zeros(self.count)
        physics.set_substep(self._substep_fields if self.control == "fields" else self._substep_accel)
        super().initialize_episode(physics)

    def action_spec(self, physics: Physics):
        """M*3 values in [-1, 1]: accelerations (x, y, z) or gain adjustments (k_tar, k_sep, k_com) per eVTOL."""
        axes = ("accel_x", "accel_y", "accel_z") if self.control == "accel" else ("k_tar", "k_sep", "k_com")
        names = "\t".join(f"evtol{i}/{a}" for i in range(self.count) for a in axes)
        return bounded_action_spec(3 * self.count, names)

    def before_step(self, action: np.ndarray, physics: Physics) -> None:
        """Hold the new accelerations (one guidance update), or adjust the gains by up to +-GAIN_STEP."""
        M = self.count
        if self.control == "accel":
            a = check_action(action, 3 * M, "desired acceleration / a_max, per eVTOL x, y, z").reshape(M, 3)
            physics.flight.guidance_update(accel=np.clip(a, -1.0, 1.0) * self._a_max)
        else:
            a = check_action(action, 3 * M, "gain adjustment / GAIN_STEP, per eVTOL k_tar, k_sep, k_com")
            self._gains = apply_adjustments(self._gains, a.reshape(M, 3))
        self._substeps = 0

    def after_step(self, physics: Physics) -> None:
        """Serve the platoon when a slot ends (comm), then the reward colours."""
        if self.comm and physics.time() + _TIME_EPS >= self._next_serve:
            self._serve(physics)
            slot = self.scenario.time.slot_s
            while self._next_serve <= physics.time() + _TIME_EPS:
                self._next_serve += slot
        super().after_step(physics)

    def _serve(self, physics: Physics) -> None:
        q = physics.world.positions
        if np.all(np.isfinite(q)):
            self._rates = np.asarray(self._station.serve(q)[0], dtype=float)
        else:
            self._rates = np.zeros(self.count)

    def _substep_accel(self, physics: Physics) -> None:
        physics.flight.actuate()

    def _substep_fields(self, physics: Physics) -> None:
        flight = physics.flight
        if self._substeps % physics.steps_per_guidance == 0:
            flight.guidance_update(gains=self._gains)
        self._substeps += 1
        flight.actuate()

    # ---- observation, reward, termination ------------------------------------------------------------------
    def get_observation(self, physics: Physics) -> OrderedDict:
        """The per-eVTOL observation rows (layout and scales: docs/rl.md)."""
        M = self.count
        world = physics.world
        p = self.scenario.fields
        q = world.positions
        cp = physics.closest()
        obs = OrderedDict()
        obs["corridor_position"] = physics.corridor_coordinates(cp)
        obs["centreline_offset"] = cp.offset / physics.corridor.radius
        obs["velocity"] = world.velocities / p.v_max
        obs["attitude"] = physics.body_z_axes()
        obs["angular_velocity"] = world.angular_velocities
        obs["target_offset"] = (physics.target_points(cp) - q) / p.lookahead_m
        obs["neighbours"] = physics.neighbour_offsets().reshape(M, 3 * (M - 1)) / p.d_sep
        obs["obstacles"] = physics.nearest_obstacles(NEAREST_OBSTACLES).reshape(M, 4 * NEAREST_OBSTACLES)
        if self.comm:
            obs["sim_rate"] = self._rates / RATE_REFERENCE
        if self.control == "fields":
            obs["gains"] = self._gains - 1.0
        return obs

    def reward_terms(self, physics: Physics) -> OrderedDict:
        """The reward's terms, each in [0, 1]: keep, progress, spacing, clearance (M,) and rate (scalar)."""
        p = self.scenario.fields
        s_safe = self.scenario.platoon.safety_separation
        r_v = physics.world.vehicle.bounding_radius
        R = physics.corridor.radius
        cp = physics.closest()
        sep = np.minimum(physics.separations(), _FAR)
        clear = np.minimum(physics.obstacle_clearances(), _FAR)
        terms = OrderedDict()
        terms["keep"] = rewards.tolerance(cp.deviation, bounds=(0.0, 0.6 * R), margin=0.4 * R, sigmoid="linear",
                                          value_at_margin=0.0)
        terms["progress"] = rewards.tolerance(physics.along_track_speeds(cp), bounds=(0.9 * p.v_cruise, p.v_max),
                                              margin=0.9 * p.v_cruise, sigmoid="linear", value_at_margin=0.0)
        terms["spacing"] = rewards.tolerance(sep, bounds=(s_safe, np.inf), margin=max(s_safe - 2.0 * r_v, 1.0),
                                             sigmoid="linear", value_at_margin=0.0)
        terms["clearance"] = rewards.tolerance(clear, bounds=(s_safe, np.inf), margin=max(s_safe - r_v, 1.0),
                                               sigmoid="linear", value_at_margin=0.0)
        terms["rate"] = rewards.tolerance(float(self._rates.sum()), bounds=(RATE_REFERENCE, np.inf),
                                          margin=RATE_REFERENCE, sigmoid="linear", value_at_margin=0.0)
        return terms

    def get_reward(self, physics: Physics) -> float:
        """mean_i keep_i spacing_i clearance_i ((1 - w) progress_i + w rate), w = RATE_WEIGHT with comm, else 0."""
        t = self.reward_terms(physics)
        w = RATE_WEIGHT if self.comm else 0.0
        per = t["keep"] * t["spacing"] * t["clearance"] * ((1.0 - w) * t["progress"] + w * t["rate"])
        reward = float(np.mean(per))
        return reward if np.isfinite(reward) else 0.0

    def get_termination(self, physics: Physics) -> float | None:
        """0.0 on a contact or divergence and once every eVTOL has passed the exit (a terminal state), else None."""
        world = physics.world
        if world.events:
            return 0.0
        q, v = world.positions, world.velocities
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
            return 0.0
        cp = physics.closest()
        if physics.flight.problem(q, v, cp.deviation) is not None:
            return 0.0
        if np.all(cp.s >= physics.corridor.length):
            return 0.0
        return None


# ---------------------------------------------------------------------------------------------------- tasks
def _environment(name: str, control: str, time_limit: float | None, random: object, comm: bool | None,
                 entry_jitter_m: float, environment_kwargs: dict | None, safety: bool = True):
    if not isinstance(safety, bool):
        raise ValueError(f"safety must be True or False, got {safety!r}")
    scenario = load(name)
    if not safety:          # the agent's raw accelerations reach the controller unfiltered
        scenario = scenario.replace(safety=dataclasses.replace(scenario.safety, enabled=False))
    task = CorridorFlight(scenario, control=control, comm=comm, entry_jitter_m=entry_jitter_m, random=random)
    limit = scenario.time.slots * scenario.time.slot_s if time_limit is None else time_limit
    return make_environment(make_physics(scenario), task, limit, task.control_timestep, environment_kwargs)


@SUITE.add("benchmarking", "easy")
def no_obstacles(time_limit: float | None = None, random: object = None, comm: bool = False,
                 entry_jitter_m: float | None = None, environment_kwargs: dict | None = None, safety: bool = True):
    """The straight corridor with nothing in the way, acceleration control. ``safety=False``: no safety filter."""
    return _environment("no_obstacles", "accel", time_limit, random, comm, entry_jitter_m, environment_kwargs,
                        safety)


@SUITE.add("benchmarking", "hard")
def three_obstacles(time_limit: float | None = None, random: object = None, comm: bool = False,
                    entry_jitter_m: float | None = None, environment_kwargs: dict | None = None, safety: bool = True):
    """Three spheres on the centreline, acceleration control. ``safety=False``: no safety filter."""
    return _environment("three_obstacles", "accel", time_limit, random, comm, entry_jitter_m, environment_kwargs,
                        safety)


@SUITE.add("benchmarking", "hard")
def five_obstacles(time_limit: float | None = None, random: object = None, comm: bool = False,
                   entry_jitter_m: float | None = None, environment_kwargs: dict | None = None, safety: bool = True):
    """Five spheres along the corridor, acceleration control. ``safety=False``: no safety filter."""
    return _environment("five_obstacles", "accel", time_limit, random, comm, entry_jitter_m, environment_kwargs,
                        safety)


@SUITE.add("benchmarking", "hard")
def curved(time_limit: float | None = None, random: object = None, comm: bool = False,
           entry_jitter_m: float | None = None, environment_kwargs: dict | None = None, safety: bool = True):
    """The S-bent corridor with one sphere, acceleration control. ``safety=False``: no safety filter."""
    return _environment("curved", "accel", time_limit, random, comm, entry_jitter_m, environment_kwargs,
                        safety)


@SUITE.add("fields", "comm")
def no_obstacles_fields(time_limit: float | None = None, random: object = None, comm: bool = True,
                        entry_jitter_m: float | None = None, environment_kwargs: dict | None = None):
    """The straight corridor with nothing in the way, field-gain control, SIM rates per slot."""
    return _environment("no_obstacles", "fields", time_limit, random, comm, entry_jitter_m, environment_kwargs)


@SUITE.add("fields", "comm")
def three_obstacles_fields(time_limit: float | None = None, random: object = None, comm: bool = True,
                           entry_jitter_m: float | None = None, environment_kwargs: dict | None = None):
    """Three spheres on the centreline, field-gain control, SIM rates per slot."""
    return _environment("three_obstacles", "fields", time_limit, random, comm, entry_jitter_m, environment_kwargs)


@SUITE.add("fields", "comm")
def five_obstacles_fields(time_limit: float | None = None, random: object = None, comm: bool = True,
                          entry_jitter_m: float | None = None, environment_kwargs: dict | None = None):
    """Five spheres along the corridor, field-gain control, SIM rates per slot."""
    return _environment("five_obstacles", "fields", time_limit, random, comm, entry_jitter_m, environment_kwargs)


@SUITE.add("fields", "comm")
def curved_fields(time_limit: float | None = None, random: object = None, comm: bool = True,
                  entry_jitter_m: float | None = None, environment_kwargs: dict | None = None):
    """The S-bent corridor with one sphere, field-gain control, SIM rates per slot."""
    return _environment("curved", "fields", time_limit, random, comm, entry_jitter_m, environment_kwargs)
