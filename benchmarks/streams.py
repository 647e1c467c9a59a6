"""What bounds a scheduled fleet's rates: the SIM's sum rate against the number of streams served at once.

The fleet scenario (``benchmarks/scenarios/fleet100.toml``, a grid of 100, K = 16 meta-atoms per layer as in the
scheduled rows of ``scale.py``) at its first slot's positions, and the same grid moved along the corridor until its
centre is 1 and 2 km past the station (horizontally): for n = 1, 2, 4, 8, 13, 16 streams, three random sets of n
eVTOLs, each optimised from a cold start (3 seeded restarts, the station's objective and method, n antennas).
Printed: the sum rate per slot (mean over the sets, and the least) and what it gives each of the 100 eVTOLs when
the slots are shared fairly (sum / 100: the per-eVTOL mean rate at equal shares). The station's own setting, n = 16
antennas, is the baseline row. With every eVTOL served in at least one slot in eight (``served_fraction_per_evtol``
>= 0.125), at least 13 of the 100 are served per slot on average, which bounds the per-eVTOL mean by the n = 13
row. ``--json`` prints one JSON object; ``--quick``: one set per n, the first slot's positions only.

    PYTHONPATH=. .venv/bin/python benchmarks/streams.py [--quick] [--json]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scale import fleet  # noqa: E402

from aam_mujoco.comm.channel import SimChannel  # noqa: E402
from aam_mujoco.comm.optimize import optimize_joint  # noqa: E402
from aam_mujoco.flight.step import Flight  # noqa: E402

STREAMS = (1, 2, 4, 8, 13, 16)
FLEET_SIZE = 100


def sum_rates(positions: np.ndarray, config, n: int, seeds: int, rng: np.random.Generator) -> list[float]:
    """Sum rate (bit/s/Hz) of ``seeds`` random sets of n of ``positions`` (C, 3), each cold-optimised on n streams."""
    cfg = config.at_station(0, n)
    channel = SimChannel(cfg)
    out = []
    for _ in range(seeds):
        chosen = np.sort(rng.choice(positions.shape[0], n, replace=False))
        sol = optimize_joint(channel, positions[chosen][None], objective=cfg.objective,
                             phase_method=cfg.joint_method, restarts=3, seed=int(rng.integers(2**31)))
        out.append(float(np.asarray(sol.rates).sum()))
    return out


def run(quick: bool) -> dict:
    """Every (distance, n) cell: the mean sum rate over the sets and the per-eVTOL share."""
    sc = fleet(FLEET_SIZE, antennas=16, atoms=16)
    grid = np.asarray(Flight(sc, visual=False).world.positions, dtype=float)     # the first slot's positions
    station = np.asarray(sc.sim.station, dtype=float)
    centre = grid.mean(axis=0)
    along = np.asarray(sc.corridor.points[1]) - np.asarray(sc.corridor.points[0])
    along = along / np.linalg.norm(along)
    rng = np.random.default_rng(0)
    rows = []
    t0 = time.process_time()
    for target in ((None,) if quick else (None, 1000.0, 2000.0)):
        shift = 0.0 if target is None else target - float((centre - station) @ along)     # centre past B
        q = grid + shift * along
        dist = float(np.linalg.norm(q.mean(axis=0) - station))
        for n in STREAMS:
            sums = sum_rates(q, sc.sim, n, 1 if quick else 3, rng)
            rows.append({"centre_distance_m": dist, "streams": n, "sum_rate_bps_hz": float(np.mean(sums)),
                         "sum_rate_min_bps_hz": float(np.min(sums)), "per_evtol_share_bps_hz":
                         float(np.mean(sums)) / FLEET_SIZE, "baseline": n == 16})
    return {"benchmark": "streams", "quick": quick, "scenario": "fleet100.toml", "atoms_per_layer": 16,
            "cpu_s": time.process_time() - t0, "python": platform.python_version(), "rows": rows}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one set per n, the first slot's positions only")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    args = parser.parse_args()
    res = run(args.quick)
    if args.json:
        print(json.dumps(res))
        return
    print(f"SIM sum rate against the streams served at once (fleet100 grid, K = 16; {res['cpu_s']:.0f} CPU s)")
    print(f"{'centre to station':>18} {'streams':>8} {'sum rate':>9} {'(least)':>8} {'per eVTOL share':>16}")
    for r in res["rows"]:
        mark = "  <- the station's 16 antennas (baseline)" if r["baseline"] else ""
        print(f"{r['centre_distance_m']:>16.0f} m {r['streams']:>8d} {r['sum_rate_bps_hz']:>9.3f} "
              f"{r['sum_rate_min_bps_hz']:>8.3f} {r['per_evtol_share_bps_hz']:>16.4f}{mark}")


if __name__ == "__main__":
    main()
