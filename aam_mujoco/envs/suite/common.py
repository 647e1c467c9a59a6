"""Shared pieces of the dm_control domains: a `Physics` that wraps an `aam_mujoco.physics.world.World`, a base `Task`,
and the environment factory.

`FlightPhysics` shares the World's ``MjModel``/``MjData`` (no copy), so dm_control's named indexing, rendering
(``physics.render(height, width, camera_id=...)``, off-screen through MUJOCO_GL, which ``aam_mujoco`` sets to EGL
on import) and ``get_state``/``set_state`` see the same simulation as the World. Stepping goes through the World,
one physics step at a time: obstacle motion and presence, wind drag and contact events stay as `World.step`
defines them, and a task may install a *sub-step hook* (``set_substep``) that runs before every physics step,
e.g. the thrust controller that turns a desired acceleration into rotor thrusts at the physics rate.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from dm_control import mujoco
from dm_control.mujoco import wrapper
from dm_control.rl import control
from dm_control.suite import base
from dm_env import specs

from aam_mujoco.physics.world import World, vehicle_prefix

__all__ = ["FlightPhysics", "FlightTask", "make_environment", "bounded_action_spec",
           "check_action", "REWARD_HIGHLIGHT"]

REWARD_HIGHLIGHT = np.array([0.15, 0.85, 0.25, 1.0])
"""Colour the eVTOLs' accent material takes at reward 1 when the task's ``visualize_reward`` is on."""

SubstepHook = Callable[["FlightPhysics"], None]


class FlightPhysics(mujoco.Physics):
    """dm_control Physics over an aam_mujoco World; build it with `from_world` (see the module docstring)."""

    _world: World | None = None
    _substep: SubstepHook | None = None
    _extras: Mapping[str, Any] = {}

    @classmethod
    def from_world(cls, world: World, **extras: Any) -> FlightPhysics:
        """Wrap ``world`` (shares its model and data). ``extras`` become attributes (``_<name>``) and are
        passed on by `copy`; domain subclasses use them for their geometry (corridor, target, ...)."""
        if not isinstance(world, World):
            raise ValueError(f"world must be an aam_mujoco.physics.world.World, got {type(world).__name__}")
        physics = cls(wrapper.MjData(world.data))
        physics._world = world
        physics._substep = None
        physics._extras = dict(extras)
        for name, value in extras.items():
            setattr(physics, f"_{name}", value)
        wanted = {f"{vehicle_prefix(i)}accent" for i in range(world.count)}
        accent = [k for k in range(world.model.nmat) if world.model.material(k).name in wanted]
        physics._accent_ids = np.array(accent, dtype=int)
        physics._accent_default = world.model.mat_rgba[physics._accent_ids].copy()
        physics._after_build()
        return physics

    def __getstate__(self) -> dict[str, Any]:
        """Pickling and deepcopy: the World (rebuilt from its spec with its state), the extras and the sub-step
        hook (dm_control's own Physics pickles its MjData alone, which would lose the World)."""
        return {"world": self._world, "extras": self._extras, "substep": self._substep}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(type(self).from_world(state["world"], **state["extras"]).__dict__)
        self._substep = state["substep"]

    def _after_build(self) -> None:
        """Hook for subclasses: adjust the fresh model (runs in from_world and in copy)."""

    # ---------------------------------------------------------------------------------------------- stepping
    @property
    def world(self) -> World:
        """The wrapped aam_mujoco World."""
        if self._world is None:
            raise RuntimeError("FlightPhysics was not built with FlightPhysics.from_world")
        return self._world

    @property
    def count(self) -> int:
        """Number of eVTOLs M."""
        return self.world.count

    def set_substep(self, hook: SubstepHook | None) -> None:
        """Install ``hook(physics)``, called before every physics step (None: none)."""
        if hook is not None and not callable(hook):
            raise ValueError(f"hook must be callable or None, got {type(hook).__name__}")
        self._substep = hook

    def step(self, nstep: int = 1) -> None:
        """Advance ``nstep`` physics steps through `World.step`, running the sub-step hook before each."""
        world, hook = self.world, self._substep
        with self.check_invalid_state():
            for _ in range(int(nstep)):
                if hook is not None:
                    hook(self)
                world.step()

    def reset(self, keyframe_id: int | None = None) -> None:
        """Back to the World's initial state (time 0, motors at hover thrust, contact events cleared)."""
        if keyframe_id is not None:
            raise ValueError(f"keyframe_id: the aam_mujoco world has no keyframes; allowed: None, got {keyframe_id!r}")
        self.world.reset()

    def copy(self, share_model: bool = False) -> FlightPhysics:
        """An independent copy: a new World built from the same spec, with this state, wind and events.

        ``share_model`` is accepted for dm_control compatibility; the copy always owns its model (the World
        edits obstacle visibility in its model as time passes). The sub-step hook is not copied."""
        world = self.world.copy(with_state=True)
        world.events.extend(self.world.events)
        return type(self).from_world(world, **self._extras)

    # ---------------------------------------------------------------------------------------------- state
    def _physics_state_items(self) -> list[np.ndarray]:
        """dm_control's state (qpos, qvel, act) plus ``userdata``: the wrench model's rotor lag state and commands."""
        return [*super()._physics_state_items(), self.data.userdata]

    def positions(self) -> np.ndarray:
        """(M,3) eVTOL positions (CoM), world frame, m."""
        return self.world.positions

    def velocities(self) -> np.ndarray:
        """(M,3) eVTOL velocities, world frame, m/s."""
        return self.world.velocities

    def rotations(self) -> np.ndarray:
        """(M,3,3) body-to-world rotation matrices."""
        return self.world.rotations

    def quaternions(self) -> np.ndarray:
        """(M,4) attitude quaternions (w, x, y, z)."""
        return self.world.quaternions

    def body_z_axes(self) -> np.ndarray:
        """(M,3) each eVTOL's body z axis (thrust direction) in the world frame."""
        return self.world.rotations[:, :, 2].copy()

    def tilt_cosines(self) -> np.ndarray:
        """(M,) cosine of each eVTOL's tilt from upright (1 level, -1 upside down)."""
        return self.world.rotations[:, 2, 2].copy()

    def angular_velocities(self) -> np.ndarray:
        """(M,3) angular velocities, body frame, rad/s."""
        return self.world.angular_velocities

    def rotor_thrusts(self) -> np.ndarray:
        """(M,R) thrust each rotor produces now (the motors' filter state), N."""
        return self.world.rotor_thrusts

    def normalised_rotor_thrusts(self) -> np.ndarray:
        """(M,R) rotor thrusts mapped from [thrust_min, thrust_max] to [-1, 1]."""
        v = self.world.vehicle
        return 2.0 * (self.world.rotor_thrusts - v.thrust_min) / (v.thrust_max - v.thrust_min) - 1.0

    def thrusts_from_action(self, action: np.ndarray) -> np.ndarray:
        """Rotor thrusts (M,R) in N for normalised commands in [-1, 1] (clipped), linear onto the rotor range."""
        v = self.world.vehicle
        a = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
        return v.thrust_min + 0.5 * (a + 1.0) * (v.thrust_max - v.thrust_min)

    def obstacle_positions(self) -> np.ndarray:
        """(O,3) obstacle centres now, m."""
        return self.world.obstacle_positions

    def obstacle_radii(self) -> np.ndarray:
        """(O,) obstacle radii, m."""
        return self.world.obstacle_radii

    def obstacle_active(self) -> np.ndarray:
        """(O,) whether each obstacle is present (drawn, collidable) now."""
        return self.world.obstacle_active

    def contact_events(self) -> list:
        """The World's contact events since the episode began (``ContactEvent(time, vehicle, other)``)."""
        return list(self.world.events)

    def set_reward_colour(self, reward: float) -> None:
        """Blend the eVTOLs' accent colour from its default to REWARD_HIGHLIGHT by reward**4 (dm_control's rule)."""
        blend = float(np.clip(reward, 0.0, 1.0)) ** 4
        self.model.mat_rgba[self._accent_ids] = blend * REWARD_HIGHLIGHT + (1.0 - blend) * self._accent_default


class FlightTask(base.Task):
    """Base task: reward visualisation on the eVTOLs' accent material.

    Observation specs are inferred by ``control.Environment`` from ``get_observation`` (so that
    ``flat_observation=True`` works); every task's ``get_observation`` works on any state, before the first reset
    too."""

    def after_step(self, physics: FlightPhysics) -> None:
        """Colours the eVTOLs by the reward when ``visualize_reward`` is on."""
        if self.visualize_reward:
            physics.set_reward_colour(float(self.get_reward(physics)))


def bounded_action_spec(size: int, name: str) -> specs.BoundedArray:
    """A float64 action spec of ``size`` values in [-1, 1]."""
    return specs.BoundedArray(shape=(int(size),), dtype=np.float64, minimum=-1.0, maximum=1.0, name=name)


def check_action(action: object, size: int, what: str) -> np.ndarray:
    """The action as a float array of ``size`` values; ValueError naming the expected layout otherwise."""
    a = np.asarray(getattr(action, "continuous_actions", action), dtype=float)
    if a.size != size:
        raise ValueError(f"action must hold {size} values ({what}) in [-1, 1], got shape {a.shape}")
    a = a.reshape(size)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"action must be finite ({what}), got {a.tolist()}")
    return a


def make_environment(physics: FlightPhysics, task: FlightTask, time_limit: float, control_timestep: float,
                     environment_kwargs: Mapping[str, Any] | None) -> control.Environment:
    """`control.Environment` with the task's defaults; ``environment_kwargs`` override them (``time_limit``,
    ``control_timestep`` or ``n_sub_steps``, ``flat_observation``, ...)."""
    kwargs: dict[str, Any] = {"time_limit": time_limit, "control_timestep": control_timestep}
    extra = dict(environment_kwargs or {})
    if "n_sub_steps" in extra:
        kwargs.pop("control_timestep")
    kwargs.update(extra)
    return control.Environment(physics, task, **kwargs)
