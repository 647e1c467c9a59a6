"""The SIM's configuration: `SimConfig` (linear SI units, the paper's defaults) and its reading from a scenario's
``[sim]`` table (dB and dBm there), every value checked through `aam_mujoco.util.checks`. See docs/sim.md."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import partial

from aam_mujoco.util.checks import Vec3, check_choice, check_int, check_num, check_vec3

__all__ = ["AUTO_JOINT_ATOMS", "CHANNEL_MODELS", "DB_KEYS", "OBJECTIVES", "SCHEDULERS", "SIM_BOUNDS", "SIM_KEYS",
           "SIM_PHASE_METHODS", "MAX_STATIONS", "SimConfig", "check_objective"]

CHANNEL_MODELS = ("los", "rician", "paper_literal")
OBJECTIVES = ("sum_rate", "proportional_fair")
SIM_PHASE_METHODS = ("auto", "armijo", "lbfgs", "joint")
"""[sim] phase_method: "armijo" / "lbfgs" the phase block of the block-coordinate ascent, "joint" one L-BFGS over
phases and powers together, "auto" Alg. 3 below AUTO_JOINT_ATOMS meta-atoms per layer and "joint" from there."""
AUTO_JOINT_ATOMS = 16
SCHEDULERS = ("proportional_fair", "round_robin")

SIM_KEYS = (
    "layers", "atoms_per_layer", "wavelength_m", "thickness_m", "antennas", "p_total_dbm", "rho0_db",
    "noise_dbm", "path_loss_exp", "rician_db", "channel", "seed", "station", "objective", "phase_method",
    "scheduler", "pf_window_slots", "max_wait_slots", "stations", "handover_margin_db",
)
"""The keys of a scenario's [sim] table, in the order of the scenario reference."""

# Upper bounds of the [sim] table: a SIM of at most 100 layers of 100 x 100 atoms, at most 10 m thick, wavelengths
# up to 10 m (30 MHz); at most 1000 antennas (one per eVTOL, as many as a platoon may have); the transmit power up
# to 60 dBm (1 kW); a reference gain up to 0 dB (no gain at 1 m); noise up to 30 dBm (1 W); path-loss exponents
# up to 10; a Rician factor within +-100 dB; the station within 1000 km of the origin; a proportional-fair window of
# at most 10000 slots (a day of 2 s slots is 43200: longer windows no longer track anything).
SIM_BOUNDS: dict[str, tuple[float, float]] = {
    "layers": (1, 100), "atoms_per_layer": (1, 10_000), "wavelength_m": (0.0, 10.0), "thickness_m": (0.0, 10.0),
    "antennas": (1, 1000), "p_total_dbm": (-100.0, 60.0), "rho0_db": (-200.0, 0.0), "noise_dbm": (-250.0, 30.0),
    "path_loss_exp": (0.0, 10.0), "rician_db": (-100.0, 100.0), "station": (-1.0e6, 1.0e6),
    "pf_window_slots": (1, 10_000), "max_wait_slots": (0, 10_000), "stations": (-1.0e6, 1.0e6),
    "handover_margin_db": (0.0, 20.0),
}
MAX_STATIONS = 100
"""At most this many stations in [sim] stations (a 100 km corridor with one every kilometre)."""
DB_KEYS: dict[str, tuple[str, float]] = {"p_total_dbm": ("p_total", 30.0), "rho0_db": ("rho0", 0.0),
                                         "noise_dbm": ("noise", 30.0), "rician_db": ("rician", 0.0),
                                         "handover_margin_db": ("handover_margin", 0.0)}
"""[sim] key in dB (offset 0) or dBm (offset 30: W) -> (SimConfig field, offset in dB)."""


def check_objective(objective: object) -> str:
    """The objective's name if it is one of OBJECTIVES ("sum_rate", "proportional_fair"), else ValueError."""
    return check_choice("objective", objective, OBJECTIVES)


def _square(name: str, value: object) -> int:
    """K = Kx * Kx meta-atoms per layer, at most SIM_BOUNDS' 10000."""
    k = check_int(name, value, ge=1, le=10_000)
    root = math.isqrt(k)
    if root * root != k:
        raise ValueError(f"{name}: must be a square number (K = Kx*Kx: 1, 4, 9, 16, ...), got {k}")
    return k


def _linear(name: str, value: object, offset_db: float) -> float:
    """The linear value (W for dBm) of a dB/dBm number within SIM_BOUNDS[name]."""
    lo, hi = SIM_BOUNDS[name]
    return 10.0 ** ((check_num(name, value, ge=lo, le=hi, say="interval") - offset_db) / 10.0)


_STATION_TEXT = "a 3-vector [x, y, z] of finite numbers in metres"
def _stations(name: str, value: object) -> tuple[tuple[float, float, float], ...]:
    """() (one station, at ``station``) or 1..MAX_STATIONS points [x, y, z], each within SIM_BOUNDS'."""
    sized = not isinstance(value, (str, bytes)) and hasattr(value, "__len__")
    if not sized or len(value) > MAX_STATIONS:  # type: ignore[arg-type]
        raise ValueError(f"{name}: must be a list of at most {MAX_STATIONS} points [[x, y, z], ...] in metres, "
                         f"got {value!r}")
    pts = tuple(check_vec3(name, v, bound=SIM_BOUNDS["station"][1], what=_STATION_TEXT)
                for v in value)  # type: ignore[attr-defined]
    if len(set(pts)) != len(pts):
        raise ValueError(f"{name}: the stations must be at distinct points, got {value!r}")
    return pts


_CHECKS: dict[str, Callable[[str, object], object]] = {
    "layers": partial(check_int, ge=1, le=100),
    "atoms_per_layer": _square,
    "wavelength": partial(check_num, gt=0.0, le=10.0, say="whole"),
    "thickness": partial(check_num, gt=0.0, le=10.0, say="whole"),
    "antennas": partial(check_int, ge=1, le=1000),
    "p_total": partial(check_num, gt=0.0, le=1.0e3, say="whole"),  # W: 60 dBm
    "rho0": partial(check_num, gt=0.0, le=1.0, say="whole"),
    "noise": partial(check_num, gt=0.0, le=1.0, say="whole"),
    "path_loss_exp": partial(check_num, ge=0.0, le=10.0, say="whole"),
    "rician": partial(check_num, ge=0.0, le=1.0e10, say="whole"),
    "channel": partial(check_choice, choices=CHANNEL_MODELS),
    "seed": partial(check_int, ge=0, le=2**63 - 1),
    "station": partial(check_vec3, bound=SIM_BOUNDS["station"][1], what=_STATION_TEXT),
    "objective": partial(check_choice, choices=OBJECTIVES),
    "phase_method": partial(check_choice, choices=SIM_PHASE_METHODS),
    "scheduler": partial(check_choice, choices=SCHEDULERS),
    "pf_window_slots": partial(check_int, ge=1, le=10_000),
    "max_wait_slots": partial(check_int, ge=0, le=10_000),
    "stations": _stations,
    "handover_margin": partial(check_num, ge=1.0, le=100.0, say="whole"),  # linear: 0-20 dB
}
"""SimConfig field -> its check (name, value) -> the value; the [sim] keys are checked with the same, by key name."""


@dataclass(frozen=True)
class SimConfig:
    """SIM and link parameters in linear SI units; defaults are the paper's Table "Simulation parameters".

    layers: L; atoms_per_layer: K (a square number); wavelength, thickness: m; antennas: the streams (at most one
    per eVTOL; fewer than the eVTOLs and the station schedules them, ``scheduler``);
    p_total: P_ATC in W; rho0: reference gain at 1 m (linear); noise: σ² in W; path_loss_exp: α; rician: κ
    (linear); channel: "los" | "rician" | "paper_literal"; seed: seeds the Rician draws; station: B in metres;
    objective: what the station optimises, "sum_rate" (the paper, its figures) | "proportional_fair" (ERRATA 11);
    phase_method: SIM_PHASE_METHODS (``joint_method`` resolves "auto"); scheduler: who is served when the eVTOLs
    outnumber the antennas, "proportional_fair" | "round_robin"; pf_window_slots: the proportional-fair average's
    window, in slots; max_wait_slots: an eVTOL unserved for this many slots in a row is served first (0: never;
    read from the window, so a bound above pf_window_slots acts as pf_window_slots); stations: () for the one
    station at ``station``, else every station (``station`` is then the first; each has this SIM and its own power
    budget p_total, on its own orthogonal channel); handover_margin: the hysteresis of the association (linear
    power ratio, >= 1): an eVTOL leaves its station only for one whose channel gain is this much larger
    (docs/sim.md, "Several stations").
    """

    layers: int = 5
    atoms_per_layer: int = 4
    wavelength: float = 0.01
    thickness: float = 0.05
    antennas: int = 3
    p_total: float = 0.01
    rho0: float = 1e-3
    noise: float = 1e-12
    path_loss_exp: float = 2.0
    rician: float = 10.0
    channel: str = "los"
    seed: int = 0
    station: tuple[float, float, float] = (0.0, 0.0, 0.0)
    objective: str = "sum_rate"
    phase_method: str = "auto"
    scheduler: str = "proportional_fair"
    pf_window_slots: int = 20
    max_wait_slots: int = 7
    stations: tuple[Vec3, ...] = ()
    handover_margin: float = 10.0 ** 0.3

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, _CHECKS[f.name](f.name, getattr(self, f.name)))
        if self.stations:
            object.__setattr__(self, "station", self.stations[0])

    @property
    def station_points(self) -> tuple[tuple[float, float, float], ...]:
        """Every station's position, m: ``stations``, or (``station``,) for the one-station form."""
        return self.stations or (self.station,)

    def at_station(self, index: int, antennas: int | None = None) -> SimConfig:
        """The one-station configuration of station ``index`` (its SIM, power budget, seed), with ``antennas``
        streams when given (a station serving fewer eVTOLs than the scenario's antennas)."""
        return dataclasses.replace(self, station=self.station_points[index], stations=(),
                                   antennas=self.antennas if antennas is None else antennas)

    @property
    def atoms_per_side(self) -> int:
        """Kx = √K."""
        return math.isqrt(self.atoms_per_layer)

    @property
    def joint_method(self) -> str:
        """The method ``optimize_joint`` runs: phase_method, with "auto" as "armijo" below K = AUTO_JOINT_ATOMS
        (the paper's setting, its figures and the golden records) and "joint" from there."""
        if self.phase_method != "auto":
            return self.phase_method
        return "armijo" if self.atoms_per_layer < AUTO_JOINT_ATOMS else "joint"

    @property
    def layer_spacing(self) -> float:
        """Gap between adjacent layers (and from the antennas to layer 1): thickness / L, in metres."""
        return self.thickness / self.layers

    @classmethod
    def from_scenario(cls, table: Mapping[str, object]) -> SimConfig:
        """Build from a scenario's ``[sim]`` table (dB/dBm units; keys SIM_KEYS; all optional).

        Raises ValueError naming the key for an unknown key, a wrong type or a bad value.
        """
        if not isinstance(table, Mapping):
            raise ValueError(f"[sim] must be a table (mapping), got {type(table).__name__}")
        unknown = sorted(str(k) for k in table if k not in SIM_KEYS)
        if unknown:
            raise ValueError(f"unknown key(s) {', '.join(repr(k) for k in unknown)}; allowed: {', '.join(SIM_KEYS)}")
        if "station" in table and "stations" in table:
            raise ValueError("station, stations: give one of them (station = [x, y, z] for one station, "
                             "stations = [[x, y, z], ...] for several), got both")
        if "stations" in table and isinstance(table["stations"], (list, tuple)) and not table["stations"]:
            raise ValueError(f"stations: must be a list of 1 to {MAX_STATIONS} points [[x, y, z], ...] in metres, "
                             "got []")
        kw: dict[str, object] = {}
        for key in SIM_KEYS:
            if key not in table:
                continue
            if key in DB_KEYS:
                field, offset = DB_KEYS[key]
                kw[field] = _linear(key, table[key], offset)
            else:
                field = key.removesuffix("_m")
                kw[field] = _CHECKS[field](key, table[key])
        return cls(**kw)  # type: ignore[arg-type]
