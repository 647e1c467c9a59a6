"""The batched vector env as a Stable-Baselines3 VecEnv (same-step autoreset, ``terminal_observation`` in info).

``sb3_vec_env(num_envs, scenario=..., **kwargs)`` builds a `CorridorFieldsVectorEnv` (the single env's keywords;
``flatten_obs=True`` gives SB3's MlpPolicy a 1-D observation) and wraps it; each sub-env's final info carries
``episode`` (SB3 reads ``r`` and ``l``; the rest is `episode_metrics`). Needs the ``rl`` extra. Guide: docs/rl.md.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from aam_mujoco.envs.batched import CorridorFieldsVectorEnv

__all__ = ["BatchedVecEnv", "sb3_vec_env"]


class BatchedVecEnv(VecEnv):
    """SB3's VecEnv over a `CorridorFieldsVectorEnv` (the sub-envs that end are reset in the same step)."""

    def __init__(self, venv: CorridorFieldsVectorEnv) -> None:
        self.venv = venv
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        self._actions: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        seeds = list(self._seeds) if any(s is not None for s in self._seeds) else None   # seed(s): s + k
        obs, _ = self.venv.reset(seed=seeds, options=self._options[0] if self._options else None)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions).reshape(self.venv.action_space.shape)

    def step_wait(self):
        obs, rewards, terminated, truncated, info = self.venv.step(self._actions)
        done = terminated | truncated
        infos: list[dict[str, Any]] = [{"TimeLimit.truncated": bool(truncated[k] and not terminated[k])}
                                       for k in range(self.num_envs)]
        for k in np.flatnonzero(done):
            infos[k]["terminal_observation"] = obs[k]
            if "episode" in info:
                infos[k]["episode"] = {key: value[k] for key, value in info["episode"].items()
                                       if not key.startswith("_")}
        if done.any():
            obs = self.venv.reset_ended()
        return obs, rewards.astype(np.float32), done, infos

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self.venv.env, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        raise AttributeError(f"set_attr: the batched env's sub-envs share one configuration; {attr_name!r} is "
                             f"read-only")

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        raise AttributeError(f"env_method: the batched env has no per-sub-env {method_name!r}")

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]


def sb3_vec_env(num_envs: int, scenario: Any = "three_obstacles", **kwargs: Any) -> BatchedVecEnv:
    """The batched env of `num_envs` platoons of `scenario` (the single env's keywords) as an SB3 VecEnv."""
    return BatchedVecEnv(CorridorFieldsVectorEnv(num_envs, scenario, **kwargs))
