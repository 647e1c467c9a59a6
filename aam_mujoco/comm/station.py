"""The ATCo station: serves each slot's reported positions with its SIM, warm-started from the previous slot."""

from __future__ import annotations

import numpy as np

from aam_mujoco.comm.channel import SimChannel
from aam_mujoco.comm.config import SimConfig
from aam_mujoco.comm.optimize import optimize_joint

__all__ = ["Station"]


class Station:
    """The ATCo station's SIM: optimises power and phases for reported positions, one slot at a time, for the
    configuration's objective (``SimConfig.objective``: the sum rate, or proportional fairness).

    Each slot is warm-started from the previous slot's solution (beam tracking), as a real station would do; the
    first slot uses three seeded random restarts."""

    def __init__(self, config: SimConfig, seed: int) -> None:
        self.config = config
        self.channel = SimChannel(config)
        self.rng = np.random.default_rng(seed)
        self.theta: np.ndarray | None = None  # (L, K)
        self.power: np.ndarray | None = None  # (M,)

    def serve(self, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Optimises P, Ψ for one slot at `positions` (M,3); returns (rates (M,), power (M,), theta (L, K))."""
        q = np.asarray(positions, dtype=float)[None]
        if self.theta is not None:
            kwargs = {"theta0": self.theta[None], "p0": self.power[None]}
        else:
            kwargs = {"restarts": 3, "seed": int(self.rng.integers(2**31))}
        sol = optimize_joint(self.channel, q, objective=self.config.objective, phase_method=self.config.joint_method,
                             **kwargs)
        self.theta = np.asarray(sol.theta)[0]
        self.power = np.asarray(sol.p)[0]
        return np.asarray(sol.rates)[0], self.power, self.theta
