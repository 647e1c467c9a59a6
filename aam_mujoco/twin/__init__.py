"""Digital twin (Alg. 5): the SIM twin and the eVTOL twin deduce P, Ψ and the field gains; sync every f_re slots.

The physical world flies `Flight(scenario, disturbances=True)`; the eVTOL twin (`TwinFlight`) is its clean copy
(no wind, no gusts, the charted obstacles plus the reported ones) and the SIM twin is the `comm` optimiser.
`DigitalTwin.deduce` alternates the two from a slot to the end; `run_twin` flies a physical platoon guided by the
twin under the schemes `dt` (a sync every f_re slots), `predetermined` (one plan before entry) and `no_comm`;
`compare_schemes` pairs them over seeds (`aam twin compare`). Reports and gains travel over the SIM link itself.

Modules: evtol_twin (the twin flight and its state), deduction (Alg. 5), sim_twin (the SIM twin's scheduling and
several stations), guided_run (the twin-guided run), schemes (the comparison), messages (message sizes), rule (a
rule-based stand-in for the DQN).

The algorithm, the delivery rules, the messages and the synchronisation in detail: docs/twin.md.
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
