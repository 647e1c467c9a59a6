"""Gymnasium environments (ids "aam_mujoco/..."), the PettingZoo parallel env and, in `aam_mujoco.envs.suite`, the
dm_control task suite.

Importing this package (``import aam_mujoco`` does) registers the gymnasium ids, with string entry points only, so
that registering imports neither MuJoCo nor torch:
- ``aam_mujoco/CorridorFields-v0`` (``scenario=`` picks the scenario; default three_obstacles),
- one id per shipped scenario, e.g. ``aam_mujoco/CorridorFields-ThreeObstacles-v0``,
- the "without Comm" variants, e.g. ``aam_mujoco/CorridorFieldsNoComm-ThreeObstacles-v0``.

``gym.make(id, slots=..., count=..., disturbances=..., objective=..., sim=...)`` configures an episode (see
`corridor_env.CorridorFieldsEnv`); ``parallel_env(scenario=..., **kwargs)`` is the same platoon as a PettingZoo
``ParallelEnv`` with one agent per eVTOL (needs the ``marl`` extra: ``pip install 'aam-mujoco[marl]'``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import gymnasium as gym

from aam_mujoco.util.paths import scenarios_dir

if TYPE_CHECKING:
    from aam_mujoco.envs.marl import CorridorFieldsParallelEnv

__all__ = ["ENTRY_POINT", "ENV_IDS", "SINGLE_ID", "VECTOR_ENTRY_POINT", "parallel_env", "per_evtol_vec_env"]

ENTRY_POINT = "aam_mujoco.envs.corridor_env:CorridorFieldsEnv"
VECTOR_ENTRY_POINT = "aam_mujoco.envs.batched:CorridorFieldsVectorEnv"
SINGLE_ID = "aam_mujoco/CorridorFieldsSingle-v0"
"""A platoon of one (``scenario=`` as for CorridorFields-v0): Discrete(27) actions, a 1-D observation (SB3's DQN)."""


def _camel(name: str) -> str:
    return "".join(part.capitalize() for part in name.split("_"))


def _register_all() -> list[str]:
    ids = []
    specs = [("aam_mujoco/CorridorFields-v0", {}), (SINGLE_ID, {"single_evtol": True})]
    for path in sorted(scenarios_dir().glob("*.toml")):
        specs.append((f"aam_mujoco/CorridorFields-{_camel(path.stem)}-v0", {"scenario": path.stem}))
        specs.append((f"aam_mujoco/CorridorFieldsNoComm-{_camel(path.stem)}-v0", {"scenario": path.stem,
                                                                                  "comm": False}))
    for env_id, kwargs in specs:
        if env_id not in gym.registry:
            # max_episode_steps stays None here: the env truncates at its own `slots` and its spec reports it
            gym.register(id=env_id, entry_point=ENTRY_POINT, vector_entry_point=VECTOR_ENTRY_POINT, kwargs=kwargs)
        ids.append(env_id)
    return ids


ENV_IDS = tuple(_register_all())


def parallel_env(scenario: str = "three_obstacles", **kwargs: Any) -> CorridorFieldsParallelEnv:
    """The platoon as a PettingZoo ParallelEnv (agents ``evtol_0..evtol_{M-1}``); kwargs as for the gym env."""
    from aam_mujoco.envs.marl import CorridorFieldsParallelEnv

    return CorridorFieldsParallelEnv(scenario, **kwargs)


def per_evtol_vec_env(scenario: str = "three_obstacles", copies: int = 1, **kwargs: Any):
    """An SB3 VecEnv in which each eVTOL of `copies` platoons is one sub-env sharing one policy (Discrete(27)
    actions: SB3's DQN): the PettingZoo env through SuperSuit (``black_death_v3``, then its vector conversions).
    Needs the ``rl`` extra; kwargs as for the gym env (``neighbours=K`` gives rows of any platoon size)."""
    import supersuit as ss

    if isinstance(copies, bool) or not isinstance(copies, int) or not 1 <= copies <= 256:
        raise ValueError(f"copies: must be an integer in 1..256, got {copies!r}")
    env = ss.pettingzoo_env_to_vec_env_v1(ss.black_death_v3(parallel_env(scenario, **kwargs)))
    return ss.concat_vec_envs_v1(env, copies, num_cpus=0, base_class="stable_baselines3")
