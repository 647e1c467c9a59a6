"""Benchmark: joint SIM optimisation (aam_mujoco.comm.optimize_joint) to convergence, Armijo (Alg. 3) vs L-BFGS.

For each (L, K) it runs, on N slots of a straight corridor (y = 100 m, z = 100 m, x from −800 m to 800 m, three
eVTOLs 40 m apart, station at the origin), in the same run:

* the baseline: Alg. 3 under the old cap of 30 rounds (``max_iter=30``), which large surfaces hit unconverged;
* ``phase_method="armijo"`` (Alg. 3, the paper's method) and ``phase_method="lbfgs"`` (batched L-BFGS on the same
  exact gradient), both stopping on the tolerance (the default ``max_iter`` is only a safety cap);

and reports rounds to convergence (max and mean over slots), the fraction of slots converged, the mean slot sum
rate at convergence against the rate at the old cap, and the time per slot. For the paper's setting (L = 5, K = 4,
N = 30) it also times the slot-by-slot loop (the batching baseline) and checks that it gives identical results.
BLAS is pinned to one thread (one core); times are the best of ``repeats`` runs.

    python benchmarks/sim.py            # K = 4, 16, 64, 100 with L = 5 and 7, N = 30 slots (several minutes)
    python benchmarks/sim.py --quick    # paper setting, then K = 16, 64, 100 with L = 5 on 2 slots (< 1 minute)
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

OLD_CAP = 30
METHODS = ("armijo", "lbfgs")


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


def summary(res, seconds: float, slots: int) -> dict:
    return {
        "s": seconds, "ms_per_slot": 1e3 * seconds / slots, "rounds_max": int(res.iterations.max()),
        "rounds_mean": float(res.iterations.mean()), "converged_fraction": float(res.converged.mean()),
        "mean_slot_sum_rate": float(res.slot_sum_rates.mean()),
    }


def case(layers: int, atoms: int, slots: int, repeats: int, loop: bool) -> dict:
    channel = SimChannel(SimConfig(layers=layers, atoms_per_layer=atoms))
    q = corridor(slots, channel.M)
    optimize_joint(channel, q[:1])                                      # warm-up
    row: dict = {"layers": layers, "atoms_per_layer": atoms, "antennas": channel.M, "slots": slots}
    t, res = best_time(lambda: optimize_joint(channel, q, max_iter=OLD_CAP), repeats)
    row["old_cap"] = summary(res, t, slots)
    for method in METHODS:
        t, res = best_time(lambda m=method: optimize_joint(channel, q, phase_method=m), repeats)
        row[method] = summary(res, t, slots)
        if loop and method == "armijo":
            t_loop, per = best_time(lambda: [optimize_joint(channel, q[i:i + 1]) for i in range(slots)], repeats)
            row["slot_loop_s"] = t_loop
            row["identical"] = all(np.array_equal(r.theta[0], res.theta[i]) and np.array_equal(r.p[0], res.p[i])
                                   for i, r in enumerate(per))
    row["lbfgs_speedup"] = row["armijo"]["s"] / row["lbfgs"]["s"]
    return row


def print_table(report: dict) -> None:
    print(f"SIM joint optimisation to convergence, M = 3, one BLAS thread (numpy {report['numpy']}); "
          f"old cap = {OLD_CAP} rounds (baseline, same run)")
    print(f"{'L':>2} {'K':>4} {'N':>3} | {'old cap: rate':>13} {'conv':>5} {'ms/slot':>8} | "
          f"{'armijo: rounds':>14} {'rate':>8} {'ms/slot':>8} | {'lbfgs: rounds':>13} {'rate':>8} {'ms/slot':>8} | "
          f"{'speed-up':>8}")
    for r in report["cases"]:
        c, a, b = r["old_cap"], r["armijo"], r["lbfgs"]
        print(f"{r['layers']:>2} {r['atoms_per_layer']:>4} {r['slots']:>3} | {c['mean_slot_sum_rate']:>13.4f} "
              f"{c['converged_fraction']:>5.2f} {c['ms_per_slot']:>8.1f} | "
              f"{a['rounds_max']:>6} (mean {a['rounds_mean']:>4.1f}) {a['mean_slot_sum_rate']:>8.4f} "
              f"{a['ms_per_slot']:>8.1f} | {b['rounds_max']:>5} (mean {b['rounds_mean']:>4.1f}) "
              f"{b['mean_slot_sum_rate']:>8.4f} {b['ms_per_slot']:>8.1f} | {r['lbfgs_speedup']:>7.1f}x")
    paper = report["cases"][0]
    print(f"paper setting (L=5, K=4, N={paper['slots']}), Armijo to convergence: {report['paper_setting_s']:.3f} s "
          f"(aim < 0.5 s: {'met' if report['paper_setting_under_0_5_s'] else 'missed'}); slot-by-slot loop "
          f"{paper['slot_loop_s']:.3f} s, identical: {paper['identical']}")
    unconverged = [f"L={r['layers']} K={r['atoms_per_layer']}" for r in report["cases"]
                   if min(r["armijo"]["converged_fraction"], r["lbfgs"]["converged_fraction"]) < 1.0]
    print("every slot converged on its tolerance" if not unconverged else f"unconverged slots in {unconverged}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="paper setting + K = 16, 64, 100 (L = 5) on 2 slots")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    if args.quick:
        grid = [(5, 4, 30), (5, 16, 2), (5, 64, 2), (5, 100, 2)]
    else:
        grid = [(5, 4, 30), (7, 4, 30)] + [(layers, k, 30) for k in (16, 64, 100) for layers in (5, 7)]
    rows = [case(layers, atoms, slots, repeats=(3 if args.quick else 5) if atoms == 4 else 1,
                 loop=(layers, atoms) == (5, 4))
            for layers, atoms, slots in grid]
    paper = rows[0]
    report = {
        "benchmark": "sim_joint_convergence_armijo_vs_lbfgs",
        "python": platform.python_version(), "numpy": np.__version__,
        "blas_threads": os.environ["OPENBLAS_NUM_THREADS"], "quick": args.quick, "old_cap_rounds": OLD_CAP,
        "cases": rows, "paper_setting_s": paper["armijo"]["s"],
        "paper_setting_under_0_5_s": paper["armijo"]["s"] < 0.5,
        "all_converged": all(min(r["armijo"]["converged_fraction"], r["lbfgs"]["converged_fraction"]) == 1.0
                             for r in rows),
    }
    if args.json:
        print(json.dumps(report))
    else:
        print_table(report)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
