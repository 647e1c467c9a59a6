"""Flight metrics from recorded series (pure numpy): deviation, corridor violations, separation, obstacle clearance,
collisions, arrival, path length, sum rate.

An eVTOL arrives at the first sample within `arrival_radius` of its exit point, or past the exit plane inside the
tube, and never if it touched anything; corridor statistics cover the flight up to arrival, separation, clearance
and path length the whole series. A quantity with nothing to measure is None; the rate keys are present only when
rates are given, the safety filter's only when its corrections are.

The conventions of every metric in detail: docs/metrics.md.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from aam_mujoco.guidance.corridor import Corridor, CorridorPoint
from aam_mujoco.guidance.sweep import sweep_min_sq, sweep_pairs

SERIES_SWEEP_FROM = 64
"""eVTOLs from which the separations of a series come from a sort-and-sweep per sample (`guidance.sweep`; below,
the rows of every pair are cheaper)."""

__all__ = ["SERIES_SWEEP_FROM", "flight_metrics", "arrival", "longest_run", "min_separation", "min_obstacle_clearance",
           "path_length", "handover_metrics", "rate_metrics", "collision_counts", "touched", "contact_list",
           "losses_of_separation", "filter_metrics"]


def _series(positions: ArrayLike) -> np.ndarray:
    p = np.asarray(positions, dtype=float)
    if p.ndim != 3 or p.shape[2] != 3 or p.shape[0] < 1:
        raise ValueError(f"positions: expected shape (T, M, 3) with T >= 1, got {p.shape}")
    return p


def arrival(times: ArrayLike, positions: ArrayLike, corridor: Corridor, exits: ArrayLike,
            arrival_radius: float, closest: CorridorPoint | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(arrived (M,) bool, index (M,) of the arrival sample, T where not arrived); `closest`: the positions'
    ``corridor.closest`` (T M points) when the caller has it."""
    p = _series(positions)
    t_len, m, _ = p.shape
    ex = np.asarray(exits, dtype=float).reshape(m, 3)
    if not arrival_radius > 0.0:
        raise ValueError(f"arrival_radius: must be > 0 (metres), got {arrival_radius}")
    cp = corridor.closest(p.reshape(-1, 3)) if closest is None else closest
    s = cp.s.reshape(t_len, m)
    dev = cp.deviation.reshape(t_len, m)
    near = np.linalg.norm(p - ex[None], axis=2) <= arrival_radius
    crossed = (s >= corridor.length) & (dev <= corridor.radius)
    hit = near | crossed
    arrived = hit.any(axis=0)
    index = np.where(arrived, np.argmax(hit, axis=0), t_len)
    return arrived, index


def _pair_rows(p: np.ndarray) -> Iterator[tuple[int, np.ndarray]]:
    """(a, s) for a = 0..M-2: s (T, M-1-a) the squared distances from eVTOL a to a+1..M-1 at every sample.

    Row by row with plain slices (no (T, M(M-1)/2, 3) gather): (dx² + dy²) + dz², in the order np.linalg.norm sums
    them, so sqrt(s) equals the norm of p[:, a] - p[:, b] to the last bit; the temporaries are (T, M) at most.
    """
    x, y, z = (np.ascontiguousarray(p[:, :, k]) for k in range(3))
    m = p.shape[1]
    for a in range(m - 1):
        dx = x[:, a: a + 1] - x[:, a + 1:]
        dy = y[:, a: a + 1] - y[:, a + 1:]
        dz = z[:, a: a + 1] - z[:, a + 1:]
        np.multiply(dx, dx, dx)
        np.multiply(dy, dy, dy)
        np.add(dx, dy, dx)
        np.multiply(dz, dz, dz)
        np.add(dx, dz, dx)
        yield a, dx


def _separations(p: np.ndarray, separation: float | None, times: np.ndarray | None = None
                 ) -> tuple[float | None, list[dict[str, Any]], np.ndarray]:
    """One pass over the pairs: (smallest distance (None for one eVTOL), the loss-of-separation episodes (unsorted,
    pair order), (T,) whether any pair is closer than `separation`); no episodes when `separation` is None. From
    SERIES_SWEEP_FROM eVTOLs the pairs come from a sort-and-sweep per sample (`_sweep_separations`): the same
    figures."""
    t_len, m, _ = p.shape
    any_below = np.zeros(t_len, dtype=bool)
    episodes: list[dict[str, Any]] = []
    if m < 2:
        return None, episodes, any_below
    if m >= SERIES_SWEEP_FROM:
        return _sweep_separations(p, separation, times)
    best = np.inf
    for a, sq in _pair_rows(p):
        best = min(best, float(sq.min()))          # sqrt is monotone: sqrt(min s) = min sqrt(s), exactly
        if separation is None:
            continue
        _episodes(np.sqrt(sq), separation, times, np.full(sq.shape[1], a), a + 1 + np.arange(sq.shape[1]),
                  episodes, any_below)
    return float(np.sqrt(best)), episodes, any_below


def _episodes(d: np.ndarray, separation: float, times: np.ndarray | None, first: np.ndarray, second: np.ndarray,
              episodes: list[dict[str, Any]], any_below: np.ndarray) -> None:
    """Appends the episodes of the pairs (first[k], second[k]) whose distances d[:, k] (T, P) go below
    `separation`, in column order, and marks the samples where one does."""
    below = d < separation
    cols = np.flatnonzero(below.any(axis=0))
    if not cols.size:
        return
    any_below |= below.any(axis=1)
    for k in cols:
        col = np.concatenate([[False], below[:, k], [False]]).astype(np.int8)
        starts, ends = np.flatnonzero(np.diff(col) == 1), np.flatnonzero(np.diff(col) == -1)
        for s0, s1 in zip(starts, ends, strict=True):
            episodes.append({"time_s": float(times[s0]) if times is not None else float(s0),
                             "pair": [int(first[k]), int(second[k])], "min_separation_m": float(d[s0:s1, k].min())})


def _exact(p: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """(T, P) squared distances of the pairs (i, j) summed as `_pair_rows` sums them (the same bits)."""
    dx, dy, dz = (p[:, i, k] - p[:, j, k] for k in range(3))
    return (dx * dx + dy * dy) + dz * dz


def _sweep_separations(p: np.ndarray, separation: float | None, times: np.ndarray | None
                      ) -> tuple[float, list[dict[str, Any]], np.ndarray]:
    """`_separations` from a sort-and-sweep per sample: its smallest squared distance (summed as `_pair_rows` sums
    it) and, with `separation`, at the samples where that is below it, the pairs within a hair beyond it (the
    episodes, over the union of those pairs in pair order, each distance summed as `_pair_rows` sums it)."""
    t_len, m, _ = p.shape
    any_below = np.zeros(t_len, dtype=bool)
    episodes: list[dict[str, Any]] = []
    nearest = np.array([sweep_min_sq(p[t]) for t in range(t_len)])
    best = float(nearest.min())
    if separation is not None:                  # only the samples with some pair below `separation` hold episodes
        reach = separation * (1.0 + 1e-9) + 1e-9
        keys = [i * m + j for i, j, _, _ in (sweep_pairs(p[t], reach) for t in np.flatnonzero(nearest < reach ** 2))]
        key = np.unique(np.concatenate(keys)) if keys else np.zeros(0, dtype=np.intp)
        if key.size:
            i, j = key // m, key % m
            _episodes(np.sqrt(_exact(p, i, j)), separation, times, i, j, episodes, any_below)
    return float(np.sqrt(best)), episodes, any_below


def min_separation(positions: ArrayLike) -> float | None:
    """Smallest eVTOL-eVTOL distance over the series (None for one eVTOL).

    Memory-light: the pairs are taken one eVTOL's row at a time (temporaries of (T, M) values, not one
    (T, M(M-1)/2, 3) array); each distance is the norm of the difference to the last bit.
    """
    return _separations(_series(positions), None)[0]


def min_obstacle_clearance(positions: ArrayLike, obstacle_positions: ArrayLike, obstacle_radii: ArrayLike,
                           obstacle_active: ArrayLike | None = None) -> tuple[float | None, list[float | None]]:
    """(overall, per obstacle) minimum of centre distance − radius over the active samples (None: never active)."""
    p = _series(positions)
    t_len = p.shape[0]
    c = np.asarray(obstacle_positions, dtype=float)
    r = np.asarray(obstacle_radii, dtype=float).reshape(-1)
    o = r.shape[0]
    if o == 0:
        return None, []
    if c.shape == (o, 3):
        c = np.broadcast_to(c, (t_len, o, 3))
    if c.shape != (t_len, o, 3):
        raise ValueError(f"obstacle_positions: expected shape ({t_len}, {o}, 3) or ({o}, 3), got {c.shape}")
    if obstacle_active is None:
        act = np.ones((t_len, o), dtype=bool)
    else:
        act = np.broadcast_to(np.asarray(obstacle_active, dtype=bool), (t_len, o))
    clear = np.linalg.norm(p[:, :, None, :] - c[:, None, :, :], axis=3) - r[None, None, :]   # (T,M,O)
    clear = np.where(act[:, None, :], clear, np.inf).min(axis=(0, 1))
    per = [float(x) if np.isfinite(x) else None for x in clear]
    finite = [x for x in per if x is not None]
    return (min(finite) if finite else None), per


def path_length(positions: ArrayLike) -> np.ndarray:
    """Length (M,) of each eVTOL's sampled path."""
    p = _series(positions)
    return np.linalg.norm(np.diff(p, axis=0), axis=2).sum(axis=0)


def _event_vehicle(ev: object) -> int:
    if isinstance(ev, Mapping):
        return int(ev["vehicle"])
    if hasattr(ev, "vehicle"):
        return int(ev.vehicle)          # type: ignore[attr-defined]
    return int(ev[1])                   # type: ignore[index]


def collision_counts(events: Iterable[object], count: int) -> tuple[int, list[int]]:
    """(total, per eVTOL) contact events; an event is a ContactEvent(time, vehicle, other), a mapping with a
    ``vehicle`` key, or a tuple (time, vehicle, other)."""
    per = [0] * count
    total = 0
    for ev in events:
        total += 1
        v = _event_vehicle(ev)
        if 0 <= v < count:
            per[v] += 1
    return total, per


def _event_fields(ev: object) -> tuple[float, int, str, float]:
    if isinstance(ev, Mapping):
        return (float(ev["time"]), int(ev["vehicle"]), str(ev["other"]), float(ev.get("closing_speed_mps", 0.0)))
    if hasattr(ev, "vehicle"):
        return (float(ev.time), int(ev.vehicle), str(ev.other),   # type: ignore[attr-defined]
                float(getattr(ev, "closing_speed", 0.0)))
    t, v, o = ev[:3]                                              # type: ignore[index]
    return float(t), int(v), str(o), 0.0


def touched(events: Iterable[object], count: int) -> np.ndarray:
    """(M,) bool: eVTOLs in any contact event, on either side ("evtol<j>" as what was hit counts for j)."""
    out = np.zeros(count, dtype=bool)
    for ev in events:
        _, v, other, _ = _event_fields(ev)
        if 0 <= v < count:
            out[v] = True
        if other.startswith("evtol") and other[5:].isdigit() and int(other[5:]) < count:
            out[int(other[5:])] = True
    return out


def contact_list(events: Iterable[object]) -> list[dict[str, Any]]:
    """Every contact event as {time_s, evtol, other, closing_speed_mps}."""
    return [{"time_s": t, "evtol": v, "other": o, "closing_speed_mps": c} for t, v, o, c in map(_event_fields, events)]


def losses_of_separation(times: ArrayLike, positions: ArrayLike, separation: float, dt: float
                         ) -> tuple[list[dict[str, Any]], float]:
    """(episodes {time_s, pair, min_separation_m} of a pair closer than `separation`, time any pair was, s)."""
    p = _series(positions)
    tt = np.asarray(times, dtype=float).reshape(-1)
    _, episodes, any_below = _separations(p, separation, tt)
    episodes.sort(key=lambda e: e["time_s"])
    return episodes, float(np.count_nonzero(any_below) * dt)


def filter_metrics(corrections: ArrayLike | None, fallbacks: ArrayLike | None) -> dict[str, Any]:
    """filter_active_fraction, filter_mean_correction_mps2, filter_fallbacks from (T, M) series (None: off)."""
    if corrections is None:
        return {"filter_active_fraction": None, "filter_mean_correction_mps2": None, "filter_fallbacks": None}
    c = np.asarray(corrections, dtype=float)
    f = np.zeros(c.shape, dtype=bool) if fallbacks is None else np.asarray(fallbacks, dtype=bool)
    return {"filter_active_fraction": float(np.count_nonzero(c > 0) / max(c.size, 1)),
            "filter_mean_correction_mps2": float(c.mean()) if c.size else 0.0,
            "filter_fallbacks": int(np.count_nonzero(f))}


def longest_run(mask: np.ndarray) -> np.ndarray:
    """Per column of an (N, M) boolean series, the longest run of consecutive True entries (M,)."""
    m = np.asarray(mask, dtype=bool)
    run, best = np.zeros(m.shape[1], dtype=int), np.zeros(m.shape[1], dtype=int)
    for row in m:
        run = np.where(row, run + 1, 0)
        best = np.maximum(best, run)
    return best


def handover_metrics(serving: ArrayLike, stations: int | None = None) -> dict[str, Any]:
    """From the (N, M) serving-station series: ``handovers`` per eVTOL (slots whose station differs from the
    previous slot's) and ``station_share`` (the fraction of eVTOL-slots each of the `stations` served; default
    as many as the largest index + 1)."""
    s = np.asarray(serving, dtype=int)
    if s.ndim != 2 or s.shape[0] < 1:
        raise ValueError(f"serving: expected shape (N, M) with N >= 1, got {s.shape}")
    n_st = int(s.max()) + 1 if stations is None else int(stations)
    return {"handovers": [int(x) for x in np.count_nonzero(np.diff(s, axis=0), axis=0)],
            "station_share": [float(x) for x in np.bincount(s.ravel(), minlength=n_st) / s.size]}


def rate_metrics(rates: ArrayLike, served: ArrayLike | None = None) -> dict[str, Any]:
    """From an (N, M) rate series (bit/s/Hz, 0 where an eVTOL went unserved) and the (N, M) served mask (None: all
    served): mean per-slot sum rate, total over slots, per-eVTOL mean and its minimum, the minimum, the fraction
    of slots each eVTOL was served, the longest run of slots any eVTOL went unserved."""
    r = np.asarray(rates, dtype=float)
    if r.ndim != 2 or r.shape[0] < 1:
        raise ValueError(f"rates: expected shape (N, M) with N >= 1, got {r.shape}")
    s = np.ones(r.shape, dtype=bool) if served is None else np.asarray(served, dtype=bool)
    if s.shape != r.shape:
        raise ValueError(f"served: expected shape {r.shape} (one flag per rate), got {s.shape}")
    per_slot = r.sum(axis=1)
    per_evtol = r.mean(axis=0)
    return {
        "sum_rate_bps_hz": float(per_slot.mean()),          # mean over slots of Σ_m R_m[n]
        "total_rate_bps_hz": float(per_slot.sum()),         # Σ_n Σ_m R_m[n]: the objective of P1
        "rate_per_evtol_bps_hz": [float(x) for x in per_evtol],
        "min_rate_bps_hz": float(r.min()),                  # 0 wherever an eVTOL went unserved
        "min_mean_rate_bps_hz": float(per_evtol.min()),
        "served_fraction_per_evtol": [float(x) for x in s.mean(axis=0)],
        "max_unserved_gap_slots": int(longest_run(~s).max()),
    }


def flight_metrics(times: ArrayLike, positions: ArrayLike, corridor: Corridor, exits: ArrayLike,
                   obstacle_positions: ArrayLike, obstacle_radii: ArrayLike, obstacle_active: ArrayLike | None,
                   events: Iterable[object], dt: float, rates: ArrayLike | None = None,
                   arrival_radius: float = 30.0, safety_separation: float | None = None,
                   corrections: ArrayLike | None = None, fallbacks: ArrayLike | None = None,
                   served: ArrayLike | None = None) -> dict[str, Any]:
    """All flight metrics as a JSON-ready dict (conventions: docs/metrics.md).

    times (T,), positions (T,M,3), exits (M,3), obstacle_positions (T,O,3) or (O,3), obstacle_radii (O,),
    obstacle_active (T,O) or (O,) or None (all active), events: contact events, dt: time per sample (s),
    rates (N,M) or None, served (N,M) the SIM's served mask (None: every eVTOL every slot), safety_separation:
    the losses-of-separation distance (m; None: none counted),
    corrections / fallbacks (T,M): the safety filter's (None: it was off)."""
    events = list(events)
    p = _series(positions)
    t_len, m, _ = p.shape
    tt = np.asarray(times, dtype=float).reshape(-1)
    if tt.shape[0] != t_len:
        raise ValueError(f"times: expected {t_len} samples (one per position sample), got {tt.shape[0]}")
    if not dt > 0.0:
        raise ValueError(f"dt: must be > 0 (seconds per sample), got {dt}")
    cp = corridor.closest(p.reshape(-1, 3))
    dev = cp.deviation.reshape(t_len, m)
    s = cp.s.reshape(t_len, m)
    inside = (dev <= corridor.radius + 1e-6) & (s >= -1e-6) & (s <= corridor.length + 1e-6)
    arrived, index = arrival(tt, p, corridor, exits, arrival_radius, cp)
    arrived &= ~touched(events, m)
    k = np.arange(t_len)[:, None]
    upto = k <= index[None, :]
    before = k < index[None, :]
    closest, los, los_any = _separations(p, safety_separation or None, tt)   # one pass over the pairs
    clearance, per_obstacle = min_obstacle_clearance(p, obstacle_positions, obstacle_radii, obstacle_active)
    total, per_vehicle = collision_counts(events, m)
    speeds = np.linalg.norm(np.diff(p, axis=0), axis=2) / np.maximum(np.diff(tt), 1e-12)[:, None]
    out: dict[str, Any] = {
        "mean_deviation_m": float(dev[upto].mean()),
        "max_deviation_m": float(dev[upto].max()),
        "time_outside_corridor_s": float(np.count_nonzero(~inside & before) * dt),
        "min_separation_m": closest,
        "min_obstacle_clearance_m": clearance,
        "min_obstacle_clearance_per_obstacle_m": per_obstacle,
        "collisions": total,
        "collisions_per_evtol": per_vehicle,
        "arrived": [bool(a) for a in arrived],
        "arrival_time_s": [float(tt[i]) if a else None for a, i in zip(arrived, index, strict=True)],
        "path_length_m": [float(x) for x in path_length(p)],
        "max_speed_mps": float(speeds.max()) if speeds.size else 0.0,
        "duration_s": float(tt[-1] - tt[0]),
        "contacts": contact_list(events),
    }
    los.sort(key=lambda e: e["time_s"])
    out.update({"losses_of_separation": los, "loss_of_separation_s": float(np.count_nonzero(los_any) * dt)})
    out.update(filter_metrics(corrections, fallbacks))
    if rates is not None:
        out.update(rate_metrics(rates, served))
    return out
