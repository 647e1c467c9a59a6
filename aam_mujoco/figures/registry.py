"""The figure registry: one registered function per figure, `@figure("name")`, looked up by `builder(name)`.

A builder takes the figure context and returns a `Drawn` (figure, CSV table, headline numbers), or raises
FiguresError naming the missing input. `FIGURES` fixes the order in which figures are made; the registry is filled
once, when the figure modules are imported (aam_mujoco.figures imports them all).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

__all__ = ["FIGURES", "builder", "figure", "registered"]

FIGURES: tuple[str, ...] = ("sim_optimisation", "dqn_convergence", "sim_vs_mimo", "rate_vs_config",
                            "trajectories_dqn", "schemes_three", "schemes_five", "sync_frequency", "energy",
                            "long_corridor_stations")
"""The figures, in the order they are made."""

Builder = Callable[[Any], Any]
F = TypeVar("F", bound=Builder)
_BUILDERS: dict[str, Builder] = {}


def figure(name: str) -> Callable[[F], F]:
    """Registers the decorated function as the builder of figure `name` (one of FIGURES, once)."""
    if name not in FIGURES:
        raise ValueError(f"unknown figure {name!r}; add it to FIGURES first ({', '.join(FIGURES)})")

    def register(fn: F) -> F:
        old = _BUILDERS.get(name)
        if old is not None and (old.__module__, old.__qualname__) != (fn.__module__, fn.__qualname__):
            raise ValueError(f"figure {name!r} is registered twice ({old.__qualname__}, "
                             f"{fn.__qualname__})")
        _BUILDERS[name] = fn
        return fn

    return register


def builder(name: str) -> Builder:
    """The registered builder of figure `name`."""
    try:
        return _BUILDERS[name]
    except KeyError:
        raise ValueError(f"figure {name!r} has no registered builder") from None


def registered() -> tuple[str, ...]:
    """The figures that have a builder, in FIGURES order."""
    return tuple(n for n in FIGURES if n in _BUILDERS)
