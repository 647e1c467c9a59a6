"""Fleet scale: cost per eVTOL-step from 1 to 100 (1000) eVTOLs, against the MJCF actuator model in the same run.

For M = 1, 3, 10, 30, 100 (and 300 and 1000 without ``--quick``), each M in its own process (so that its peak memory
is its own), on the fleet scenario ``benchmarks/scenarios/fleet100.toml`` (default fields) with ``platoon.count = M``
(a ``grid`` formation, rows of 10; the SIM gets M antennas and K >= M meta-atoms per layer, the smallest square,
at least 4):

* ``bare``: World.step with constant hover commands (rotor lag and wrench, wind drag, MuJoCo);
* ``control``: + ThrustController every physics step and a position hold at 20 Hz (the physics.py loop);
* ``scenario``: the whole scenario headless without the SIM (fields, controller, physics, metrics), fixed gains;
* the SIM (its own table): the whole scenario with the ATCo station every slot, cold first slot included, at
  M = 10, 30, 100 with M antennas on K >= M meta-atoms, and (scheduled) 100 and 300 eVTOLs on 16 antennas, K = 16,
  for 40 slots: cold and warm slot CPU times, x real time, the per-eVTOL mean rate (min, 5 %, median), the served
  fraction; baseline in the same run: today's optimiser (``phase_method = "armijo"``, Alg. 3 in the
  block-coordinate ascent) at M = 10 and 30, and there also the ascent with the L-BFGS phase block ("lbfgs").

All worlds are headless (``visual=False``: no visual-only geoms, no rotor sites for the wrench model), as
``runner.run`` builds them without a video.

Figures: simulated seconds per CPU second of this process (x real time on one core; wall-clock in brackets), us per
eVTOL-step (CPU), and the peak memory: numpy/Python under tracemalloc in a separate, untimed pass of ``mem_slots``
slots (tracemalloc slows Python 2-3x, so the timed pass runs without it), and the process's peak RSS.
Baseline in the same run: ``rotor_model = "actuators"`` at M = 3 and 100 (bare, control, scenario), each measured
right after the wrench model at the same M. The wrench rows fly with the energy accounting and the turbulence off
(``[energy] enabled = false``, no Dryden); the ``+E`` rows at M = 3 and 100, measured right after them, with both on
(moderate Dryden turbulence every physics step): their cost is the ratio of the two. Every figure is the fastest of
3 runs (bare, control) or 2 (scenario): on a shared machine the least disturbed one. BLAS threads are pinned to 1.
``--json`` prints one JSON object.

``--quick`` (under a minute): 1 s of bare and control, 3 slots of scenario (1 slot for the actuators at M = 100),
the SIM at M = 10 only (3 slots, with its baseline), memory pass of 1 slot.
Full: M up to 1000, 3 s of bare and control, 15 slots of scenario, the SIM table above (15 slots at M = 10 and 30,
8 at M = 100, 40 scheduled), memory pass of 2 slots.

    PYTHONPATH=. .venv/bin/python benchmarks/scale.py [--quick] [--json] [--sim-only] [--counts 300,1000]
        [--sim-counts 10,100] [--sim-method auto]

``--sim-only``: the SIM table alone; ``--counts``: the wrench rows of these M alone (no baselines, no SIM table),
with the full run's durations unless ``--quick`` (to compare two checkouts: run it with PYTHONPATH at each).
``--sim-counts``: the SIM table's rows of these M alone (scheduled rows included); ``--sim-method``: its rows of
this ``phase_method`` alone (e.g. ``--sim-only --sim-counts 100 --sim-method auto``: the M = K = 100 row alone).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import multiprocessing  # noqa: E402
import platform  # noqa: E402
import resource  # noqa: E402
import time  # noqa: E402
import tracemalloc  # noqa: E402
from pathlib import Path  # noqa: E402

FLEET = Path(__file__).resolve().parent / "scenarios" / "fleet100.toml"
GUIDANCE_HZ = 20.0


def fleet(count: int, rotor_model: str = "wrench", *, slots: int = 15, antennas: int | None = None,
          atoms: int | None = None, phase_method: str = "auto", atmosphere: bool = False):
    """The fleet scenario with M = count (the corridor grows with the rows beyond 10 and the slots beyond 15), SIM
    with `antennas` (default M) and `atoms` (default the smallest square >= M, at least 4) per layer;
    `atmosphere`: the energy accounting and moderate Dryden turbulence on (else both off)."""
    import sys

    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover
        import tomli as tomllib

    from aam_mujoco.scenario import from_dict

    table = tomllib.loads(FLEET.read_text())
    table["platoon"]["count"] = count
    table["time"]["rotor_model"] = rotor_model
    table["sim"]["antennas"] = count if antennas is None else antennas
    table["sim"]["atoms_per_layer"] = max(2, math.isqrt(count - 1) + 1) ** 2 if atoms is None else atoms
    table["sim"]["phase_method"] = phase_method
    table["time"]["slots"] = max(slots, 15)
    rows = math.ceil(count / 10)
    speed, slot_s = table["fields"]["v_cruise"], table["time"]["slot_s"]
    table["corridor"]["points"][1][0] += 30.0 * max(0, rows - 10) + speed * slot_s * max(0, slots - 15)
    table["energy"] = {"enabled": atmosphere}
    if atmosphere:
        table.setdefault("disturbances", {}).update(turbulence="dryden", turbulence_level="moderate")
    return from_dict(table, source=str(FLEET))


def _clock() -> tuple[float, float]:
    return time.perf_counter(), time.process_time()


def _figures(sim_s: float, steps: int, count: int, start: tuple[float, float]) -> dict:
    wall, cpu = time.perf_counter() - start[0], time.process_time() - start[1]
    return {"sim_s": sim_s, "wall_s": wall, "cpu_s": cpu, "x_realtime": sim_s / max(cpu, 1e-9),
            "x_realtime_wall": sim_s / wall, "us_per_evtol_step": cpu / (steps * count) * 1e6}


def bare(count: int, rotor_model: str, sim_s: float, atmosphere: bool = False) -> dict:
    """World.step with the hover commands the world starts with."""
    from aam_mujoco.flight.step import Flight

    world = Flight(fleet(count, rotor_model, atmosphere=atmosphere), visual=False).world
    steps = int(round(sim_s / world.timestep))
    t0 = _clock()
    for _ in range(steps):
        world.step()
    return _figures(steps * world.timestep, steps, count, t0)


def _best(runs: list[dict]) -> dict:
    """The run with the least CPU time (the one the background load disturbed least), with how many were made."""
    best = dict(min(runs, key=lambda f: f["cpu_s"]))
    best["repeats"] = len(runs)
    return best


def control(count: int, rotor_model: str, sim_s: float, atmosphere: bool = False) -> dict:
    """ThrustController + set_rotor_thrusts + World.step every step, position hold at 20 Hz."""
    import numpy as np

    from aam_mujoco.flight.step import Flight
    from aam_mujoco.physics.control import ThrustController, position_hold_acceleration

    world = Flight(fleet(count, rotor_model, atmosphere=atmosphere), visual=False).world
    ctrl = ThrustController(world.vehicle, count, dt=world.timestep)
    V = world.views
    hold = world.positions + 2.0
    yaw = np.zeros(count)
    per_guidance = max(1, round(1.0 / (GUIDANCE_HZ * world.timestep)))
    steps = int(round(sim_s / world.timestep))
    accel = np.zeros((count, 3))
    t0 = _clock()
    for k in range(steps):
        if k % per_guidance == 0:
            accel = position_hold_acceleration(V.positions, V.velocities, hold)
        world.set_rotor_thrusts(ctrl(accel, yaw, V.rotations, V.angular_velocities, velocities=V.velocities))
        world.step()
    return _figures(steps * world.timestep, steps, count, t0)


def scenario(count: int, rotor_model: str, slots: int, comm: bool, mem_slots: int = 0, repeats: int = 1,
             atmosphere: bool = False) -> dict:
    """The whole scenario headless (runner.run, world building included), with or without the SIM, after a warm-up
    slot (imports, caches); the world's build time apart; the fastest of `repeats` runs. Timed without tracemalloc;
    then, when `mem_slots` > 0, a separate run of `mem_slots` slots under tracemalloc for the numpy/Python peak."""
    from aam_mujoco.flight.runner import run
    from aam_mujoco.flight.step import Flight

    sc = fleet(count, rotor_model, atmosphere=atmosphere)
    run(sc, slots=1, comm=False)
    runs, builds = [], []
    sim_s = slots * sc.time.slot_s
    for _ in range(repeats):
        t0 = _clock()
        Flight(sc, visual=False)
        builds.append(time.process_time() - t0[1])
        t0 = _clock()
        result = run(sc, slots=slots, comm=comm)
        runs.append(_figures(sim_s, int(round(sim_s / sc.time.physics_dt)), count, t0))
    out = _best(runs)
    out["build_cpu_s"] = min(builds)
    out["slots"] = slots
    out["peak_traced_mib"] = None
    if mem_slots:
        tracemalloc.start()
        run(sc, slots=mem_slots, comm=comm)
        out["peak_traced_mib"] = tracemalloc.get_traced_memory()[1] / 2 ** 20
        out["peak_traced_slots"] = mem_slots
        tracemalloc.stop()
    m = result.metrics
    out.update(status=result.status, collisions=m["collisions"], arrived=sum(m["arrived"]),
               min_separation_m=m["min_separation_m"], filter_active_fraction=m["filter_active_fraction"],
               filter_fallbacks=m["filter_fallbacks"])
    return out


def measure(job: dict) -> dict:
    """One M (and rotor model) in this process: the parts asked for, and the process's peak RSS."""
    count, model, atm = job["count"], job["rotor_model"], job.get("atmosphere", False)
    row: dict = {"count": count, "rotor_model": model + ("+E" if atm else "")}
    row["bare"] = _best([bare(count, model, job["sim_s"], atm) for _ in range(job["repeats"])])
    row["control"] = _best([control(count, model, job["sim_s"], atm) for _ in range(job["repeats"])])
    row["scenario"] = scenario(count, model, job["slots"], comm=False, mem_slots=job["mem_slots"],
                               repeats=job["scenario_repeats"], atmosphere=atm)
    row["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return row


SIM_QUICK = ((10, None, None, 3, "auto"), (10, None, None, 3, "armijo"))
SIM_FULL = ((10, None, None, 15, "auto"), (10, None, None, 15, "armijo"), (10, None, None, 15, "lbfgs"),
            (30, None, None, 15, "auto"), (30, None, None, 15, "armijo"), (30, None, None, 15, "lbfgs"),
            (100, None, None, 8, "auto"), (100, 16, 16, 40, "auto"), (300, 16, 16, 40, "auto"))
"""SIM jobs (count, antennas (None: M), atoms per layer (None: smallest square >= M), slots, phase_method)."""


def sim_fleet(job: dict) -> dict:
    """The whole fleet scenario with the SIM (runner.run, the cold first slot included) after a warm-up slot
    without it and the compiled ascent's load; every Station.serve timed (CPU) through a subclass that the runner's
    ``make_station`` is made to build (one station)."""
    import numpy as np

    from aam_mujoco.comm import Station
    from aam_mujoco.flight import runner

    sc = fleet(job["count"], slots=job["slots"], antennas=job["antennas"], atoms=job["atoms"],
               phase_method=job["method"])
    serve_s: list[float] = []

    class TimedStation(Station):
        def serve(self, positions):
            t0 = time.process_time()
            out = super().serve(positions)
            serve_s.append(time.process_time() - t0)
            return out

    runner.run(sc, slots=1, comm=False)
    _load_compiled_ascent()
    make_station = runner.make_station
    runner.make_station = TimedStation
    try:
        t0 = _clock()
        result = runner.run(sc, slots=job["slots"], comm=True)
        fig = _figures(job["slots"] * sc.time.slot_s, 1, job["count"], t0)
    finally:
        runner.make_station = make_station
    m = result.metrics
    per = np.asarray(m["rate_per_evtol_bps_hz"])
    served = np.asarray(m["served_fraction_per_evtol"])
    warm = np.asarray(serve_s[1:]) if len(serve_s) > 1 else np.full(1, np.nan)
    return {"count": job["count"], "antennas": sc.sim.antennas, "atoms_per_layer": sc.sim.atoms_per_layer,
            "slots": job["slots"], "phase_method": job["method"], "method_run": sc.sim.joint_method,
            "x_realtime": fig["x_realtime"], "x_realtime_wall": fig["x_realtime_wall"], "cpu_s": fig["cpu_s"],
            "cold_slot_cpu_s": serve_s[0], "warm_slot_cpu_s_median": float(np.median(warm)),
            "warm_slot_cpu_s_max": float(warm.max()), "sim_cpu_s": float(sum(serve_s)),
            "rate_mean_min_bps_hz": float(per.min()), "rate_mean_p5_bps_hz": float(np.percentile(per, 5)),
            "rate_mean_median_bps_hz": float(np.median(per)), "served_fraction_min": float(served.min()),
            "max_unserved_gap_slots": m["max_unserved_gap_slots"], "status": result.status,
            "collisions": m["collisions"]}


def _load_compiled_ascent() -> None:
    """One small joint solve, untimed: the compiled ascent is loaded from numba's cache (or compiled, once per
    install) outside the cold slot's time."""
    import numpy as np

    from aam_mujoco.comm import SimChannel, SimConfig, optimize_joint

    q = np.array([[[-40.0, 100.0, 100.0], [40.0, 100.0, 100.0]]])
    optimize_joint(SimChannel(SimConfig(layers=2, atoms_per_layer=16, antennas=2)), q, phase_method="joint")


def _pool_run(fn, jobs: list[dict]) -> list[dict]:
    ctx = multiprocessing.get_context("spawn")
    rows = []
    for job in jobs:
        with ctx.Pool(1) as pool:
            rows.append(pool.apply(fn, (job,)))
    return rows


def run(quick: bool, sim_only: bool = False, only: tuple[int, ...] | None = None,
        sim_counts: tuple[int, ...] | None = None, sim_method: str | None = None) -> dict:
    """Every job in a fresh spawned process, one at a time; `only`: the wrench rows of these M alone; `sim_counts`,
    `sim_method`: the SIM rows of these M, of this method, alone."""
    counts = only or (() if sim_only else (1, 3, 10, 30, 100) if quick else (1, 3, 10, 30, 100, 300, 1000))
    sim_s = 1.0 if quick else 3.0
    slots = 3 if quick else 15
    mem_slots = 1 if quick else 2
    repeats = {"repeats": 3, "scenario_repeats": 2}
    jobs = []
    for m in counts:                   # each baseline right after its wrench job: the same background load
        jobs.append({"count": m, "rotor_model": "wrench", "sim_s": sim_s, "slots": slots, "mem_slots": mem_slots,
                     **repeats})
        if m in (3, 100) and not only:
            jobs.append({"count": m, "rotor_model": "wrench", "sim_s": sim_s, "slots": slots, "mem_slots": 0,
                         "atmosphere": True, **repeats})
            jobs.append({"count": m, "rotor_model": "actuators", "sim_s": sim_s, "slots": 1 if quick and m > 3 else
                         slots, "mem_slots": 0 if quick else mem_slots, **repeats})
    rows = _pool_run(measure, jobs)
    rows.sort(key=lambda r: (r["rotor_model"] != "wrench", r["rotor_model"], r["count"]))
    sim_jobs = [{"count": c, "antennas": a, "atoms": k, "slots": n, "method": meth}
                for c, a, k, n, meth in (() if only else SIM_QUICK if quick else SIM_FULL)
                if (sim_counts is None or c in sim_counts) and (sim_method is None or meth == sim_method)]
    sim_rows = _pool_run(sim_fleet, sim_jobs)
    import mujoco
    import numpy as np

    return {"benchmark": "scale", "quick": quick, "scenario": str(FLEET.name), "simulated_s_bare_control": sim_s,
            "slots": slots, "memory_pass_slots": mem_slots, "python": platform.python_version(),
            "mujoco": mujoco.__version__,
            "numpy": np.__version__, "cpu": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
            "load_average_1min": os.getloadavg()[0], "results": rows, "sim": sim_rows}


def _table(res: dict) -> None:
    print(f"aam-mujoco fleet scale ({res['scenario']}, grid of rows of 10; bare/control "
          f"{res['simulated_s_bare_control']:g} s simulated, scenario {res['slots']} slots of 2 s unless said); "
          f"mujoco {res['mujoco']}, numpy {res['numpy']}, "
          f"load average {res['load_average_1min']:.2f}")
    if res["results"]:
        _physics_table(res["results"])
    if res["sim"]:
        _sim_table(res["sim"])


def _physics_table(results: list[dict]) -> None:
    print("x real time on one core (CPU time of the process) [wall clock], us per eVTOL-step (CPU):")
    print(f"{'M':>4} {'model':>9} | {'bare':>15} {'us':>6} | {'control':>15} {'us':>6} | {'scenario':>15} {'us':>6} | "
          f"{'build s':>7} {'peak MiB':>8} {'RSS MiB':>7} | ok")
    for r in results:
        cells = []
        for part in ("bare", "control", "scenario"):
            f = r[part]
            cells.append(f"{f['x_realtime']:>7.1f} [{f['x_realtime_wall']:>5.1f}] {f['us_per_evtol_step']:>6.1f}")
        sc = r["scenario"]
        ok = (f"{sc['slots']} slots: {sc['status']}, {sc['collisions']} contacts, {sc['arrived']} arrived, filter "
              f"active {100 * (sc['filter_active_fraction'] or 0):.1f} %, {sc['filter_fallbacks'] or 0} fallbacks")
        print(f"{r['count']:>4} {r['rotor_model']:>9} | {' | '.join(cells)} | {sc['build_cpu_s']:>7.2f} "
              f"{_mib(sc['peak_traced_mib']):>8} "
              f"{r['peak_rss_mib']:>7.0f} | {ok}")


def _sim_table(rows: list[dict]) -> None:
    print("the SIM in the whole scenario (cold first slot included; CPU s per Station.serve; per-eVTOL mean rate "
          "over the flight, bit/s/Hz):")
    print(f"{'M':>4} {'A':>4} {'K':>4} {'slots':>5} {'method':>14} | {'x RT':>6} {'cold s':>7} {'warm s':>7} "
          f"{'max s':>7} | {'min':>7} {'5 %':>7} {'median':>7} | {'served min':>10} {'gap':>4} | ok")
    for r in rows:
        meth = r["phase_method"] + (f" ({r['method_run']})" if r["phase_method"] == "auto" else "")
        print(f"{r['count']:>4} {r['antennas']:>4} {r['atoms_per_layer']:>4} {r['slots']:>5} {meth:>14} | "
              f"{r['x_realtime']:>6.2f} {r['cold_slot_cpu_s']:>7.3f} {r['warm_slot_cpu_s_median']:>7.3f} "
              f"{r['warm_slot_cpu_s_max']:>7.3f} | {r['rate_mean_min_bps_hz']:>7.4f} {r['rate_mean_p5_bps_hz']:>7.4f} "
              f"{r['rate_mean_median_bps_hz']:>7.4f} | {r['served_fraction_min']:>10.3f} "
              f"{r['max_unserved_gap_slots']:>4} | {r['status']}, {r['collisions']} contacts")
    base = {(r["count"], r["slots"]): r for r in rows if r["phase_method"] == "armijo"}
    for r in rows:
        b = base.get((r["count"], r["slots"]))
        if b is not None and r["phase_method"] == "auto":
            print(f"M = {r['count']}: auto ({r['method_run']}) over today's armijo: warm slot "
                  f"{b['warm_slot_cpu_s_median'] / r['warm_slot_cpu_s_median']:.1f}x faster, cold slot "
                  f"{b['cold_slot_cpu_s'] / r['cold_slot_cpu_s']:.1f}x, whole run x real time "
                  f"{r['x_realtime'] / b['x_realtime']:.1f}x; min per-eVTOL mean rate {r['rate_mean_min_bps_hz']:.4f} "
                  f"vs {b['rate_mean_min_bps_hz']:.4f}")


def _mib(x: float | None) -> str:
    return "-" if x is None else f"{x:.1f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short measurements, M up to 100")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    parser.add_argument("--sim-only", action="store_true", help="only the SIM table (no physics rows)")
    parser.add_argument("--counts", default="", help="comma-separated M: only their wrench rows, no SIM table")
    parser.add_argument("--sim-counts", default="", help="comma-separated M: only these rows of the SIM table")
    parser.add_argument("--sim-method", default=None, help="only the SIM rows of this phase_method (e.g. auto)")
    args = parser.parse_args()
    only = tuple(int(c) for c in args.counts.split(",") if c.strip()) or None
    sim_counts = tuple(int(c) for c in args.sim_counts.split(",") if c.strip()) or None
    res = run(args.quick, args.sim_only, only, sim_counts, args.sim_method)
    if args.json:
        print(json.dumps(res))
        return
    _table(res)
    rows = {(r["count"], r["rotor_model"]): r for r in res["results"]}
    if (10, "wrench") in rows and (100, "wrench") in rows:
        ratio = rows[100, "wrench"]["scenario"]["us_per_evtol_step"] / rows[10, "wrench"]["scenario"][
            "us_per_evtol_step"]
        print(f"scenario cost per eVTOL-step, M = 100 over M = 10: {ratio:.2f} (aim <= 1.5)")
    for m in (3, 100):
        if (m, "wrench+E") in rows:
            new, old = rows[m, "wrench+E"], rows[m, "wrench"]
            print(f"M = {m}: energy accounting + Dryden turbulence, extra CPU time: control "
                  f"{100 * (old['control']['x_realtime'] / new['control']['x_realtime'] - 1):.1f} %, scenario "
                  f"{100 * (old['scenario']['x_realtime'] / new['scenario']['x_realtime'] - 1):.1f} % (aim <= 10 %)")
        if (m, "actuators") in rows:
            new, old = rows[m, "wrench"], rows[m, "actuators"]
            print(f"M = {m}: wrench over actuators, x real time: bare "
                  f"{new['bare']['x_realtime'] / old['bare']['x_realtime']:.2f}, control "
                  f"{new['control']['x_realtime'] / old['control']['x_realtime']:.2f}, scenario "
                  f"{new['scenario']['x_realtime'] / old['scenario']['x_realtime']:.2f}")


if __name__ == "__main__":
    main()
