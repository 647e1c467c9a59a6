"""The eVTOL twin: the scenario's platoon flown without the disturbances a twin cannot know, plus what was reported."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from aam_mujoco.flight.step import Flight
from aam_mujoco.physics.world import ObstacleSpec, VehicleState, build
from aam_mujoco.scenario import Scenario

__all__ = ["TwinFlight", "TwinState"]


@dataclass(frozen=True, eq=False)
class TwinState:
    """The twin's integration state at a slot boundary: the slot index, the vehicles' state (time included) and the
    velocities of the last guidance update (the safety filter's measured acceleration starts from them)."""

    slot: int
    vehicles: VehicleState
    last_velocities: np.ndarray | None = None

    @property
    def time(self) -> float:
        """Simulated time, s."""
        return self.vehicles.time

    def at(self, slot: int, time: float) -> TwinState:
        """The same vehicle state, labelled `slot` at `time`."""
        return TwinState(slot, dataclasses.replace(self.vehicles, time=time), self.last_velocities)


class TwinFlight(Flight):
    """The eVTOL twin: ``Flight(scenario, disturbances=False)`` without the energy accounting (a prediction draws
    no battery) plus the obstacles the eVTOLs have reported."""

    def __init__(self, scenario: Scenario, *, seed: int | None = None) -> None:
        unmetered = dataclasses.replace(scenario, energy=dataclasses.replace(scenario.energy, enabled=False))
        super().__init__(unmetered, seed=seed, disturbances=False, visual=False)  # never rendered
        self.charted: tuple[ObstacleSpec, ...] = self.spec.obstacles
        self.reported: dict[str, ObstacleSpec] = {}
        self.rebuilds = 0

    def know(self, reported: dict[str, ObstacleSpec]) -> bool:
        """Adds/updates reported obstacles (by name); rebuilds the world when the chart changed. True if rebuilt."""
        merged = {**self.reported, **reported}
        if merged == self.reported:
            return False
        self.reported = merged
        self.spec = dataclasses.replace(self.spec, obstacles=self.charted + tuple(merged.values()))
        self.world = build(self.spec)
        self.rebuilds += 1
        return True

    def capture(self) -> TwinState:
        """The current state."""
        last = None if self._v_last is None else self._v_last.copy()
        return TwinState(int(self.slot), self.world.vehicle_state(), last)

    def restore(self, state: TwinState) -> None:
        """Puts the twin in `state` (valid across a rebuild: obstacles are mocap bodies, the dofs are the vehicles');
        the contact events start afresh and the controller is reset."""
        self.world.restore_vehicle_state(state.vehicles)
        self.world.events.clear()
        self.controller.reset()
        self._v_last = None if state.last_velocities is None else np.array(state.last_velocities, dtype=float)
        self.slot = state.slot
