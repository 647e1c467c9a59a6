"""The long_corridor_stations figure: long_corridor flown with its three stations, each eVTOL's rate and serving
station against its arc length along the corridor, beside where the stations' coverage crosses."""

from __future__ import annotations

from typing import Any

import numpy as np

from aam_mujoco.analysis.coverage import coverage_crossings, coverage_summary
from aam_mujoco.figures.common import EVTOL_COLOURS, EVTOL_MARKERS, Drawn, FiguresError
from aam_mujoco.figures.context import Context
from aam_mujoco.figures.plotting import new_figure
from aam_mujoco.figures.registry import figure

__all__ = ["long_corridor_stations"]

SCENARIO = "long_corridor"


def _fly(ctx: Context) -> tuple[Any, Any, np.ndarray]:
    """(scenario, result, arc lengths (N, M) of each eVTOL at the start of each slot)."""
    from aam_mujoco.flight.runner import DivergenceError, run

    scenario = ctx.scenario(SCENARIO)
    try:
        r = run(scenario, slots=ctx.settings.flight_slots, scheme="fixed")
    except DivergenceError as err:
        raise FiguresError(f"{SCENARIO}: the flight diverged: {err}") from None
    if r.serving_station is None:
        raise FiguresError(f"{SCENARIO}: the run has no serving_station series (one station?)")
    q = r.slot_positions[:-1]
    arc = scenario.build_corridor().closest(q.reshape(-1, 3)).s.reshape(q.shape[:2])
    return scenario, r, arc


@figure("long_corridor_stations")
def long_corridor_stations(ctx: Context) -> Drawn:
    """(a) rate per eVTOL and (b) its serving station against arc length, the coverage crossings marked."""
    from aam_mujoco.comm.network import link_gains

    scenario, r, arc = _fly(ctx)
    corridor = scenario.build_corridor()
    samples = max(2, int(corridor.length / 5.0) + 1)
    along = np.linspace(0.0, corridor.length, samples)
    crossings = coverage_crossings(link_gains(np.asarray(scenario.sim.station_points), corridor.sample(samples),
                                              scenario.sim), along)
    header = ["evtol", "slot", "arc_length_m", "rate_bps_hz", "serving_station"]
    rows = [[m, n, float(arc[n, m]), float(r.rates[n, m]), int(r.serving_station[n, m])]
            for m in range(arc.shape[1]) for n in range(arc.shape[0])]
    fig, axes = new_figure(2, 1, (10.0, 6.0), sharex=True)
    a, b = axes[:, 0]
    for m in range(arc.shape[1]):
        colour, marker = EVTOL_COLOURS[m % len(EVTOL_COLOURS)], EVTOL_MARKERS[m % len(EVTOL_MARKERS)]
        a.plot(arc[:, m], r.rates[:, m], marker=marker, ms=3, lw=0.8, color=colour, label=f"eVTOL {m}")
        b.step(arc[:, m], r.serving_station[:, m] + 0.05 * (m - arc.shape[1] / 2), where="post", color=colour,
               marker=marker, ms=3, label=f"eVTOL {m}")
    for ax in (a, b):
        for c in crossings:
            ax.axvline(c["arc_m"], color="0.5", ls="--", lw=0.8)
        ax.grid(alpha=0.3)
    a.set_ylabel("rate (bit/s/Hz)")
    a.set_title(f"(a) rate per eVTOL along {SCENARIO} (dashed: where the strongest station changes)")
    a.legend(fontsize=7, ncols=3)
    b.set_yticks(range(len(scenario.sim.station_points)))
    b.set_ylabel("serving station")
    b.set_xlabel("arc length along the corridor (m)")
    b.set_title("(b) serving station per eVTOL (3 dB hysteresis)")
    headline = coverage_summary(arc, r.rates, r.serving_station, corridor.length, crossings)
    headline.update({"slots": r.slots, "rate_per_evtol_bps_hz": r.metrics["rate_per_evtol_bps_hz"],
                     "handovers_per_evtol": r.metrics["handovers"], "station_share": r.metrics["station_share"]})
    return Drawn(fig, header, rows, headline)
