"""Benchmark: batched joint SIM optimisation (aam_mujoco.comm.optimize_joint) against a per-slot Python loop.

For each configuration it times ``optimize_joint`` over N slots of a straight corridor (y = 100 m, z = 100 m,
x from −800 m to 800 m, three eVTOLs 40 m apart, station at the origin) and, in the same run, the same
optimisation called slot by slot in a Python loop; it reports wall time, time per slot, the speed-up and whether
both give identical results. BLAS is pinned to one thread (one core).

    python benchmarks/sim.py            # paper setting + K = 16, 64, 100 with L = 5 and 7
    python benchmarks/sim.py --quick    # paper setting + K = 16, 64 with L = 5, fewer rounds (< 1 minute)
    python benchmarks/sim.py --json     # one JSON object with the same figures
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from aam_mujoco.comm import SimChannel, SimConfig, optimize_joint  # noqa: E402


def corridor(n: int, m: int = 3) -> np.ndarray:
    """Positions (n, m, 3): a platoon 40 m apart flying along x at y = 100 m, z = 100 m."""
    q = np.zeros((n, m, 3))
    q[:, :, 0] = np.linspace(-800.0, 800.0, n)[:, None] + 40.0 * (np.arange(m) - (m - 1) / 2.0)
    q[:, :, 1] = 100.0
    q[:, :, 2] = 100.0
    return q


def best_time(fn, repeats: int) -> tuple[float, object]:
    best, out = np.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def case(layers: int, atoms: int, slots: int, options: dict, repeats: int) -> dict:
    channel = SimChannel(SimConfig(layers=layers, atoms_per_layer=atoms))
    q = corridor(slots, channel.M)
    optimize_joint(channel, q[:1], **options)                           # warm-up
    t_batch, res = best_time(lambda: optimize_joint(channel, q, **options), repeats)

    def loop():
        return [optimize_joint(channel, q[i:i + 1], **options) for i in range(slots)]

    t_loop, per = best_time(loop, 1 if atoms >= 64 else repeats)
    same = all(np.array_equal(r.theta[0], res.theta[i]) and np.array_equal(r.p[0], res.p[i])
               for i, r in enumerate(per))
    return {
        "layers": layers, "atoms_per_layer": atoms, "antennas": channel.M, "slots": slots,
        "batched_s": t_batch, "batched_per_slot_ms": 1e3 * t_batch / slots,
        "loop_s": t_loop, "loop_per_slot_ms": 1e3 * t_loop / slots, "speedup": t_loop / t_batch,
        "identical": bool(same), "mean_slot_sum_rate": float(res.slot_sum_rates.mean()),
        "rounds_max": int(res.iterations.max()), "converged_fraction": float(res.converged.mean()),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer and smaller cases (< 1 minute)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    slots = 30
    if args.quick:
        grid = [(5, 4), (5, 16), (5, 64)]
        big = {"max_iter": 10, "phase_iter": 20}
    else:
        grid = [(5, 4), (5, 16), (7, 16), (5, 64), (7, 64), (5, 100), (7, 100)]
        big = {}
    rows = []
    for layers, atoms in grid:
        options = {} if atoms == 4 else big
        rows.append(case(layers, atoms, slots, options, repeats=5 if atoms == 4 else 1) | {"options": options})
    paper = rows[0]
    report = {
        "benchmark": "sim_joint_batched_vs_slot_loop",
        "python": platform.python_version(), "numpy": np.__version__,
        "blas_threads": os.environ["OPENBLAS_NUM_THREADS"],
        "quick": args.quick, "cases": rows,
        "paper_setting_s": paper["batched_s"], "paper_setting_under_0_5_s": paper["batched_s"] < 0.5,
    }
    k100 = [r for r in rows if r["atoms_per_layer"] == 100]
    if k100:
        report["speedup_at_K100_min"] = min(r["speedup"] for r in k100)
    if args.json:
        print(json.dumps(report))
        return 0
    print(f"SIM joint optimisation, N = {slots} slots, M = 3, one BLAS thread (numpy {np.__version__})")
    print(f"{'L':>2} {'K':>4} {'batched s':>10} {'ms/slot':>8} {'loop s':>8} {'ms/slot':>8} {'speedup':>8} "
          f"{'same':>5} {'rate/slot':>9} {'rounds':>6}")
    for r in rows:
        print(f"{r['layers']:>2} {r['atoms_per_layer']:>4} {r['batched_s']:>10.3f} {r['batched_per_slot_ms']:>8.2f} "
              f"{r['loop_s']:>8.3f} {r['loop_per_slot_ms']:>8.2f} {r['speedup']:>7.1f}x {str(r['identical']):>5} "
              f"{r['mean_slot_sum_rate']:>9.3f} {r['rounds_max']:>6}")
    if big:
        print(f"cases with K > 4 capped at {big}")
    print(f"paper setting (L=5, K=4): {paper['batched_s']:.3f} s (aim < 0.5 s: "
          f"{'met' if paper['batched_s'] < 0.5 else 'missed'})")
    if k100:
        print(f"speed-up at K = 100: {report['speedup_at_K100_min']:.1f}x (aim >= 5x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
