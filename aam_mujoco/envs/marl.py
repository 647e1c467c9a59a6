"""PettingZoo ParallelEnv: the platoon's eVTOLs as agents ``evtol_0..evtol_{M-1}``, one step = one slot.

The same machinery as the gymnasium env: it wraps a `CorridorFieldsEnv` (the flight, the SIM, the observation rows of
`aam_mujoco.flight.retune` and the reward terms are that env's), and splits its per-eVTOL arrays by agent:

- observation: the eVTOL's row, ``Box(-10, 10, (obs_dim,), float32)``; action: ``Discrete(27)``, the eVTOL's gain
  adjustment (`retune.ACTION_DELTAS`); reward: the eVTOL's own reward (``info["rewards"][i]`` of the gym env, its
  collision penalty included), its terms in ``infos[agent]["reward_<term>"]``;
- termination: the eVTOL arrived (passed the exit plane) or touched something in this step, or the flight diverged
  (every agent); truncation: the episode's ``slots`` are flown;
- an agent that terminated or truncated is removed from ``agents``; its eVTOL stays in the physics and keeps flying
  on its last gains (its action is "no change"), so the others still see and avoid it (SuperSuit: docs/rl.md);
- ``state()``: every eVTOL's row concatenated (``state_space``); the last step's infos carry ``"episode"``.

Built by ``aam_mujoco.envs.parallel_env(scenario=..., **kwargs)`` with the gym env's keywords; needs the ``marl`` extra.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from aam_mujoco.envs.corridor_env import REWARD_TERMS, CorridorFieldsEnv
from aam_mujoco.envs.options import RESET_OPTIONS
from aam_mujoco.flight.retune import N_ACTIONS, NO_CHANGE_ACTION
from aam_mujoco.scenario import Scenario

__all__ = ["CorridorFieldsParallelEnv", "agent_name"]


def agent_name(index: int) -> str:
    """The agent id of eVTOL `index`: ``evtol_<index>``."""
    return f"evtol_{index}"


class CorridorFieldsParallelEnv(ParallelEnv):
    """Field-gain retuning with one agent per eVTOL (see the module docstring)."""

    metadata = {"name": "aam_mujoco_corridor_fields_v0", "render_modes": ["rgb_array"],
                "render_fps": CorridorFieldsEnv.metadata["render_fps"], "is_parallelizable": True}

    def __init__(self, scenario: str | Path | Scenario = "three_obstacles", **kwargs: Any) -> None:
        for name in ("flatten_obs", "single_evtol"):
            if kwargs.get(name):
                raise ValueError(f"{name}: the PettingZoo env's observations and actions are per agent; allowed: False")
        self.env = CorridorFieldsEnv(scenario, **kwargs)
        self.render_mode = self.env.render_mode
        self.metadata = {**type(self).metadata, "render_fps": self.env.metadata["render_fps"]}
        self.possible_agents = [agent_name(i) for i in range(self.env.count)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        obs_space = spaces.Box(-10.0, 10.0, shape=(self.env.obs_dim,), dtype=np.float32)
        self._observation_spaces = {a: obs_space for a in self.possible_agents}
        self._action_spaces = {a: spaces.Discrete(N_ACTIONS) for a in self.possible_agents}
        self.state_space = spaces.Box(-10.0, 10.0, shape=(self.env.count * self.env.obs_dim,), dtype=np.float32)

    def observation_space(self, agent: str) -> spaces.Box:
        """The agent's observation space (the same object on every call)."""
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        """The agent's action space, Discrete(27) (the same object on every call)."""
        return self._action_spaces[agent]

    def reset(self, seed: int | None = None, options: dict | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
        """A new episode: every eVTOL is an agent again; `options` as the gym env's, but an unknown key is ignored
        with a UserWarning (PettingZoo's API test resets with ``{"options": 1}``, which a PettingZoo env accepts)."""
        if isinstance(options, Mapping):
            unknown = sorted(str(k) for k in options if k not in RESET_OPTIONS)
            if unknown:
                warnings.warn(f"options: unknown key(s) {', '.join(map(repr, unknown))} ignored; allowed: "
                              f"{', '.join(RESET_OPTIONS)}", UserWarning, stacklevel=1)
                options = {k: v for k, v in options.items() if k in RESET_OPTIONS}
        obs, info = self.env.reset(seed=seed, options=options)
        self.agents = list(self.possible_agents)
        return ({a: obs[i] for i, a in enumerate(self.agents)},
                {a: self._agent_info(info, i) for i, a in enumerate(self.agents)})

    def state(self) -> np.ndarray:
        """The global state (M * obs_dim,): every eVTOL's observation row, in agent order."""
        if self.env.flight is None:
            raise RuntimeError("call reset() before state()")
        return self.env.observation().reshape(-1)

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """One slot: the live agents' actions (removed agents fly on unchanged); dicts over the agents live before
        (empty, and nothing flown, once every agent is done)."""
        if self.env.flight is not None and not self.agents:      # SuperSuit's black_death steps once more
            return {}, {}, {}, {}, {}
        codes = self._codes(actions)
        obs, _, _, _, info = self.env.advance(codes)
        live = list(self.agents)
        truncated = self.env.slot >= self.env.slots
        observations, rewards, terminations, truncations, infos = {}, {}, {}, {}, {}
        for agent in live:
            i = self._index[agent]
            observations[agent] = obs[i]
            rewards[agent] = float(info["rewards"][i])
            terminations[agent] = bool(info["diverged"] or info["arrived"][i] or info["collided"][i])
            truncations[agent] = bool(truncated and not terminations[agent])
            infos[agent] = self._agent_info(info, i)
        self.agents = [a for a in live if not (terminations[a] or truncations[a])]
        if not self.agents and self.env.episode_key is not None:
            summary = self.env.episode_summary()
            for agent in live:
                infos[agent][self.env.episode_key] = summary
        return observations, rewards, terminations, truncations, infos

    def render(self) -> np.ndarray | None:
        """An RGB frame of the whole platoon (render_mode "rgb_array"), else None."""
        return self.env.render()

    def close(self) -> None:
        self.env.close()

    # ---- internals ---------------------------------------------------------------------------------------------
    def _codes(self, actions: dict[str, Any]) -> np.ndarray:
        """The action code of every eVTOL: the live agents' actions, "no change" for removed agents."""
        if not isinstance(actions, dict):
            raise ValueError(f"actions: must be a dict agent -> action in 0..{N_ACTIONS - 1}, got "
                             f"{type(actions).__name__}")
        unknown = sorted(set(actions) - set(self.possible_agents))
        missing = sorted(set(self.agents) - set(actions))
        if unknown or missing:
            raise ValueError(f"actions: {'unknown agents ' + str(unknown) if unknown else ''}"
                             f"{'; ' if unknown and missing else ''}"
                             f"{'no action for live agents ' + str(missing) if missing else ''}; live agents: "
                             f"{', '.join(self.agents) or 'none (call reset())'}")
        codes: list[Any] = [NO_CHANGE_ACTION] * len(self.possible_agents)
        for agent in self.agents:
            codes[self._index[agent]] = np.asarray(actions[agent]).reshape(())
        return np.asarray(codes)  # validated (integers in 0..26) by the gym env

    def _agent_info(self, info: dict[str, Any], i: int) -> dict[str, Any]:
        out = {"slot": info["slot"], "gains": info["gains"][i].copy(), "arrived": bool(info["arrived"][i]),
               "collided": bool(info["collided"][i])}
        out.update({f"reward_{t}": float(info["reward_terms"][t][i]) for t in REWARD_TERMS})
        if "rates" in info:
            out["rate_bps_hz"] = float(info["rates"][i])
        return out
