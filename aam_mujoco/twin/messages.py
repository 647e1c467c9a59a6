"""The sizes of the digital twin's synchronisation messages (float32 fields)."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["FLOAT_BYTES", "MESSAGES", "MessageSizes"]

FLOAT_BYTES = 4  # float32


@dataclass(frozen=True)
class MessageSizes:
    """Sizes of the synchronisation messages, bytes (float32 fields)."""

    state_floats: int = 6          # report: position (3) + velocity (3)
    obstacle_floats: int = 7       # per detected obstacle: centre (3) + velocity (3) + radius (1)
    gain_floats: int = 3           # per eVTOL per slot: k_tar, k_sep, k_com

    def report_bytes(self, obstacles: int = 0) -> int:
        """One eVTOL's report with `obstacles` detected obstacles."""
        return FLOAT_BYTES * (self.state_floats + self.obstacle_floats * int(obstacles))

    def gains_bytes(self, slots: int) -> int:
        """One eVTOL's gain schedule for `slots` remaining slots (the only air-link download)."""
        return FLOAT_BYTES * self.gain_floats * int(slots)

    def fibre_bytes(self, slots: int, count: int, layers: int, atoms: int) -> int:
        """P (M floats) and Ψ (L K phases) per remaining slot, station <- edge server, by fibre."""
        return FLOAT_BYTES * (int(count) + int(layers) * int(atoms)) * int(slots)


MESSAGES = MessageSizes()
