"""Chooses MuJoCo's off-screen GL backend before mujoco is first imported: EGL, else OSMesa with a warning; and
probes a backend in a subprocess before a video is rendered (``check_backend``), naming those that work here.

MuJoCo reads the environment variable MUJOCO_GL once, when `mujoco` is imported: a bad value (``bogus``, ``glfw``
without a display, ``osmesa`` without libOSMesa) fails in that import or the first GL context, so only a fresh
process can try it. A value the user set is kept. See docs/videos.md.
"""

from __future__ import annotations

import ctypes.util
import os
import re
import subprocess
import sys
import warnings

__all__ = ["BACKEND", "BACKENDS", "GLBackendError", "check_backend", "choose_backend", "probe_backend"]

BACKENDS = ("egl", "osmesa", "glfw")
"""The MUJOCO_GL values MuJoCo's off-screen rendering accepts."""

_PROBE = ("import mujoco\nm = mujoco.MjModel.from_xml_string('<mujoco/>')\nr = mujoco.Renderer(m, 16, 16)\n"
          "r.update_scene(mujoco.MjData(m))\nr.render()\nr.close()\n")


class GLBackendError(RuntimeError):
    """The chosen MUJOCO_GL backend cannot render here (one line: why, and the backends that work)."""


def choose_backend() -> str:
    """Sets MUJOCO_GL to 'egl' when libEGL is present, else 'osmesa' (with a warning); returns the backend."""
    chosen = os.environ.get("MUJOCO_GL")
    if chosen:
        return chosen
    if ctypes.util.find_library("EGL"):
        chosen = "egl"
    else:
        chosen = "osmesa"
        warnings.warn("libEGL not found: falling back to OSMesa software rendering (slow). On Debian install "
                      "libegl1 and libgl1-mesa-dri for EGL.", RuntimeWarning, stacklevel=2)
    if "mujoco" in sys.modules:
        warnings.warn("mujoco was imported before aam_mujoco chose a GL backend; set MUJOCO_GL=egl yourself",
                      RuntimeWarning, stacklevel=2)
    os.environ["MUJOCO_GL"] = chosen
    return chosen


def probe_backend(backend: str, timeout_s: float = 120.0) -> str | None:
    """None when a fresh Python renders a 16x16 MuJoCo frame with MUJOCO_GL=`backend`, else why not (its first
    error line)."""
    env = dict(os.environ, MUJOCO_GL=backend)
    if backend != os.environ.get("MUJOCO_GL"):
        env.pop("PYOPENGL_PLATFORM", None)            # the user's setting belongs to the user's backend
    try:
        res = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True,
                             timeout=timeout_s, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        return f"no GL context within {timeout_s:g} s"
    if res.returncode == 0:
        return None
    lines = [line.strip() for line in res.stderr.splitlines()
             if line.strip() and not line.startswith((" ", "\t", "Traceback", "Exception ignored"))]
    errors = [line for line in lines if re.match(r"[\w.]*(Error|Exception|FatalError)\b", line)]
    return (errors[0] if errors else lines[-1] if lines else f"exit code {res.returncode}")[:200]


def check_backend(backend: str | None = None) -> str:
    """The backend (default: MUJOCO_GL as chosen) if it renders here; else GLBackendError naming the reason and the
    backends of BACKENDS that work here (each probed in its own process)."""
    backend = backend or os.environ.get("MUJOCO_GL") or choose_backend()
    reason = probe_backend(backend)
    if reason is None:
        return backend
    working = [b for b in BACKENDS if b != backend and probe_backend(b) is None]
    hint = (f"backends that work here: {', '.join(working)} (set MUJOCO_GL to one of them)" if working else
            "no backend works here (install libegl1 for EGL or libosmesa6 for OSMesa, or run without --video)")
    raise GLBackendError(f"MUJOCO_GL={backend!r} cannot render here ({reason}); {hint}")


BACKEND = choose_backend()
