"""The ``[energy]`` table: battery, reserve, drive efficiency and the rotor power model's constants (momentum theory).

Capacity in kWh at this boundary (`capacity_j` in J inside); the rotor geometry (radius, solidity, tip speed) is the
airframe's, in ``assets/evtol.xml``. Every default and its source: docs/energy.md.
"""

from __future__ import annotations

from dataclasses import dataclass

from aam_mujoco.util.checks import check_num

__all__ = ["EnergyConfig", "J_PER_KWH"]

J_PER_KWH = 3.6e6
"""Joules in one kilowatt-hour."""


@dataclass(frozen=True)
class EnergyConfig:
    """Battery (kWh, usable and reserve fractions), motor/ESC efficiency and the rotor power model's factors."""

    enabled: bool = True
    battery_kwh: float = 44.0
    usable_fraction: float = 0.9
    reserve_fraction: float = 0.2
    drive_efficiency: float = 0.9
    induced_factor: float = 1.15
    coax_factor: float = 1.281
    blade_cd0: float = 0.011
    profile_k: float = 4.65

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ValueError(f"enabled: must be true or false, got {self.enabled!r}")
        # 1000 kWh: some twenty times the largest eVTOL pack announced
        object.__setattr__(self, "battery_kwh", check_num("battery_kwh", self.battery_kwh, gt=0.0, le=1000.0))
        object.__setattr__(self, "usable_fraction", check_num("usable_fraction", self.usable_fraction, gt=0.0,
                                                              le=1.0))
        object.__setattr__(self, "reserve_fraction", check_num("reserve_fraction", self.reserve_fraction, ge=0.0,
                                                               lt=1.0))
        object.__setattr__(self, "drive_efficiency", check_num("drive_efficiency", self.drive_efficiency, gt=0.0,
                                                               le=1.0))
        # momentum theory is the floor (1); 3 is beyond any measured rotor's empirical induced factor
        object.__setattr__(self, "induced_factor", check_num("induced_factor", self.induced_factor, ge=1.0, le=3.0))
        object.__setattr__(self, "coax_factor", check_num("coax_factor", self.coax_factor, ge=1.0, le=2.0))
        object.__setattr__(self, "blade_cd0", check_num("blade_cd0", self.blade_cd0, ge=0.0, le=0.1))
        object.__setattr__(self, "profile_k", check_num("profile_k", self.profile_k, ge=0.0, le=10.0))

    @property
    def capacity_j(self) -> float:
        """Nameplate battery energy, J."""
        return self.battery_kwh * J_PER_KWH

    @property
    def usable_j(self) -> float:
        """The energy that state of charge 1 -> 0 spans (nameplate times the usable fraction), J."""
        return self.capacity_j * self.usable_fraction
