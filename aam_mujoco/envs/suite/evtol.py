"""Domain `evtol`: one full-scale eVTOL (900 kg, 16 rotors) flown at the lowest level.

Tasks (a 0.02 s control step = 4 physics steps of 0.005 s): `hover` (20 s: hold a target 60 m above the ground from
a perturbed start), `waypoint` (30 s: fly to a waypoint 15-40 m away and stay there), and `hover_accel`,
`waypoint_accel`, the same tasks flown through the thrust controller. Actions: the 16 normalised rotor thrust
commands in [-1, 1] (0 is the hover thrust), or the desired acceleration (3,) in [-1, 1] scaled by A_MAX = 4 m/s^2.
Observations: target offset, velocity, orientation (9,), angular velocity, rotor thrusts. Rewards in [0, 1]: near x
upright x still (hover) or calm (waypoint). Termination (discount 0): a contact, a non-finite state, or a flight
more than 150 m from the target.

The tasks' initial states, the scales and the reward tolerances in detail: docs/rl.md.
"""

from __future__ import annotations

import abc
import math
from collections import OrderedDict

import numpy as np
from dm_control.utils import containers, rewards

from aam_mujoco.envs.suite.common import FlightPhysics, FlightTask, bounded_action_spec, check_action, make_environment
from aam_mujoco.physics.control import ThrustController
from aam_mujoco.physics.world import WorldSpec, build

__all__ = ["SUITE", "Physics", "Hover", "Waypoint", "hover", "waypoint", "hover_accel", "waypoint_accel",
           "ACTIONS", "A_MAX", "CONTROL_TIMESTEP"]

SUITE = containers.TaggedTasks()

CONTROL_TIMESTEP = 0.02          # s (4 physics steps)
PHYSICS_TIMESTEP = 0.005         # s
ALTITUDE = 60.0                  # m, the start / hover point is (0, 0, ALTITUDE)
A_MAX = 4.0                      # m/s^2 per axis at action +-1 (accel tasks)
ACTIONS = ("thrust", "accel")
POSITION_SCALE = 10.0            # m
VELOCITY_SCALE = 10.0            # m/s
FLYAWAY = 150.0                  # m from the target: terminate
_HOVER_TIME = 20.0
_WAYPOINT_TIME = 30.0
_MARKER_GEOM = "corridor/seg0"   # the World's tube (one capsule from two points), reshaped into the target sphere
_MARKER_RGBA = (1.0, 0.72, 0.10, 0.55)
_MARKER_RADIUS = 1.5
_UPRIGHT_COS = math.cos(math.radians(15.0))
# the region each task can visit: it sizes the scene and frames the fixed cameras
_HOVER_REGION = np.array([8.0, 8.0, 8.0])
_WAYPOINT_REGION = np.array([42.0, 42.0, 17.0])


class Physics(FlightPhysics):
    """Physics of the evtol domain: one vehicle and a target point (drawn as a marker)."""

    _target: np.ndarray = np.array([0.0, 0.0, ALTITUDE])

    def _after_build(self) -> None:
        m = self.model
        self._marker = m.name2id(_MARKER_GEOM, "geom")
        m.geom_size[self._marker, :2] = (_MARKER_RADIUS, 0.01)
        m.geom_quat[self._marker] = (1.0, 0.0, 0.0, 0.0)
        m.geom_rgba[self._marker] = _MARKER_RGBA
        self._target = np.array(self._target, dtype=float)
        self.set_target(self._target)

    def __getstate__(self) -> dict:
        """As FlightPhysics's, with the target."""
        return {**super().__getstate__(), "target": self._target}

    def __setstate__(self, state: dict) -> None:
        super().__setstate__(state)
        self.set_target(state["target"])

    def copy(self, share_model: bool = False) -> Physics:
        """An independent copy (see FlightPhysics.copy) with the same target."""
        other = super().copy(share_model)
        other.set_target(self.target_position())
        return other

    def set_target(self, position: np.ndarray) -> None:
        """Move the target (and its marker) to ``position`` (3,), m."""
        p = np.asarray(position, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f"target position must be 3 finite numbers (m), got {position!r}")
        self._target = p.copy()
        self.model.geom_pos[self._marker] = p

    def target_position(self) -> np.ndarray:
        """(3,) the target, world frame, m."""
        return self._target.copy()

    def target_offset(self) -> np.ndarray:
        """(3,) target minus the vehicle's position, world frame, m."""
        return self._target - self.world.positions[0]

    def distance_to_target(self) -> float:
        """Distance from the vehicle's CoM to the target, m."""
        return float(np.linalg.norm(self.target_offset()))

    def speed(self) -> float:
        """The vehicle's speed, m/s."""
        return float(np.linalg.norm(self.world.velocities[0]))

    def tilt_cosine(self) -> float:
        """Cosine of the vehicle's tilt from upright."""
        return float(self.world.rotations[0, 2, 2])


def make_physics(region: np.ndarray) -> Physics:
    """One eVTOL at (0, 0, ALTITUDE) at rest; the scene (and the side/top cameras) frames +-``region`` around it."""
    centre = np.array([0.0, 0.0, ALTITUDE])
    spec = WorldSpec(positions=centre[None], timestep=PHYSICS_TIMESTEP,
                     tube_points=np.stack([centre - region, centre + region]), tube_radius=_MARKER_RADIUS)
    return Physics.from_world(build(spec), target=centre)


def _rotation(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """Body-to-world rotation Rz(yaw) Ry(pitch) Rx(roll)."""
    cy, sy, cp, sp, cr, sr = (math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch), math.cos(roll),
                              math.sin(roll))
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


class _EvtolTask(FlightTask):
    """Shared parts of the evtol tasks; ``action`` is "thrust" (16 rotor commands) or "accel" (3 axes)."""

    def __init__(self, action: str = "thrust", random: object = None) -> None:
        if action not in ACTIONS:
            raise ValueError(f"action must be one of {', '.join(repr(a) for a in ACTIONS)}, got {action!r}")
        self.action = action
        self._controller: ThrustController | None = None
        self._accel = np.zeros((1, 3))
        self._yaw = np.zeros(1)
        super().__init__(random=random)

    # ---- the episode ---------------------------------------------------------------------------------------
    @abc.abstractmethod
    def _sample(self, physics: Physics) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(target, position, velocity (3,) each, rotation (3,3), body rates (3,)) of a new episode."""

    def initialize_episode(self, physics: Physics) -> None:
        """Target and initial state from ``self.random``; the controller is reset (accel tasks)."""
        target, pos, vel, rot, omega = self._sample(physics)
        physics.set_target(target)
        physics.world.set_vehicle_states(pos[None], vel[None], rot[None], omega[None])
        self._accel[:] = 0.0
        if self.action == "accel":
            if self._controller is None:
                self._controller = ThrustController(physics.world.vehicle, 1, dt=physics.timestep())
            self._controller.reset()
            physics.set_substep(self._substep)
        else:
            physics.set_substep(None)
        super().initialize_episode(physics)

    def action_spec(self, physics: Physics):
        """16 rotor commands (thrust) or 3 acceleration axes (accel), all in [-1, 1]."""
        if self.action == "thrust":
            return bounded_action_spec(physics.world.rotor_count, "\t".join(physics.world.vehicle.actuators))
        return bounded_action_spec(3, "accel_x\taccel_y\taccel_z")

    def before_step(self, action: np.ndarray, physics: Physics) -> None:
        """Rotor commands straight to the motors, or the desired acceleration for the controller."""
        if self.action == "thrust":
            a = check_action(action, physics.world.rotor_count, "normalised rotor thrusts")
            physics.world.set_rotor_thrusts(physics.thrusts_from_action(a)[None])
        else:
            a = check_action(action, 3, "desired acceleration / A_MAX, world x, y, z")
            self._accel[0] = np.clip(a, -1.0, 1.0) * A_MAX

    def _substep(self, physics: Physics) -> None:
        world = physics.world
        views = world.views
        thrusts = self._controller(self._accel, self._yaw, views.rotations, views.angular_velocities,
                                   velocities=views.velocities)
        world.set_rotor_thrusts(thrusts)

    # ---- observation, reward, termination ------------------------------------------------------------------
    def get_observation(self, physics: Physics) -> OrderedDict:
        """Target offset, velocity, orientation, body rates and motor thrusts (layout and scales: docs/rl.md)."""
        world = physics.world
        obs = OrderedDict()
        obs["target_offset"] = physics.target_offset() / POSITION_SCALE
        obs["velocity"] = world.velocities[0] / VELOCITY_SCALE
        obs["orientation"] = world.rotations[0].reshape(9)
        obs["angular_velocity"] = world.angular_velocities[0]
        obs["rotor_thrusts"] = physics.normalised_rotor_thrusts()[0]
        return obs

    def _upright(self, physics: Physics) -> float:
        return rewards.tolerance(physics.tilt_cosine(), bounds=(_UPRIGHT_COS, 1.0), margin=1.0 + _UPRIGHT_COS,
                                 sigmoid="linear", value_at_margin=0.0)

    def get_termination(self, physics: Physics) -> float | None:
        """0.0 on a contact, a non-finite state or a fly-away (> 150 m from the target); else None."""
        if physics.world.events:
            return 0.0
        d = physics.distance_to_target()
        if not math.isfinite(d) or d > FLYAWAY or not np.all(np.isfinite(physics.world.velocities)):
            return 0.0
        return None


class Hover(_EvtolTask):
    """Hold position at the target (start state and reward: docs/rl.md)."""

    def _sample(self, physics: Physics):
        rnd = self.random
        target = np.array([0.0, 0.0, ALTITUDE])
        pos = target + rnd.uniform(-5.0, 5.0, 3)
        vel = rnd.uniform(-1.0, 1.0, 3)
        rot = _rotation(rnd.uniform(-math.pi / 6, math.pi / 6), *rnd.uniform(-math.radians(5.0),
                                                                             math.radians(5.0), 2))
        omega = rnd.uniform(-0.1, 0.1, 3)
        return target, pos, vel, rot, omega

    def get_reward(self, physics: Physics) -> float:
        """near * (1 + upright) / 2 * (1 + still) / 2, in [0, 1]."""
        near = rewards.tolerance(physics.distance_to_target(), bounds=(0.0, 1.0), margin=10.0,
                                 sigmoid="long_tail", value_at_margin=0.1)
        still = rewards.tolerance(physics.speed(), bounds=(0.0, 0.5), margin=5.0, sigmoid="long_tail",
                                  value_at_margin=0.1)
        return float(near * (1.0 + self._upright(physics)) / 2.0 * (1.0 + still) / 2.0)


class Waypoint(_EvtolTask):
    """Fly to a waypoint and hold there (start state and reward: docs/rl.md)."""

    def _sample(self, physics: Physics):
        rnd = self.random
        start = np.array([0.0, 0.0, ALTITUDE])
        bearing = rnd.uniform(-math.pi, math.pi)
        dist = rnd.uniform(15.0, 40.0)
        target = start + np.array([dist * math.cos(bearing), dist * math.sin(bearing), rnd.uniform(-15.0, 15.0)])
        pos = start + rnd.uniform(-1.0, 1.0, 3)
        rot = _rotation(rnd.uniform(-math.pi / 6, math.pi / 6), 0.0, 0.0)
        return target, pos, np.zeros(3), rot, np.zeros(3)

    def get_reward(self, physics: Physics) -> float:
        """near * (1 + upright) / 2 * (1 + calm) / 2, in [0, 1]."""
        near = rewards.tolerance(physics.distance_to_target(), bounds=(0.0, 2.0), margin=40.0,
                                 sigmoid="long_tail", value_at_margin=0.1)
        calm = rewards.tolerance(physics.speed(), bounds=(0.0, 12.0), margin=12.0, sigmoid="linear",
                                 value_at_margin=0.0)
        return float(near * (1.0 + self._upright(physics)) / 2.0 * (1.0 + calm) / 2.0)


# ---------------------------------------------------------------------------------------------------- tasks
@SUITE.add("benchmarking", "hard")
def hover(time_limit: float = _HOVER_TIME, random: object = None, environment_kwargs: dict | None = None):
    """Hover at the target with direct rotor-thrust commands."""
    return make_environment(make_physics(_HOVER_REGION), Hover("thrust", random=random), time_limit,
                            CONTROL_TIMESTEP, environment_kwargs)


@SUITE.add("benchmarking", "hard")
def waypoint(time_limit: float = _WAYPOINT_TIME, random: object = None, environment_kwargs: dict | None = None):
    """Fly to a waypoint with direct rotor-thrust commands."""
    return make_environment(make_physics(_WAYPOINT_REGION), Waypoint("thrust", random=random), time_limit,
                            CONTROL_TIMESTEP, environment_kwargs)


@SUITE.add("benchmarking", "easy")
def hover_accel(time_limit: float = _HOVER_TIME, random: object = None, environment_kwargs: dict | None = None):
    """Hover at the target with desired accelerations through the thrust controller."""
    return make_environment(make_physics(_HOVER_REGION), Hover("accel", random=random), time_limit,
                            CONTROL_TIMESTEP, environment_kwargs)


@SUITE.add("benchmarking", "easy")
def waypoint_accel(time_limit: float = _WAYPOINT_TIME, random: object = None,
                   environment_kwargs: dict | None = None):
    """Fly to a waypoint with desired accelerations through the thrust controller."""
    return make_environment(make_physics(_WAYPOINT_REGION), Waypoint("accel", random=random), time_limit,
                            CONTROL_TIMESTEP, environment_kwargs)
