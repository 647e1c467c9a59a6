"""The safety filter: its cost, a seeded random stress test, and the shipped scenarios x schemes, each with and
without the filter.

    python benchmarks/safety.py [--quick] [--json] [--part cost|compile|stress|shipped|rss|all] [--scenarios N]
                                [--seeds N] [--workers N]

* cost: one guidance step (sense, field, filter, heading; then the controller and mj_step for each physics step) of
  five_obstacles at M = 3 with the filter and without (the baseline), interleaved, best of repeats; and the
  filter alone (rows + check) against the number of obstacles present (linear in O).
* compile: the safety kernel's cold compile time (a fresh process with an empty numba cache: import, build a
  filter, first call) against the same with the cache it left (the baseline), best of repeats.
* stress: N seeded random scenarios (corridors with 0-3 rounded turns, 1-8 eVTOLs, 0-8 obstacles: static, crossing
  at constant velocity up to 20 m/s from any side, waypoint movers, appearing ones no closer than the filter's
  braking distance plus margin; cross wind up to 5 m/s, gusts up to 3 m/s; gains drawn uniformly from
  [retune.GAIN_MIN, GAIN_MAX] for every eVTOL every slot): contact-free fraction, arrivals, clearance and
  separation quantiles, filter activity, and the seed and reason of every failure.
* rss: peak RSS (resource.getrusage, each case in a fresh process) of 1000 eVTOLs: the filter alone over one slot
  (40 guidance steps; --quick 3) of a dense cluster whose QPs have up to ~1000 rows (the bounded pool, POOL_MAX),
  and one whole slot of the fleet scenario (benchmarks/scenarios/fleet100.toml at M = 1000, headless, no SIM);
  baselines in the same run: the process after its imports and world building, and the fleet slot at M = 100.
* shipped: every shipped scenario x scheme (fixed, dqn, dt, predetermined, no_comm) x seeds with the twin
  comparison's disturbances (twin.COMPARE_DISTURBANCES): contacts and losses of separation.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from aam_mujoco import scenario as S  # noqa: E402
from aam_mujoco.flight import (
    retune,
    runner,  # noqa: E402
)
from aam_mujoco.safety.filter import SafetyConfig  # noqa: E402

SPEED = 33.0        # m/s, the cruise speed used to time the movers and appearances
SCHEMES = ("fixed", "dqn", "dt", "predetermined", "no_comm")
QUICK_SCHEMES = ("fixed", "dt", "no_comm")  # --quick: the fixed gains, the twin, no link


# ------------------------------------------------------------------------------------------------ cost
def _guidance_steps(flight: Any, n: int, gains: np.ndarray) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        flight.guidance_update(gains=gains)
        for _ in range(flight.steps_per_guidance):
            flight.actuate()
            flight.world.step()
    return (time.perf_counter() - t0) / n


class _FilterClock:
    """Time spent inside SafetyFilter.__call__ while installed (a context manager wrapping the class's method)."""

    def __init__(self) -> None:
        self.seconds = 0.0

    def __enter__(self) -> _FilterClock:
        from aam_mujoco.safety.filter import SafetyFilter

        self._call = call = SafetyFilter.__call__

        def timed(filt: Any, *args: Any, **kwargs: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return call(filt, *args, **kwargs)
            finally:
                self.seconds += time.perf_counter() - t0

        SafetyFilter.__call__ = timed
        return self

    def __exit__(self, *exc: Any) -> None:
        from aam_mujoco.safety.filter import SafetyFilter

        SafetyFilter.__call__ = self._call


def cost(repeats: int) -> dict[str, Any]:
    """µs per guidance step over a whole five_obstacles flight (M = 3) with / without the filter (interleaved,
    best of repeats), the filter's share of it (the difference of the two flights, and the time measured inside the
    filter's calls of the filtered flight over the unfiltered step), and the filter alone (rows + check) against the
    obstacles."""
    from aam_mujoco.flight.step import Flight

    sc = S.load("five_obstacles")
    gains = sc.gains()
    steps = sc.time.slots * round(sc.time.slot_s * sc.time.guidance_hz)
    on, off, inside = [], [], []
    for _ in range(repeats):
        for enabled, out in ((True, on), (False, off)):
            flight = Flight(sc, safety=enabled)
            with _FilterClock() as clock:
                out.append(_guidance_steps(flight, steps, gains))
            if enabled:
                inside.append(clock.seconds / steps)
    flight.safety_enabled = True
    per_o = {}
    base = S.load("no_obstacles")
    for O in (0, 4, 8, 16, 32, 64):
        obs = tuple(S.ObstacleConfig(radius=30.0, position=(-600.0 + 1200.0 * k / max(O, 1), 140.0, 100.0))
                    for k in range(O))
        f = Flight(base.replace(obstacles=obs))
        sf = f.safety_filter
        q, v = f.positions, f.velocities
        cp = f.corridor.closest(q)
        c, a, w = f.world.obstacle_positions, f.world.obstacle_active, f.world.obstacle_velocities
        acc = np.zeros((f.count, 3))
        best = math.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            for _ in range(200):
                sf(acc, q, v, c, w, a, cp)
            best = min(best, (time.perf_counter() - t0) / 200)
        per_o[O] = best * 1e6
    step_on, step_off = min(on) * 1e6, min(off) * 1e6
    return {"guidance_step_us_with_filter": step_on, "guidance_step_us_without": step_off,
            "filter_share_of_step": (step_on - step_off) / step_off,
            "filter_us_in_flight": min(inside) * 1e6, "filter_share_in_flight": min(inside) / min(off),
            "filter_us_vs_obstacles": per_o,
            "note": "whole 60 s flight of five_obstacles at M = 3, fixed gains; best of the repeats"}


# ------------------------------------------------------------------------------------------------ rss
_DENSE = """
import json, resource, sys, time
import numpy as np
from aam_mujoco.guidance.corridor import Corridor
from aam_mujoco.safety import filter as F
M = 1000
rng = np.random.default_rng(0)
q = np.column_stack([rng.uniform(-150, 150, M), rng.uniform(-150, 150, M), rng.uniform(60, 160, M)])
v = -0.2 * (q - q.mean(axis=0)) + rng.normal(0.0, 3.0, (M, 3))        # converging: many rows bind
corridor = Corridor([[-2000.0, 0.0, 100.0], [4000.0, 0.0, 100.0]], 400.0)
f = F.SafetyFilter(M, [], a_max=3.5, config=F.SafetyConfig(), separation_m=20.0, body_radius_m=4.7, floor_z=0.0,
                   corridor_radius=400.0)
cp = corridor.closest(q)
seen = {"problems": 0, "max_rows": 0}
real = F.solve_qp
def spy(a0, G, b, a_max):
    seen["problems"] += len(a0); seen["max_rows"] = max(seen["max_rows"], G.shape[1])
    return real(a0, G, b, a_max)
F.solve_qp = spy
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
t0 = time.perf_counter()
for _ in range(int(sys.argv[1])):
    f(np.zeros((M, 3)), q, v, np.zeros((0, 3)), None, None, cp)
print(json.dumps(dict(seen, steps=int(sys.argv[1]), rss_before_mib=before, wall_s=time.perf_counter() - t0,
                      peak_rss_mib=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)))
"""

_SLOT = """
import json, resource, sys, time
sys.path.insert(0, "benchmarks")
import scale
from aam_mujoco.flight.runner import run
from aam_mujoco.flight.step import Flight
sc = scale.fleet(int(sys.argv[1]))
Flight(sc, visual=False)
built = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
t0 = time.perf_counter()
res = run(sc, slots=1, comm=False)
print(json.dumps({"count": sc.platoon.count, "status": res.status, "rss_after_build_mib": built,
                  "wall_s": time.perf_counter() - t0,
                  "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}))
"""


def rss(steps: int) -> dict[str, Any]:
    """Peak RSS (MiB) of `steps` filter calls on a dense cluster of 1000 and of one slot of 1000 (100: baseline)."""
    import os
    import subprocess

    root = Path(__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=str(root))

    def child(code: str, *argv: str) -> dict[str, Any]:
        res = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True, env=env,
                             cwd=root, check=True)
        return json.loads(res.stdout.strip().splitlines()[-1])

    from aam_mujoco.safety.qp import POOL_MAX

    return {"pool_max_rows": POOL_MAX, "dense_filter_1000": child(_DENSE, str(steps)),
            "slot_1000": child(_SLOT, "1000"), "baseline_slot_100": child(_SLOT, "100"), "limit_mib": 4096}


# ------------------------------------------------------------------------------------------------ compile
_FIRST_CALL = """
import time
t0 = time.perf_counter()
import numpy as np
from aam_mujoco.guidance.corridor import Corridor
from aam_mujoco.safety.filter import SafetyConfig, SafetyFilter
corridor = Corridor([[-2000.0, 0.0, 100.0], [4000.0, 0.0, 100.0]], 150.0)
f = SafetyFilter(3, [50.0], a_max=3.5, config=SafetyConfig(), separation_m=20.0, body_radius_m=4.7, floor_z=0.0,
                 corridor_radius=150.0)
q = np.array([[0.0, 0.0, 100.0], [30.0, 0.0, 100.0], [0.0, 40.0, 100.0]])
v = np.tile([30.0, 0.0, 0.0], (3, 1))
f(np.zeros((3, 3)), q, v, np.array([[300.0, 0.0, 100.0]]), None, None, corridor.closest(q), np.ones((3, 3)))
print(time.perf_counter() - t0)
"""


def compile_time(repeats: int) -> dict[str, Any]:
    """Seconds from import to the first filtered command in a fresh process: cold (empty numba cache) and warm."""
    import os
    import subprocess
    import tempfile

    root = str(Path(__file__).resolve().parents[1])
    cold, warm = [], []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as cache:
            env = dict(os.environ, NUMBA_CACHE_DIR=cache, PYTHONPATH=root)
            for out in (cold, warm):
                run = subprocess.run([sys.executable, "-c", _FIRST_CALL], env=env, capture_output=True, text=True,
                                     check=True)
                out.append(float(run.stdout.strip().splitlines()[-1]))
    return {"first_call_s_cold_cache": min(cold), "first_call_s_warm_cache": min(warm),
            "compile_s": min(cold) - min(warm), "note": "import + filter + first call at M = 3, fresh process"}


# ------------------------------------------------------------------------------------------------ stress
def _corridor(rng: np.random.Generator) -> list[list[float]]:
    pts = [np.array([0.0, 0.0, 100.0])]
    heading = 0.0
    for leg in range(int(rng.integers(1, 5))):
        if leg:
            heading += rng.choice([-1.0, 1.0]) * math.radians(rng.uniform(10.0, 35.0))
        length = rng.uniform(450.0, 750.0)
        pts.append(pts[-1] + length * np.array([math.cos(heading), math.sin(heading), 0.0]))
    return [p.tolist() for p in pts]


def _obstacle(rng: np.random.Generator, corridor: Any, kind: str, margin: float, abar: float) -> dict[str, Any]:
    s = rng.uniform(300.0, corridor.length - 100.0)
    _, h, w = (x[0] for x in corridor.frame_at(np.array([s])))
    centre = corridor.point_at(np.array([s]))[0]
    r = float(rng.uniform(20.0, 60.0))
    u, z = rng.uniform(-0.6, 0.6, 2) * corridor.radius
    point = centre + u * h + z * w
    if kind == "static":
        return {"radius": r, "position": point.tolist()}
    ang = rng.uniform(0.0, 2.0 * math.pi)
    side = math.cos(ang) * h + math.sin(ang) * w               # any side, across the corridor
    arrive = s / SPEED
    if kind == "crossing":
        vel = rng.uniform(5.0, 20.0) * side
        return {"radius": r, "position": (point - vel * arrive).tolist(), "velocity": vel.tolist()}
    if kind == "waypoints":
        speed = float(rng.uniform(5.0, 15.0))
        a, b = point - 200.0 * side, point + 200.0 * side
        return {"radius": r, "waypoints": [a.tolist(), b.tolist()], "speed": speed}
    ahead = SPEED**2 / (2.0 * abar) + r + 5.0 + margin + rng.uniform(0.0, 150.0)     # braking distance + margin
    return {"radius": r, "position": point.tolist(), "appear_time": max(0.0, (s - ahead) / SPEED)}


def random_table(seed: int, safety: bool) -> dict[str, Any]:
    """The seeded random scenario table of the stress test."""
    from aam_mujoco.guidance.corridor import Corridor

    rng = np.random.default_rng(seed)
    pts = _corridor(rng)
    corridor = Corridor(pts, 150.0, 500.0)
    count = int(rng.integers(1, 9))
    cfg = SafetyConfig(enabled=safety)
    abar = cfg.brake_fraction * 3.5
    kinds = rng.choice(["static", "crossing", "waypoints", "appearing"], int(rng.integers(0, 9)))
    obstacles = [_obstacle(rng, corridor, str(k), cfg.margin_m, abar) for k in kinds]
    wind_dir = rng.uniform(0.0, 2.0 * math.pi)
    wind = rng.uniform(0.0, 5.0) * np.array([math.cos(wind_dir), math.sin(wind_dir), 0.0])
    slots = int(math.ceil((corridor.length / SPEED + 12.0) / 2.0))
    return {"name": f"stress{seed}", "seed": seed, "corridor": {"points": pts, "radius": 150.0, "corner_radius": 500.0},
            "time": {"slots": slots, "slot_s": 2.0, "physics_dt": 0.01, "guidance_hz": 20.0},
            "platoon": {"count": count, "spacing": float(rng.uniform(30.0, 40.0)),
                        "formation": "line" if count <= 4 or rng.random() < 0.5 else "triangle"},
            "fields": {"d_com": 90.0}, "obstacles": obstacles, "safety": {"enabled": safety},
            "sim": {"antennas": count},
            "disturbances": {"wind": wind.tolist(), "gust_std": float(rng.uniform(0.0, 3.0))}}


def stress_case(seed: int, safety: bool) -> dict[str, Any]:
    """One stress run: {seed, safety, status, contacts, arrived, clearance, separation, filter, why}."""
    table = random_table(seed, safety)
    try:
        sc = S.from_dict(table, source=f"stress{seed}")
    except S.ScenarioError as err:
        return {"seed": seed, "safety": safety, "status": "invalid", "why": str(err)}
    rng = np.random.default_rng(10_000 + seed)
    M = sc.platoon.count

    def random_gains(flight: Any, gains: np.ndarray, slot: int) -> np.ndarray:
        return rng.uniform(retune.GAIN_MIN, retune.GAIN_MAX, (M, 3))

    try:
        result = runner.run(sc, comm=False, policy=random_gains)
    except runner.DivergenceError as err:
        result = err.result
    m = result.metrics
    why = "; ".join(f"t={c['time_s']:.1f}s eVTOL {c['evtol']} hit {c['other']} at {c['closing_speed_mps']:.1f} m/s"
                    for c in m["contacts"][:3]) or (result.message if result.status == "diverged" else "")
    return {"seed": seed, "safety": safety, "status": result.status, "contacts": len(m["contacts"]),
            "evtols": M, "arrived": int(sum(m["arrived"])), "clearance": m["min_obstacle_clearance_m"],
            "separation": m["min_separation_m"], "losses_of_separation": len(m["losses_of_separation"]),
            "filter_active_fraction": m["filter_active_fraction"], "filter_fallbacks": m["filter_fallbacks"],
            "filter_mean_correction_mps2": m["filter_mean_correction_mps2"], "why": why}


def _q(values: list[float | None]) -> dict[str, float | None]:
    x = np.array([v for v in values if v is not None], dtype=float)
    if not x.size:
        return {"min": None, "p5": None, "median": None}
    return {"min": float(x.min()), "p5": float(np.percentile(x, 5)), "median": float(np.median(x))}


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The stress figures of one setting (filter on or off)."""
    valid = [r for r in rows if r["status"] != "invalid"]
    free = [r for r in valid if r["contacts"] == 0 and r["status"] != "diverged"]
    out = {"scenarios": len(valid), "contact_free_fraction": len(free) / max(len(valid), 1),
           "evtols_arrived_fraction": sum(r["arrived"] for r in valid) / max(sum(r["evtols"] for r in valid), 1),
           "clearance_m": _q([r["clearance"] for r in valid]), "separation_m": _q([r["separation"] for r in valid]),
           "runs_with_loss_of_separation": sum(r["losses_of_separation"] > 0 for r in valid),
           "failures": [{"seed": r["seed"], "status": r["status"], "why": r["why"]} for r in valid if r not in free]}
    act = [r["filter_active_fraction"] for r in valid if r["filter_active_fraction"] is not None]
    if act:
        out["filter_active_fraction_mean"] = float(np.mean(act))
        out["filter_mean_correction_mps2"] = float(np.mean([r["filter_mean_correction_mps2"] for r in valid]))
        out["filter_fallbacks"] = int(sum(r["filter_fallbacks"] for r in valid))
    return out


# ------------------------------------------------------------------------------------------------ shipped
def shipped_case(name: str, scheme: str, seed: int, safety: bool) -> dict[str, Any]:
    """One shipped scenario x scheme x seed with COMPARE_DISTURBANCES: contacts and losses of separation."""
    from aam_mujoco.batch.cases import policy_path
    from aam_mujoco.flight.retune import RetunePolicy
    from aam_mujoco.twin import COMPARE_DISTURBANCES, run_twin

    sc = S.load(name)
    sc = sc.replace(disturbances=COMPARE_DISTURBANCES, safety=SafetyConfig(enabled=safety))
    try:
        if scheme in S.TWIN_SCHEMES:
            result = run_twin(sc, scheme=scheme, seed=seed, policy=policy_path(sc.name, count=sc.platoon.count),
                              policy_no_comm=policy_path(sc.name, no_comm=True, count=sc.platoon.count))
        elif scheme == "dqn":
            path = policy_path(sc.name, count=sc.platoon.count)
            if path is None:
                return {"scenario": name, "scheme": scheme, "seed": seed, "safety": safety, "status": "no policy"}
            result = runner.run(sc, seed=seed, policy=RetunePolicy(path, sc), scheme="dqn")
        else:
            result = runner.run(sc, seed=seed)
    except runner.DivergenceError as err:
        result = err.result
    m = result.metrics
    return {"scenario": name, "scheme": scheme, "seed": seed, "safety": safety, "status": result.status,
            "contacts": m["contacts"], "losses_of_separation": len(m["losses_of_separation"]),
            "mean_deviation_m": m["mean_deviation_m"], "arrived": int(sum(m["arrived"])),
            "filter_active_fraction": m["filter_active_fraction"]}


def _map(fn: Any, args: list[tuple], workers: int) -> list[Any]:
    if workers <= 1:
        return [fn(*a) for a in args]
    with ProcessPoolExecutor(workers) as pool:
        return list(pool.map(fn, *zip(*args, strict=True), chunksize=4))


def _rows(fn: Any, todo: list[tuple], workers: int, rows_file: Path | None) -> list[dict]:
    """fn(*t) for every t in `todo`; with `rows_file` (JSON lines) each row is appended as it finishes and the
    cases already in the file (matched on the row's "case" key) are not run again (an interrupted run resumes)."""
    if rows_file is None:
        return [dict(r, case=list(t)) for r, t in zip(_map(fn, todo, workers), todo, strict=True)]
    done = {}
    if rows_file.exists():
        for line in rows_file.read_text().splitlines():
            if line.strip():
                row = json.loads(line)
                done[tuple(row["case"])] = row
    left = [t for t in todo if t not in done]
    pool = ProcessPoolExecutor(workers) if workers > 1 and left else None
    results = (fn(*t) for t in left) if pool is None else pool.map(fn, *zip(*left, strict=True))
    with rows_file.open("a") as out:
        for t, row in zip(left, results, strict=True):
            row = dict(row, case=list(t))
            out.write(json.dumps(row, default=float) + "\n")
            out.flush()
            done[t] = row
    if pool is not None:
        pool.shutdown()
    return [done[t] for t in todo]


def main(argv: list[str] | None = None) -> int:
    """Prints the figures (and --json one object of them)."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true",
                    help="8 stress scenarios, 1 shipped scenario x 3 schemes x 1 seed, fewer repeats, 2 workers")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--part", default="all", choices=("cost", "compile", "stress", "shipped", "rss", "all"))
    ap.add_argument("--scenarios", type=int, default=None, help="stress scenarios (default 500, quick 8)")
    ap.add_argument("--seeds", type=int, default=None, help="seeds per shipped case (default 10, quick 1)")
    ap.add_argument("--workers", type=int, default=None,
                    help="processes for the stress and shipped cases (default 1; quick: 2 where the CPUs allow)")
    ap.add_argument("--rows", type=Path, default=None,
                    help="append each row to this JSON-lines file and skip the cases already in it (resume)")
    ap.add_argument("--filter", default="both", choices=("both", "on", "off"),
                    help="which settings (filter on, off or both)")
    args = ap.parse_args(argv)
    if args.workers is None:
        args.workers = min(2, os.cpu_count() or 1) if args.quick else 1
    out: dict[str, Any] = {}
    if args.part in ("cost", "all"):
        out["cost"] = cost(3 if args.quick else 10)
    if args.part in ("compile", "all"):
        out["compile"] = compile_time(1 if args.quick else 3)
    if args.part in ("rss", "all"):
        out["rss"] = rss(3 if args.quick else 40)
    if args.part in ("stress", "all"):
        n = args.scenarios or (8 if args.quick else 500)
        settings = {"both": (True, False), "on": (True,), "off": (False,)}[args.filter]
        rows = _rows(stress_case, [(s, on) for s in range(n) for on in settings], args.workers, args.rows)
        out["stress"] = {key: summarise([r for r in rows if r["safety"] == on])
                         for key, on in (("with_filter", True), ("without_filter", False)) if on in settings}
    if args.part in ("shipped", "all"):
        seeds = args.seeds or (1 if args.quick else 10)
        names = S.shipped()[:1] if args.quick else S.shipped()
        settings = {"both": (True, False), "on": (True,), "off": (False,)}[args.filter]
        # seed-major: a run cut short (and resumed with --rows) covers every scenario x scheme with fewer seeds
        cases = [(n, sch, s, on) for s in range(seeds) for n in names
                 for sch in (QUICK_SCHEMES if args.quick else SCHEMES) for on in settings]
        rows = _rows(shipped_case, cases, args.workers, args.rows)
        out["shipped"] = {key: {"runs": len(sel), "contacts": sum(len(r.get("contacts", [])) for r in sel),
                                "runs_with_loss_of_separation": sum(r.get("losses_of_separation", 0) > 0 for r in sel),
                                "contact_list": [dict(r["contacts"][0], scenario=r["scenario"], scheme=r["scheme"],
                                                      seed=r["seed"]) for r in sel if r.get("contacts")]}
                          for key, sel in (("with_filter", [r for r in rows if r["safety"]]),
                                           ("without_filter", [r for r in rows if not r["safety"]]))}
        out["shipped"]["rows"] = rows
    if args.json:
        print(json.dumps(out, default=float))
    else:
        print(json.dumps({k: v for k, v in out.items()}, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
