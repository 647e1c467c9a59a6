"""aam-mujoco: a MuJoCo flight simulator for Advanced Air Mobility with SIM communication and a digital twin."""

from . import gl as _gl  # noqa: F401  (sets MUJOCO_GL before anything imports mujoco)

__version__ = "0.1.0"
