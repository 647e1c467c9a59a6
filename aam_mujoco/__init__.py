"""aam-mujoco: a MuJoCo flight simulator for Advanced Air Mobility with SIM communication and a digital twin.

Importing the package registers its gymnasium ids (``aam_mujoco/CorridorFields-v0`` and one per shipped scenario;
string entry points, so nothing heavy is imported): ``gym.make("aam_mujoco/CorridorFields-v0")`` works after
``import aam_mujoco`` (or ``gym.register_envs(aam_mujoco)``). MuJoCo, torch and dm_control load on first use.
"""

from . import envs as _envs  # noqa: F401  (registers the gymnasium ids)
from . import gl as _gl  # noqa: F401  (sets MUJOCO_GL before anything imports mujoco)
from ._version import __version__

__all__ = ["__version__"]
