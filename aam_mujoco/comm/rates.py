"""Link-level numbers from the cascade's gains: SINR terms, per-eVTOL rates (bit/s/Hz), the per-slot objective
(weighted sum rate or proportional fairness) and its sensitivity, and the checks of powers and weights.
Formulas and conventions: docs/sim.md."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["LN2", "PF_RATE_FLOOR", "check_power", "check_weights", "literal_gains2", "rate_sensitivity",
           "rates_from_gains", "sinr_terms", "slot_objective"]

LN2 = math.log(2.0)
#: Rates below this (bit/s/Hz) are floored inside the proportional-fair logarithm.
PF_RATE_FLOOR = 1e-12


def check_weights(weights: object, n: int, m: int) -> np.ndarray:
    """Validate per-eVTOL weights, shape (M,) or (N, M), all finite and > 0; returns an (N, M) float array."""
    if weights is None:
        return np.ones((n, m))
    w = np.asarray(weights, dtype=float)
    if w.shape not in ((m,), (n, m)):
        raise ValueError(f"weights: must have shape ({m},) or ({n}, {m}), got {w.shape}")
    if not np.all(np.isfinite(w)) or np.any(w <= 0.0):
        raise ValueError("weights: must be finite and > 0")
    return np.array(np.broadcast_to(w, (n, m)))


def check_power(p: object, n: int, m: int, p_total: float | None = None, name: str = "p") -> np.ndarray:
    """Validate powers of shape (N, M): finite, >= 0 and (if p_total is given) summing to at most p_total per slot."""
    arr = np.asarray(p, dtype=float)
    if arr.shape != (n, m):
        raise ValueError(f"{name}: must have shape ({n}, {m}) (slots, eVTOLs), got {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0.0):
        raise ValueError(f"{name}: powers must be finite and >= 0 W")
    if p_total is not None and np.any(arr.sum(axis=1) > p_total * (1.0 + 1e-12)):
        raise ValueError(f"{name}: the powers of a slot sum to more than p_total = {p_total} W")
    return np.array(arr)



def literal_gains2(gains2: np.ndarray) -> np.ndarray:
    """Cross-gain matrix that reproduces the paper's literal SINR: entry [m, m′] = |g_{m′m′}|²."""
    diag = np.diagonal(gains2, axis1=-2, axis2=-1)
    return np.array(np.broadcast_to(diag[..., None, :], gains2.shape))


def sinr_terms(gains2: np.ndarray, p: np.ndarray, noise: float) -> tuple[np.ndarray, np.ndarray]:
    """Signal S_m = |g_mm|² p_m and interference-plus-noise I_m = Σ_{m′≠m} |g_mm′|² p_m′ + σ², each (N, M)."""
    m = gains2.shape[-1]
    diag = np.diagonal(gains2, axis1=-2, axis2=-1)
    signal = diag * p
    off = gains2 * (1.0 - np.eye(m))
    interference = np.matmul(off, p[..., None])[..., 0] + noise
    return signal, interference


def rates_from_gains(gains2: np.ndarray, p: np.ndarray, noise: float, paper_literal: bool = False) -> np.ndarray:
    """Per-eVTOL rates (N, M) in bit/s/Hz from |g|² (N, M, M) (row: receiving eVTOL, column: stream) and p (N, M)."""
    g2 = literal_gains2(gains2) if paper_literal else gains2
    signal, interference = sinr_terms(g2, p, noise)
    return np.log1p(signal / interference) / LN2


def slot_objective(rates: np.ndarray, weights: np.ndarray | None = None, objective: str = "sum_rate") -> np.ndarray:
    """Per-slot objective (N,): Σ_m w_m R_m ("sum_rate") or Σ_m w_m ln(max(R_m, floor)) ("proportional_fair")."""
    w = np.ones_like(rates) if weights is None else weights
    if objective == "proportional_fair":
        return (w * np.log(np.maximum(rates, PF_RATE_FLOOR))).sum(axis=-1)
    return (w * rates).sum(axis=-1)


def rate_sensitivity(rates: np.ndarray, weights: np.ndarray, objective: str) -> np.ndarray:
    """∂(objective)/∂R_m per slot (N, M): w_m for the sum rate, w_m/R_m for proportional fairness."""
    if objective == "proportional_fair":
        return np.where(rates > PF_RATE_FLOOR, weights / np.maximum(rates, PF_RATE_FLOOR), 0.0)
    return weights
