"""``reset(options={...})`` of the environments: domain randomisation of one episode (keys in RESET_OPTIONS).

- ``disturbances``: as the env keyword (True, False or a mapping of ``[disturbances]`` keys), for this episode;
- ``obstacle_jitter_m``: each obstacle (its position and waypoints) shifted by a uniform offset of up to this many
  metres per axis, drawn from the env's seeded generator;
- ``initial_gains``: the episode's initial gains, one row [k_tar, k_sep, k_com] or one per eVTOL, in the retuning
  envelope.

Each bad key or value is a ValueError of one line naming the option and the allowed values; the env is unchanged.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np

from aam_mujoco.envs.configure import DISTURBANCE_KEYS, with_disturbances
from aam_mujoco.flight.retune import GAIN_MAX, GAIN_MIN
from aam_mujoco.scenario import Scenario

__all__ = ["RESET_OPTIONS", "check_reset_options", "episode_options"]

RESET_OPTIONS = ("disturbances", "obstacle_jitter_m", "initial_gains")
"""The keys ``reset(options=...)`` takes."""


def check_reset_options(options: Any, scenario: Scenario) -> dict[str, Any]:
    """The validated options (a dict, possibly empty); ValueError of one line for a bad key or value."""
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise ValueError(f"options: must be a mapping of {', '.join(RESET_OPTIONS)} or None, got "
                         f"{type(options).__name__}")
    unknown = sorted(str(k) for k in options if k not in RESET_OPTIONS)
    if unknown:
        raise ValueError(f"options: unknown key(s) {', '.join(map(repr, unknown))}; allowed: "
                         f"{', '.join(RESET_OPTIONS)}")
    out = dict(options)
    d = out.get("disturbances", True)
    if not isinstance(d, (bool, Mapping)):
        raise ValueError(f"options: disturbances must be True, False or a mapping of {', '.join(DISTURBANCE_KEYS)}, "
                         f"got {d!r}")
    if isinstance(d, Mapping):
        with_disturbances(scenario, d, "options: disturbances")
    j = out.get("obstacle_jitter_m", 0.0)
    if isinstance(j, bool) or not isinstance(j, (int, float)) or not 0.0 <= j <= 1000.0:
        raise ValueError(f"options: obstacle_jitter_m must be a number of metres in [0, 1000], got {j!r}")
    if "initial_gains" in out:
        g = np.asarray(out["initial_gains"], dtype=float) if _numeric(out["initial_gains"]) else None
        m = scenario.platoon.count
        if g is None or g.shape not in ((3,), (1, 3), (m, 3)) or not np.all(np.isfinite(g)) or np.any(
                (g < GAIN_MIN) | (g > GAIN_MAX)):
            raise ValueError(f"options: initial_gains must be [k_tar, k_sep, k_com] or {m} such rows, each in "
                             f"[{GAIN_MIN:g}, {GAIN_MAX:g}], got {out['initial_gains']!r}")
        out["initial_gains"] = tuple(map(tuple, g.reshape(-1, 3).tolist()))
    return out


def _numeric(value: Any) -> bool:
    try:
        np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return False
    return True


def episode_options(scenario: Scenario, disturbances: bool, options: dict[str, Any], rng: np.random.Generator
                    ) -> tuple[Scenario, bool]:
    """The episode's scenario and disturbance switch under validated `options` (`check_reset_options`); the
    obstacle jitter is drawn from `rng` (nothing is drawn without it)."""
    d = options.get("disturbances")
    if isinstance(d, bool):
        disturbances = d
    elif isinstance(d, Mapping):
        scenario, disturbances = with_disturbances(scenario, d, "options: disturbances"), True
    jitter = float(options.get("obstacle_jitter_m", 0.0))
    if jitter > 0.0 and scenario.obstacles:
        offsets = rng.uniform(-jitter, jitter, (len(scenario.obstacles), 3))
        moved = tuple(dataclasses.replace(ob, position=tuple(np.add(ob.position, dx)),
                                          waypoints=tuple(tuple(np.add(w, dx)) for w in ob.waypoints))
                      for ob, dx in zip(scenario.obstacles, offsets, strict=True))
        scenario = _replaced(scenario, "obstacle_jitter_m", obstacles=moved)
    if "initial_gains" in options:
        scenario = _replaced(scenario, "initial_gains", initial_gains=options["initial_gains"])
    return scenario, disturbances


def _replaced(scenario: Scenario, name: str, **changes: Any) -> Scenario:
    try:
        return scenario.replace(**changes)
    except ValueError as err:
        raise ValueError(f"options: {name}: {err}") from None
