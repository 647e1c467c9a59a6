"""What the `aam` command writes and prints about a run: the `aam run --json` document (its keys documented in
one table, RUN_JSON_KEYS, that a test checks against a real run and that docs/run-json.md is generated from) and
the summary table that `aam train` ends with.

`python -m aam_mujoco.cli.reports [PATH]` writes the generated docs page (default docs/run-json.md)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from aam_mujoco._version import __version__

RUN_JSON_SCHEMA_VERSION = 2
"""The layout of the `aam run --json` document; raised when a key changes meaning or is removed."""

ALWAYS, TWIN = "always", "digital-twin schemes (dt, predetermined, no_comm)"
RUN_JSON_KEYS: tuple[tuple[str, str, str], ...] = (
    ("schema_version", ALWAYS, f"the layout of this document (an integer, now {RUN_JSON_SCHEMA_VERSION})"),
    ("aam_version", ALWAYS, "the aam-mujoco version that wrote it"),
    ("scenario", ALWAYS, "the scenario's name"),
    ("scheme", ALWAYS, "fixed, dqn, dt, predetermined or no_comm"),
    ("seed", ALWAYS, "the seed flown (the scenario's or --seed)"),
    ("status", ALWAYS, "ok, collided (an eVTOL touched something) or diverged (partial result)"),
    ("message", ALWAYS, "why the status is not ok (empty when ok)"),
    ("slots", ALWAYS, "slots flown N"),
    ("slot_s", ALWAYS, "slot length δ, s"),
    ("wall_s", ALWAYS, "wall-clock time of the flight, s"),
    ("metrics", ALWAYS, "deviation (m), separation and clearance (m), collisions and contacts, losses of "
                        "separation, safety-filter activity, arrival (per eVTOL), with the energy accounting "
                        "electric_energy_j, electric_power_mean_w, electric_power_peak_w, energy_per_km_j (per "
                        "eVTOL), min_soc, final_soc and the reserve_breached events, and, with the SIM, sum rate, "
                        "rate per eVTOL and its minimum (bit/s/Hz), served fraction per eVTOL and the longest "
                        "unserved gap (slots), and, with several stations, handovers per eVTOL and station_share "
                        "(the fraction of eVTOL-slots each station served; docs/metrics.md)"),
    ("events", ALWAYS, "time-stamped events of the flight (contacts, obstacles appearing, ...)"),
    ("record", ALWAYS, "the path of the flight record written beside it (`--record`; the series: docs/record.md), "
                       "or null"),
    ("twin", TWIN, "the digital twin's record: syncs, messages and bytes, prediction errors, totals"),
)
"""Every top-level key of the `aam run --json` document: (key, when present, what it holds)."""


def run_document(result: Any, record: str | Path | None = None) -> dict[str, Any]:
    """The `aam run --json` document of a RunResult: schema and package versions, the result's dict (metrics and
    events) and the path of its flight record (None: not written)."""
    return {"schema_version": RUN_JSON_SCHEMA_VERSION, "aam_version": __version__, **result.to_dict(),
            "record": None if record is None else str(record)}


def write_run_json(path: str | Path, result: Any, record: str | Path | None = None) -> Path:
    """Writes the run document atomically (the project's atomic JSON writer)."""
    from aam_mujoco.util.io import write_json_atomic

    return write_json_atomic(path, run_document(result, record))


def run_json_markdown() -> str:
    """The docs page on the run JSON, generated from RUN_JSON_KEYS."""
    rows = "\n".join(f"| `{key}` | {when} | {text} |" for key, when, text in RUN_JSON_KEYS)
    return ("# The `aam run --json` document\n\n"
            "Generated from `RUN_JSON_KEYS` in `aam_mujoco/cli/reports.py` by `python -m aam_mujoco.cli.reports`; do "
            "not "
            "edit (a test regenerates it and compares).\n\n"
            "One JSON object in SI units (rates in bit/s/Hz): metrics and events. The series (states, "
            "attitudes, thrusts, filter activity, gains, rates, powers, SIM phases) are in the flight record, "
            "`aam run --record OUT.nc` ([record.md](record.md)), named by `record`. Schema 1 carried "
            "`slot_series` and `step_series` here (`aam render` refuses such a file: re-run with `--record`); "
            "`--no-series` is now a no-op. A diverged run's partial document has the same keys.\n\n"
            f"| key | present | holds |\n|---|---|---|\n{rows}\n")


def _cell(value: Any) -> str:
    return f"{value:.3f}" if isinstance(value, float) else str(value)


def train_summary_table(summary: Any, convergence_path: Path | None = None) -> str:
    """The table `aam train` ends with (as `aam run` ends with its metrics table), from a learn.TrainSummary and the
    convergence plot written (None: matplotlib missing)."""
    returns = summary.returns
    rows = [("episodes", f"{summary.episodes} ({len(returns)} run now)"
                         + (", stopped early" if summary.stopped_early else "")),
            ("steps", str(summary.steps)), ("updates", str(summary.updates)),
            ("epsilon", f"{summary.epsilon:.3f}"),
            ("mean return", f"{sum(returns) / len(returns):.3f} (episodes run now)" if returns else "-"),
            ("last return", f"{returns[-1]:.3f}" if returns else "-")]
    for key in ("return", "mean_deviation_m", "sum_rate_bps_hz", "collisions"):
        values = [r[key] for r in summary.eval_results if r.get(key) is not None]
        if values:
            rows.append((f"eval {key}", " ".join(_cell(v) for v in values)
                         + f" (seeds {' '.join(str(r['seed']) for r in summary.eval_results)})"))
    rows += [("wall time", f"{summary.wall_s:.1f} s"), ("training log", str(summary.log_path)),
             ("checkpoint", str(summary.checkpoint_path)),
             ("convergence plot", str(convergence_path or "- (matplotlib missing)"))]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


def main(argv: list[str] | None = None) -> int:
    """Writes the generated docs page (default docs/run-json.md)."""
    from aam_mujoco.util.io import write_text_atomic

    args = sys.argv[1:] if argv is None else argv
    path = Path(args[0]) if args else Path("docs") / "run-json.md"
    write_text_atomic(path, run_json_markdown())
    print(f"written {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
