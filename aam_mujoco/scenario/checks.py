"""Scenario value checks and the error type shared by every table (layer 0)."""

from __future__ import annotations

import math
import re

import numpy as np

__all__ = ["ScenarioError", "TWIN_SCHEMES", "FLIGHT_SCHEMES", "CAMERAS", "Vec3"]

TWIN_SCHEMES = ("dt", "predetermined", "no_comm")
"""The digital-twin schemes of Alg. 5."""
FLIGHT_SCHEMES = ("fixed", "dqn", *TWIN_SCHEMES)
"""Every scheme a flight can be guided by: fixed gains, the DQN policy, or a digital-twin scheme."""
CAMERAS = ("chase", "side", "top")
_CAMERA_RE = re.compile(r"^(chase|side|top|evtol\d+/chase)$")
Vec3 = tuple[float, float, float]


class ScenarioError(ValueError):
    """A scenario file or table is invalid; the message names the file, the field and what is allowed."""


# ---------------------------------------------------------------------------------------------------- value checks
def _real(x: object) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool)


def _check_num(name: str, value: object, *, gt: float | None = None, ge: float | None = None) -> float:
    if not _real(value) or not math.isfinite(float(value)):  # type: ignore[arg-type]
        raise ValueError(f"{name}: must be a finite number, got {value!r}")
    v = float(value)  # type: ignore[arg-type]
    if gt is not None and not v > gt:
        raise ValueError(f"{name}: must be > {gt:g}, got {v:g}")
    if ge is not None and not v >= ge:
        raise ValueError(f"{name}: must be >= {ge:g}, got {v:g}")
    return v


def _check_int(name: str, value: object, *, ge: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name}: must be an integer >= {ge}, got {value!r}")
    if value < ge:
        raise ValueError(f"{name}: must be an integer >= {ge}, got {value}")
    return int(value)


def _check_vec3(name: str, value: object) -> Vec3:
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != 3:  # type: ignore[arg-type]
        raise ValueError(f"{name}: must be 3 numbers [x, y, z], got {value!r}")
    return tuple(_check_num(f"{name}[{i}]", v) for i, v in enumerate(value))  # type: ignore[return-value, union-attr]


def _check_choice(name: str, value: object, choices: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{name}: must be one of {', '.join(repr(c) for c in choices)}, got {value!r}")
    return value

