"""Shared numba helpers of the compiled kernels (physics.kernels, safety.kernel): numpy's NaN-propagating
``maximum`` / ``minimum`` on scalars, so that a kernel reproduces the numpy expression it replaced to the bit.

Every kernel is compiled on first use and cached next to its module (``cache=True``; numba falls back to its
user-wide cache directory where the package's folder is read-only), with IEEE division (``error_model="numpy"``)
and no fast-math.
"""

from __future__ import annotations

from numba import njit

__all__ = ["nan_max", "nan_min"]


@njit(cache=True, inline="always", error_model="numpy")
def nan_max(a: float, b: float) -> float:
    """numpy.maximum on scalars: NaN if either is NaN, the second operand on a tie."""
    return a if (a > b or a != a) else b


@njit(cache=True, inline="always", error_model="numpy")
def nan_min(a: float, b: float) -> float:
    """numpy.minimum on scalars: NaN if either is NaN, the second operand on a tie."""
    return a if (a < b or a != a) else b
