"""One progress bar for `aam run`, `aam train`, `aam batch` and the twin.

On a terminal it is a live tqdm bar; on any other stream (a file, a pipe, a CI log) it prints one plain line at
each 10 % step and a last one at the end, so that logs stay short. Layer 0: the standard library and tqdm.
"""

from __future__ import annotations

import sys
import time
from types import TracebackType
from typing import Any, TextIO

__all__ = ["Progress", "format_duration"]


def format_duration(seconds: float) -> str:
    """A duration as 1h02m03s, 2m03s or 3s."""
    seconds = int(round(seconds))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}h{m:02d}m{s:02d}s" if h else f"{m}m{s:02d}s" if m else f"{s}s"


def _is_tty(stream: TextIO) -> bool:
    isatty = getattr(stream, "isatty", None)
    try:
        return bool(isatty()) if callable(isatty) else False
    except (OSError, ValueError):  # a closed or detached stream
        return False


class Progress:
    """Progress of `total` steps (slots, episodes, cases) labelled `label`, drawn on `stream` (default stderr).

    `initial` steps count as done before the bar starts (e.g. resumed cases); the ETA counts only the steps made
    after it. `enabled=False` prints nothing. Use as a context manager, or call `close()`."""

    def __init__(self, total: int, label: str, *, unit: str = "slot", enabled: bool = True,
                 stream: TextIO | None = None, initial: int = 0) -> None:
        if int(total) < 0 or int(initial) < 0:
            raise ValueError(f"total and initial must be >= 0, got {total} and {initial}")
        self.total, self.label, self.unit = int(total), label, unit
        self.n = self.initial = int(initial)
        self.note = ""
        self.enabled = bool(enabled)
        self.stream: TextIO | None = (sys.stderr if stream is None else stream) if self.enabled else None
        self.tty = self.stream is not None and _is_tty(self.stream)
        self._t0 = time.monotonic()
        self._decile = self._decile_of(self.n)  # the last 10 % step printed (plain mode)
        self._printed_n: int | None = None  # n of the last plain line
        self._closed = False
        self._bar: Any = None
        if self.tty:
            from tqdm import tqdm

            self._bar = tqdm(total=self.total, desc=label, unit=unit, initial=self.n, file=self.stream,
                             dynamic_ncols=True, leave=True)

    def _decile_of(self, n: int) -> int:
        return 10 * n // self.total if self.total else 0

    def update(self, n: int = 1, note: str = "") -> None:
        """Advances by n steps (0: only the note changes); `note` is a short status shown beside the bar."""
        if self._closed:
            return
        self.n += int(n)
        if note:
            self.note = note
        if self.stream is None:
            return
        if self._bar is not None:
            if note:
                self._bar.set_postfix_str(note, refresh=False)
            if n:
                self._bar.update(int(n))
            else:
                self._bar.refresh()
            return
        decile = self._decile_of(self.n)
        if decile > self._decile:
            self._decile = decile
            self._write_line()

    def line(self) -> str:
        """The plain progress line: label, steps done, percentage, elapsed time, ETA and the note."""
        elapsed = time.monotonic() - self._t0
        pct = f" ({100 * self.n / self.total:.0f}%)" if self.total else ""
        made, left = self.n - self.initial, self.total - self.n
        eta = "0s" if left <= 0 else format_duration(elapsed / made * left) if made > 0 else "--"
        note = f", {self.note}" if self.note else ""
        return (f"{self.label}: {self.n}/{self.total} {self.unit}s{pct}, elapsed {format_duration(elapsed)}, "
                f"ETA {eta}{note}")

    def _write_line(self) -> None:
        assert self.stream is not None
        self.stream.write(self.line() + "\n")
        self.stream.flush()
        self._printed_n = self.n

    def close(self) -> None:
        """Ends the bar: a tty bar is left on screen; a plain stream gets the final line unless it has it."""
        if self._closed:
            return
        self._closed = True
        if self._bar is not None:
            if self.note:
                self._bar.set_postfix_str(self.note, refresh=False)
            self._bar.close()
        elif self.stream is not None and self._printed_n != self.n:
            self._write_line()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Progress({self.label!r}, {self.n}/{self.total} {self.unit}s)"

