"""The contact gate's exactness check: a flight with the gate equals, to the byte and the contact, the same flight
with the gate held open (``ContactGate.update`` replaced by ``invalidate``)."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from aam_mujoco.physics import broadphase

Flown = tuple[bytes, list, int]
"""(the final state's bytes, the contact events, the physics steps the gate skipped mj_collision on)."""


def assert_gate_is_exact(flight: Callable[[], Flown], monkeypatch: pytest.MonkeyPatch, min_skipped: int,
                         obstacle: str = "obstacle0") -> None:
    """``flight()`` skips collision on more than ``min_skipped`` steps, touches ``obstacle``, and flies exactly as
    with the gate held open (which then skips nothing)."""
    gated, events, skipped = flight()
    assert skipped > min_skipped and any(e.other == obstacle for e in events)
    monkeypatch.setattr(broadphase.ContactGate, "update", lambda self, *args: broadphase.ContactGate.invalidate(self))
    plain, plain_events, none = flight()
    assert none == 0 and plain == gated and plain_events == events
