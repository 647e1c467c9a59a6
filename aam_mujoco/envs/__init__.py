"""Gymnasium environments (ids "aam_mujoco/...") and, in `aam_mujoco.envs.suite`, the dm_control task suite.

Importing this package registers the gymnasium ids:
- ``aam_mujoco/CorridorFields-v0`` (``scenario=`` picks the scenario; default three_obstacles),
- one id per shipped scenario, e.g. ``aam_mujoco/CorridorFields-ThreeObstacles-v0``,
- the "without Comm" variants, e.g. ``aam_mujoco/CorridorFieldsNoComm-ThreeObstacles-v0``.
"""

from __future__ import annotations

import gymnasium as gym

from ..paths import scenarios_dir

ENTRY_POINT = "aam_mujoco.envs.corridor_env:CorridorFieldsEnv"


def _camel(name: str) -> str:
    return "".join(part.capitalize() for part in name.split("_"))


def _register_all() -> list[str]:
    ids = []
    specs = [("aam_mujoco/CorridorFields-v0", {})]
    for path in sorted(scenarios_dir().glob("*.toml")):
        specs.append((f"aam_mujoco/CorridorFields-{_camel(path.stem)}-v0", {"scenario": path.stem}))
        specs.append((f"aam_mujoco/CorridorFieldsNoComm-{_camel(path.stem)}-v0", {"scenario": path.stem,
                                                                                  "comm": False}))
    for env_id, kwargs in specs:
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=ENTRY_POINT, kwargs=kwargs)
        ids.append(env_id)
    return ids


ENV_IDS = tuple(_register_all())
