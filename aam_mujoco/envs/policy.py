"""A trained DQN checkpoint as a gain policy of the scenario runner (greedy, the same observation as the env)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..flight import Flight
from ..scenario import Scenario
from .corridor_env import ACTION_DELTAS, GAIN_MAX, GAIN_MIN, CorridorFieldsEnv, observe


def expected_layout(scenario: Scenario) -> dict:
    """The observation/action layout of the environment for `scenario` (what a checkpoint must match)."""
    return CorridorFieldsEnv.layout_for(scenario.platoon.count)


class CheckpointGainPolicy:
    """runner.Policy from a DQN checkpoint: each slot, the greedy action of every eVTOL adjusts its gains."""

    def __init__(self, path: str | Path, scenario: Scenario) -> None:
        from ..learn import GainPolicy

        self.path = Path(path)
        if not self.path.exists():
            raise FileNotFoundError(f"policy checkpoint {self.path} does not exist")
        self.policy = GainPolicy.from_checkpoint(self.path, expected_layout(scenario))

    def __call__(self, flight: Flight, gains: np.ndarray, slot: int) -> np.ndarray:
        actions = np.asarray(self.policy(observe(flight, gains, slot)), dtype=np.int64)
        return np.clip(gains + ACTION_DELTAS[actions], GAIN_MIN, GAIN_MAX)


def checkpoint_policy(path: str | Path, scenario: Scenario) -> CheckpointGainPolicy:
    """Loads a checkpoint (refused with the differing fields if its layout is not this scenario's)."""
    return CheckpointGainPolicy(path, scenario)
