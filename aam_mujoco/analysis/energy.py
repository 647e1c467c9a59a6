"""Energy metrics of a flight from numbers (layer 0): energy, mean and peak electrical power, energy per km, state
of charge and the reserve breaches. The physics meter (`aam_mujoco.physics.energy`) supplies the numbers; the
model and the conventions: docs/energy.md.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["ENERGY_KEYS", "energy_metrics", "trapezoid_energy"]

ENERGY_KEYS = ("electric_energy_j", "electric_power_mean_w", "electric_power_peak_w", "energy_per_km_j", "min_soc",
               "final_soc", "reserve_breached")
"""The metrics `energy_metrics` returns (present when the energy accounting was on)."""


def energy_metrics(energy_j: ArrayLike, peak_w: ArrayLike, elapsed_s: float, distance_m: ArrayLike,
                   usable_j: float, breaches: Iterable[object] = ()) -> dict[str, Any]:
    """JSON-ready energy metrics of M eVTOLs: energy_j, peak_w, distance_m (M,) in J, W, m; elapsed_s flown (s);
    usable_j the energy that state of charge 1 -> 0 spans; breaches: objects with time, vehicle, soc."""
    e = np.asarray(energy_j, dtype=float).reshape(-1)
    peak = np.asarray(peak_w, dtype=float).reshape(-1)
    dist = np.asarray(distance_m, dtype=float).reshape(-1)
    if not (peak.shape == dist.shape == e.shape):
        raise ValueError(f"energy_j, peak_w and distance_m must have one value per eVTOL, got shapes {e.shape}, "
                         f"{peak.shape}, {dist.shape}")
    if not usable_j > 0.0:
        raise ValueError(f"usable_j: must be > 0 (J), got {usable_j}")
    soc = 1.0 - e / usable_j
    mean = e / elapsed_s if elapsed_s > 0.0 else np.zeros_like(e)
    return {
        "electric_energy_j": [float(x) for x in e],
        "electric_power_mean_w": [float(x) for x in mean],
        "electric_power_peak_w": [float(x) for x in peak],
        "energy_per_km_j": [float(x / (d / 1000.0)) if d > 0.0 else None for x, d in zip(e, dist, strict=True)],
        "min_soc": float(soc.min()),
        "final_soc": [float(x) for x in soc],
        "reserve_breached": [{"time_s": float(b.time), "evtol": int(b.vehicle), "soc": float(b.soc)}  # type: ignore[attr-defined]
                             for b in breaches],
    }


def trapezoid_energy(times: ArrayLike, power_w: ArrayLike) -> np.ndarray:
    """(M,) energy in J of a sampled power series (T,M) by the trapezoid rule over times (T,) s."""
    t = np.asarray(times, dtype=float)
    p = np.asarray(power_w, dtype=float)
    return np.sum(0.5 * (p[1:] + p[:-1]) * np.diff(t)[:, None], axis=0)
