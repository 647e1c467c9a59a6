"""A transparent rule-based gain policy on observations, a stand-in for a trained DQN."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from aam_mujoco.flight.retune import GAIN_STEP, encode_actions
from aam_mujoco.scenario import Scenario

__all__ = ["LaneRecoveryRule"]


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
        deltas = np.zeros((obs.shape[0], 3))                      # hold k_sep and k_com
        deltas[error > self.engage_m, 0] = GAIN_STEP
        deltas[(error < self.release_m) & (k_tar > self.base + 1e-9), 0] = -GAIN_STEP
        return encode_actions(deltas)

