"""Digital twin (Alg. 5): the SIM twin and the eVTOL twin deduce P, Ψ and the field gains; sync every f_re slots.

Two worlds fly the same scenario. The *physical* world is ``Flight(scenario, disturbances=True)``: steady wind,
gusts, obstacles that move or appear without warning and sensor noise on what the eVTOLs report. The *eVTOL twin*
(:class:`TwinFlight`) is the clean copy ``Flight(scenario, disturbances=False)`` (no wind, no gusts, only the
charted obstacles: static and present from the start) to which the obstacles the eVTOLs have reported are added.
The *SIM twin* is the ``comm`` optimiser (Alg. 2 + Alg. 3 by block-coordinate ascent, ``optimize_joint``).

Alg. 5 (:meth:`DigitalTwin.deduce`), from slot k to the end N:

1. Q ← initial trajectory: the lanes of the platoon sampled at the slot times at cruise speed (the corridor
   centreline, before entry), or the previous prediction (at a sync).
2. repeat up to ``max_iterations`` (t_max) times: the SIM twin optimises P[k..N-1], Ψ[k..N-1] over Q, warm-started
   from the previous iteration, until the per-round gain of g is below ε_thr (``eps_thr``); the eVTOL twin then
   restarts from the synchronised state and deduces the gains slot by slot (``retune.RetunePolicy``: observation
   ``observe(twin, gains, n)`` -> policy actions -> ``apply_actions(gains, a)``, exactly as the gym environment),
   flying each slot, which gives the next Q (slot-boundary positions) and the gain schedule; stop once Q moves by
   less than ``trajectory_tol_m`` (max over slots and eVTOLs).
3. a last warm SIM solve on the final Q, so that the delivered P, Ψ belong to the delivered trajectory.

The settings of the deduction (t_max, the trajectory tolerance, ε_thr, the restarts of the first SIM solve, the sensing
range and whether obstacles are reported) are the scenario's ``[twin]`` table (``TwinConfig``).

The gain deduction is a policy on observations: a DQN (``GainPolicy``, or a checkpoint path), any callable
``obs (M, obs_dim) -> actions (M,)``, or, with none, the fixed initial gains ("CPF without DQN": the schedule is
the scenario's ``initial_gains`` for every slot). The policies see no rates (the observation holds none): the SIM
reaches the flight only through the rate term of the reward a DQN was trained on, so the loop of step 2 settles at
its second pass (the second flight reproduces the first exactly); the check is kept, as Alg. 5 has it.

Modules: ``flight`` (the eVTOL twin and its saved state), ``deduction`` (Alg. 5), ``run`` (a physical flight guided
by the twin, through the runner's slot loop), ``compare`` (the scheme comparison, ``aam twin compare``),
``messages`` (message sizes) and ``rule`` (a rule-based stand-in for the DQN).

Schemes (``run_twin``):

* ``dt``: Alg. 5 before entry, then a synchronisation at every slot boundary n = f_re, 2 f_re, ... < N.
* ``predetermined``: Alg. 5 once before entry, no synchronisation (a static, pre-optimised plan).
* ``no_comm``: as ``predetermined`` (the paper's "without Comm" scheme has no DT sync), with the gains deduced by
  ``policy_no_comm``, a policy trained without the rate term (fixed gains when none is given: the fixed CPF
  ignores rates by construction). The SIM is still optimised over the predicted trajectory, so rates are reported.

Delivery. The plan made before entry is loaded before the platoon enters (reliably: it is the flight plan). In
flight, a synchronisation at slot boundary n goes over the SIM air link: eVTOL m's report reaches the station only
if its rate in slot n under the P, Ψ the station is using then (the plan in force), at the true positions, exceeds
``min_rate_bps_hz`` (uplink = downlink rate, reciprocity); a dropped report leaves the twin on its own predicted
state for that eVTOL. The new P, Ψ reach the station by fibre (always) and are used from slot n on; the new gain
schedule reaches eVTOL m only if its rate in slot n under the *new* P, Ψ exceeds the threshold; otherwise the eVTOL
keeps the schedule it has (its last delivered gains). The station learns each delivery's outcome (link-layer
acknowledgement, not counted), so the twin restarts every eVTOL from the gains it really flies.

Messages (float32 throughout, :class:`MessageSizes`): report = position + velocity, 6 floats = 24 bytes per eVTOL,
plus 7 floats = 28 bytes (centre, velocity, radius) per obstacle it detected that the twin's chart lacks (eVTOLs
sense obstacles within ``[safety] sense_range_m`` of their surface, the safety filter's range; moving ones are
modelled by the twin as constant-velocity movers from the reported centre and velocity); down the air link only
the gains, 3 floats = 12 bytes per eVTOL per remaining slot (the paper's argument: the SIM parameters go to the
station by fibre, (M + L K) floats per slot).

Synchronisation detail: the twin restarts from its own predicted full state at slot n (attitude, motor states) with
the reported positions and velocities written in, and its controller reset (``Flight`` drives the controller
without velocity feedback, so it holds no state between calls). Reports carry sensor noise
(``disturbances.sensor_noise_m``, also on the reported obstacle centres) drawn from the twin's own seeded generator,
not from ``Flight.reported_state``: the physical flight's generator also draws the gusts, and sharing it would make
the gust realisation depend on how often a scheme syncs (the schemes are compared on identical disturbances).

Objective (errata 11): ``objective="sum_rate"`` (the paper) gives, in most geometries, all the power to one eVTOL and
~0 rate to the others, whose links then drop every sync; ``"proportional_fair"`` keeps every link up.

A twin flight that diverges (``DivergenceError``) aborts that deduction: the station and the eVTOLs keep the plan in
force (their last good parameters and gains) and the failure is recorded in ``extra["twin"]["failures"]``.
"""

from aam_mujoco.scenario import TWIN_SCHEMES
from aam_mujoco.twin.deduction import Deduction, DigitalTwin, lane_trajectory
from aam_mujoco.twin.evtol_twin import TwinFlight, TwinState
from aam_mujoco.twin.guided_run import run_twin, sync_every_for, syncs_for
from aam_mujoco.twin.messages import FLOAT_BYTES, MESSAGES, MessageSizes
from aam_mujoco.twin.rule import LaneRecoveryRule
from aam_mujoco.twin.schemes import COMPARE_DISTURBANCES, compare_schemes, format_comparison

__all__ = [
    "COMPARE_DISTURBANCES", "FLOAT_BYTES", "MESSAGES", "TWIN_SCHEMES", "Deduction", "DigitalTwin", "LaneRecoveryRule",
    "MessageSizes", "TwinFlight", "TwinState", "compare_schemes", "format_comparison", "lane_trajectory", "run_twin",
    "sync_every_for", "syncs_for",
]
