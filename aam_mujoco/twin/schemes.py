"""The scheme comparison: dt / predetermined / no_comm over seeds, and the deviation against the number of syncs."""

from __future__ import annotations

import dataclasses
import sys
import time as _time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from aam_mujoco.analysis.stats import describe
from aam_mujoco.scenario import TWIN_SCHEMES, DisturbanceConfig, Scenario, load
from aam_mujoco.twin.guided_run import run_twin, sync_every_for
from aam_mujoco.twin.rule import LaneRecoveryRule
from aam_mujoco.util.paths import assets_dir

__all__ = ["COMPARE_DISTURBANCES", "compare_schemes", "format_comparison"]

COMPARE_DISTURBANCES = DisturbanceConfig(wind=(0.0, 2.0, 0.0), gust_std=3.0, gust_tau_s=5.0, sensor_noise_m=1.0)
"""What `compare_schemes` adds to the shipped (disturbance-free) scenarios: a 2 m/s crosswind (+y), gusts of
3 m/s std with a 5 s time constant (per eVTOL, Ornstein-Uhlenbeck) and 1 m of position noise on the reports."""



def _auto_policy(name: str, suffix: str) -> Path | None:
    path = assets_dir() / "policies" / f"{name}{suffix}.pt"
    return path if path.is_file() else None


def compare_schemes(scenarios: Sequence[str | Scenario] = ("three_obstacles", "five_obstacles"),
                    seeds: Sequence[int] = tuple(range(10)), *,
                    disturbances: DisturbanceConfig | None = COMPARE_DISTURBANCES, policy: object = "auto",
                    policy_no_comm: object = "auto", objective: str | None = None, sync_every: int = 10,
                    sync_counts: Sequence[int] = (0, 2, 4), sync_scenario: str | Scenario = "three_obstacles",
                    slots: int | None = None, progress: bool = False) -> dict[str, Any]:
    """dt / predetermined / no_comm on each scenario over `seeds` (sum rate, mean deviation, link statistics),
    and the mean deviation against the number of syncs on `sync_scenario`. ``policy="auto"``: the checkpoint
    assets/policies/<scenario>.pt (and <scenario>_no_comm.pt) if it exists, else fixed gains; "rule": the
    LaneRecoveryRule for both. `disturbances` replace the scenarios' (None: keep them); so does `objective`, the
    station's SIM objective (None: each scenario's ``[sim] objective``)."""
    def prepared(sc: str | Scenario) -> Scenario:
        s = sc if isinstance(sc, Scenario) else load(sc)
        s = s.with_sim(objective=objective) if objective is not None else s
        return s.replace(disturbances=disturbances) if disturbances is not None else s

    def policies(sc: Scenario) -> tuple[object, object, str]:
        if policy == "rule":
            rule = LaneRecoveryRule.for_scenario(sc)
            return rule, rule, "LaneRecoveryRule (rule-based stand-in for the DQN, both schemes)"
        p = _auto_policy(sc.name, "") if policy == "auto" else policy
        pn = _auto_policy(sc.name, "_no_comm") if policy_no_comm == "auto" else policy_no_comm
        desc = f"dt/predetermined: {p or 'fixed initial gains'}; no_comm: {pn or 'fixed initial gains'}"
        return p, pn, desc

    cache: dict[tuple, dict[str, Any]] = {}

    def one(sc: Scenario, scheme: str, seed: int, f_re: int, p: object, pn: object) -> dict[str, Any]:
        key = (sc.name, scheme, seed, f_re if scheme == "dt" else None)
        if key not in cache:
            cache[key] = fresh(sc, scheme, seed, f_re, p, pn)
        return cache[key]

    def fresh(sc: Scenario, scheme: str, seed: int, f_re: int, p: object, pn: object) -> dict[str, Any]:
        r = run_twin(sc, scheme, seed=seed, sync_every=f_re, policy=p, policy_no_comm=pn, slots=slots)
        t = r.extra["twin"]["totals"]
        return {"sum_rate": r.metrics["sum_rate_bps_hz"], "deviation": r.metrics["mean_deviation_m"],
                "collisions": r.metrics["collisions"], "syncs": t["syncs"],
                "reports_dropped": t["reports_dropped"], "deliveries_dropped": t["deliveries_dropped"]}

    out: dict[str, Any] = {"seeds": list(seeds), "objective": objective or "each scenario's",
                           "sync_every": sync_every,
                           "disturbances": dataclasses.asdict(disturbances) if disturbances is not None else None,
                           "schemes": [], "sync_sweep": [], "policies": {}}
    t_start = _time.perf_counter()
    for sc_in in scenarios:
        sc = prepared(sc_in)
        p, pn, desc = policies(sc)
        out["policies"][sc.name] = desc
        for scheme in TWIN_SCHEMES:
            runs = [one(sc, scheme, s, sync_every, p, pn) for s in seeds]
            if progress:
                print(f"  {sc.name} {scheme}: done ({_time.perf_counter() - t_start:.0f} s)", file=sys.stderr)
            out["schemes"].append({"scenario": sc.name, "scheme": scheme, "runs": runs,
                                   **{k: describe([r[k] for r in runs]) for k in ("sum_rate", "deviation")},
                                   "collisions": sum(r["collisions"] for r in runs),
                                   "reports_dropped": sum(r["reports_dropped"] for r in runs),
                                   "deliveries_dropped": sum(r["deliveries_dropped"] for r in runs)})
    out["paired"] = []
    for name in dict.fromkeys(r["scenario"] for r in out["schemes"]):
        rows = {r["scheme"]: r["runs"] for r in out["schemes"] if r["scenario"] == name}
        for other in ("predetermined", "no_comm"):
            out["paired"].append({"scenario": name, "pair": f"dt - {other}", **{
                k: describe([a[k] - b[k] for a, b in zip(rows["dt"], rows[other], strict=True)])
                for k in ("sum_rate", "deviation")}})
    sc = prepared(sync_scenario)
    p, pn, desc = policies(sc)
    out["policies"].setdefault(sc.name, desc)
    n_slots = sc.time.slots if slots is None else slots
    for k in sync_counts:
        f_re = sync_every_for(k, n_slots)
        scheme = "dt" if k > 0 else "predetermined"
        runs = [one(sc, scheme, s, f_re, p, pn) for s in seeds]
        if progress:
            print(f"  {sc.name} {k} syncs: done ({_time.perf_counter() - t_start:.0f} s)", file=sys.stderr)
        out["sync_sweep"].append({"scenario": sc.name, "syncs": int(k), "sync_every": f_re if k > 0 else None,
                                  "runs": runs,
                                  **{m: describe([r[m] for r in runs]) for m in ("sum_rate", "deviation")}})
    out["wall_s"] = _time.perf_counter() - t_start
    return out


def format_comparison(result: dict[str, Any]) -> str:
    """The comparison as text tables (mean ± sample std over the seeds, [min, max])."""
    def cell(s: dict[str, float], digits: int) -> str:
        return f"{s['mean']:.{digits}f} ± {s['std']:.{digits}f} [{s['min']:.{digits}f}, {s['max']:.{digits}f}]"

    lines = [f"seeds: {len(result['seeds'])} ({result['seeds'][0]}..{result['seeds'][-1]}), SIM objective "
             f"{result['objective']}, dt sync_every {result['sync_every']}",
             f"disturbances: {result['disturbances']}"]
    for name, desc in result["policies"].items():
        lines.append(f"gains on {name}: {desc}")
    lines.append("")
    head = f"{'scenario':<16} {'scheme':<14} {'sum rate (bit/s/Hz)':<34} {'mean deviation (m)':<34} " \
           f"{'coll.':>5} {'rep.drop':>8} {'del.drop':>8}"
    lines += [head, "-" * len(head)]
    for row in result["schemes"]:
        lines.append(f"{row['scenario']:<16} {row['scheme']:<14} {cell(row['sum_rate'], 3):<34} "
                     f"{cell(row['deviation'], 2):<34} {row['collisions']:>5} {row['reports_dropped']:>8} "
                     f"{row['deliveries_dropped']:>8}")
    lines.append("")
    head = f"{'scenario':<16} {'paired difference':<24} {'Δ sum rate (bit/s/Hz)':<34} {'Δ mean deviation (m)':<34}"
    lines += [head, "-" * len(head)]
    for row in result["paired"]:
        lines.append(f"{row['scenario']:<16} {row['pair']:<24} {cell(row['sum_rate'], 4):<34} "
                     f"{cell(row['deviation'], 3):<34}")
    lines.append("")
    head = f"{'scenario':<16} {'syncs':>5} {'f_re':>5} {'sum rate (bit/s/Hz)':<34} {'mean deviation (m)':<34}"
    lines += [head, "-" * len(head)]
    for row in result["sync_sweep"]:
        f_re = "-" if row["sync_every"] is None else str(row["sync_every"])
        lines.append(f"{row['scenario']:<16} {row['syncs']:>5} {f_re:>5} {cell(row['sum_rate'], 3):<34} "
                     f"{cell(row['deviation'], 2):<34}")
    lines.append(f"\nwall time {result['wall_s']:.0f} s")
    return "\n".join(lines)


