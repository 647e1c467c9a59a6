"""The schemes_three / schemes_five figures: dt, predetermined and no_comm from the batch grid
scenarios/grids/schemes.toml (slot sum rate, mean ± std over the seeds, and the lowest seed's trajectories)."""

from __future__ import annotations

from typing import Any

import numpy as np

from aam_mujoco.analysis.stats import mean_ci
from aam_mujoco.figures.common import (
    PAPER,
    SCHEME_LABELS,
    SCHEME_SCENARIOS,
    SCHEME_STYLE,
    TWIN_SCHEME_ORDER,
    Drawn,
    FiguresError,
)
from aam_mujoco.figures.context import Context, by_seed, failure_note, matching, metric, slot_positions, slot_sums
from aam_mujoco.figures.plotting import draw_geometry, draw_platoon, markevery, new_figure, position_columns
from aam_mujoco.figures.registry import figure

__all__ = ["schemes_five", "schemes_three"]


def _paired_runs(ctx: Context, name: str) -> tuple[Any, dict[str, dict[int, dict]], list[int], list[dict]]:
    """(batch data, ok lines per scheme by seed, the seeds ok for every scheme, failed lines) of a schemes figure."""
    scenario_name = SCHEME_SCENARIOS[name]
    data = ctx.batch("schemes")
    grid = data.grid
    per_scheme, failed = {}, []
    for scheme in TWIN_SCHEME_ORDER:
        ok, bad = matching(data, scenario_name, scheme, grid.fixed)
        per_scheme[scheme] = by_seed(ok)
        failed += bad
    seeds = sorted(set.intersection(*(set(v) for v in per_scheme.values())))
    if not seeds:
        note = f"; {len(failed)} failed, first: {failed[0].get('error', '')}" if failed else ""
        raise FiguresError(f"{name} ({data.source}): no seed has ok results for all of "
                           f"{', '.join(TWIN_SCHEME_ORDER)} on {scenario_name} with {dict(grid.fixed)}{note}")
    return data, per_scheme, seeds, failed


def _table(rates: dict[str, np.ndarray], traj: dict[str, np.ndarray], seeds: list[int], slot_s: float,
           traj_seed: int) -> tuple[list[str], list[list[Any]]]:
    """CSV header and rows: per scheme and slot boundary, the rate statistics and the trajectory seed's positions."""
    header = ["scheme", "slot", "time_s", "sum_rate_mean_bps_hz", "sum_rate_std_bps_hz", "n_seeds",
              "trajectory_seed"] + position_columns(traj["dt"].shape[1])
    rows: list[list[Any]] = []
    for k in TWIN_SCHEME_ORDER:
        r = rates[k]
        mean = r.mean(axis=0)
        std = r.std(axis=0, ddof=1) if len(seeds) > 1 else np.full(r.shape[1], np.nan)
        for n in range(traj[k].shape[0]):
            has = n < r.shape[1]
            rows.append([k, n, n * slot_s, mean[n] if has else None, std[n] if has else None, len(seeds),
                         traj_seed] + [float(v) for v in traj[k][n].ravel()])
    return header, rows


def _draw(scenario: Any, scenario_name: str, rates: dict[str, np.ndarray], traj: dict[str, np.ndarray],
          seeds: list[int], traj_seed: int) -> Any:
    """The 2 x 2 figure: rates (mean ± std band) and one top-view trajectory panel per scheme."""
    fig, axes = new_figure(2, 2, (13.0, 6.5))
    ax = axes[0, 0]
    for k in TWIN_SCHEME_ORDER:
        r = rates[k]
        x = np.arange(r.shape[1])
        mean = r.mean(axis=0)
        colour, marker = SCHEME_STYLE[k]
        ax.plot(x, mean, color=colour, marker=marker, ms=4, markevery=markevery(len(x)), lw=1.6,
                label=f"{SCHEME_LABELS[k]}")
        if len(seeds) > 1:
            std = r.std(axis=0, ddof=1)
            ax.fill_between(x, mean - std, mean + std, color=colour, alpha=0.2, lw=0)
    ax.set_xlabel("slot")
    ax.set_ylabel("slot sum rate (bit/s/Hz)")
    ax.set_title(f"(a) transmission rate, mean ± std over {len(seeds)} seed(s)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    for k, pos, label in zip(TWIN_SCHEME_ORDER, ((0, 1), (1, 0), (1, 1)), "bcd", strict=True):
        ax = axes[pos]
        draw_geometry(ax, scenario, "xy")
        draw_platoon(ax, traj[k], "xy")
        ax.set_title(f"({label}) {SCHEME_LABELS[k]}: trajectory, seed {traj_seed}")
        ax.grid(alpha=0.2)
    fig.legend(*axes[0, 1].get_legend_handles_labels(), loc="outside lower center", ncols=7, fontsize=8)
    fig.suptitle(f"Flight control schemes on {scenario_name}")
    return fig


def _headline(name: str, per_scheme: dict[str, dict[int, dict]], seeds: list[int], failed: list[dict],
              source: str, where: str) -> dict[str, Any]:
    """Per scheme: sum rate and mean deviation statistics, collisions, policy; the dt gains; the failures."""
    headline: dict[str, Any] = {"scenario": SCHEME_SCENARIOS[name], "seeds": seeds, "source": source}
    for k in TWIN_SCHEME_ORDER:
        recs = [per_scheme[k][s] for s in seeds]
        headline[k] = {
            "sum_rate_bps_hz": mean_ci([metric(x, "sum_rate_bps_hz", where) for x in recs]),
            "mean_deviation_m": mean_ci([metric(x, "mean_deviation_m", where) for x in recs]),
            "collisions": int(sum(metric(x, "collisions", where) for x in recs)),
            "policy": sorted({str(x.get("result", {}).get("twin", {}).get("policy", "")) for x in recs}),
        }
    dt = headline["dt"]["sum_rate_bps_hz"]["mean"]
    for other in ("no_comm", "predetermined"):
        ref = headline[other]["sum_rate_bps_hz"]["mean"]
        headline[f"dt_gain_over_{other}_pct"] = 100.0 * (dt / ref - 1.0) if ref else None
    headline["failed_cases"] = failure_note(failed)
    headline["paper"] = PAPER.get(name, {})
    return headline


def _schemes(ctx: Context, name: str) -> Drawn:
    """A schemes figure on SCHEME_SCENARIOS[name], over the seeds with ok results for every scheme."""
    data, per_scheme, seeds, failed = _paired_runs(ctx, name)
    scenario_name = SCHEME_SCENARIOS[name]
    where = f"{name} ({data.source})"
    scenario = ctx.scenario(scenario_name)
    rates = {k: np.stack([slot_sums(per_scheme[k][s], where) for s in seeds]) for k in TWIN_SCHEME_ORDER}
    traj_seed = seeds[0]
    traj = {k: slot_positions(per_scheme[k][traj_seed], where) for k in TWIN_SCHEME_ORDER}
    first = per_scheme["dt"][traj_seed]
    slot_s = float(first.get("result", {}).get("slot_s") or scenario.time.slot_s)
    header, rows = _table(rates, traj, seeds, slot_s, traj_seed)
    fig = _draw(scenario, scenario_name, rates, traj, seeds, traj_seed)
    return Drawn(fig, header, rows, _headline(name, per_scheme, seeds, failed, data.source, where))


@figure("schemes_three")
def schemes_three(ctx: Context) -> Drawn:
    """The flight control schemes on three_obstacles."""
    return _schemes(ctx, "schemes_three")


@figure("schemes_five")
def schemes_five(ctx: Context) -> Drawn:
    """The flight control schemes on five_obstacles."""
    return _schemes(ctx, "schemes_five")
