"""Where the digital twin pays off: dt / predetermined / no_comm against disturbance strength, one factor at a time.

The five grids scenarios/grids/dt_{wind,gust,noise,appearing,obstacles}.toml vary one factor each around the base
case (three_obstacles; 2 m/s crosswind, 3 m/s gusts, 1 m sensor noise, no appearing obstacle; a DT sync every 10
slots; sum-rate objective). ``run`` flies them through the batch evaluator into OUT/dt_<factor>[.seeds<N>]; the base
case is flown once (in dt_wind) and dropped from the other grids' levels, since its cases (same id) are the same.
``summarize`` merges every results.jsonl under OUT by case id and writes, per factor level and scheme, the mean ±
95 % interval of the mean distance deviation and of the sum rate, and the paired differences dt − predetermined and
dt − no_comm (same seeds): OUT/summary.json, OUT/summary.csv, OUT/dt_sweep.png, and a Markdown table on stdout.

    python scripts/dt_sweep.py run [--seeds N] [--factors wind,gust] [--out runs/dt_sweep]
    python scripts/dt_sweep.py summarize [--out runs/dt_sweep]

Run under ``nice -n 10``; one worker (a dt flight takes 20-45 s on the shared 2-core machine).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import json
import sys
from pathlib import Path

from aam_mujoco.analysis.stats import mean_ci, paired_differences
from aam_mujoco.batch import CaseSpace, load_grid, run_batch
from aam_mujoco.batch.store import append_jsonl, prepare_folder, read_results
from aam_mujoco.util.io import write_json_atomic, write_text_atomic
from aam_mujoco.util.paths import scenarios_dir

FACTORS: dict[str, str | None] = {"wind": "disturbances.wind_y", "gust": "disturbances.gust_std",
                                  "noise": "disturbances.sensor_noise_m", "appearing": "obstacles.appearing",
                                  "obstacles": None, "trail": "disturbances.gust_std"}
"""Factor -> the swept parameter (None: the scenario, three versus five obstacles). "trail": the gusts again, on
no_obstacles_trail (a column on the centreline, where the corridor's geometry adds no deviation of its own)."""
TRAIL = "no_obstacles_trail"
BASE = {"disturbances.wind_y": 2.0, "disturbances.gust_std": 3.0, "disturbances.sensor_noise_m": 1.0,
        "obstacles.appearing": False}
BASE_SCENARIO = "three_obstacles"
SCHEMES = ("dt", "predetermined", "no_comm")
METRICS = ("mean_deviation_m", "sum_rate_bps_hz")


def factor_grid(factor: str, seeds: int | None, keep_base: bool, schemes: tuple[str, ...] = SCHEMES,
                extremes: bool = False):
    """The factor's grid (first `seeds` seeds, `schemes` only, only its strongest level when `extremes`), without
    the base level unless `keep_base`. The folder name says which subset it holds."""
    grid = load_grid(scenarios_dir() / "grids" / f"dt_{factor}.toml", CaseSpace.from_module())
    name = grid.name + ("" if seeds is None else f".seeds{seeds}")
    changes: dict = {"schemes": tuple(s for s in grid.schemes if s in schemes)}
    if changes["schemes"] != grid.schemes:
        name += "." + "-".join(changes["schemes"])
    if seeds is not None:
        changes["seeds"] = grid.seeds[:seeds]
    key = FACTORS[factor]
    keep_base = keep_base or factor == "trail"         # its cases are never the base case's
    if key is None:
        changes["scenarios"] = tuple(s for s in grid.scenarios if keep_base or s != BASE_SCENARIO)
    else:
        levels = {k: tuple(v for v in vals if keep_base or v != BASE[k]) for k, vals in grid.sweep}
        if extremes:
            levels = {k: tuple(v for v in vals if v == BASE[k] or v == max(vals)) for k, vals in levels.items()}
            name += ".extremes"
        changes["sweep"] = tuple(levels.items())
    return dataclasses.replace(grid, name=name, **changes)


def run(factors: list[str], seeds: int | None, out: Path, schemes: tuple[str, ...] = SCHEMES,
        extremes: bool = False) -> int:
    """Flies the factor grids in order (the first one keeps the base case); returns the number of failed cases."""
    failed = 0
    for i, factor in enumerate(factors):
        grid = factor_grid(factor, seeds, keep_base=(i == 0), schemes=schemes, extremes=extremes)
        reused = prefill(grid, out)
        report = run_batch(grid, out / grid.name, workers=1, progress=sys.stderr)
        if reused:
            print(f"dt_sweep: {grid.name}: {reused} case(s) taken from other folders under {out} (same id)")
        print(f"dt_sweep: {grid.name}: {report.total} cases, {report.ran} flown, {report.failed} failed, "
              f"{report.wall_s:.0f} s", flush=True)
        failed += report.failed
        if report.interrupted:
            print("dt_sweep: interrupted; rerun the same command to go on", file=sys.stderr)
            return max(failed, 1)
    return failed


def prefill(grid, out: Path) -> int:
    """Copies into OUT/<grid name> the finished cases of this grid found in the other folders under OUT (a case id
    hashes the whole case, so they are the same flights); returns how many."""
    folder = out / grid.name
    folder.mkdir(parents=True, exist_ok=True)
    prepare_folder(grid, folder)
    have = read_results(folder)
    others = {i: r for i, r in load_cases(out).items() if i not in have}
    ids = {c["id"] for c in grid.cases()}
    lines = [r for i, r in others.items() if i in ids]
    for line in lines:
        append_jsonl(folder / "results.jsonl", line)
    return len(lines)


def load_cases(out: Path) -> dict[str, dict]:
    """Every ok case under OUT (merged by id)."""
    merged: dict[str, dict] = {}
    for results in sorted(out.glob("*/results.jsonl")):
        merged.update({i: r for i, r in read_results(results).items() if r["status"] == "ok"})
    return merged


def level_of(case: dict) -> tuple[str, object] | None:
    """(factor, level) of a case that differs from the base case in at most one factor; the base case is
    ("base", None)."""
    params = case["params"]
    diffs = [k for k, v in BASE.items() if params.get(k, v) != v]
    if case["scenario"] == TRAIL:
        gust = FACTORS["trail"]
        return ("trail", params.get(gust, BASE[gust])) if not set(diffs) - {gust} else None
    if case["scenario"] != BASE_SCENARIO:
        return ("obstacles", case["scenario"]) if not diffs else None
    if not diffs:
        return ("base", None)
    if len(diffs) > 1:
        return None
    factor = next(f for f, k in FACTORS.items() if k == diffs[0])
    return factor, params[diffs[0]]


def _values(cases: dict, level_cases: list[dict], scheme: str, metric: str) -> dict[int, float]:
    return {c["case"]["seed"]: float(c["result"]["metrics"][metric]) for c in level_cases
            if c["case"]["scheme"] == scheme and c["result"]["metrics"].get(metric) is not None}


def _paired(a: dict[int, float], b: dict[int, float]) -> dict:
    seeds = sorted(set(a) & set(b))
    diff = paired_differences([a[s] for s in seeds], [b[s] for s in seeds])
    out = mean_ci(diff) if diff else {"n": 0}
    base = [b[s] for s in seeds]
    out["relative"] = (sum(diff) / sum(base)) if diff and sum(base) else None
    return out


def summary_rows(cases: dict[str, dict]) -> list[dict]:
    """One row per (factor, level): per scheme and metric mean_ci, and the paired differences of dt."""
    groups: dict[tuple, list[dict]] = {}
    for rec in cases.values():
        lv = level_of(rec["case"])
        if lv is not None:
            groups.setdefault((lv[0], json.dumps(lv[1])), []).append(rec)
    rows = []
    for factor in FACTORS:
        base_level = BASE_SCENARIO if FACTORS[factor] is None else BASE[FACTORS[factor]]
        levels = [] if factor == "trail" else [(json.dumps(base_level), groups.get(("base", "null"), []))]
        levels += [(lv, g) for (f, lv), g in groups.items() if f == factor]
        for lv, group in sorted(levels, key=lambda x: str(json.loads(x[0])) if factor == "obstacles"
                                else float(json.loads(x[0]))):
            is_base = factor != "trail" and json.loads(lv) == base_level
            row = {"factor": factor, "level": json.loads(lv), "base": is_base}
            for metric in METRICS:
                vals = {s: _values(cases, group, s, metric) for s in SCHEMES}
                row[metric] = {s: mean_ci(list(v.values())) if v else {"n": 0} for s, v in vals.items()}
                row[metric]["dt_minus_predetermined"] = _paired(vals["dt"], vals["predetermined"])
                row[metric]["dt_minus_no_comm"] = _paired(vals["dt"], vals["no_comm"])
            row["contacts"] = {s: int(sum(c["result"]["metrics"].get("collisions") or 0 for c in group
                                          if c["case"]["scheme"] == s)) for s in SCHEMES}
            rows.append(row)
    return rows


def _fmt(v: dict) -> str:
    if not v.get("n"):
        return "-"
    lo, hi = v.get("ci95_low"), v.get("ci95_high")
    ci = f" [{lo:.2f}, {hi:.2f}]" if lo is not None else ""
    return f"{v['mean']:.2f}{ci}"


def markdown(rows: list[dict]) -> str:
    """The summary as a Markdown table (deviation and rate per scheme; paired dt − predetermined)."""
    head = ("| factor | level | n | deviation dt / predetermined / no_comm (m) | dt − pred. deviation (m) | rel. | "
            "sum rate dt / predetermined / no_comm (bit/s/Hz) | dt − pred. rate | contacts |")
    lines = [head, "|" + "---|" * 9]
    for r in rows:
        d, q = r["mean_deviation_m"], r["sum_rate_bps_hz"]
        rel = d["dt_minus_predetermined"].get("relative")
        lines.append(f"| {r['factor']} | {r['level']}{' (base)' if r['base'] else ''} | {d['dt'].get('n', 0)} | "
                     + " / ".join(_fmt(d[s]) for s in SCHEMES) + f" | {_fmt(d['dt_minus_predetermined'])} | "
                     + ("-" if rel is None else f"{100 * rel:+.1f} %") + " | "
                     + " / ".join(_fmt(q[s]) for s in SCHEMES) + f" | {_fmt(q['dt_minus_predetermined'])} | "
                     + " / ".join(str(r["contacts"][s]) for s in SCHEMES) + " |")
    return "\n".join(lines)


def write_csv(rows: list[dict], path: Path) -> None:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["factor", "level", "metric", "scheme", "n", "mean", "std", "ci95_low", "ci95_high"])
    for r in rows:
        for metric in METRICS:
            for scheme, v in r[metric].items():
                w.writerow([r["factor"], r["level"], metric, scheme, v.get("n"), v.get("mean"), v.get("std"),
                            v.get("ci95_low"), v.get("ci95_high")])
    write_text_atomic(path, buf.getvalue())


def plot(rows: list[dict], path: Path) -> None:
    """Deviation (top) and sum rate (bottom) against each factor's level, per scheme, with 95 % intervals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(FACTORS), figsize=(4 * len(FACTORS), 6.5), squeeze=False)
    for j, factor in enumerate(FACTORS):
        sub = [r for r in rows if r["factor"] == factor]
        labels = [str(r["level"]) for r in sub]
        for i, metric in enumerate(METRICS):
            ax = axes[i][j]
            for k, scheme in enumerate(SCHEMES):
                xs = [x + 0.1 * (k - 1) for x in range(len(sub))]
                v = [r[metric][scheme] for r in sub]
                ys = [c.get("mean") for c in v]
                err = [[(c["mean"] - c["ci95_low"]) if c.get("ci95_low") is not None else 0 for c in v],
                       [(c["ci95_high"] - c["mean"]) if c.get("ci95_high") is not None else 0 for c in v]]
                ok = [y is not None for y in ys]
                if any(ok):
                    ax.errorbar([x for x, o in zip(xs, ok, strict=True) if o], [y for y in ys if y is not None],
                                yerr=[[e for e, o in zip(err[0], ok, strict=True) if o],
                                      [e for e, o in zip(err[1], ok, strict=True) if o]],
                                marker="o", capsize=3, label=scheme)
            ax.set_xticks(range(len(sub)), labels)
            ax.set_xlabel(FACTORS[factor] or "scenario")
            ax.set_ylabel("mean deviation (m)" if i == 0 else "sum rate (bit/s/Hz)")
            ax.grid(alpha=0.3)
    axes[0][0].legend()
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    from aam_mujoco.util.io import write_bytes_atomic

    write_bytes_atomic(path, buf.getvalue())


def summarize(out: Path) -> None:
    rows = summary_rows(load_cases(out))
    write_json_atomic(out / "summary.json", rows)
    write_csv(rows, out / "summary.csv")
    plot(rows, out / "dt_sweep.png")
    print(markdown(rows))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("command", choices=("run", "summarize"))
    ap.add_argument("--seeds", type=int, default=None, help="the first N seeds of each grid (default all 10)")
    ap.add_argument("--factors", default=",".join(FACTORS), help=f"comma list from {', '.join(FACTORS)}")
    ap.add_argument("--schemes", default=",".join(SCHEMES), help="a subset of the schemes (default all three)")
    ap.add_argument("--extremes", action="store_true", help="only the base and the strongest level of each factor")
    ap.add_argument("--out", type=Path, default=Path("runs/dt_sweep"))
    args = ap.parse_args(argv)
    factors = [f for f in args.factors.split(",") if f]
    schemes = tuple(s for s in args.schemes.split(",") if s)
    bad = [f for f in factors if f not in FACTORS] + [s for s in schemes if s not in SCHEMES]
    if bad or not schemes or (args.seeds is not None and args.seeds < 1):
        print(f"dt_sweep: --factors must be from {', '.join(FACTORS)}, --schemes from {', '.join(SCHEMES)} (got "
              f"{', '.join(bad) or 'ok'}); --seeds >= 1", file=sys.stderr)
        return 2
    if args.command == "run":
        return 1 if run(factors, args.seeds, args.out, schemes, args.extremes) else 0
    summarize(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
