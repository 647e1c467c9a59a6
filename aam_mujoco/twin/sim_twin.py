"""The SIM twin's scheduling and, with several stations, its multi-station plan: the association along the
predicted trajectory, each station's P, Ψ for its own eVTOLs, and the links' rates at the flown positions
(docs/twin.md, "Several stations")."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aam_mujoco.comm import SimChannel, SimConfig, associate, optimize_joint
from aam_mujoco.comm.network import link_gains
from aam_mujoco.comm.schedule import Scheduler, achievable_rates

__all__ = ["SimPlan", "StationsTwin", "lost_at_handover", "schedule_slots"]


@dataclass(frozen=True, eq=False)
class SimPlan:
    """The SIM twin's P, Ψ for n slots of M eVTOLs: p (n, M) W and rates (n, M) bit/s/Hz (0 for the unserved),
    theta (n, L, K) rad ((n, S, L, K) with S stations), served (n, M) bool, streams (n, A) the powers of the A
    antennas' streams (the warm start), serving (n, M) each eVTOL's station (None: one station)."""

    p: np.ndarray
    theta: np.ndarray
    rates: np.ndarray
    served: np.ndarray
    streams: np.ndarray
    serving: np.ndarray | None = None


def schedule_slots(channel: SimChannel, positions: np.ndarray, theta0: np.ndarray | None,
                   history: np.ndarray | None) -> np.ndarray:
    """(n, C) served masks of slots at `positions` (n, C, 3) by the station's rule, its window seeded with
    `history` (earlier slots' served rates, (h, C)); the served-rate estimate is the achievable rate."""
    cfg, ch = channel.config, channel
    n, m = positions.shape[:2]
    sch = Scheduler(cfg.scheduler, m, ch.M, cfg.pf_window_slots, cfg.max_wait_slots)
    if history is not None and len(history):
        sch.history = np.asarray(history, dtype=float)[-cfg.pf_window_slots:]
    served = np.zeros((n, m), dtype=bool)
    hh = np.conj(ch._links(positions, ch.atom_positions[-1], 0, -1.0))
    for j in range(n):
        theta = np.zeros((ch.L, ch.K)) if theta0 is None else theta0[min(j, len(theta0) - 1)]
        ach = achievable_rates(ch, theta, hh[j])
        served[j, sch.choose(ach)] = True
        sch.record(np.where(served[j], ach, 0.0))
    return served


def _runs(serving: np.ndarray, s: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """(slots, members) of the contiguous runs of slots in which station s serves the same non-empty set."""
    out: list[tuple[list[int], np.ndarray]] = []
    for j, row in enumerate(serving):
        mem = np.flatnonzero(row == s)
        if mem.size and out and out[-1][0][-1] == j - 1 and np.array_equal(out[-1][1], mem):
            out[-1][0].append(j)
        elif mem.size:
            out.append(([j], mem))
    return [(np.asarray(js), mem) for js, mem in out]


def lost_at_handover(delivered: np.ndarray, planned: np.ndarray, actual: np.ndarray,
                     previous: np.ndarray | None) -> np.ndarray:
    """The eVTOLs (M,) bool whose message was lost at a handover: not delivered while their station differs from
    the plan's or from the previous slot's."""
    moved = planned != actual
    if previous is not None:
        moved = moved | (actual != previous)
    return ~np.asarray(delivered, dtype=bool) & moved


class StationsTwin:
    """The SIM twin of S >= 2 stations (``config.stations``): ``plan`` optimises each station's P, Ψ for the eVTOLs
    it serves along a predicted trajectory, one batched ``optimize_joint`` call per run of slots with the same
    eVTOLs; ``rates`` evaluates a slot's plan at flown positions."""

    def __init__(self, config: SimConfig, rng: np.random.Generator, restarts: int, tol: float,
                 objective: str) -> None:
        self.config, self.rng, self.restarts, self.tol, self.objective = config, rng, restarts, tol, objective
        self.points = np.asarray(config.station_points, dtype=float)
        self.count = self.points.shape[0]
        self._channels: dict[tuple[int, int], SimChannel] = {}

    def channel(self, s: int, streams: int) -> SimChannel:
        """Station s's channel with `streams` antennas (built once)."""
        key = (s, streams)
        if key not in self._channels:
            self._channels[key] = SimChannel(self.config.at_station(s, streams))
        return self._channels[key]

    def associate(self, positions: np.ndarray, serving0: np.ndarray | None) -> np.ndarray:
        """(n, M) the serving station of each slot at `positions` (n, M, 3), with hysteresis from `serving0`."""
        out, prev = [], serving0
        for q in np.asarray(positions, dtype=float):
            prev = associate(link_gains(self.points, q, self.config), prev, self.config.handover_margin)
            out.append(prev)
        return np.asarray(out)

    def plan(self, positions: np.ndarray, theta0: np.ndarray | None, serving0: np.ndarray | None) -> SimPlan:
        """P, Ψ of every station for the slots starting at `positions` (n, M, 3); theta0 (n, S, L, K) warm starts."""
        q = np.asarray(positions, dtype=float)
        n, m = q.shape[:2]
        cfg = self.config
        serving = self.associate(q, serving0)
        p, rates, served = np.zeros((n, m)), np.zeros((n, m)), np.zeros((n, m), dtype=bool)
        theta = np.zeros((n, self.count, cfg.layers, cfg.atoms_per_layer)) if theta0 is None else np.array(theta0)
        for s in range(self.count):
            for js, mem in _runs(serving, s):
                a = min(cfg.antennas, mem.size)
                ch = self.channel(s, a)
                qs = q[js][:, mem]
                th0 = None if theta0 is None else theta[js, s]
                local = np.ones(qs.shape[:2], dtype=bool) if mem.size <= a else schedule_slots(ch, qs, th0, None)
                common = {"objective": self.objective, "tol": self.tol, "phase_method": cfg.joint_method}
                q_s = qs[local].reshape(js.size, a, 3)
                if th0 is None:
                    sol = optimize_joint(ch, q_s, restarts=self.restarts, seed=int(self.rng.integers(2**31)),
                                         **common)
                else:
                    sol = optimize_joint(ch, q_s, theta0=th0, **common)
                rows = np.repeat(js, a)
                cols = np.broadcast_to(mem, local.shape)[local]
                p[rows, cols], rates[rows, cols] = np.asarray(sol.p).ravel(), np.asarray(sol.rates).ravel()
                served[rows, cols] = True
                theta[js, s] = np.asarray(sol.theta)
        return SimPlan(p=p, theta=theta, rates=rates, served=served, streams=p, serving=serving)

    def rates(self, theta: np.ndarray, p: np.ndarray, positions: np.ndarray, served: np.ndarray,
              planned: np.ndarray, actual: np.ndarray | None = None) -> np.ndarray:
        """Rates (M,) of one slot's plan (theta (S, L, K), p (M,), served (M,), planned (M,) stations) at
        `positions` (M, 3): each station's streams to its planned eVTOLs; 0 for the unserved and for those
        `actual`ly associated with another station than the plan's (they listen to another channel)."""
        q = np.asarray(positions, dtype=float)
        out = np.zeros(q.shape[0])
        for s in range(self.count):
            srv = np.flatnonzero((planned == s) & served)
            if srv.size:
                ch = self.channel(s, srv.size)
                out[srv] = ch.rates(theta[s][None], p[srv][None], q[srv][None])[0]
        if actual is not None:
            out[actual != planned] = 0.0
        return out
