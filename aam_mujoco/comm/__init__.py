"""SIM communication (layer 0, numpy and scipy only): the stacked-intelligent-metasurface downlink of the ATCo
station and its optimisation.

``SimConfig`` (config.py) configures the link, ``SimChannel`` (channel.py) models it and ``rates_from_gains`` /
``slot_objective`` (rates.py) score it; ``optimize_power`` is Alg. 2 (power.py), ``optimize_phases`` Alg. 3 and its
L-BFGS alternative (phase.py), ``optimize_joint`` their block-coordinate combination with the baselines
(optimize.py); ``compare_sim_schemes`` / ``format_table`` run and tabulate every scheme (comparison.py) and
``Station`` serves one slot at a time with warm starts (station.py), ``StationNetwork`` several stations with
handover (network.py). The model, its conventions and the
algorithms: docs/sim.md.
"""

from aam_mujoco.comm.channel import SimChannel
from aam_mujoco.comm.comparison import Comparison, compare_sim_schemes, format_table
from aam_mujoco.comm.config import CHANNEL_MODELS, OBJECTIVES, SimConfig
from aam_mujoco.comm.network import StationNetwork, associate, make_station
from aam_mujoco.comm.optimize import SCHEMES, JointResult, mimo_baseline, optimize_joint, phase_only, power_only
from aam_mujoco.comm.phase import PHASE_METHODS, PhaseResult, optimize_phases, wrap_phase
from aam_mujoco.comm.power import optimize_power
from aam_mujoco.comm.rates import rates_from_gains, slot_objective
from aam_mujoco.comm.station import Station

__all__ = [
    "CHANNEL_MODELS", "OBJECTIVES", "PHASE_METHODS", "SCHEMES", "Comparison", "JointResult", "PhaseResult",
    "SimChannel", "SimConfig", "Station", "StationNetwork", "associate", "compare_sim_schemes", "format_table",
    "make_station", "mimo_baseline", "optimize_joint",
    "optimize_phases", "optimize_power", "phase_only", "power_only", "rates_from_gains", "slot_objective",
    "wrap_phase",
]
