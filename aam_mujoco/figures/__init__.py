"""The figures of the paper's Section V (Performance Evaluation), each as an image (PNG, PDF or SVG) and a CSV
(`aam figures`).

    aam figures [--quick] [--out render/figures] [--from-batch DIR] [--seeds N] [--workers N] [--only NAME,...]
                [--logs DIR] [--policy PATH] [--format png|pdf|svg]

Every figure is computed here (or read from batch results) and written as ``<out>/<name>.<format>`` and
``<out>/<name>.csv``; ``<out>/figures.json`` holds, per figure, its status ("ok" or "error" with the reason), its
files and its headline numbers (what the README's results table quotes). A figure whose input is missing (no
training log, no trained policy, failed batch cases) is reported as an error and not drawn: no curve is ever made
up. Rates are in bit/s/Hz; a "sum rate" is Σ_m R_m of one slot, and a run's sum rate is the mean over its slots
(``metrics.sum_rate_bps_hz``). Standard deviations are sample standard deviations (ddof 1) over seeds, empty
where there is a single seed. CSV numbers are written in full precision (Python ``repr``); an empty cell is
undefined.

Figures and the columns of their CSV (one row per plotted point):

``sim_optimisation`` — Fig. "Transmission rate comparison of different SIM communication optimizations". One
    ``comm.compare_sim_schemes`` call on the three_obstacles centreline trajectory (``Scenario.lane_positions`` at
    N arc lengths evenly over the corridor: the platoon flown along its lanes) with the scenario's SIM (L = 5,
    K = 4). Left panel: mean over the slots of the slot sum rate against the iteration of each scheme's own
    algorithm (joint: block-coordinate rounds of Alg. 2 + Alg. 3, started from the best of the baselines'
    solutions and the restarts; phase-only: Alg. 3 steps; power-only: Alg. 2 iterations; a scheme that has
    stopped keeps its final value).
    Right panel: the converged slot sum rate against the slot.
    Columns: ``panel`` ("iteration" | "slot"), ``x`` (iteration or slot index), ``joint_bps_hz``,
    ``phase_only_bps_hz``, ``power_only_bps_hz``.
``dqn_convergence`` — Fig. "Mean distance deviation of the eVTOL with the proposed DQN-based flight control". The
    committed training logs (``assets/policies``, or ``--logs DIR``): per policy the per-seed logs
    ``logs/<name>.seed<k>.csv`` when there are any, else the single ``<name>.csv`` (or ``<name>/train_log.csv``).
    Panel (a): the trailing moving average of each episode's mean deviation over the last ``moving_average``
    episodes (fewer at the start), mean over the seeds with a ± 1 std band (one seed: its raw curve beside it);
    panel (b): the training time per policy (sum of the episodes' ``wall_s``; bar: mean, dots: seeds). Columns:
    ``log``, ``seed`` (empty: the single log), ``episode``, ``mean_deviation_m``, ``moving_average_m`` (that seed's),
    ``moving_average_mean_m``, ``moving_average_std_m`` (over the seeds), ``n_seeds``.
``sim_vs_mimo`` — Fig. "Transmission rate of SIM v.s. that of without SIM". Slot sum rate against the slot on the
    same trajectory for the SIM configurations (L, K) = (3, 4), (5, 4), (7, 4), (5, 9), (5, 16) (thickness 0.05 m,
    joint optimisation) and the MIMO station without SIM (Alg. 2 powers). Columns: ``slot``,
    ``L<L>_K<K>_bps_hz`` per configuration, ``mimo_bps_hz``.
``rate_vs_config`` — Fig. "Transmission rate v.s. different SIM configurations". The run's sum rate (mean over
    slots of the slot sum rate, joint optimisation) against L (K = 4, thickness 0.05 m), against K (L = 5,
    thickness 0.05 m) and against the layer spacing Thick/L for several L (K = 4; thickness = L · spacing). Columns:
    ``panel`` ("layers" | "atoms" | "spacing"), ``layers``, ``atoms_per_layer``, ``thickness_m``, ``spacing_m``,
    ``sum_rate_bps_hz``.
``trajectories_dqn`` — Fig. "DQN-based CPF method can maintain the eVTOL trajectory in the corridor". three_obstacles
    flown by ``runner.run`` with the committed DQN (``batch.cases.policy_path``) and with the fixed initial gains (CPF
    without DQN), top view (x-y) and side view (x-z), positions at the guidance rate. The corridor boundary
    (centreline ± radius along the cross-section axes) and the obstacles (at t = 0) come from the scenario file.
    Columns: ``scheme`` ("dqn" | "fixed"), ``time_s``, then ``x<i>_m``, ``y<i>_m``, ``z<i>_m`` per eVTOL i.
``schemes_three`` / ``schemes_five`` — Figs. "Transmission rate with different flight control schemes" and
    "Different flight control schemes with 5 obstacles". The batch grid ``scenarios/grids/schemes.toml`` (dt,
    predetermined, no_comm; dt syncs every 10 slots; crosswind, gusts and sensor noise): the slot sum rate, mean
    over the seeds with a ± 1 std band, and the slot-boundary trajectories (top view) of the lowest seed. Only
    seeds with ok results for all three schemes are used (paired comparison). Columns: ``scheme``, ``slot``
    (0..N: slot n's rate and the positions at its start; on row N, the final positions, the rate cells are
    empty), ``time_s``, ``sum_rate_mean_bps_hz``, ``sum_rate_std_bps_hz``, ``n_seeds``, ``trajectory_seed``,
    then ``x<i>_m``, ``y<i>_m``, ``z<i>_m`` per eVTOL i.
``sync_frequency`` — Fig. "Impact of DT synchronization in a corridor with three obstacles". The batch grid
    ``scenarios/grids/sync_frequency.toml``: dt on three_obstacles with sync_every f, which gives
    floor((N − 1)/f) syncs at n = f, 2f, ... < N (``twin.syncs_for``); on N = 30 slots f = 30, 15, 10, 8, 6, 5 is
    0, 1, 2, 3, 4, 5 syncs (0 syncs: the plan made before entry, i.e. the predetermined scheme); ``--quick`` runs
    f = 30, 10, 6 (the paper's 0, 2, 4). Run sum rate and mean deviation, mean ± std over the seeds, against the
    number of syncs (points with ± 1 std error bars). Columns: ``syncs``, ``sync_every``,
    ``sum_rate_mean_bps_hz``, ``sum_rate_std_bps_hz``, ``mean_deviation_mean_m``, ``mean_deviation_std_m``,
    ``n_seeds``.

figures.json: ``{"out", "quick", "from_batch", "settings", "wall_s", "figures": {name: {"status", "image",
"format", <format>, "csv", "columns", "wall_s", "headline"} | {"status": "error", "error"}}}``; ``image`` (and the
key named by the format, e.g. ``png``) is the image file written; file names are relative to ``out``. Headline keys:

* sim_optimisation: ``final_bps_hz`` {joint, phase_only, power_only, mimo} (mean over slots of the converged slot
  sum rate), ``total_bps_hz`` (Σ over slots), ``iterations`` per scheme, ``slots``, ``restarts``, ``paper``.
* dqn_convergence: per log {``files``, ``seeds``, ``episodes``, ``first_m``, ``moving_average_at_50_m``,
  ``final_moving_average_m`` (the converged deviation), ``final_moving_average_std_m``, ``min_moving_average_m``
  (all of the mean over seeds), ``train_time_s`` {mean, per_seed}}, ``window``, ``paper``.
* sim_vs_mimo: ``mean_bps_hz`` and ``total_bps_hz`` per configuration and mimo, ``better_than_mimo``, ``paper``.
* rate_vs_config: ``vs_layers`` {L: rate}, ``vs_atoms`` {K: rate}, ``vs_spacing`` {"L<L>": {spacing: rate}},
  ``paper``.
* trajectories_dqn: per scheme (dqn, fixed) ``mean_deviation_m``, ``max_deviation_m``, ``time_outside_corridor_s``,
  ``collisions``, ``min_obstacle_clearance_m``, ``sum_rate_bps_hz``, ``path_length_m``; ``policy``.
* schemes_three / schemes_five: per scheme {``sum_rate_bps_hz``, ``mean_deviation_m``: {n, mean, std, ci95_low,
  ci95_high}, ``collisions``, ``policy``}, ``seeds``, ``dt_gain_over_no_comm_pct``,
  ``dt_gain_over_predetermined_pct``, ``failed_cases``, ``source``.
* sync_frequency: ``by_syncs`` {syncs: {sync_every, sum_rate_bps_hz, mean_deviation_m (as above), syncs_recorded}},
  ``deviation_change_pct`` (most syncs against none), ``seeds``, ``failed_cases``, ``source``.

Batches: the multi-seed figures run their grid with ``batch.run_batch`` (``--workers`` processes) into
``<out>/batch/<grid>-<n>seeds-<digest>``, where the digest covers the cases, the case function and the policy
checkpoints that ``batch.cases.run_case`` flies (a new checkpoint gets a fresh folder instead of stale results); a
rerun resumes (finished cases are skipped, failed ones retried). ``--from-batch DIR`` runs nothing for these
figures: it reads every ``results.jsonl`` in DIR and in its subfolders (two levels) and uses the cases that match
the grid's scenarios, schemes and fixed parameters, with whatever seeds (and, for sync_frequency, whatever
sync_every values) it finds. The other figures are always computed (seconds).

Style: plan (x-y) and side (x-z) views are equal-aspect (a sphere is a circle), the side view has a ground line at
z = 0 and no corridor below it; panel letters are unique within a figure; schemes and other compared series take
``SERIES_COLOURS`` and eVTOLs ``EVTOL_COLOURS`` (disjoint sets), each series of an axes its own marker; wherever
there are seeds, a ± 1 std band.

``--quick``: 2 seeds, 1 restart, the SIM figures at 10 positions along the corridor (not 30), fewer L and spacing
values, sync_every 30, 10, 6 (under 5 minutes on 2 cores); the full set uses the grid files' 10 seeds.
matplotlib (the ``figures`` extra) is imported lazily and drawn through the Agg canvas without pyplot.

Modules: registry (``@figure("name")``: one registered function per figure, in ``FIGURES`` order), common
(settings, constants, FiguresError), plotting (matplotlib and CSV helpers), context (what the figures compute from:
scenarios, SIM comparisons, batch results), one module per figure family (sim, dqn, trajectories, schemes, sync)
and make (``run_figures``, ``make_figures``). The ``aam figures`` command line is in aam_mujoco.cli.app.
"""


from __future__ import annotations

from aam_mujoco.figures.common import DEFAULT_CASE_FN, FiguresError, FigureSettings
from aam_mujoco.figures.dqn import moving_average
from aam_mujoco.figures.make import FiguresReport, make_figures, run_figures
from aam_mujoco.figures.registry import FIGURES, builder, figure

__all__ = ["DEFAULT_CASE_FN", "FIGURES", "FigureSettings", "FiguresError", "FiguresReport", "builder", "figure",
           "make_figures", "moving_average", "run_figures"]
