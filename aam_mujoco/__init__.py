"""aam-mujoco: a MuJoCo flight simulator for Advanced Air Mobility with SIM communication and a digital twin.

Importing the package registers its gymnasium ids (``aam_mujoco/CorridorFields-v0`` and one per shipped scenario;
string entry points, so nothing heavy is imported): ``gym.make("aam_mujoco/CorridorFields-v0")`` works after
``import aam_mujoco`` (or ``gym.register_envs(aam_mujoco)``). MuJoCo, torch and dm_control load on first use;
``from aam_mujoco import suite`` is the dm_control task suite (`aam_mujoco.envs.suite`), imported on first access;
``aam_mujoco.open_record(path)`` opens a flight record as an xarray.Dataset (docs/record.md; xarray loads on call).
"""

from typing import Any

from aam_mujoco import envs as _envs  # noqa: F401, I001  (registers the gymnasium ids; after the GL choice)
from aam_mujoco._version import __version__
from aam_mujoco.viz import gl as _gl  # noqa: F401  (sets MUJOCO_GL before anything imports mujoco)

__all__ = ["__version__", "open_record", "suite"]


def __getattr__(name: str) -> Any:
    """Lazy attributes: ``suite`` (the dm_control task suite) and ``open_record`` (the flight record reader,
    aam_mujoco.util.record) are imported on first access."""
    import importlib

    if name == "suite":
        return importlib.import_module("aam_mujoco.envs.suite")
    if name == "open_record":
        return importlib.import_module("aam_mujoco.util.record").open_record
    raise AttributeError(f"module 'aam_mujoco' has no attribute {name!r}")
