"""Pickling a World (pickle, cloudpickle, copy.deepcopy): the spec, a copy of MjData and the state kept outside it.

MjSpec does not pickle and numpy views do not survive pickling, so a copy is rebuilt from its `WorldSpec` (the same
model, the same views into its MjData), then MjData is copied in and the stepped attributes restored in place: the
copy steps on bit for bit (tests/envs/test_copy.py).
"""

from __future__ import annotations

import copy
from typing import Any

import mujoco
import numpy as np

__all__ = ["STEPPED", "restore_world", "world_state"]

STEPPED = ("events", "_touching", "_wind", "_obs_active", "_next_appear", "_t_last")
"""The World's attributes outside MjData that stepping changes."""

World = Any   # aam_mujoco.physics.world.World (not imported: the world imports this module)


def world_state(world: World) -> dict[str, Any]:
    """What a pickled World carries: its spec, a copy of MjData, the STEPPED attributes, the contact gate, the
    air, the turbulence (its filters and generator) and the energy meter's state."""
    state = {k: world.__dict__[k] for k in STEPPED}
    gate = world._gate
    state.update(spec=world.spec, data=copy.copy(world.data),
                 gate=(gate.until, gate.clear, int(world.model.opt.disableflags)), air=world._air,
                 turbulence=world.turbulence, energy=None if world.energy is None else world.energy.snapshot())
    return state


def restore_world(world: World, state: dict[str, Any]) -> None:
    """`world` (unpickled, empty) rebuilt from `state` (`world_state`)."""
    world.__dict__.update(type(world)(state["spec"]).__dict__)
    mujoco.mj_copyData(world.data, world.model, state["data"])
    for k in STEPPED:
        value, current = copy.deepcopy(state[k]), getattr(world, k)
        if isinstance(current, np.ndarray) and current.shape == np.shape(value):
            current[...] = value           # in place: other attributes may be views of it (the air, drag)
        else:
            setattr(world, k, value)
    world.set_turbulence(state["turbulence"])              # the state is the copy's own (pickle, deepcopy)
    world._air[...] = state["air"]
    if world.energy is not None:
        world.energy.restore(state["energy"])               # in place: the rotor kernel holds its arrays
    if world._obs_geoms.size:
        world._set_active(world._obs_active)
    world._gate.until, world._gate.clear, flags = state["gate"]
    world.model.opt.disableflags = flags
