"""The communication field at fleet size: 100 eVTOLs in a grid and in a line, no SIM, the default fields.

Each case flies `benchmarks/scenarios/fleet100.toml` (its grid; or `formation = "line"` in a corridor of radius
1.6 km, the line of 100 at 30 m being 2.97 km wide) three ways in one process, one after the other:

* ``k2``: the default field, the communication term on each eVTOL's ``com_neighbours = 2`` nearest others;
* ``all``: the paper's sum over every other eVTOL (``com_neighbours = 0``), the baseline;
* ``off``: no communication term (``c_com = 0``), the other baseline.

Figures: x real time on one core (simulated s per CPU s of the flight, world building apart), the share of eVTOL
guidance steps on which the safety filter changed the command (``filter_active_fraction``) and on which it fell back
(``filter_fallbacks`` over eVTOL guidance steps), minimum separation, contacts, arrivals. A warm-up flight of one slot
first (imports, compiled kernels). ``--quick``: 3 slots (full: 15); ``--json``: one JSON object.

    PYTHONPATH=. .venv/bin/python benchmarks/fleet_field.py [--quick] [--json]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import tomllib  # noqa: E402

FLEET = Path(__file__).resolve().parent / "scenarios" / "fleet100.toml"
VARIANTS = {"k2": {}, "all": {"com_neighbours": 0}, "off": {"c_com": 0.0}}
LINE_RADIUS_M = 1600.0


def case(formation: str, variant: str):
    """fleet100 in `formation` ("grid" or "line") with the fields of `variant` (VARIANTS)."""
    from aam_mujoco.scenario import from_dict

    table = tomllib.loads(FLEET.read_text())
    table["platoon"]["formation"] = formation
    if formation == "line":
        table["corridor"]["radius"] = LINE_RADIUS_M
    table["fields"].update(VARIANTS[variant])
    return from_dict(table, source=str(FLEET))


def fly(formation: str, variant: str, slots: int) -> dict:
    """One flight's figures (see the module docstring)."""
    from aam_mujoco.flight.runner import run

    sc = case(formation, variant)
    t0 = time.process_time()
    result = run(sc, slots=slots, comm=False)
    cpu = time.process_time() - t0
    m = result.metrics
    steps = slots * sc.time.slot_s * sc.time.guidance_hz * sc.platoon.count
    return {"formation": formation, "variant": variant, "slots": slots, "cpu_s": cpu,
            "x_realtime": slots * sc.time.slot_s / cpu, "filter_active_fraction": m["filter_active_fraction"],
            "fallback_fraction": (m["filter_fallbacks"] or 0) / steps, "min_separation_m": m["min_separation_m"],
            "collisions": m["collisions"], "arrived": sum(m["arrived"]), "status": result.status}


def measure(quick: bool) -> dict:
    from aam_mujoco.flight.runner import run

    run(case("grid", "k2"), slots=1, comm=False)                   # warm-up: imports, compiled kernels
    slots = 3 if quick else 15
    rows = [fly(f, v, slots) for f in ("grid", "line") for v in VARIANTS]
    import mujoco

    return {"benchmark": "fleet_field", "quick": quick, "slots": slots, "python": platform.python_version(),
            "mujoco": mujoco.__version__, "cpus": os.cpu_count(), "load_average_1min": os.getloadavg()[0],
            "results": rows}


def _table(res: dict) -> None:
    print(f"fleet100 without the SIM, {res['slots']} slots of 2 s; load average {res['load_average_1min']:.2f}")
    print(f"{'case':>10} | {'x real time':>11} | {'filter active':>13} | {'fallbacks':>9} | {'min sep m':>9} | "
          f"{'contacts':>8} | {'arrived':>7}")
    for r in res["results"]:
        print(f"{r['formation'] + ' ' + r['variant']:>10} | {r['x_realtime']:>11.1f} | "
              f"{100 * (r['filter_active_fraction'] or 0):>12.2f}% | {100 * r['fallback_fraction']:>8.3f}% | "
              f"{r['min_separation_m']:>9.1f} | {r['collisions']:>8} | {r['arrived']:>7}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 slots per flight")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    args = parser.parse_args()
    res = measure(args.quick)
    print(json.dumps(res) if args.json else "", end="\n" if args.json else "")
    if not args.json:
        _table(res)


if __name__ == "__main__":
    main()
