"""Who the station serves when the eVTOLs outnumber its streams: proportional fair (the cellular rule: the largest
ratio of achievable to average served rate, eVTOLs that waited ``max_wait_slots`` first) or round robin, over a
window of past slots. The achievable rate and the tie rules: docs/sim.md, "Scheduling"."""

from __future__ import annotations

import numpy as np

from aam_mujoco.comm.channel import SimChannel
from aam_mujoco.comm.rates import LN2

__all__ = ["Scheduler", "achievable_rates", "pf_order"]


def achievable_rates(channel: SimChannel, theta: np.ndarray, hh: np.ndarray) -> np.ndarray:
    """Single-stream rates (C,) of C eVTOLs (hh = conj(h) (C, K)) at phases theta (L, K): log2(1 + (P_ATC/M) ḡ/σ²),
    with ḡ the mean over the M antennas of |h^H G w^1_a|² (no interference: the scheduler's estimate)."""
    cfg = channel.config
    a_last = channel._forward(np.exp(1j * np.asarray(theta, dtype=float))[None])[-1]      # (1, M, K)
    g = channel._gains_from(np.asarray(hh)[None], a_last)[0]                               # (C, M)
    mean_g2 = (g.real**2 + g.imag**2).mean(axis=1)
    return np.log1p(cfg.p_total / channel.M * mean_g2 / cfg.noise) / LN2


def pf_order(achievable: np.ndarray, average: np.ndarray) -> np.ndarray:
    """eVTOL indices by proportional-fair priority: first those with no served rate in the window (average 0), by
    achievable rate; then by achievable / average; ties to the lower index."""
    starved = ~(average > 0.0)
    metric = np.where(starved, achievable, achievable / np.where(starved, 1.0, average))
    return np.lexsort((np.arange(achievable.size), -metric, ~starved))


class Scheduler:
    """The served set of each slot for ``count`` eVTOLs on ``streams`` streams (``streams < count``), by the
    configuration's ``scheduler`` and ``pf_window_slots``; ``record`` feeds each slot's served rates back."""

    def __init__(self, rule: str, count: int, streams: int, window: int, max_wait: int = 0) -> None:
        self.rule, self.count, self.streams, self.window = rule, int(count), int(streams), int(window)
        self.max_wait = min(int(max_wait), self.window)          # the wait is read from the window
        self.history = np.zeros((0, self.count))          # the last `window` slots' served rates
        self.slot = 0

    def average(self) -> np.ndarray:
        """Mean served rate per eVTOL over the window so far (0 before the first slot), bit/s/Hz."""
        return self.history.mean(axis=0) if self.history.shape[0] else np.zeros(self.count)

    def waited(self) -> np.ndarray:
        """Slots since each eVTOL was last served (its trailing unserved slots in the window; the window's length
        when it was not served in it), (count,)."""
        served = self.history > 0.0
        n = served.shape[0]
        if n == 0:
            return np.zeros(self.count, dtype=int)
        since = np.argmax(served[::-1], axis=0)                 # trailing unserved slots (0 if served last)
        return np.where(served.any(axis=0), since, n)

    def choose(self, achievable: np.ndarray | None) -> np.ndarray:
        """The served eVTOLs' indices, ascending (``streams`` of them); ``achievable`` (count,) for proportional
        fair (unused by round robin): those that waited ``max_wait`` slots first, longest wait first, then by
        :func:`pf_order`."""
        if self.rule == "round_robin":
            served = (self.slot * self.streams + np.arange(self.streams)) % self.count
            return np.sort(served)
        order = pf_order(np.asarray(achievable, dtype=float), self.average())
        if self.max_wait:
            wait = self.waited()[order]
            late = wait >= self.max_wait
            order = order[np.lexsort((np.arange(order.size), np.where(late, -wait, 0), ~late))]
        return np.sort(order[:self.streams])

    def record(self, rates: np.ndarray) -> None:
        """Append a slot's rates (count,) (0 for the unserved) to the window and move to the next slot."""
        self.history = np.concatenate([self.history, np.asarray(rates, dtype=float)[None]])[-self.window:]
        self.slot += 1
