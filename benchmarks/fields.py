"""Cost of one composite-field guidance call, ``fields.acceleration`` (µs per call), against the old code.

New: the compiled field (``guidance/field_kernel.py``, one numba pass over the eVTOLs). Baseline, measured in the
same run: ``benchmarks/baselines/fields_old.py``, a frozen copy of the numpy field before it was composed of its term
functions (commit c1ee980: inline terms, a dense and a sparse separation chosen at 40 eVTOLs).
Old and new are timed alternately in CPU time of this process (``time.process_time``, so that other jobs on a
shared machine count less; the minimum of the repeats) and their accelerations compared. States: the
five_obstacles platoon (M = 3) at its entry, 250 m in (bypass active), beside an obstacle and without obstacles;
M = 10 in a triangle at the bypass; fleets of M = 100 and 300 in the fleet100 grid (communication off, as shipped
in benchmarks/scenarios/fleet100.toml, and on; ``_pairs``: the new field given the flight's neighbour pairs, as
``flight/`` can pass them, the old one querying its own); M = 3 and 10 with communication off (the new field's pairs
from the k-d tree, the old one's dense). Then the first call in a fresh interpreter (s): with an empty numba cache
(the cold compile), with the cache it left, and the old field's; numba's own start-up apart.

    python benchmarks/fields.py [--quick] [--json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import time
import timeit
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from aam_mujoco import scenario as S  # noqa: E402
from aam_mujoco.guidance import fields as F  # noqa: E402
from aam_mujoco.guidance.corridor import Corridor  # noqa: E402
from aam_mujoco.guidance.geometry import close_pairs  # noqa: E402
from benchmarks.baselines import fields_old as OLD  # noqa: E402

FLEET = Path(__file__).resolve().parent / "scenarios" / "fleet100.toml"


def _old_params(p: F.FieldParams) -> OLD.FieldParams:
    """The old field's parameters: the same values (it has no ``com_neighbours``: its communication term is the
    paper's sum over all pairs, which the new field computes with ``com_neighbours = 0``)."""
    known = {f.name for f in dataclasses.fields(OLD.FieldParams)}
    return OLD.FieldParams(**{f.name: getattr(p, f.name) for f in dataclasses.fields(p) if f.name in known})


def platoon_cases() -> dict[str, tuple]:
    """(q, v, gains, corridor, params, centres, radii, lanes, active) of the M = 3 and M = 10 states."""
    scn = S.load("five_obstacles", with_sim=False)
    cor, p = scn.build_corridor(), scn.fields
    entry, _ = scn.entry_exit()
    lanes, v, g = scn.lanes(), scn.initial_velocities(), scn.gains()
    obs = (scn.obstacle_positions(0.0), scn.obstacle_radii(), scn.obstacle_active(0.0))
    lanes10 = Corridor.lane_offsets(10, 25.0, "triangle")
    q10, v10 = cor.lane_points(np.zeros(10), lanes10) + [250.0, 0.0, 0.0], np.tile(v[:1], (10, 1))
    off = dataclasses.replace(p, c_com=0.0)
    return {
        "M3_O5_entry": (entry, v, g, cor, p, obs[0], obs[1], lanes, obs[2]),
        "M3_O5_bypass": (entry + [250.0, 0.0, 0.0], v, g, cor, p, obs[0], obs[1], lanes, obs[2]),
        "M3_O5_beside": (entry + [800.0, 0.0, 60.0], v, g, cor, p, obs[0], obs[1], lanes, obs[2]),
        "M3_O0": (entry, v, g, cor, p, None, None, lanes, None),
        "M10_O5_bypass": (q10, v10, np.ones((10, 3)), cor, p, obs[0], obs[1], lanes10, obs[2]),
        "M3_O5_bypass_nocom": (entry + [250.0, 0.0, 0.0], v, g, cor, off, obs[0], obs[1], lanes, obs[2]),
        "M10_O5_bypass_nocom": (q10, v10, np.ones((10, 3)), cor, off, obs[0], obs[1], lanes10, obs[2]),
    }


def fleet_cases(counts: tuple[int, ...] = (100, 300)) -> dict[str, tuple]:
    """The fleet100 grid (10 abreast, 30 m apart) with M members, 200 m in, jittered by 3 m (``_pairs``: with the
    pairs within d_sep given, a tenth element)."""
    scn = S.load(FLEET, with_sim=False)
    cor, p = scn.build_corridor(), dataclasses.replace(scn.fields, c_com=0.0)   # "_com": with the term
    out = {}
    for m in counts:
        lanes = Corridor.lane_offsets(m, scn.platoon.spacing, "grid")
        s = Corridor.entry_arc_lengths(m, scn.platoon.spacing, "grid") + 200.0
        q = cor.lane_points(s, lanes) + np.random.default_rng(m).normal(0.0, 3.0, (m, 3))
        v = np.tile([33.0, 0.0, 0.0], (m, 1))
        for tag, params in (("", p), ("_com", dataclasses.replace(p, c_com=0.002))):
            out[f"M{m}_O0{tag}"] = (q, v, np.ones((m, 3)), cor, params, None, None, lanes, None)
        out[f"M{m}_O0_pairs"] = (*out[f"M{m}_O0"], close_pairs(q, p.d_sep))
    return out


def time_pair(new, old, number: int, repeat: int) -> tuple[float, float]:
    """Minimum µs per call of `new` and of `old`, timed alternately."""
    t_new, t_old = [], []
    for _ in range(repeat):
        t_new.append(timeit.Timer(new, timer=time.process_time).timeit(number))
        t_old.append(timeit.Timer(old, timer=time.process_time).timeit(number))
    return min(t_new) / number * 1e6, min(t_old) / number * 1e6


def measure(name: str, case: tuple, calls: int, repeat: int) -> dict[str, float]:
    q, v, g, cor, p, c, r, ln, act, *given = case
    po, p = _old_params(p), dataclasses.replace(p, com_neighbours=0)     # both: the all-pairs communication sum
    pairs = given[0] if given else None

    def new() -> np.ndarray:
        return F.acceleration(q, v, g, cor, p, c, r, lanes=ln, active=act, pairs=pairs)

    def old() -> np.ndarray:
        return OLD.acceleration(q, v, g, cor, po, c, r, lanes=ln, active=act)

    diff = float(np.max(np.abs(new() - old())))
    assert diff <= 1e-12 * max(1.0, float(np.max(np.abs(old())))), (name, diff)
    number = max(5, calls // q.shape[0])
    t_new, t_old = time_pair(new, old, number, repeat)
    return {f"{name}_new_us": t_new, f"{name}_old_us": t_old, f"{name}_speedup": t_old / t_new,
            f"{name}_max_abs_diff": diff}


def first_call() -> dict[str, float]:
    """Seconds of this interpreter's first numba call (``util.jit.nan_max``: numba's start-up, which every kernel
    shares), then of its first call of the new and of the old field (M = 3, five obstacles)."""
    from aam_mujoco.util.jit import nan_max

    q, v, g, cor, p, c, r, ln, act = platoon_cases()["M3_O5_bypass"]
    po = _old_params(p)
    t0 = time.perf_counter()
    nan_max(1.0, 2.0)
    t1 = time.perf_counter()
    F.acceleration(q, v, g, cor, p, c, r, lanes=ln, active=act)
    t2 = time.perf_counter()
    OLD.acceleration(q, v, g, cor, po, c, r, lanes=ln, active=act)
    return {"numba_start": t1 - t0, "new": t2 - t1, "old": time.perf_counter() - t2}


def compile_seconds() -> dict[str, float]:
    """First calls in fresh interpreters sharing one empty numba cache: cold (compiles), then cached (loads)."""
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        for tag in ("cold", "cached"):
            run = subprocess.run([sys.executable, __file__, "--first-call"], env=env, check=True, capture_output=True,
                                 text=True)
            first = json.loads(run.stdout)
            out[f"first_call_{tag}_s"] = first["new"]
            out[f"numba_start_{tag}_s"] = first["numba_start"]
            out[f"first_call_{tag}_old_s"] = first["old"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repetitions (well under a minute)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--first-call", action="store_true", help=argparse.SUPPRESS)    # compile_seconds' child
    args = ap.parse_args()
    if args.first_call:
        print(json.dumps(first_call()))
        return
    calls, repeat = (600, 3) if args.quick else (3000, 7)
    cases = {**platoon_cases(), **fleet_cases()}
    out: dict[str, float] = {}
    for name, case in cases.items():
        out.update(measure(name, case, calls, repeat))
    out.update(compile_seconds())
    if args.json:
        print(json.dumps(out))
        return
    print(f"{'state':20s} {'new':>10s} {'old (baseline)':>15s} {'speed-up':>9s} {'max |new - old|':>16s}")
    for name in cases:
        print(f"{name:20s} {out[f'{name}_new_us']:7.1f} us {out[f'{name}_old_us']:12.1f} us "
              f"{out[f'{name}_speedup']:8.2f}x {out[f'{name}_max_abs_diff']:16.2e}")
    for tag in ("cold", "cached"):
        print(f"first call, numba cache {tag + ':':8s} {out[f'first_call_{tag}_s']:6.2f} s after numba's start-up "
              f"{out[f'numba_start_{tag}_s']:.2f} s (old field: {out[f'first_call_{tag}_old_s']:.3f} s)")


if __name__ == "__main__":
    main()
