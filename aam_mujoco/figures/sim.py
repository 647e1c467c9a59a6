"""The SIM figures, from `comm.compare_sim_schemes` on the three_obstacles centreline trajectory:
sim_optimisation (convergence and per-slot rates of joint / phase-only / power-only), sim_vs_mimo (SIM
configurations against MIMO without SIM) and rate_vs_config (sum rate against L, K and the layer spacing).

The paper's objective is the sum rate; every figure also reports the proportional-fair optimum beside it (the
objective the shipped scenarios' station flies), whose sum is lower but which serves every eVTOL."""

from __future__ import annotations

from typing import Any

import numpy as np

from aam_mujoco.figures.common import (
    PAPER,
    SCHEME_STYLE,
    SERIES_COLOURS,
    SERIES_MARKERS,
    SIM_LABELS,
    SIM_SCENARIO,
    Drawn,
)
from aam_mujoco.figures.context import Context
from aam_mujoco.figures.plotting import markevery, new_figure
from aam_mujoco.figures.registry import figure

__all__ = ["rate_vs_config", "sim_optimisation", "sim_vs_mimo"]


@figure("sim_optimisation")
def sim_optimisation(ctx: Context) -> Drawn:
    """Mean slot sum rate against the iteration of each scheme's algorithm, and the converged rate per slot."""
    scenario = ctx.scenario(SIM_SCENARIO)
    cfg = scenario.sim
    comp = ctx.comparison(cfg.layers, cfg.atoms_per_layer, cfg.thickness)
    schemes = ("joint", "phase_only", "power_only")
    hist = {k: comp.results[k].history.mean(axis=1) for k in schemes}
    length = max(len(h) for h in hist.values())
    filled = {k: np.concatenate([h, np.full(length - len(h), h[-1])]) for k, h in hist.items()}
    slots = {k: comp.results[k].slot_sum_rates for k in schemes}
    fair = ctx.comparison(cfg.layers, cfg.atoms_per_layer, cfg.thickness, "proportional_fair")
    fair_joint = fair.results["joint"].slot_sum_rates
    n = len(slots["joint"])
    header = ["panel", "x"] + [f"{k}_bps_hz" for k in schemes] + ["joint_proportional_fair_bps_hz"]
    rows = [["iteration", i] + [filled[k][i] for k in schemes] + [""] for i in range(length)]
    rows += [["slot", i] + [slots[k][i] for k in schemes] + [fair_joint[i]] for i in range(n)]

    fig, axes = new_figure(1, 2, (11.0, 4.2))
    ax_it, ax_sl = axes[0]
    it = np.arange(length)
    for k in schemes:
        colour, marker = SCHEME_STYLE[k]
        ax_it.plot(it, filled[k], color=colour, lw=1.6, marker=marker, ms=4, markevery=markevery(length),
                   label=SIM_LABELS[k])
        ax_sl.plot(np.arange(n), slots[k], color=colour, lw=1.4, marker=marker, ms=4, markevery=markevery(n),
                   label=SIM_LABELS[k])
    ax_sl.plot(np.arange(n), fair_joint, color=SCHEME_STYLE["joint"][0], lw=1.4, ls="--", marker="D", ms=4,
               markevery=markevery(n), label=f"{SIM_LABELS['joint']}, proportional fair")
    ax_it.set_xscale("symlog", linthresh=1.0)
    ax_it.set_xlabel("iteration (joint: BCD round; phase only: Alg. 3 step; power only: Alg. 2 iteration)")
    ax_it.set_ylabel("sum rate, mean over slots (bit/s/Hz)")
    ax_it.set_title("(a) convergence")
    ax_sl.set_xlabel("slot")
    ax_sl.set_ylabel("slot sum rate (bit/s/Hz)")
    ax_sl.set_title("(b) along the trajectory")
    for ax in (ax_it, ax_sl):
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle(f"SIM optimisation on the {SIM_SCENARIO} centreline (L={cfg.layers}, K={cfg.atoms_per_layer}, "
                 f"{n} slots)")
    headline = {
        "final_bps_hz": {k: float(comp.results[k].slot_sum_rates.mean()) for k in (*schemes, "mimo")},
        "total_bps_hz": {k: comp.results[k].sum_rate for k in (*schemes, "mimo")},
        "rate_per_evtol_bps_hz": {k: comp.results[k].rates.mean(axis=0).tolist() for k in (*schemes, "mimo")},
        "proportional_fair": {
            "final_bps_hz": {k: float(fair.results[k].slot_sum_rates.mean()) for k in (*schemes, "mimo")},
            "rate_per_evtol_bps_hz": {k: fair.results[k].rates.mean(axis=0).tolist() for k in (*schemes, "mimo")},
            "min_rate_bps_hz": {k: float(fair.results[k].rates.min()) for k in (*schemes, "mimo")}},
        "iterations": {k: len(hist[k]) - 1 for k in schemes},
        "slots": n, "restarts": ctx.settings.restarts, "paper": PAPER["sim_optimisation"],
    }
    return Drawn(fig, header, rows, headline)



def _series_style(i: int) -> tuple[str, str]:
    """(colour, marker) of the i-th compared series (SERIES_COLOURS less black, which is MIMO's)."""
    return SERIES_COLOURS[i % (len(SERIES_COLOURS) - 1)], SERIES_MARKERS[i % len(SERIES_MARKERS)]


def _config_name(layers: int, atoms: int) -> str:
    return f"L{layers}_K{atoms}"


@figure("sim_vs_mimo")
def sim_vs_mimo(ctx: Context) -> Drawn:
    """Slot sum rate of each SIM configuration (joint optimisation) and of MIMO without SIM."""
    thickness = ctx.scenario(SIM_SCENARIO).sim.thickness
    series = {}
    for layers, atoms in ctx.settings.sim_configs:
        series[_config_name(layers, atoms)] = ctx.comparison(layers, atoms, thickness).results["joint"].slot_sum_rates
    base = ctx.scenario(SIM_SCENARIO).sim
    mimo = ctx.comparison(base.layers, base.atoms_per_layer, thickness).results["mimo"].slot_sum_rates
    n = len(mimo)
    header = ["slot"] + [f"{k}_bps_hz" for k in series] + ["mimo_bps_hz"]
    rows = [[i] + [s[i] for s in series.values()] + [mimo[i]] for i in range(n)]
    fig, axes = new_figure(1, 1, (8.0, 4.5))
    ax = axes[0, 0]
    for i, (name, s) in enumerate(series.items()):
        layers, atoms = name[1:].split("_K")
        colour, marker = _series_style(i)
        ax.plot(np.arange(n), s, color=colour, lw=1.5, marker=marker, ms=4, markevery=markevery(n),
                label=f"SIM L={layers}, K={atoms}")
    colour, marker = SCHEME_STYLE["mimo"]
    ax.plot(np.arange(n), mimo, color=colour, lw=1.8, ls="--", marker=marker, ms=5, markevery=markevery(n),
            label="MIMO without SIM")
    ax.set_xlabel("slot")
    ax.set_ylabel("slot sum rate (bit/s/Hz)")
    ax.set_title(f"SIM vs MIMO without SIM on the {SIM_SCENARIO} centreline (thickness {thickness:g} m)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    means = {k: float(s.mean()) for k, s in series.items()}
    fair = {_config_name(layers, atoms): float(ctx.comparison(layers, atoms, thickness, "proportional_fair")
                                               .results["joint"].slot_sum_rates.mean())
            for layers, atoms in ctx.settings.sim_configs}
    fair_mimo = ctx.comparison(base.layers, base.atoms_per_layer, thickness, "proportional_fair").results["mimo"]
    headline = {"mean_bps_hz": {**means, "mimo": float(mimo.mean())},
                "proportional_fair_mean_bps_hz": {**fair, "mimo": float(fair_mimo.slot_sum_rates.mean())},
                "total_bps_hz": {**{k: float(s.sum()) for k, s in series.items()}, "mimo": float(mimo.sum())},
                "better_than_mimo": [k for k, v in means.items() if v > float(mimo.mean())],
                "paper": PAPER["sim_vs_mimo"]}
    return Drawn(fig, header, rows, headline)


@figure("rate_vs_config")
def rate_vs_config(ctx: Context) -> Drawn:
    """The run's sum rate against L, against K and against the layer spacing Thick/L."""
    s = ctx.settings
    thickness = ctx.scenario(SIM_SCENARIO).sim.thickness

    def rate(layers: int, atoms: int, thick: float) -> list[float]:
        return [float(ctx.comparison(layers, atoms, thick, objective).results["joint"].slot_sum_rates.mean())
                for objective in ("sum_rate", "proportional_fair")]

    header = ["panel", "layers", "atoms_per_layer", "thickness_m", "spacing_m", "sum_rate_bps_hz",
              "proportional_fair_sum_bps_hz"]
    rows: list[list[Any]] = []
    for layers in s.layers_sweep:
        rows.append(["layers", layers, 4, thickness, thickness / layers, *rate(layers, 4, thickness)])
    for atoms in s.atoms_sweep:
        rows.append(["atoms", s.atoms_layers, atoms, thickness, thickness / s.atoms_layers,
                     *rate(s.atoms_layers, atoms, thickness)])
    for layers in s.spacing_layers:
        for spacing in s.spacing_sweep:
            thick = round(layers * spacing, 12)
            rows.append(["spacing", layers, 4, thick, spacing, *rate(layers, 4, thick)])

    fig, axes = new_figure(1, 3, (13.0, 4.0))
    a, b, c = axes[0]
    pa = [r for r in rows if r[0] == "layers"]
    sum_style, fair_style = _series_style(0), _series_style(1)
    a.plot([r[1] for r in pa], [r[5] for r in pa], "-", marker=sum_style[1], color=sum_style[0], label="sum rate")
    a.plot([r[1] for r in pa], [r[6] for r in pa], "--", marker=fair_style[1], color=fair_style[0],
           label="proportional fair")
    a.legend()
    a.set_xlabel("layers L")
    a.set_title(f"(a) K = 4, Thick = {thickness:g} m")
    pb = [r for r in rows if r[0] == "atoms"]
    b.plot([r[2] for r in pb], [r[5] for r in pb], "-", marker=sum_style[1], color=sum_style[0], label="sum rate")
    b.plot([r[2] for r in pb], [r[6] for r in pb], "--", marker=fair_style[1], color=fair_style[0],
           label="proportional fair")
    b.legend()
    b.set_xlabel("meta-atoms per layer K")
    b.set_title(f"(b) L = {s.atoms_layers}, Thick = {thickness:g} m")
    for i, layers in enumerate(s.spacing_layers):
        pc = [r for r in rows if r[0] == "spacing" and r[1] == layers]
        colour, marker = _series_style(i + 2)
        c.plot([r[4] for r in pc], [r[5] for r in pc], "-", marker=marker, color=colour, label=f"L = {layers}")
    c.set_xlabel("layer spacing Thick/L (m)")
    c.set_title("(c) K = 4, Thick = L x spacing")
    c.legend()
    for ax in (a, b, c):
        ax.set_ylabel("sum rate, mean over slots (bit/s/Hz)")
        ax.grid(alpha=0.3)
    headline = {
        "vs_layers": {str(r[1]): r[5] for r in pa},
        "vs_atoms": {str(r[2]): r[5] for r in pb},
        "vs_spacing": {f"L{layers}": {repr(r[4]): r[5] for r in rows if r[0] == "spacing" and r[1] == layers}
                       for layers in s.spacing_layers},
        "proportional_fair": {
            "vs_layers": {str(r[1]): r[6] for r in pa}, "vs_atoms": {str(r[2]): r[6] for r in pb},
            "vs_spacing": {f"L{layers}": {repr(r[4]): r[6] for r in rows if r[0] == "spacing" and r[1] == layers}
                           for layers in s.spacing_layers}},
        "paper": PAPER["rate_vs_config"],
    }
    return Drawn(fig, header, rows, headline)

