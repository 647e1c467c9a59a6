"""Value checks of the configuration dataclasses (layer 0, stdlib and numpy only): each raises ValueError whose
message starts with the field's name and says what is allowed."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["FIELD_UPPER_BOUNDS", "check_choice", "check_field_bounds", "check_int", "check_num", "check_vec3",
           "is_real"]

Vec3 = tuple[float, float, float]


def is_real(x: object) -> bool:
    """A real number (int or float, numpy's too), not a bool."""
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, (bool, np.bool_))


def _range_text(gt: float | None, ge: float | None, lt: float | None, le: float | None) -> str:
    low = f"> {gt:g}" if gt is not None else f">= {ge:g}" if ge is not None else ""
    high = f"< {lt:g}" if lt is not None else f"<= {le:g}" if le is not None else ""
    return " and ".join(t for t in (low, high) if t)


def _interval_text(gt: float | None, ge: float | None, lt: float | None, le: float | None) -> str:
    low = f"({gt:g}" if gt is not None else f"[{ge:g}" if ge is not None else "(-inf"
    high = f"{lt:g})" if lt is not None else f"{le:g}]" if le is not None else "inf)"
    return f"{low}, {high}"


def check_num(name: str, value: object, *, gt: float | None = None, ge: float | None = None,
              lt: float | None = None, le: float | None = None, say: str = "bounds") -> float:
    """`value` as a float if it is a finite number within the bounds given, else ValueError naming `name`, worded by
    `say`: "bounds" ("a finite number", or "> 0 and <= 10"), "whole" ("a finite number > 0 and <= 10" whatever
    failed, with the value's repr) or "interval" ("a finite number", or "in [lo, hi]")."""
    finite = is_real(value) and math.isfinite(float(value))  # type: ignore[arg-type]
    v = float(value) if finite else math.nan  # type: ignore[arg-type]
    if finite and not ((gt is not None and not v > gt) or (ge is not None and not v >= ge)
                       or (lt is not None and not v < lt) or (le is not None and not v <= le)):
        return v
    bounds = _range_text(gt, ge, lt, le)
    if say == "whole":
        raise ValueError(f"{name}: must be a finite number{' ' + bounds if bounds else ''}, got {value!r}")
    if not finite:
        raise ValueError(f"{name}: must be a finite number, got {value!r}")
    if say == "interval":
        raise ValueError(f"{name}: must be in {_interval_text(gt, ge, lt, le)}, got {v:g}")
    raise ValueError(f"{name}: must be {bounds}, got {v:g}")


def check_int(name: str, value: object, *, ge: int, le: int | None = None) -> int:
    """`value` as an int if it is an integer in [ge, le], else ValueError naming `name`."""
    allowed = f"an integer >= {ge}" + (f" and <= {le}" if le is not None else "")
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name}: must be {allowed}, got {value!r}")
    if value < ge or (le is not None and value > le):
        raise ValueError(f"{name}: must be {allowed}, got {value}")
    return int(value)


def check_vec3(name: str, value: object, *, bound: float | None = None, what: str | None = None) -> Vec3:
    """Three finite numbers [x, y, z], each of magnitude <= `bound` when given. `what` (e.g. "a 3-vector [x, y, z]
    of finite numbers in metres") words every failure as one message on the whole value instead of per component."""
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != 3:  # type: ignore[arg-type]
        raise ValueError(f"{name}: must be {what or '3 numbers [x, y, z]'}, got {value!r}")
    lo = None if bound is None else -bound
    if what is None:
        return tuple(check_num(f"{name}[{i}]", v, ge=lo, le=bound)  # type: ignore[return-value]
                     for i, v in enumerate(value))  # type: ignore[arg-type]
    try:
        return tuple(check_num(name, v, ge=lo, le=bound) for v in value)  # type: ignore[return-value,attr-defined]
    except ValueError:
        each = "" if bound is None else f", each of magnitude <= {bound:g}"
        raise ValueError(f"{name}: must be {what}{each}, got {value!r}") from None


def check_choice(name: str, value: object, choices: tuple[str, ...]) -> str:
    """`value` if it is one of `choices`, else ValueError naming `name` and the choices."""
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{name}: must be one of {', '.join(repr(c) for c in choices)}, got {value!r}")
    return value


FIELD_UPPER_BOUNDS: dict[str, float] = {
    # Upper bounds (magnitudes) of a scenario's [fields] table, about 100-1000 times the defaults: a field strength
    # beyond them commands accelerations no 900 kg eVTOL can fly, and 1e308 overflows the gradients to NaN. The
    # library's FieldParams itself accepts any finite value (tests switch limits off with huge ones).
    "lookahead_m": 10_000.0, "c_tar": 10.0, "d_sep": 10_000.0, "c_sep": 1.0e5, "sep_floor_m": 1000.0,
    "d_com": 50_000.0, "d_max": 50_000.0, "c_com": 1.0, "c_obs": 1.0e7, "obstacle_range_m": 10_000.0,
    "obstacle_floor_m": 1000.0, "c_bypass": 50.0, "bypass_clearance_m": 10_000.0, "bypass_horizon_s": 3600.0,
    "bypass_bias_m": 10_000.0, "bypass_centre_weight": 100.0, "c_cor": 1.0e5, "corridor_inner": 1.0,
    "corridor_cap": 1.0, "floor_z": 10_000.0, "c_ground": 1.0e7, "ground_range_m": 10_000.0,
    "ground_floor_m": 1000.0, "c_along": 100.0, "c_cross": 100.0, "brake_decel": 50.0, "c_governor": 100.0,
    # speeds (m/s) up to about twice the fastest eVTOL's cruise; accelerations up to 5 g
    "v_cruise": 150.0, "v_max": 150.0, "a_max": 50.0,
}
"""Upper bounds of the numeric [fields] keys (bypass_bias: each component of magnitude <= 1000)."""


def check_field_bounds(params: object) -> None:
    """ValueError naming ``fields.<key>`` when a FieldParams value exceeds FIELD_UPPER_BOUNDS."""
    for name, upper in FIELD_UPPER_BOUNDS.items():
        value = float(getattr(params, name))
        if abs(value) > upper:
            raise ValueError(f"fields.{name}: must be of magnitude <= {upper:g}, got {value:g}")
    bias = getattr(params, "bypass_bias", (0.0, 0.0, 0.0))
    for i, b in enumerate(bias):
        if abs(b) > 1.0e3:
            raise ValueError(f"fields.bypass_bias[{i}]: must be of magnitude <= 1000 (a direction), got {b:g}")
