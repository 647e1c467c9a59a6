"""The sync_frequency figure: dt on three_obstacles with sync_every f from the batch grid
scenarios/grids/sync_frequency.toml; run sum rate and mean deviation against the number of syncs."""

from __future__ import annotations

from typing import Any

import numpy as np

from aam_mujoco.analysis.stats import mean_ci
from aam_mujoco.figures.common import PAPER, SCHEME_STYLE, Drawn, FiguresError
from aam_mujoco.figures.context import Context, failure_note, matching, metric, slot_sums
from aam_mujoco.figures.plotting import new_figure
from aam_mujoco.figures.registry import figure

__all__ = ["sync_frequency"]


def _syncs(sync_every: int, slots: int) -> int:
    """Syncs of a dt run: the slot boundaries f, 2f, ... < N (twin.syncs_for)."""
    return len(range(int(sync_every), int(slots), int(sync_every)))


@figure("sync_frequency")
def sync_frequency(ctx: Context) -> Drawn:
    """Run sum rate and mean deviation, mean ± std over the seeds, against the number of DT syncs."""
    data = ctx.batch("sync_frequency")
    grid = data.grid
    where = f"sync_frequency ({data.source})"
    scenario_name = grid.scenarios[0]
    lines, failed = matching(data, scenario_name, "dt", grid.fixed, ignore=("twin.sync_every",))
    wanted = dict(grid.sweep).get("twin.sync_every") if ctx.from_batch is None else None
    groups: dict[int, dict[int, dict]] = {}
    for rec in lines:
        f = rec["case"]["params"].get("twin.sync_every")
        if f is None or (wanted is not None and f not in wanted):
            continue
        groups.setdefault(int(f), {})[int(rec["case"]["seed"])] = rec
    if not groups:
        note = f"; {len(failed)} failed, first: {failed[0].get('error', '')}" if failed else ""
        raise FiguresError(f"{where}: no ok dt results on {scenario_name} with twin.sync_every set and "
                           f"{dict(grid.fixed)}{note}")
    seeds = sorted(set.intersection(*(set(v) for v in groups.values())))
    if not seeds:
        raise FiguresError(f"{where}: no seed has ok results for every sync_every in {sorted(groups)}")
    slots = len(slot_sums(next(iter(groups.values()))[seeds[0]], where))
    order = sorted(groups, key=lambda f: (_syncs(f, slots), -f))
    header = ["syncs", "sync_every", "sum_rate_mean_bps_hz", "sum_rate_std_bps_hz", "mean_deviation_mean_m",
              "mean_deviation_std_m", "n_seeds"]
    rows: list[list[Any]] = []
    by_syncs: dict[str, Any] = {}
    for f in order:
        recs = [groups[f][s] for s in seeds]
        rate = mean_ci([metric(x, "sum_rate_bps_hz", where) for x in recs])
        dev = mean_ci([metric(x, "mean_deviation_m", where) for x in recs])
        k = _syncs(f, slots)
        rows.append([k, f, rate["mean"], rate["std"], dev["mean"], dev["std"], len(seeds)])
        recorded = sorted({x.get("result", {}).get("twin", {}).get("totals", {}).get("syncs") for x in recs},
                          key=lambda v: (v is None, v))
        key = str(k) if str(k) not in by_syncs else f"{k} (sync_every {f})"
        by_syncs[key] = {"sync_every": f, "sum_rate_bps_hz": rate, "mean_deviation_m": dev,
                         "syncs_recorded": recorded}
    fig, axes = new_figure(1, 2, (11.0, 4.2))
    a, b = axes[0]
    ks = [r[0] for r in rows]
    xs = np.arange(len(rows))
    for ax, mean_i, std_i, label in ((a, 2, 3, "sum rate, mean over slots (bit/s/Hz)"),
                                     (b, 4, 5, "mean distance deviation (m)")):
        means = np.array([r[mean_i] for r in rows], dtype=float)
        stds = np.array([np.nan if r[std_i] is None else r[std_i] for r in rows], dtype=float)
        colour, marker = SCHEME_STYLE["dt"]
        ax.errorbar(xs, means, yerr=None if np.all(np.isnan(stds)) else np.nan_to_num(stds), fmt="-",
                    marker=marker, color=colour, capsize=4, lw=1.5, ms=6, label="dt, mean over seeds")
        if len(seeds) > 1:
            ax.fill_between(xs, means - stds, means + stds, color=colour, alpha=0.2, lw=0, label="± 1 std")
        ax.legend(fontsize=8)
        ax.set_xticks(xs, [f"{r[0]}\n(every {r[1]})" for r in rows])
        ax.set_xlabel(f"DT synchronisations in {slots} slots (sync_every)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    a.set_title(f"(a) transmission rate ({len(seeds)} seed(s))")
    b.set_title("(b) mean distance deviation")
    fig.suptitle(f"Impact of DT synchronisation on {scenario_name}")
    none = by_syncs.get("0")
    most = by_syncs[str(max(ks))]
    change = None
    if none is not None and max(ks) > 0 and none["mean_deviation_m"]["mean"]:
        change = 100.0 * (most["mean_deviation_m"]["mean"] / none["mean_deviation_m"]["mean"] - 1.0)
    headline = {"scenario": scenario_name, "slots": slots, "seeds": seeds, "by_syncs": by_syncs,
                "deviation_change_pct": change, "failed_cases": failure_note(failed), "source": data.source,
                "paper": PAPER["sync_frequency"]}
    return Drawn(fig, header, rows, headline)

