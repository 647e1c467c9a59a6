"""Several ATCo stations: each slot associates every eVTOL with the station of the strongest channel (with a
hysteresis margin), and each station optimises and schedules only its own eVTOLs with its own SIM and power
budget, on its own orthogonal channel (no inter-station interference). docs/sim.md, "Several stations"."""

from __future__ import annotations

import numpy as np

from aam_mujoco.comm.config import SimConfig
from aam_mujoco.comm.schedule import Scheduler
from aam_mujoco.comm.station import Station

__all__ = ["StationNetwork", "associate", "link_gains", "make_station"]


def link_gains(points: np.ndarray, positions: np.ndarray, config: SimConfig) -> np.ndarray:
    """Channel power gains ρ0 / d^α (S, M) from each station (S, 3) to each eVTOL (M, 3) (the links' path loss,
    ``SimChannel._links``' amplitude squared; every station has the same SIM, so the gain of the cascade is common)."""
    d = np.sqrt(((np.asarray(positions, dtype=float)[None] - np.asarray(points, dtype=float)[:, None]) ** 2
                 ).sum(axis=-1))
    return config.rho0 / d ** config.path_loss_exp


def associate(gains: np.ndarray, previous: np.ndarray | None, margin: float) -> np.ndarray:
    """The serving station (M,) of each eVTOL from the gains (S, M): the strongest (ties to the lower index); an
    eVTOL already served by ``previous`` (M,) stays unless the strongest is more than ``margin`` (linear) times
    stronger than its station's channel."""
    g = np.asarray(gains, dtype=float)
    best = np.argmax(g, axis=0)
    if previous is None:
        return best
    prev = np.asarray(previous, dtype=int)
    cols = np.arange(g.shape[1])
    stay = g[best, cols] <= margin * g[prev, cols]
    return np.where(stay, prev, best)


def _remap(scheduler: Scheduler, old: np.ndarray, new: np.ndarray) -> Scheduler:
    """The scheduler of a station whose eVTOLs changed from ``old`` to ``new`` (global indices): each staying
    eVTOL keeps its served-rate history, an arriving one starts with none."""
    out = Scheduler(scheduler.rule, new.size, scheduler.streams, scheduler.window, scheduler.max_wait)
    hist = np.zeros((scheduler.history.shape[0], new.size))
    where = {int(e): i for i, e in enumerate(old)}
    for j, e in enumerate(new):
        if int(e) in where and where[int(e)] < scheduler.history.shape[1]:
            hist[:, j] = scheduler.history[:, where[int(e)]]
    out.history, out.slot = hist, scheduler.slot
    return out


class StationNetwork:
    """S >= 2 stations serving one platoon, slot by slot, with ``Station``'s interface: ``serve(positions)`` ->
    (rates (M,), power (M,), theta (S, L, K)); ``served`` (M,) the last slot's served mask, ``serving`` (M,) the
    last slot's station per eVTOL. A station serving k eVTOLs uses min(antennas, k) streams; its phases warm-start
    from its last slot whatever its eVTOLs (its powers only when they are the same)."""

    def __init__(self, config: SimConfig, seed: int) -> None:
        self.config = config
        self.points = np.asarray(config.station_points, dtype=float)
        s = self.points.shape[0]
        self.seeds = [int(seed)] + [int(np.random.default_rng([int(seed), i]).integers(2**31)) for i in range(1, s)]
        self.stations: list[Station | None] = [None] * s
        self.members: list[np.ndarray | None] = [None] * s
        self.theta = np.zeros((s, config.layers, config.atoms_per_layer))
        self.serving: np.ndarray | None = None
        self.served: np.ndarray | None = None

    def _station(self, s: int, members: np.ndarray) -> Station:
        """Station s ready to serve ``members`` (global indices, ascending)."""
        st, old = self.stations[s], self.members[s]
        streams = min(self.config.antennas, members.size)
        if st is None or st.channel.M != streams:
            new = Station(self.config.at_station(s, streams), self.seeds[s])
            if st is not None:
                new.theta, new.rng, new.scheduler = st.theta, st.rng, st.scheduler
            st = new
        if old is not None and not np.array_equal(old, members):
            st.served = None                                    # a new set of eVTOLs: the equal split
            if st.scheduler is not None:
                st.scheduler = _remap(st.scheduler, old, members)
        self.stations[s], self.members[s] = st, members
        return st

    def serve(self, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Associates, then optimises each station's SIM for its eVTOLs at `positions` (count, 3); returns (rates
        (count,), power (count,), theta (S, L, K)), rate and power 0 for the eVTOLs not served."""
        q = np.asarray(positions, dtype=float)
        self.serving = associate(link_gains(self.points, q, self.config), self.serving, self.config.handover_margin)
        rates, power = np.zeros(q.shape[0]), np.zeros(q.shape[0])
        served = np.zeros(q.shape[0], dtype=bool)
        for s in range(self.points.shape[0]):
            members = np.flatnonzero(self.serving == s)
            if members.size == 0:
                continue
            st = self._station(s, members)
            rates[members], power[members], self.theta[s] = st.serve(q[members])
            served[members] = st.served
        self.served = served
        return rates, power, self.theta


def make_station(config: SimConfig, seed: int) -> Station | StationNetwork:
    """The ATCo side of a scenario: one ``Station`` (exactly as before) or a ``StationNetwork`` of several."""
    return StationNetwork(config, seed) if len(config.station_points) > 1 else Station(config, seed)
