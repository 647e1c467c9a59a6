"""Coverage of a corridor by several stations: the mean rate per eVTOL in each part of the corridor, the handovers
per station boundary, and where the stations' coverage crosses along the centreline (docs/sim.md, "Several
stations")."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["coverage_crossings", "coverage_summary", "handovers_by_boundary", "rate_by_part"]


def rate_by_part(arc: np.ndarray, rates: np.ndarray, length: float, parts: int = 5) -> np.ndarray:
    """(parts, M) the mean rate of each eVTOL over the slots that start in each of `parts` equal parts of the
    corridor's arc length (arc, rates: (N, M)); NaN where an eVTOL started no slot in a part."""
    a, r = np.asarray(arc, dtype=float), np.asarray(rates, dtype=float)
    part = np.clip((a / length * parts).astype(int), 0, parts - 1)
    out = np.full((parts, a.shape[1]), np.nan)
    for k in range(parts):
        hit = part == k
        n = hit.sum(axis=0)
        out[k, n > 0] = (np.where(hit, r, 0.0).sum(axis=0)[n > 0] / n[n > 0])
    return out


def handovers_by_boundary(serving: np.ndarray) -> dict[tuple[int, int], list[int]]:
    """Per station boundary (a, b), a < b, the handovers of each eVTOL across it (either way), from the (N, M)
    serving-station series."""
    s = np.asarray(serving, dtype=int)
    out: dict[tuple[int, int], list[int]] = {}
    for n, m in zip(*np.nonzero(np.diff(s, axis=0)), strict=True):
        key = (int(min(s[n, m], s[n + 1, m])), int(max(s[n, m], s[n + 1, m])))
        out.setdefault(key, [0] * s.shape[1])[m] += 1
    return out


def coverage_crossings(gains: np.ndarray, arc: np.ndarray) -> list[dict[str, Any]]:
    """Where the strongest station changes along a path: gains (S, P) at the path's points of arc length (P,)
    -> [{"stations": (a, b), "arc_m": the midpoint of the change}]."""
    best = np.argmax(np.asarray(gains, dtype=float), axis=0)
    a = np.asarray(arc, dtype=float)
    return [{"stations": (int(min(best[i], best[i + 1])), int(max(best[i], best[i + 1]))),
             "arc_m": float(0.5 * (a[i] + a[i + 1]))} for i in np.flatnonzero(np.diff(best))]


def coverage_summary(arc: np.ndarray, rates: np.ndarray, serving: np.ndarray, length: float,
                     crossings: list[dict[str, Any]], parts: int = 5) -> dict[str, Any]:
    """The long-corridor aims measured: the mean rate per eVTOL in each part and its minimum, the handovers per
    boundary and their maximum per eVTOL, and each handover's arc length beside the coverage crossing."""
    by_part = rate_by_part(arc, rates, length, parts)
    s = np.asarray(serving, dtype=int)
    where = [{"evtol": int(m), "from": int(s[n, m]), "to": int(s[n + 1, m]), "arc_m": float(arc[n + 1, m])}
             for n, m in zip(*np.nonzero(np.diff(s, axis=0)), strict=True)]
    per_boundary = handovers_by_boundary(s)
    return {"rate_by_part_bps_hz": [[None if np.isnan(x) else float(x) for x in row] for row in by_part],
            "min_rate_by_part_bps_hz": [None if np.all(np.isnan(row)) else float(np.nanmin(row)) for row in by_part],
            "handovers_by_boundary": {f"{a}-{b}": v for (a, b), v in sorted(per_boundary.items())},
            "max_handovers_per_boundary": max((max(v) for v in per_boundary.values()), default=0),
            "handovers": where, "coverage_crossings": crossings}
