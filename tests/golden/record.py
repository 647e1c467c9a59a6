"""The golden files of the layer-2 redesign: what the runner, the twin and the gym env produce, pinned to 1e-12.

Regenerate (only in a change that alters these numbers on purpose, quoting the per-key differences in its note):

    MUJOCO_GL=egl .venv/bin/python -m tests.golden.record

Cases: every shipped scenario x the schemes fixed, dqn, dt, predetermined, no_comm at seed 0, 10 slots, as shipped
and with the disturbances of scenarios/grids/schemes.toml; dt syncs every 5 slots so that a sync is flown. The gym
env: CorridorFieldsEnv("three_obstacles") reset with seed 0, then 5 steps of seeded random actions.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from aam_mujoco.batch.cases import apply_overrides, policy_path
from aam_mujoco.envs.corridor_env import CorridorFieldsEnv
from aam_mujoco.flight.retune import RetunePolicy
from aam_mujoco.flight.runner import DivergenceError, RunResult, run
from aam_mujoco.scenario import FLIGHT_SCHEMES, TWIN_SCHEMES, Scenario, load, shipped
from aam_mujoco.twin import run_twin
from aam_mujoco.util.io import to_jsonable

GOLDEN = Path(__file__).resolve().parent
DISTURBED = {"disturbances.wind_y": 2.0, "disturbances.gust_std": 3.0, "disturbances.sensor_noise_m": 1.0}
VARIANTS = {"shipped": {}, "disturbed": DISTURBED}
SLOTS, SYNC_EVERY = 10, 5


def cases() -> list[tuple[str, str, str]]:
    """(scenario, variant, scheme) of every golden run."""
    return [(name, variant, scheme) for name in shipped() for variant in VARIANTS for scheme in FLIGHT_SCHEMES]


def fly(name: str, variant: str, scheme: str) -> RunResult:
    """One golden run (a diverged run's partial result counts)."""
    scenario: Scenario = apply_overrides(load(name), VARIANTS[variant])
    try:
        m = scenario.platoon.count                  # no checkpoint of this platoon size: the fixed gains
        if scheme in TWIN_SCHEMES:
            return run_twin(scenario, scheme=scheme, seed=0, slots=SLOTS, sync_every=SYNC_EVERY,
                            policy=policy_path(scenario.name, count=m),
                            policy_no_comm=policy_path(scenario.name, no_comm=True, count=m))
        policy = RetunePolicy(policy_path(scenario.name, count=m), scenario) if scheme == "dqn" else None
        return run(scenario, scheme=scheme, seed=0, slots=SLOTS, policy=policy)
    except DivergenceError as err:
        return err.result


def run_record(name: str, variant: str, scheme: str) -> dict[str, Any]:
    """The golden record of one run: its status and metrics, JSON-ready."""
    r = fly(name, variant, scheme)
    return to_jsonable({"status": r.status, "metrics": r.metrics})


def env_record() -> dict[str, Any]:
    """The gym env's reset observation and 5 (observation, reward) steps."""
    env = CorridorFieldsEnv("three_obstacles")
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    rows: dict[str, list] = {"observations": [obs.astype(float)], "rewards": []}
    for _ in range(5):
        obs, reward, *_ = env.step(rng.integers(0, 27, env.count))
        rows["observations"].append(obs.astype(float))
        rows["rewards"].append(float(reward))
    return to_jsonable(rows)


def main() -> int:
    """Writes tests/golden/env.json and runs.json."""
    (GOLDEN / "env.json").write_text(json.dumps(env_record(), indent=1) + "\n")
    runs = {}
    for name, variant, scheme in cases():
        runs[f"{name}/{variant}/{scheme}"] = run_record(name, variant, scheme)
        print(name, variant, scheme, runs[f"{name}/{variant}/{scheme}"]["status"], file=sys.stderr)
    (GOLDEN / "runs.json").write_text(json.dumps(runs, indent=1, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
