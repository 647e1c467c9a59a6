"""Chooses MuJoCo's off-screen GL backend before mujoco is first imported: EGL, else OSMesa with a warning.

MuJoCo reads the environment variable MUJOCO_GL once, when `mujoco` is imported. A value the user set is kept.
"""

from __future__ import annotations

import ctypes.util
import os
import sys
import warnings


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


BACKEND = choose_backend()
