"""Temporaries of an output that a killed writer left behind (`kill -9`, a power cut): found by their name, the
`.NAME.XXXXXXXX[.PID]SUFFIX` that `util.io.temp_file_for` gives them (`.CUT~HASH8.` for a long NAME; `pid_suffix`
puts the writer's pid in it), and removed on the next write to the same output (`clean_stale`). Stale: the pid it
names is not alive, or it has not been written for STALE_AFTER_S. Layer 0, stdlib only."""

from __future__ import annotations

import hashlib
import os
import re
import time
from pathlib import Path

__all__ = ["STALE_AFTER_S", "clean_stale", "is_stale", "pid_suffix"]

STALE_AFTER_S = 24 * 3600.0
"""A temporary not written for this long is stale whatever made it (s)."""

_GRACE_S = 5.0  # a temporary younger than this is never removed (a writer on another host with the same pid space)


def pid_suffix(suffix: str = "") -> str:
    """The suffix for `temp_file_for` that names this process: ".PID" + suffix (e.g. ".4242.mp4")."""
    return f".{os.getpid()}{suffix}"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    except OSError:
        return True
    return True


def is_stale(tmp: Path, pid: int | None, now: float | None = None) -> bool:
    """Whether the temporary `tmp`, made by process `pid` (None: not named), was left by a dead writer."""
    try:
        age = (time.time() if now is None else now) - tmp.stat().st_mtime
    except OSError:
        return False
    if age >= STALE_AFTER_S:
        return True
    return pid is not None and pid != os.getpid() and age >= _GRACE_S and not _alive(pid)


def clean_stale(path: str | Path, suffix: str = "") -> list[Path]:
    """Removes the stale temporaries of output `path` (in its folder, ending in `suffix`); returns those removed."""
    path = Path(path)
    folder = path.parent
    digest = hashlib.sha256(os.fsencode(path.name)).hexdigest()[:8]  # a long name's cut form (util.io temp names)
    pattern = re.compile(rf"\.(?:{re.escape(path.name)}|.*~{digest})\.[A-Za-z0-9_]{{8}}(?:\.(\d+))?"
                         rf"{re.escape(suffix)}", re.DOTALL)
    removed = []
    try:
        names = os.listdir(folder if str(folder) else ".")
    except OSError:
        return removed
    for name in names:
        match = pattern.fullmatch(name)
        if match is None:
            continue
        tmp = folder / name
        if is_stale(tmp, int(match.group(1)) if match.group(1) else None):
            try:
                tmp.unlink()
                removed.append(tmp)
            except OSError:         # gone already, or not ours to remove: the next sweep sees it again
                pass
    return removed
