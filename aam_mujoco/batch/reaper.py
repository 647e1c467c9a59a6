"""A watchdog run as its own process (`python reaper.py DRIVER ROOT...`, stdlib only, Linux /proc): while the
process DRIVER lives it keeps track of the process trees under the ROOT pids (a local Ray instance started by a
batch: raylet, GCS, dashboard and their agents and workers); when DRIVER dies (even by SIGKILL, which no handler
sees) it SIGKILLs every tracked process. It exits once the trees are gone (a normal ray.shutdown) or after the kill.

Ray's own fate sharing takes raylet, GCS and the workers down with a killed driver, but its dashboard and
runtime-env agents were measured to outlive it (over a minute, 2.x): this is what ends them.
"""

from __future__ import annotations

import os
import signal
import sys
import time


def _parents() -> dict[int, int]:
    """pid -> parent pid of every live process."""
    out = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as fh:
                    fields = fh.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if fields[0] != "Z":
                out[int(entry)] = int(fields[1])
    return out


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def watch(driver: int, roots: set[int], poll_s: float = 0.5) -> set[int]:
    """Tracks the trees under `roots` while `driver` lives; returns the processes killed after it died."""
    tracked = set(roots)
    while _alive(driver):
        parents = _parents()
        live = {p for p in tracked if p in parents}
        grown = True
        while grown:
            new = {c for c, p in parents.items() if p in live} - live
            live |= new
            grown = bool(new)
        tracked = live
        if not tracked:
            return set()  # shut down normally
        time.sleep(poll_s)
    killed = set()
    for pid in tracked:
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:  # gone already, or not ours to kill
            continue
        killed.add(pid)
    return killed


def main(argv: list[str]) -> int:
    """`reaper.py DRIVER ROOT...`."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a Ctrl-C to the terminal is the driver's business
    watch(int(argv[1]), {int(a) for a in argv[2:]})
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
