"""The flight record's cost on the 100-eVTOL, 30 s flight (benchmarks/scenarios/fleet100.toml, no SIM), with its
baselines measured in the same run: writing the record against the flight's own time (aim <= 20 %), the record's
size against the schema-1 JSON with series that it replaces (aim <= 1/3, <= 13 MB), and `aam run --record`
against the same command with no output (aim <= 1.3x; separate processes, alternated, the fastest of each).

    python benchmarks/record.py [--quick] [--json] [--repeats N]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from aam_mujoco.flight.runner import run
from aam_mujoco.scenario import load
from aam_mujoco.util.io import to_jsonable

FLEET = Path(__file__).resolve().parent / "scenarios" / "fleet100.toml"


def schema_1_json(result) -> bytes:
    """The series part of the schema-1 run JSON (what `aam run --json` wrote before the record), as bytes."""
    r = result
    doc = {"metrics": r.metrics, "events": r.events,
           "slot_series": {"positions": r.slot_positions, "gains": r.gains, "rates": r.rates, "powers": r.powers},
           "step_series": {"times": r.times, "positions": r.positions, "velocities": r.velocities,
                           "accelerations": r.accelerations, "rotor_thrusts": r.thrusts}}
    return (json.dumps(to_jsonable(doc), indent=1) + "\n").encode()


def in_process(slots: int, folder: Path) -> dict:
    """The flight's time, the record's write time and size, the schema-1 JSON's dump time and size."""
    import xarray  # noqa: F401  (imported before the timers: the process's import cost is in the CLI figure)

    scenario = load(FLEET)
    run(scenario, slots=1, comm=False)                              # warm-up: JIT caches, first world build
    t0 = time.perf_counter()
    result = run(scenario, slots=slots, comm=False)
    flight_s = time.perf_counter() - t0
    result.write_record(folder / "warm.nc")                        # first write opens the HDF5 library
    t0 = time.perf_counter()
    path = result.write_record(folder / "fleet.nc")
    write_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    old = schema_1_json(result)
    (folder / "fleet.json").write_bytes(old)
    json_s = time.perf_counter() - t0
    size = path.stat().st_size
    return {"evtols": scenario.platoon.count, "sim_s": float(result.times[-1]), "flight_s": flight_s,
            "record_write_s": write_s, "record_over_flight": write_s / flight_s, "record_bytes": size,
            "schema1_json_s": json_s, "schema1_json_bytes": len(old), "record_over_json": size / len(old)}


def cli_ratio(slots: int, folder: Path, repeats: int) -> dict:
    """`aam run FLEET --no-comm --quiet --slots N` with `--record` and with no output, alternated; fastest of each."""
    base = [sys.executable, "-m", "aam_mujoco.cli.app", "run", str(FLEET), "--no-comm", "--quiet",
            "--slots", str(slots)]
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    times: dict[str, list[float]] = {"none": [], "record": []}
    for i in range(repeats):
        for kind in ("none", "record"):
            extra = ["--record", str(folder / f"cli{i}.nc")] if kind == "record" else []
            t0 = time.perf_counter()
            subprocess.run(base + extra, check=True, env=env, capture_output=True)
            times[kind].append(time.perf_counter() - t0)
    none, record = min(times["none"]), min(times["record"])
    return {"no_output_s": none, "record_s": record, "record_over_no_output": record / none, "repeats": repeats}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="5 slots (10 s of flight), one CLI run each")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--repeats", type=int, default=None, help="CLI runs of each kind (default 3; quick 1)")
    args = ap.parse_args()
    slots = 5 if args.quick else load(FLEET).time.slots
    repeats = args.repeats or (1 if args.quick else 3)
    with tempfile.TemporaryDirectory() as tmp:
        out = {"machine": f"{platform.machine()} {platform.processor() or ''}".strip(), "cpus": os.cpu_count(),
               "scenario": "fleet100", "slots": slots, **in_process(slots, Path(tmp)),
               "cli": cli_ratio(slots, Path(tmp), repeats)}
    if args.json:
        print(json.dumps(out))
        return
    c = out["cli"]
    print(f"fleet100: {out['evtols']} eVTOLs, {slots} slots ({out['sim_s']:.0f} s simulated), no SIM")
    print(f"  flight (baseline):                         {out['flight_s']:7.2f} s")
    print(f"  writing the record:                        {out['record_write_s']:7.3f} s  "
          f"({100 * out['record_over_flight']:.1f} % of the flight; aim <= 20 %)")
    print(f"  record size:                               {out['record_bytes'] / 1e6:7.2f} MB "
          f"({100 * out['record_over_json']:.1f} % of the schema-1 JSON; aims <= 33 %, <= 13 MB)")
    print(f"  baseline: schema-1 JSON with series:       {out['schema1_json_bytes'] / 1e6:7.2f} MB, dumped in "
          f"{out['schema1_json_s']:.2f} s")
    print(f"  aam run, no output (baseline):             {c['no_output_s']:7.2f} s")
    print(f"  aam run --record:                          {c['record_s']:7.2f} s  "
          f"({c['record_over_no_output']:.2f}x; aim <= 1.3x; fastest of {c['repeats']})")


if __name__ == "__main__":
    main()
