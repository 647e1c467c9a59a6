"""What one batch case is: a scenario (shipped, or a user's file by absolute path) flown under a scheme, with
parameter overrides, headless.

The batch evaluator (`aam_mujoco.batch`) validates grids against `SCHEMES`, `PARAMETERS`, `scenario_names()` and
`check_scenario` (scenario files) and calls `run_case(case)` in its workers.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from aam_mujoco.scenario import FLIGHT_SCHEMES, TWIN_SCHEMES, load, shipped
from aam_mujoco.util.paths import assets_dir, scenario_path

SCHEMES: tuple[str, ...] = FLIGHT_SCHEMES
"""The schemes a case may fly (`scenario.FLIGHT_SCHEMES`): fixed: the scenario's initial gains, reactive SIM per
slot (the paper's "CPF without DQN"); dqn: the committed DQN policy retunes the gains each slot, reactive SIM;
dt / predetermined / no_comm: the digital-twin schemes of Alg. 5 (aam_mujoco.twin)."""

PARAMETERS: dict[str, type] = {
    "sim.layers": int,
    "sim.atoms_per_layer": int,
    "sim.thickness_m": float,
    "sim.channel": str,
    "sim.objective": str,
    "twin.sync_every": int,
    "twin.min_rate_bps_hz": float,
    "obstacles.count": int,
    "obstacles.appearing": bool,
    "disturbances.gust_std": float,
    "disturbances.wind_y": float,
    "disturbances.sensor_noise_m": float,
    "disturbances.turbulence": str,
    "disturbances.turbulence_level": str,
    "disturbances.wind_20ft_mps": float,
    "platoon.spacing": float,
    "safety.enabled": bool,
    "energy.enabled": bool,
    "energy.battery_kwh": float,
}
"""Sweepable settings (dotted keys) and their types. ``obstacles.appearing = true`` adds an obstacle that appears at
t = 16 s ahead of the platoon (``Scenario.with_appearing_obstacle``; after ``obstacles.count`` is applied). The keys
of one table are applied together (``turbulence = "dryden"`` with its ``turbulence_level``)."""


def scenario_names() -> list[str]:
    """The shipped scenarios a grid may name."""
    return shipped()


def check_scenario(path: str | Path) -> None:
    """Validates a user's scenario file that a grid names (ScenarioError, a ValueError, or OSError if it cannot
    run); the grid then names it by its absolute path (`aam_mujoco.batch.grid`)."""
    load(path)


def policy_path(scenario_name: str, no_comm: bool = False, count: int | None = None) -> Path | None:
    """The committed DQN checkpoint for a scenario (falling back to three_obstacles'), or None; with `count`, only
    a checkpoint for platoons of that size (its sidecar's layout "M"; a checkpoint without one is taken)."""
    import json

    folder = assets_dir() / "policies"
    suffix = "_no_comm" if no_comm else ""
    for name in (f"{scenario_name}{suffix}", f"three_obstacles{suffix}"):
        path = folder / f"{name}.pt"
        if not path.exists():
            continue
        meta = path.with_name(path.name + ".json")
        m = json.loads(meta.read_text()).get("layout", {}).get("M") if count is not None and meta.exists() else None
        if m is None or m == count:
            return path
    return None


def apply_overrides(scenario: Any, params: dict[str, Any]) -> Any:
    """The scenario with the dotted-key overrides of a case applied (and validated again)."""
    sim_table = dict(scenario.sim_table)
    changes: dict[str, Any] = {}
    tables: dict[str, dict[str, Any]] = {}
    for key, value in params.items():
        if key not in PARAMETERS:
            raise ValueError(f"unknown parameter {key!r}; allowed: {', '.join(PARAMETERS)}")
        group, name = key.split(".", 1)
        if key == "obstacles.appearing":
            if not isinstance(value, bool):
                raise ValueError(f"obstacles.appearing must be true or false, got {value!r}")
            continue                                       # applied last, to the obstacles kept by the count
        if group == "sim":
            sim_table[name] = value
        elif group == "obstacles":
            if not 0 <= int(value) <= len(scenario.obstacles):
                raise ValueError(f"obstacles.count must be in 0..{len(scenario.obstacles)}, got {value}")
            changes["obstacles"] = scenario.obstacles[: int(value)]
        elif group == "disturbances" and name == "wind_y":
            w = list(tables.get("disturbances", {}).get("wind", scenario.disturbances.wind))
            w[1] = float(value)
            tables.setdefault("disturbances", {})["wind"] = tuple(w)
        else:
            tables.setdefault(group, {})[name] = value
    for group, values in tables.items():
        changes[group] = dataclasses.replace(getattr(scenario, group), **values)
    out = scenario.replace(**changes) if changes else scenario
    if params.get("obstacles.appearing"):
        out = out.with_appearing_obstacle()
    if sim_table != dict(scenario.sim_table):
        out = out.with_sim(**sim_table)
    return out


def _fly(scenario: Any, scheme: str, seed: int) -> Any:
    """The RunResult of one flight under a scheme (DivergenceError with the partial result on a blow-up)."""
    from aam_mujoco.flight.runner import run

    if scheme in TWIN_SCHEMES:
        from aam_mujoco.twin import run_twin

        m = scenario.platoon.count
        policy = policy_path(scenario.name, count=m)
        policy_nc = policy_path(scenario.name, no_comm=True, count=m)
        return run_twin(scenario, scheme=scheme, seed=seed, policy=policy, policy_no_comm=policy_nc)
    if scheme == "dqn":
        from aam_mujoco.flight.retune import RetunePolicy

        path = policy_path(scenario.name, count=scenario.platoon.count)
        if path is None:
            raise FileNotFoundError("scheme 'dqn' needs a trained policy in assets/policies/ for this platoon size; "
                                    "none is there")
        return run(scenario, seed=seed, policy=RetunePolicy(path, scenario), scheme="dqn")
    return run(scenario, seed=seed, scheme="fixed")


def run_case(case: dict[str, Any]) -> dict[str, Any]:
    """Flies one case {"scenario", "scheme", "seed", "params"} and returns its metrics (JSON-ready); a flight that
    diverges returns the metrics of what was flown with "status": "diverged" (recorded as the case's status).
    A case with "record_path" also writes its flight record there."""
    from aam_mujoco.flight.step import DivergenceError

    scheme = case["scheme"]
    if scheme not in SCHEMES:
        raise ValueError(f"unknown scheme {scheme!r}; allowed: {', '.join(SCHEMES)}")
    scenario = apply_overrides(load(scenario_path(case["scenario"])), dict(case.get("params", {})))
    seed = int(case["seed"])
    try:
        result = _fly(scenario, scheme, seed)
    except DivergenceError as err:  # a diverged flight is a result: its metrics are kept, status "diverged"
        if err.result is None:
            raise
        result = err.result
    if case.get("record_path"):                    # `aam batch --records`: the record beside results.jsonl
        result.write_record(case["record_path"])
    out = result.to_dict()
    out["trajectory"] = {"slot_positions": result.slot_positions.tolist(),
                         "rates": None if result.rates is None else result.rates.tolist()}
    return out
