"""Digital-twin run cost: the wall time of one `dt` run of three_obstacles split into SIM optimisation (the SIM twin),
twin flight (the eVTOL twin's deductions), physical flight and sync (link evaluation, reports, twin restarts), with
the share of each; baselines measured in the same run: the plain scenario runner (reactive station, no twin) and
the `predetermined` scheme (Alg. 5 once).

    python benchmarks/twin.py [--quick] [--json] [--scenario three_obstacles] [--sync-every 10] [--policy fixed|rule]
"""

from __future__ import annotations

import argparse
import json
import platform
import time

from aam_mujoco.flight.runner import run
from aam_mujoco.scenario import load
from aam_mujoco.twin import LaneRecoveryRule, run_twin


def split(result, wall: float) -> dict:
    t = result.extra["twin"]["timing"]
    parts = {"sim_optimisation": t["sim_s"], "twin_flight": t["twin_flight_s"],
             "physical_flight": t["physical_flight_s"], "sync": t["sync_s"]}
    parts["other"] = max(wall - sum(parts.values()), 0.0)
    tot = result.extra["twin"]["totals"]
    return {"wall_s": wall, "parts_s": parts, "share": {k: v / wall for k, v in parts.items()},
            "syncs": tot["syncs"], "deductions": len(result.extra["twin"]["deductions"]),
            "twin_slots_flown": sum(d["iterations"] * (result.slots - d["slot"])
                                    for d in result.extra["twin"]["deductions"]),
            "sim_s": float(result.times[-1]), "realtime_x": float(result.times[-1]) / wall}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="12 slots, sync every 4 (under a minute)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--scenario", default="three_obstacles")
    ap.add_argument("--sync-every", type=int, default=10)
    ap.add_argument("--policy", default="fixed", help="fixed | rule (LaneRecoveryRule) | PATH to a DQN checkpoint")
    args = ap.parse_args()
    scenario = load(args.scenario)
    slots = 12 if args.quick else scenario.time.slots
    f_re = 4 if args.quick else args.sync_every
    policy = {"fixed": None, "rule": LaneRecoveryRule.for_scenario(scenario)}.get(args.policy, args.policy)
    out = {"machine": f"{platform.machine()} {platform.processor() or ''}".strip(), "scenario": scenario.name,
           "slots": slots, "sync_every": f_re, "policy": args.policy}
    t0 = time.perf_counter()
    base = run(scenario, slots=slots)
    out["baseline_runner_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    pre = run_twin(scenario, "predetermined", slots=slots, policy=policy)
    out["predetermined"] = split(pre, time.perf_counter() - t0)
    t0 = time.perf_counter()
    dt = run_twin(scenario, "dt", slots=slots, sync_every=f_re, policy=policy)
    out["dt"] = split(dt, time.perf_counter() - t0)
    out["ratio_dt_over_runner"] = out["dt"]["wall_s"] / out["baseline_runner_s"]
    out["ratio_dt_over_predetermined"] = out["dt"]["wall_s"] / out["predetermined"]["wall_s"]
    out["sum_rate_bps_hz"] = {"runner": base.metrics["sum_rate_bps_hz"], "predetermined":
                              pre.metrics["sum_rate_bps_hz"], "dt": dt.metrics["sum_rate_bps_hz"]}
    if args.json:
        print(json.dumps(out))
        return
    d = out["dt"]
    print(f"scenario {scenario.name}, {slots} slots ({d['sim_s']:.0f} s simulated), dt sync every {f_re} "
          f"({d['syncs']} syncs, {d['deductions']} deductions, {d['twin_slots_flown']} twin slots flown), "
          f"gains: {args.policy}")
    print(f"  dt run wall time:                 {d['wall_s']:7.2f} s  ({d['realtime_x']:.1f}x real time)")
    for k, v in d["parts_s"].items():
        print(f"    {k:<22} {v:7.2f} s  {100 * d['share'][k]:5.1f} %")
    print(f"  baseline: plain runner (reactive station, no twin): {out['baseline_runner_s']:6.2f} s  "
          f"-> dt / runner = {out['ratio_dt_over_runner']:.2f}")
    print(f"  baseline: predetermined (Alg. 5 once):              {out['predetermined']['wall_s']:6.2f} s  "
          f"-> dt / predetermined = {out['ratio_dt_over_predetermined']:.2f}")
    s = out["sum_rate_bps_hz"]
    print(f"  sum rate (bit/s/Hz): runner {s['runner']:.3f}, predetermined {s['predetermined']:.3f}, dt {s['dt']:.3f}")


if __name__ == "__main__":
    main()
