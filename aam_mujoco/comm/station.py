"""The ATCo station: serves each slot's reported positions with its SIM, warm-started from the previous slot, and
schedules its streams when the eVTOLs outnumber them (``schedule.Scheduler``)."""

from __future__ import annotations

import numpy as np

from aam_mujoco.comm.channel import SimChannel
from aam_mujoco.comm.config import SimConfig
from aam_mujoco.comm.optimize import optimize_joint
from aam_mujoco.comm.schedule import Scheduler, achievable_rates

__all__ = ["Station"]


class Station:
    """The ATCo station's SIM: optimises power and phases for reported positions, one slot at a time, for the
    configuration's objective (``SimConfig.objective``: the sum rate, or proportional fairness) with its method
    (``SimConfig.joint_method``).

    Each slot is warm-started from the previous slot's solution (beam tracking), as a real station would do; the
    first slot uses three seeded random restarts. With more eVTOLs than antennas, each slot serves the eVTOLs the
    scheduler picks (stream m to the m-th served eVTOL, by index), warm-started from the last phases (and the last
    powers when the served set is the same, else the equal split); the others get rate 0 and no power, and are in
    nobody's interference. ``served`` is the last slot's mask."""

    def __init__(self, config: SimConfig, seed: int) -> None:
        self.config = config
        self.channel = SimChannel(config)
        self.rng = np.random.default_rng(seed)
        self.theta: np.ndarray | None = None  # (L, K)
        self.power: np.ndarray | None = None  # (M,) per stream
        self.scheduler: Scheduler | None = None
        self.served: np.ndarray | None = None  # (count,) bool

    def schedule(self, positions: np.ndarray) -> np.ndarray:
        """The indices of the eVTOLs served this slot (ascending) for positions (count, 3); all when count <= M."""
        q = np.asarray(positions, dtype=float)
        count, streams = q.shape[0], self.channel.M
        if count <= streams:
            return np.arange(count)
        cfg = self.config
        if self.scheduler is None:
            self.scheduler = Scheduler(cfg.scheduler, count, streams, cfg.pf_window_slots, cfg.max_wait_slots)
        achievable = None
        if cfg.scheduler == "proportional_fair":
            theta = np.zeros((self.channel.L, self.channel.K)) if self.theta is None else self.theta
            hh = np.conj(self.channel._links(q[None], self.channel.atom_positions[-1], 0, -1.0))[0]
            achievable = achievable_rates(self.channel, theta, hh)
        return self.scheduler.choose(achievable)

    def serve(self, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Optimises P, Ψ for one slot at `positions` (count, 3); returns (rates (count,), power (count,), theta
        (L, K)), rate and power 0 for the eVTOLs not served."""
        q_all = np.asarray(positions, dtype=float)
        served = self.schedule(q_all)
        q = q_all[served][None]
        if self.theta is not None:
            same = self.served is not None and np.array_equal(np.flatnonzero(self.served), served)
            kwargs = {"theta0": self.theta[None], "p0": self.power[None] if same else None}   # new set: equal split
        else:
            kwargs = {"restarts": 3, "seed": int(self.rng.integers(2**31))}
        sol = optimize_joint(self.channel, q, objective=self.config.objective, phase_method=self.config.joint_method,
                             **kwargs)
        self.theta = np.asarray(sol.theta)[0]
        self.power = np.asarray(sol.p)[0]
        self.served = np.zeros(q_all.shape[0], dtype=bool)
        self.served[served] = True
        if served.size == q_all.shape[0]:
            return np.asarray(sol.rates)[0], self.power, self.theta
        rates, power = np.zeros(q_all.shape[0]), np.zeros(q_all.shape[0])
        rates[served], power[served] = np.asarray(sol.rates)[0], self.power
        self.scheduler.record(rates)
        return rates, power, self.theta
