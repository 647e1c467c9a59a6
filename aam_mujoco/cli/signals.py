"""SIGTERM (a scheduler's timeout, `kill PID`) handled by the long `aam` subcommands as Ctrl-C is: raised as a
KeyboardInterrupt in the main thread, so that the same clean-up runs (the train checkpoint saved at the episode
reached, a partial video's temporary dropped) and the command ends with one line and exit 130. A second SIGTERM
during that clean-up is ignored. See docs/cli.md (exit codes)."""

from __future__ import annotations

import contextlib
import functools
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from typing import Any

from aam_mujoco.cli.common import EXIT_INTERRUPTED

__all__ = ["SIGTERM_TEXT", "interrupt_cause", "interruptible", "sigterm_as_interrupt"]

SIGTERM_TEXT = "SIGTERM"
"""The text of the KeyboardInterrupt a SIGTERM raises (a Ctrl-C's is empty)."""


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """While inside, SIGTERM raises KeyboardInterrupt("SIGTERM") in the main thread (once; later ones are ignored
    until the block is left); the previous handler is restored on leaving. Does nothing outside the main thread."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    seen = []

    def handler(signum: int, frame: Any) -> None:
        if seen:                      # the first one's clean-up is running: let it finish
            return
        seen.append(signum)
        raise KeyboardInterrupt(SIGTERM_TEXT)

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def interruptible(name: str) -> Callable[[Callable[..., int]], Callable[..., int]]:
    """Decorates a subcommand function: SIGTERM as Ctrl-C inside it, and a KeyboardInterrupt that escapes it printed
    as one line `NAME: interrupted (SIGTERM)` (or `(Ctrl-C)`) on stderr, returning EXIT_INTERRUPTED."""

    def wrap(func: Callable[..., int]) -> Callable[..., int]:
        @functools.wraps(func)
        def command(*args: Any, **kwargs: Any) -> int:
            with sigterm_as_interrupt():
                try:
                    return func(*args, **kwargs)
                except KeyboardInterrupt as err:
                    print(f"{name}: interrupted ({interrupt_cause(err)}); finished work kept", file=sys.stderr)
                    return EXIT_INTERRUPTED
        return command

    return wrap


def interrupt_cause(err: BaseException) -> str:
    """"SIGTERM" for the KeyboardInterrupt a SIGTERM raised (also as a cause or context), else "Ctrl-C"."""
    seen: set[int] = set()
    while err is not None and id(err) not in seen:
        seen.add(id(err))
        if isinstance(err, KeyboardInterrupt) and str(err) == SIGTERM_TEXT:
            return SIGTERM_TEXT
        err = err.__cause__ or err.__context__
    return "Ctrl-C"
