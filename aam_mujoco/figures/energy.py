"""The energy figure: energy per eVTOL by scheme on three and five obstacles (grids schemes and energy_schemes), and
energy and deviation against the Dryden turbulence level with the safety filter on and off (grid
energy_turbulence); means with 95 % Student-t intervals over the seeds, paired on the same seeds."""

from __future__ import annotations

from typing import Any

import numpy as np

from aam_mujoco.analysis.stats import mean_ci, paired_differences
from aam_mujoco.figures.common import SERIES_COLOURS, Drawn, FiguresError
from aam_mujoco.figures.context import Context, by_seed, failure_note, matching, metric
from aam_mujoco.figures.plotting import new_figure
from aam_mujoco.figures.registry import figure

__all__ = ["energy"]

J_PER_KWH = 3.6e6
SCHEMES = ("fixed", "dqn", "dt", "predetermined", "no_comm")
LEVELS = ("light", "moderate", "severe")
SCENARIOS = ("three_obstacles", "five_obstacles")


def _energy_kwh(rec: dict, where: str) -> float:
    """The mean over the eVTOLs of a result line's electric_energy_j, in kWh."""
    e = rec.get("result", {}).get("metrics", {}).get("electric_energy_j")
    if not e:
        raise FiguresError(f"{where}: case {rec['id']} has no metrics.electric_energy_j (energy accounting off?)")
    return float(np.mean(e)) / J_PER_KWH


def _ci(values: list[float]) -> tuple[float, float, float]:
    """(mean, low, high) of a 95 % interval (the mean for both ends with one value)."""
    s = mean_ci(values)
    m = float(s["mean"])
    return m, float(s["ci95_low"] if s["ci95_low"] is not None else m), float(
        s["ci95_high"] if s["ci95_high"] is not None else m)


def _by_scheme(ctx: Context) -> tuple[dict[tuple[str, str], list[float]], list[dict]]:
    """Energy per eVTOL (kWh), per (scenario, scheme), over the seeds every scheme flew."""
    out: dict[tuple[str, str], list[float]] = {}
    failed: list[dict] = []
    grids = {"dt": "schemes", "predetermined": "schemes", "no_comm": "schemes", "fixed": "energy_schemes",
             "dqn": "energy_schemes"}
    for scenario in SCENARIOS:
        lines: dict[str, dict[int, dict]] = {}
        for scheme in SCHEMES:
            data = ctx.batch(grids[scheme])
            ok, bad = matching(data, scenario, scheme, data.grid.fixed)
            lines[scheme], failed = by_seed(ok), failed + bad
        seeds = sorted(set.intersection(*(set(v) for v in lines.values())))
        for scheme in SCHEMES:
            out[scenario, scheme] = [_energy_kwh(lines[scheme][s], "energy") for s in seeds]
    return out, failed


def _turbulence(ctx: Context) -> tuple[dict[tuple[str, bool], dict[int, dict]], list[dict], list[int]]:
    """Result lines by (level, safety on) and seed, and the seeds flown at every level both ways."""
    data = ctx.batch("energy_turbulence")
    scenario = data.grid.scenarios[0]
    groups: dict[tuple[str, bool], dict[int, dict]] = {}
    lines, failed = matching(data, scenario, "fixed", data.grid.fixed,
                             ignore=("disturbances.turbulence_level", "safety.enabled"))
    for rec in lines:
        p = rec["case"]["params"]
        groups.setdefault((p["disturbances.turbulence_level"], bool(p["safety.enabled"])), {})[
            int(rec["case"]["seed"])] = rec
    keys = [(lv, on) for lv in LEVELS for on in (True, False)]
    if any(k not in groups for k in keys):
        raise FiguresError(f"energy ({data.source}): no ok results for every level and safety setting "
                           f"({sorted(groups)}); {failure_note(failed)}")
    seeds = sorted(set.intersection(*(set(groups[k]) for k in keys)))
    if not seeds:
        raise FiguresError(f"energy ({data.source}): no seed flew every level with the filter on and off")
    return groups, failed, seeds


@figure("energy")
def energy(ctx: Context) -> Drawn:
    """(a) energy per eVTOL by scheme and scenario; (b) energy and (c) mean deviation against turbulence level,
    safety filter on and off; the filter's paired energy cost in the headline."""
    schemes, failed = _by_scheme(ctx)
    groups, failed_t, seeds = _turbulence(ctx)
    header = ["panel", "scenario", "scheme_or_level", "safety", "quantity", "mean", "ci95_low", "ci95_high",
              "n_seeds"]
    rows: list[list[Any]] = []
    fig, axes = new_figure(1, 3, (15.0, 4.4))
    a, b, c = axes[0]
    width = 0.38
    for k, scenario in enumerate(SCENARIOS):
        stats = [_ci(schemes[scenario, s]) for s in SCHEMES]
        x = np.arange(len(SCHEMES)) + (k - 0.5) * width
        means = np.array([m for m, _, _ in stats])
        err = np.array([[m - lo for m, lo, _ in stats], [hi - m for m, _, hi in stats]])
        a.bar(x, means, width, yerr=err, capsize=3, color=SERIES_COLOURS[k], label=scenario)
        for s, (m, lo, hi) in zip(SCHEMES, stats, strict=True):
            rows.append(["a", scenario, s, "on", "energy_per_evtol_kwh", m, lo, hi, len(schemes[scenario, s])])
    a.set_xticks(np.arange(len(SCHEMES)), SCHEMES)
    a.set_ylabel("energy per eVTOL (kWh)")
    a.set_title("(a) energy per eVTOL by scheme (95 % CI)")
    a.legend(fontsize=8, loc="lower center")
    a.grid(alpha=0.3, axis="y")
    headline: dict[str, Any] = {"seeds": seeds, "levels": list(LEVELS), "by_scheme": {
        f"{sc}/{s}": mean_ci(v) for (sc, s), v in schemes.items()}, "safety_cost_kwh": {}}
    xs = np.arange(len(LEVELS))
    for on, style in ((True, ("o", SERIES_COLOURS[0])), (False, ("s", SERIES_COLOURS[1]))):
        label = "safety filter on" if on else "safety filter off"
        for ax, key, quantity in ((b, "energy", "energy_per_evtol_kwh"), (c, "dev", "mean_deviation_m")):
            stats = []
            for lv in LEVELS:
                recs = [groups[lv, on][s] for s in seeds]
                vals = [_energy_kwh(r, "energy") if key == "energy" else metric(r, "mean_deviation_m", "energy")
                        for r in recs]
                stats.append(_ci(vals))
                rows.append(["b" if key == "energy" else "c", "three_obstacles", lv, "on" if on else "off", quantity,
                             *stats[-1], len(seeds)])
            m = np.array([s[0] for s in stats])
            ax.errorbar(xs, m, yerr=np.array([m - [s[1] for s in stats], [s[2] for s in stats] - m]), marker=style[0],
                        color=style[1], capsize=4, label=label)
    for lv in LEVELS:
        on = [_energy_kwh(groups[lv, True][s], "energy") for s in seeds]
        off = [_energy_kwh(groups[lv, False][s], "energy") for s in seeds]
        headline["safety_cost_kwh"][lv] = mean_ci(paired_differences(on, off))
    for ax, label, title in ((b, "energy per eVTOL (kWh)", "(b) energy in Dryden turbulence"),
                             (c, "mean deviation (m)", "(c) deviation in Dryden turbulence")):
        ax.set_xticks(xs, [f"{lv}\n({kt} kt)" for lv, kt in zip(LEVELS, (15, 30, 45), strict=True)])
        ax.set_ylabel(label)
        ax.set_title(f"{title}, {len(seeds)} seed(s)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Energy: schemes, turbulence and the safety filter's cost")
    headline["failed_cases"] = failure_note(failed + failed_t)
    return Drawn(fig, header, rows, headline)
