"""Toy case space and case functions for the batch evaluator's tests and benchmark (no MuJoCo; ~0.05-0.2 s each).

Importable as `tests.helpers.batch_toy` (from the repository root) or by path
(`tests/helpers/batch_toy.py:sleep_case`). The space
mirrors the contract of `aam_mujoco.batch.cases`: SCHEMES, PARAMETERS, scenario_names() and case functions that take a
case dict and return a JSON-able dict with a "metrics" table.
"""

from __future__ import annotations

import hashlib
import json
import os
import time

import numpy as np

SCHEMES = ("fixed", "dqn", "dt", "predetermined", "no_comm")
PARAMETERS = {
    "sim.layers": int,
    "sim.atoms_per_layer": int,
    "sim.thickness_m": float,
    "twin.sync_every": int,
    "obstacles.count": int,
    "toy.sleep_s": float,
    "toy.work": int,
    "toy.fail_seed": int,
    "toy.log": str,
    "disturbances.wind": list,
}


def scenario_names() -> list[str]:
    """The toy scenarios."""
    return ["three_obstacles", "five_obstacles", "toy"]


def _rng(case: dict) -> np.random.Generator:
    """A generator seeded from the case's seed and the hash of its scenario, scheme and params (not its id)."""
    key = json.dumps([case["scenario"], case["scheme"], case["params"]], sort_keys=True).encode()
    return np.random.default_rng([case["seed"], int.from_bytes(hashlib.sha256(key).digest()[:4], "little")])


def metrics_of(case: dict) -> dict:
    """The deterministic toy result of a case (what every toy case function returns for it)."""
    rng = _rng(case)
    sync = case["params"].get("twin.sync_every", 10)
    return {
        "metrics": {
            "sum_rate": float(10.0 + rng.normal() + 0.1 * sync),
            "collisions": int(rng.integers(0, 3)),
            "arrived": bool(rng.random() < 0.8),
            "separation": {"min": float(rng.uniform(5.0, 30.0))},
            "rates": rng.uniform(0.0, 4.0, size=3).tolist(),
            "label": case["scheme"],
        },
        "series": rng.normal(size=20).tolist(),
    }


def sleep_case(case: dict) -> dict:
    """Sleeps params["toy.sleep_s"] (default 0.1 s) and returns `metrics_of(case)`."""
    time.sleep(case["params"].get("toy.sleep_s", 0.1))
    return metrics_of(case)


def busy_case(case: dict) -> dict:
    """Does a fixed amount of pure-Python CPU work, params["toy.work"] rounds (default 5000, ~0.15 s on one free
    core), and returns `metrics_of(case)`: a CPU-bound case for speed-up measurements."""
    x = 0
    for _ in range(case["params"].get("toy.work", 5000)):
        x += sum(i * i for i in range(1000))
    return metrics_of(case)


def failing_case(case: dict) -> dict:
    """Raises ValueError for the seed params["toy.fail_seed"] (default 1), else behaves as `sleep_case`."""
    if case["seed"] == case["params"].get("toy.fail_seed", 1):
        raise ValueError(f"toy failure for seed {case['seed']}")
    return sleep_case(case)


def diverging_case(case: dict) -> dict:
    """As `sleep_case`, but the seed params["toy.fail_seed"] (default 1) reports a diverged flight: its (partial)
    metrics with "status": "diverged", as `aam_mujoco.batch.cases.run_case` does."""
    out = sleep_case(case)
    if case["seed"] == case["params"].get("toy.fail_seed", 1):
        out.update(status="diverged", message="toy divergence")
    return out


def counting_case(case: dict) -> dict:
    """Appends "<id> <pid>" to the file params["toy.log"] when it starts, then behaves as `sleep_case`."""
    fd = os.open(case["params"]["toy.log"], os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, f"{case['id']} {os.getpid()}\n".encode())
    finally:
        os.close(fd)
    return sleep_case(case)


def crashing_case(case: dict) -> dict:
    """Kills its own process (no exception, no cleanup) for the seed params["toy.fail_seed"] (default 1), else
    behaves as `sleep_case`: a worker that dies, as a segfault in a native library would."""
    if case["seed"] == case["params"].get("toy.fail_seed", 1):
        os._exit(3)
    return sleep_case(case)


run_case = sleep_case
"""The space's default case function, as in `aam_mujoco.batch.cases.run_case`."""


def scenario_file_case(case: dict) -> dict:
    """Reads the case's scenario file (a path) and returns its slots as the metric (a resumed batch that mixed two
    versions of the file would average two values)."""
    import tomllib

    with open(case["scenario"], "rb") as fh:
        table = tomllib.load(fh)
    return {"metrics": {"slots": float(table["time"]["slots"])}}
