"""The trajectories_dqn figure: three_obstacles flown with the committed DQN and with the fixed initial gains, top
and side views with the corridor boundary and the obstacles."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from aam_mujoco.batch.cases import policy_path
from aam_mujoco.figures.common import SCHEME_LABELS, SIM_SCENARIO, Drawn, FiguresError
from aam_mujoco.figures.context import Context
from aam_mujoco.figures.plotting import draw_geometry, draw_platoon, finish_view, new_figure, position_columns
from aam_mujoco.figures.registry import figure

__all__ = ["trajectories_dqn"]


@figure("trajectories_dqn")
def trajectories_dqn(ctx: Context) -> Drawn:
    """Positions at the guidance rate of the DQN and the fixed-gain flights of three_obstacles."""
    from aam_mujoco.flight.retune import RetunePolicy
    from aam_mujoco.flight.runner import DivergenceError, run

    scenario = ctx.scenario(SIM_SCENARIO)
    path = ctx.settings.policy or policy_path(SIM_SCENARIO)
    if path is None or not Path(path).is_file():
        where = path if path is not None else "assets/policies/three_obstacles.pt"
        raise FiguresError(f"no trained DQN checkpoint at {where}: train one (aam train three_obstacles --out DIR) "
                           f"and commit DIR/checkpoint.pt as assets/policies/three_obstacles.pt; the trajectory "
                           f"figure needs the DQN")
    results = {}
    try:
        results["dqn"] = run(scenario, slots=ctx.settings.flight_slots, scheme="dqn",
                             policy=RetunePolicy(path, scenario))
        results["fixed"] = run(scenario, slots=ctx.settings.flight_slots, scheme="fixed")
    except DivergenceError as err:
        raise FiguresError(f"{SIM_SCENARIO}: a flight diverged: {err}") from None
    m = scenario.platoon.count
    header = ["scheme", "time_s"] + position_columns(m)
    rows: list[list[Any]] = []
    for name, r in results.items():
        flat = r.positions.reshape(len(r.times), -1)
        rows += [[name, float(t)] + [float(v) for v in p] for t, p in zip(r.times, flat, strict=True)]
    fig, axes = new_figure(2, 2, (13.0, 5.0))
    for col, name in enumerate(("dqn", "fixed")):
        for row, view in enumerate(("xy", "xz")):
            ax = axes[row, col]
            draw_geometry(ax, scenario, view)
            draw_platoon(ax, results[name].positions, view)
            finish_view(ax, view)
            letter = "abcd"[2 * row + col]
            ax.set_title(f"({letter}) {SCHEME_LABELS[name]}: {'top view' if view == 'xy' else 'side view'}")
            ax.grid(alpha=0.2)
    fig.legend(*axes[1, 0].get_legend_handles_labels(), loc="outside lower center", ncols=8, fontsize=8)
    keys = ("mean_deviation_m", "max_deviation_m", "time_outside_corridor_s", "collisions",
            "min_obstacle_clearance_m", "sum_rate_bps_hz", "path_length_m")
    headline: dict[str, Any] = {name: {k: r.metrics.get(k) for k in keys} for name, r in results.items()}
    headline["policy"] = str(path)
    headline["slots"] = results["dqn"].slots
    return Drawn(fig, header, rows, headline)

