"""Statistics over seeds: mean, sample standard deviation, Student-t confidence intervals, paired differences.

One implementation for the batch summaries, the figures and the twin's scheme comparison. Standard deviations are
sample standard deviations (ddof 1). Layer 0: numpy, scipy and the standard library only.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

# Student's t cdf and its inverse: what scipy.stats.t calls (scipy.stats itself takes seconds to import in every
# batch worker)
from scipy.special import stdtr, stdtrit

__all__ = ["describe", "mean", "mean_ci", "mean_std_ci", "paired_differences", "sample_std", "t_cdf", "t_ppf"]


def t_cdf(x: float, df: float) -> float:
    """P(T <= x) for Student's t with df > 0 degrees of freedom."""
    if not df > 0:
        raise ValueError(f"df must be > 0, got {df}")
    return float(stdtr(df, x))


def t_ppf(p: float, df: float) -> float:
    """The p-quantile of Student's t with df > 0 degrees of freedom, 0 < p < 1."""
    if not 0.0 < p < 1.0:
        raise ValueError(f"p must be in (0, 1), got {p}")
    if not df > 0:
        raise ValueError(f"df must be > 0, got {df}")
    return float(stdtrit(df, p))


def mean(values: Sequence[float]) -> float:
    """Mean (exactly rounded sum / n); NaN for no values."""
    n = len(values)
    return math.fsum(values) / n if n else math.nan


def sample_std(values: Sequence[float]) -> float:
    """Sample standard deviation (ddof 1); NaN for fewer than two values."""
    n = len(values)
    if n < 2:
        return math.nan
    m = mean(values)
    return math.sqrt(math.fsum((v - m) ** 2 for v in values) / (n - 1))


def mean_std_ci(values: Sequence[float], confidence: float = 0.95) -> tuple[int, float, float, float, float]:
    """(n, mean, sample std, CI low, CI high): mean ± t_{(1+c)/2, n-1} s / sqrt(n); NaN where undefined (n < 2)."""
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    n = len(values)
    m = mean(values)
    if n < 2:
        return n, m, math.nan, math.nan, math.nan
    std = sample_std(values)
    half = t_ppf(0.5 * (1.0 + confidence), n - 1) * std / math.sqrt(n)
    return n, m, std, m - half, m + half


def mean_ci(values: Sequence[float], confidence: float = 0.95) -> dict[str, float | int | None]:
    """{"n", "mean", "std", "ci<pct>_low", "ci<pct>_high"} (e.g. ci95_low) of `mean_std_ci`; None where undefined."""
    n, m, std, lo, hi = mean_std_ci([float(v) for v in values], confidence)

    def clean(x: float) -> float | None:
        return float(x) if math.isfinite(x) else None

    pct = f"{100 * confidence:g}"
    return {"n": n, "mean": clean(m), "std": clean(std), f"ci{pct}_low": clean(lo), f"ci{pct}_high": clean(hi)}


def describe(values: Sequence[float]) -> dict[str, float | int]:
    """{"mean", "std", "min", "max", "n"} of at least one value (numpy mean; std ddof 1, 0.0 for one value)."""
    a = np.asarray(values, dtype=float)
    if a.size == 0:
        raise ValueError("describe needs at least one value")
    return {"mean": float(a.mean()), "std": float(a.std(ddof=1)) if a.size > 1 else 0.0,
            "min": float(a.min()), "max": float(a.max()), "n": int(a.size)}


def paired_differences(a: Sequence[float], b: Sequence[float]) -> list[float]:
    """a[i] - b[i] for paired samples (the same seeds); ValueError when the lengths differ."""
    if len(a) != len(b):
        raise ValueError(f"paired samples must have the same length, got {len(a)} and {len(b)}")
    return [float(x) - float(y) for x, y in zip(a, b, strict=True)]
