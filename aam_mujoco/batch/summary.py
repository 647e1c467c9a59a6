"""Batch summaries: the numeric metrics of the ok cases, per scenario, scheme and swept setting, as n, mean, sample
std and a Student-t confidence interval (`aam_mujoco.analysis.stats`), written to DIR/summary.csv or shown as a table.
Beside
the statistics, every row counts the setting's cases that are ok, failed (an error) and diverged (a flight that blew
up, or collided: kept in results.jsonl with its partial metrics, left out of the statistics)."""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from aam_mujoco.batch.executors import OUTCOMES
from aam_mujoco.batch.grid import canonical_json
from aam_mujoco.batch.store import GRID_JSON, RESULTS, SUMMARY, read_results

__all__ = ["SummaryRow", "flatten_numeric", "format_summary", "summarize", "write_summary"]


def _numbers(value: Any) -> list[float] | None:
    """All numbers of a (nested) list, or None when it holds anything else."""
    out: list[float] = []
    for item in value:
        if isinstance(item, list):
            inner = _numbers(item)
            if inner is None:
                return None
            out.extend(inner)
        elif isinstance(item, (int, float)):
            out.append(float(item))
        elif item is not None:
            return None
    return out


def flatten_numeric(obj: Mapping[str, Any], prefix: str = "") -> dict[str, float]:
    """Numeric leaves of a nested dict under dotted names: numbers as floats, bools as 0/1, (nested) lists of
    numbers as their mean; None, NaN, strings, empty lists and lists of other things are left out."""
    out: dict[str, float] = {}
    for key, value in obj.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten_numeric(value, f"{name}."))
            continue
        if isinstance(value, list):
            nums = _numbers(value)
            if not nums:
                continue
            x = math.fsum(nums) / len(nums)
        elif isinstance(value, (int, float)):
            x = float(value)
        else:
            continue
        if math.isfinite(x):
            out[name] = x
    return out


@dataclass(frozen=True)
class SummaryRow:
    """Statistics of one metric over the seeds of one (scenario, scheme, swept setting)."""

    scenario: str
    scheme: str
    setting: tuple[tuple[str, Any], ...]  # swept parameter values
    metric: str
    n: int
    mean: float
    std: float
    ci_low: float
    ci_high: float
    cases_ok: int
    cases_failed: int
    cases_diverged: int = 0  # flights that diverged (or collided): not in the statistics


def summarize(out_dir: str | Path, confidence: float = 0.95) -> list[SummaryRow]:
    """Mean, sample std and a Student-t confidence interval of every numeric metric of the ok cases, per scheme and
    setting (scenario + swept parameters from grid.json; without it, the parameters that vary)."""
    out = Path(out_dir)
    if not (out / RESULTS).exists():
        raise ValueError(f"{out}: no {RESULTS} (is this a batch output folder?)")
    records = read_results(out)
    grid_file = out / GRID_JSON
    if grid_file.exists():
        grid = json.loads(grid_file.read_text())
        sweep_keys = list(grid.get("sweep", {}))
        order = [c["id"] for c in grid.get("cases", [])]
        in_grid = set(order)
        records = {i: r for i, r in records.items() if i in in_grid} if order else records
    else:
        order = []
        values: dict[str, set] = {}
        for rec in records.values():
            for k, v in rec["case"]["params"].items():
                values.setdefault(k, set()).add(canonical_json(v))
        sweep_keys = [k for k, v in values.items() if len(v) > 1]
    known = set(order)
    ordered = [records[i] for i in order if i in records] + [r for i, r in records.items() if i not in known]

    groups: dict[tuple, dict[str, Any]] = {}
    for rec in ordered:
        case = rec["case"]
        setting = tuple((k, case["params"].get(k)) for k in sweep_keys)
        key = (case["scenario"], case["scheme"], canonical_json(setting))
        group = groups.setdefault(key, {"setting": setting, "ok": 0, "failed": 0, "diverged": 0, "metrics": {}})
        if rec["status"] != "ok":
            group["diverged" if rec["status"] in OUTCOMES else "failed"] += 1
            continue
        group["ok"] += 1
        for name, x in flatten_numeric(rec.get("result", {})).items():
            group["metrics"].setdefault(name, []).append(x)
    from aam_mujoco.analysis.stats import mean_std_ci  # numpy and scipy: not at import, so that pool workers stay light

    rows = []
    for (scenario, scheme, _), group in groups.items():
        for metric, xs in group["metrics"].items():
            n, mean, std, lo, hi = mean_std_ci(xs, confidence)
            rows.append(SummaryRow(scenario, scheme, group["setting"], metric, n, mean, std, lo, hi,
                                   group["ok"], group["failed"], group["diverged"]))
        if not group["metrics"]:
            rows.append(SummaryRow(scenario, scheme, group["setting"], "", 0, math.nan, math.nan, math.nan,
                                   math.nan, group["ok"], group["failed"], group["diverged"]))
    return rows


def _cell(x: Any) -> str:
    if isinstance(x, float):
        return "" if not math.isfinite(x) else repr(x)
    return str(x)


def write_summary(out_dir: str | Path, rows: Sequence[SummaryRow] | None = None, confidence: float = 0.95) -> Path:
    """Writes DIR/summary.csv atomically: scenario, scheme, swept parameters, metric, n, mean, std, ci95_low,
    ci95_high, cases_ok, cases_failed, cases_diverged (one row per setting and metric; empty cells where undefined)."""
    from aam_mujoco.util.io import write_text_atomic

    out = Path(out_dir)
    rows = summarize(out, confidence) if rows is None else rows
    keys = list(dict.fromkeys(k for r in rows for k, _ in r.setting))
    pct = f"{100 * confidence:g}"
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["scenario", "scheme", *keys, "metric", "n", "mean", "std", f"ci{pct}_low", f"ci{pct}_high",
                     "cases_ok", "cases_failed", "cases_diverged"])
    for r in rows:
        setting = dict(r.setting)
        writer.writerow([r.scenario, r.scheme, *(_cell(setting.get(k, "")) for k in keys), r.metric, r.n,
                         _cell(r.mean), _cell(r.std), _cell(r.ci_low), _cell(r.ci_high), r.cases_ok,
                         r.cases_failed, r.cases_diverged])
    return write_text_atomic(out / SUMMARY, buf.getvalue())


def format_summary(rows: Iterable[SummaryRow]) -> str:
    """A plain-text table of summary rows: setting, metric, n, mean, std and the 95 % CI."""
    table = [("scenario", "scheme", "setting", "metric", "n", "mean", "std", "95% CI", "ok", "failed", "diverged")]

    def g(x: float) -> str:
        return f"{x:.4g}" if math.isfinite(x) else "-"

    for r in rows:
        setting = " ".join(f"{k}={v}" for k, v in r.setting) or "-"
        ci = f"[{g(r.ci_low)}, {g(r.ci_high)}]" if math.isfinite(r.ci_low) else "-"
        table.append((r.scenario, r.scheme, setting, r.metric or "-", str(r.n), g(r.mean), g(r.std), ci,
                      str(r.cases_ok), str(r.cases_failed), str(r.cases_diverged)))
    widths = [max(len(row[i]) for row in table) for i in range(len(table[0]))]
    return "\n".join("  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip()
                     for row in table)
