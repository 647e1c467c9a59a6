"""Benchmark: env steps per second (one step = one 2 s slot) of the RL envs, with and without the SIM.

In one run, on one scenario (default three_obstacles, M = 3), random actions, the same seeds:

* baselines: today's single env (``gym.make``), and ``gym.make_vec`` with ``vectorization_mode="sync"`` and
  ``"async"`` (N sub-processes; on 2 cores async gains nothing beyond 2);
* the batched vector env (``vectorization_mode="vector_entry_point"``: N platoons in one MuJoCo world).

Each figure is env steps per second (sub-env steps: N per vector step) after one warm-up step, per wall-clock second
and (``_cpu``) per CPU second of this process (what a shared machine does not distort), and the CPU µs per eVTOL
physics step of the batched env. BLAS is pinned to one thread.

    python benchmarks/envs.py            # N = 64 batched (and sync), async N = 2, 8 vector steps each
    python benchmarks/envs.py --quick    # N = 64 batched, N = 8 sync, 3 vector steps (< 1 minute)
    python benchmarks/envs.py --json     # one JSON object with the same figures
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import gymnasium as gym  # noqa: E402

import aam_mujoco.envs  # noqa: E402,F401


def _env_id(scenario: str, comm: bool) -> str:
    camel = "".join(p.capitalize() for p in scenario.split("_"))
    return f"aam_mujoco/CorridorFields{'' if comm else 'NoComm'}-{camel}-v0"


def single(env_id: str, steps: int, slots: int) -> tuple[float, float]:
    """Env steps per second of one gym.make env (reset when an episode ends): per wall second, per CPU second."""
    env = gym.make(env_id, slots=slots)
    env.reset(seed=0)
    env.action_space.seed(0)
    env.step(env.action_space.sample())
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        *_, term, trunc, _ = env.step(env.action_space.sample())
        if term or trunc:
            env.reset()
    rate = (steps / (time.perf_counter() - t0), steps / (time.process_time() - c0))
    env.close()
    return rate


def vector(env_id: str, n: int, mode: str, steps: int, slots: int) -> tuple[float, float]:
    """Sub-env steps per second of gym.make_vec(num_envs=n, vectorization_mode=mode): per wall second, per CPU
    second of this process (async: its workers' CPU is not counted)."""
    envs = gym.make_vec(env_id, num_envs=n, vectorization_mode=mode, slots=slots)
    envs.reset(seed=0)
    rng = np.random.default_rng(0)
    shape = (n,) + envs.single_action_space.shape
    envs.step(rng.integers(0, 27, shape))
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        envs.step(rng.integers(0, 27, shape))
    rate = (n * steps / (time.perf_counter() - t0), n * steps / (time.process_time() - c0))
    envs.close()
    return rate


def main(argv: list[str] | None = None) -> int:
    """Prints the figures (and --json one object of them)."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--scenario", default="three_obstacles")
    ap.add_argument("--envs", type=int, default=64, help="N of the batched env")
    ap.add_argument("--slots", type=int, default=30, help="episode length (autoresets happen within the run)")
    args = ap.parse_args(argv)
    steps = 3 if args.quick else 8
    n_sync = 8 if args.quick else args.envs
    out: dict = {"scenario": args.scenario, "N": args.envs, "vector_steps": steps, "python": platform.python_version()}
    for comm in (False, True):
        key = "sim" if comm else "no_sim"
        env_id = _env_id(args.scenario, comm)
        runs = {"single": single(env_id, steps, args.slots),
                f"sync_N{n_sync}": vector(env_id, n_sync, "sync", steps, args.slots),
                "batched": vector(env_id, args.envs, "vector_entry_point", steps, args.slots)}
        if not args.quick:
            runs["async_N2"] = vector(env_id, 2, "async", steps, args.slots)
        row = {name: wall for name, (wall, _) in runs.items()}
        row.update({f"{name}_cpu": cpu for name, (_, cpu) in runs.items() if not name.startswith("async")})
        row["batched_over_single"] = row["batched"] / row["single"]
        out[key] = row
    import aam_mujoco.scenario as sc_mod
    from aam_mujoco.util.paths import scenario_path

    sc = sc_mod.load(scenario_path(args.scenario))
    per_slot = sc.time.guidance_per_slot * sc.time.steps_per_guidance
    out["no_sim"]["us_per_evtol_step_cpu"] = 1e6 / (out["no_sim"]["batched_cpu"] * sc.platoon.count * per_slot)
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"{args.scenario}, M = {sc.platoon.count}, batched N = {args.envs}, {steps} vector steps "
          f"(env steps per second)")
    for key in ("no_sim", "sim"):
        row = out[key]
        print(f"  {key:6s}: " + ", ".join(f"{k} {v:.1f}" for k, v in row.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
