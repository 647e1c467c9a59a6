"""Gymnasium environment: retune the composite-field gains {k_tar, k_sep, k_com} of each eVTOL, one slot at a time.

One `step` is one slot δ of MuJoCo flight with the gains held fixed (Alg. 4's environment). The action is, for each
eVTOL, one of the 27 joint adjustments of (k_tar, k_sep, k_com) by {−0.06, 0, +0.06} (errata 13); the observation is
one normalised row per eVTOL: the action code, the gain envelope and the observation are the retuning contract of
`aam_mujoco.flight.retune`. The reward is the paper's Eq. (target proximity, separation and SIM rate) plus penalties
for a collision, for leaving the corridor and for deviating from the centreline; each term's value is in `info` as
`reward_<term>` (they sum to the reward); `comm=False` drops the rate term (the paper's "without Comm" scheme).

The episode is configured by keywords, through `gym.make` too (`configure.episode_scenario`); it ends with
`terminated` on a contact, a divergence or arrival, and with `truncated` after `slots` steps. Guide: docs/rl.md.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec

from aam_mujoco.comm import make_station
from aam_mujoco.envs.configure import episode_scenario
from aam_mujoco.envs.options import check_reset_options, episode_options
from aam_mujoco.flight.retune import (
    N_ACTIONS,
    apply_actions,
    check_neighbours,
    layout,
    observation_size,
    observe,
)
from aam_mujoco.flight.runner import FlightRecorder, SlotPlan
from aam_mujoco.flight.step import DivergenceError, Flight
from aam_mujoco.guidance import geometry
from aam_mujoco.guidance.corridor import Corridor
from aam_mujoco.guidance.fields import FieldParams
from aam_mujoco.scenario import Scenario

__all__ = ["CorridorFieldsEnv", "REWARD_TERMS", "RewardWeights", "VIDEO_SPEEDUP", "reward_terms", "total_reward"]

VIDEO_SPEEDUP = 10.0
"""Default speed-up of a video recorded one frame per step: render_fps = VIDEO_SPEEDUP / slot_s."""
REWARD_TERMS = ("target", "separation", "rate", "deviation", "outside", "clearance", "collision", "energy")
"""The reward's terms, in the order they are summed; ``info["reward_<term>"]`` holds each (penalties negative)."""


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward terms (per eVTOL, per slot).

    r_i = α1 v_tar,i (1 + α2 d_i,tar / L)                 target proximity (paper); v_tar in units of V_max
        + Σ_{j: d_ij < d_sep} β v_sep,ij / (d_ij / d_sep)  separation (paper); v_sep > 0 when moving apart
        + w_rate Σ_m R_m                                   SIM sum rate (paper, corrected SINR), bit/s/Hz
        − w_dev (deviation_i / radius)²                    corridor keeping (ours: the paper's metric)
        − w_clear max(0, 1 − c_i / clearance_margin_m)²     obstacle clearance (ours); c_i: the nearest present
                                                           obstacle's surface distance (centre distance − radius)
        − w_out [outside corridor]  − w_collision [collision]
        − w_energy E_i / 1 MJ                              electrical energy of the slot (ours; 0 by default, so
                                                           shipped policies and rewards do not move)
    """

    alpha1: float = 1.0
    alpha2: float = 0.5
    beta: float = 0.5
    rate: float = 0.1
    deviation: float = 10.0
    outside: float = 5.0
    collision: float = 50.0
    clearance: float = 5.0
    clearance_margin_m: float = 30.0
    energy: float = 0.0


class CorridorFieldsEnv(gym.Env):
    """Field-gain retuning of a platoon in a scenario's corridor (one step = one slot)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": VIDEO_SPEEDUP / 2.0}  # per instance: / its slot_s

    def __init__(self, scenario: str | Path | Scenario = "three_obstacles", *, comm: bool = True,
                 render_mode: str | None = None, weights: RewardWeights = RewardWeights(),
                 entry_jitter_m: float = 10.0, render_size: tuple[int, int] = (640, 360), slots: int | None = None,
                 count: int | None = None, disturbances: bool | Mapping[str, Any] = True,
                 objective: str | None = None, sim: Mapping[str, Any] | None = None,
                 video_speedup: float = VIDEO_SPEEDUP, episode_key: str | None = "episode",
                 formation: str | None = None, spacing: float | None = None, flatten_obs: bool = False,
                 neighbours: int | None = None, single_evtol: bool = False) -> None:
        super().__init__()
        _check_options(comm, render_mode, weights, entry_jitter_m, render_size, video_speedup)
        if episode_key is not None and not (isinstance(episode_key, str) and episode_key):
            raise ValueError(f"episode_key: must be a non-empty string or None, got {episode_key!r}")
        self.episode_key = episode_key
        for name, value in (("flatten_obs", flatten_obs), ("single_evtol", single_evtol)):
            if not isinstance(value, bool):
                raise ValueError(f"{name}: must be True or False, got {value!r}")
        self.neighbours = check_neighbours(neighbours)
        if single_evtol and count not in (None, 1):
            raise ValueError(f"count: single_evtol flies a platoon of one; allowed: 1 (or leave it out), got {count!r}")
        count = 1 if single_evtol else count
        self.single_evtol = single_evtol
        self.flatten_obs = flatten_obs or single_evtol
        self.scenario, self.disturbances = episode_scenario(scenario, slots=slots, count=count,
                                                            disturbances=disturbances, objective=objective, sim=sim,
                                                            formation=formation, spacing=spacing)
        if comm and self.scenario.sim is None:
            raise ValueError("comm: True needs the scenario's [sim] table (load it with with_sim=True), or comm=False")
        self.comm = comm
        self.render_mode = render_mode
        self.weights = weights
        self.entry_jitter_m = float(entry_jitter_m)
        self.render_size = (int(render_size[0]), int(render_size[1]))
        self.video_speedup = float(video_speedup)
        self.metadata = {**type(self).metadata, "render_fps": self.video_speedup / self.scenario.time.slot_s}
        self.count = self.scenario.platoon.count
        self.slots = self.scenario.time.slots
        m = self.count
        self.obs_dim = observation_size(m, self.neighbours)
        shape = (m * self.obs_dim,) if self.flatten_obs else (m, self.obs_dim)
        self.observation_space = spaces.Box(-10.0, 10.0, shape=shape, dtype=np.float32)
        self.action_space = spaces.Discrete(N_ACTIONS) if single_evtol else spaces.MultiDiscrete([N_ACTIONS] * m)
        self.flight: Flight | None = None
        self.station = None
        self._renderer = None
        self.gains = np.ones((m, 3))
        self.slot = 0
        self.rates = np.zeros(m)
        self._ended = False

    def __getstate__(self) -> dict[str, Any]:
        """Pickling, cloudpickle and deepcopy: everything but the renderer (a copy draws with its own)."""
        return {**self.__dict__, "_renderer": None}

    @property
    def spec(self) -> EnvSpec | None:
        """The EnvSpec gym.make gave (None when built directly); its max_episode_steps is the episode's `slots`."""
        return getattr(self, "_spec", None)

    @spec.setter
    def spec(self, value: EnvSpec | None) -> None:
        if value is not None and value.max_episode_steps is None:   # gym.make registers none: the env truncates
            value = dataclasses.replace(value, max_episode_steps=self.slots)
        self._spec = value

    layout_for = staticmethod(layout)

    # ---- layout ------------------------------------------------------------------------------------------------
    def metadata_layout(self) -> dict[str, Any]:
        """The observation and action layout, stored in checkpoints and compared on load (`retune.layout`)."""
        return layout(self.count, flatten_obs=self.flatten_obs, neighbours=self.neighbours)

    # ---- gymnasium API -----------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """A new episode; `options` randomise it (`aam_mujoco.envs.options.RESET_OPTIONS`), unknown keys refused."""
        opts = check_reset_options(options, self.scenario)
        super().reset(seed=seed)
        flight_seed = int(self.np_random.integers(2**31))
        scenario, disturbances = episode_options(self.scenario, self.disturbances, opts, self.np_random)
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.flight = Flight(scenario, seed=flight_seed, entry_jitter_m=self.entry_jitter_m,
                             disturbances=disturbances, visual=self.render_mode is not None)
        if self.comm:
            self.station = make_station(scenario.sim, flight_seed)
        self.recorder = FlightRecorder(self.flight)
        self.gains = scenario.gains()
        self.slot = 0
        self._ended = False
        self._return = 0.0
        self._collisions_seen = 0
        self._dev_sum = 0.0
        self._dev_n = 0
        self._new_collisions = 0
        self._slot_deviation = float(self.flight.corridor.deviation(self.flight.positions).mean())
        self.rates = self._serve() if self.comm else np.zeros(self.count)
        none = np.zeros(self.count, dtype=bool)
        return self.observation(), self._info({t: np.zeros(self.count) for t in REWARD_TERMS}, 0.0, none, none,
                                               False)

    def step(self, action):
        if self._ended:
            raise RuntimeError(f"step() after the episode ended (slot {self.slot} of {self.slots}, terminated or "
                               f"truncated): call reset()")
        out = self.advance(action)
        if out[2] or out[3]:
            self._ended = True
            if self.episode_key is not None:
                out[4][self.episode_key] = self.episode_summary()
        return out

    def advance(self, action):
        """One slot as `step`, even after the episode ended (the PettingZoo env flies on with the agents left)."""
        if self.flight is None:
            raise RuntimeError("call reset() before step()")
        self.gains = apply_actions(self.gains, np.reshape(action, (1,)) if self.single_evtol else action)
        flight = self.flight
        q0 = flight.positions
        meter = flight.world.energy
        e0 = None if meter is None else meter.energy.copy()
        diverged = False
        try:
            record = self.recorder.fly(self.gains)
        except DivergenceError as err:
            diverged = True
            record = err.result
        dev_series = flight.corridor.deviation(record.positions.reshape(-1, 3)) if record is not None else None
        self.slot += 1
        if dev_series is not None and dev_series.size:
            self._dev_sum += float(dev_series.sum())
            self._dev_n += int(dev_series.size)
        q, v = flight.positions, flight.velocities
        rates = self._serve() if self.comm and not diverged else np.zeros(self.count)
        terms = self._reward_terms(q0, q, v, rates)
        new_collisions = len(flight.world.events) - self._collisions_seen
        collided = np.zeros(self.count, dtype=bool)
        for e in flight.world.events[self._collisions_seen:]:
            collided[e.vehicle] = True
        self._collisions_seen = len(flight.world.events)
        self._new_collisions = new_collisions
        self._slot_deviation = float(dev_series.mean()) if dev_series is not None and dev_series.size else 0.0
        terms["collision"] = -self.weights.collision * (collided + float(diverged))
        slot_energy = np.zeros(self.count) if meter is None else meter.energy - e0
        terms["energy"] = -self.weights.energy * slot_energy / 1e6
        rewards = _total(terms)
        arrived = flight.corridor.closest(q).s >= flight.corridor.length
        terminated = bool(diverged or new_collisions > 0 or arrived.all())
        truncated = bool(not terminated and self.slot >= self.slots)
        self.rates = rates
        served = self.station.served if self.comm and not diverged else None
        self.recorder.add_plan(SlotPlan(self.gains, rates if self.comm else None, served=served))
        info = self._info(terms, rates.sum(), arrived, collided, diverged)
        self._return += float(rewards.sum())
        return self.observation(), float(rewards.sum()), terminated, truncated, info

    def episode_metrics(self) -> dict[str, Any]:
        """metrics.flight_metrics of the episode flown so far (deviation, separation, clearance, rate, ...)."""
        if self.flight is None:
            raise RuntimeError("no slot flown yet")
        return self.recorder.metrics()

    def episode_summary(self) -> dict[str, Any]:
        """What ``info["episode"]`` holds on the final step: the return ``r``, the slots flown ``l`` and
        `episode_metrics`."""
        return {"r": self._return, "l": self.slot, **self.episode_metrics()}

    def render(self):
        if self.render_mode != "rgb_array" or self.flight is None:
            return None
        if self._renderer is None:
            from aam_mujoco.viz.render import Renderer, RenderOptions

            w, h = self.render_size
            self._renderer = Renderer(self.flight.world.model, self.flight.world.data,
                                      RenderOptions(width=w, height=h), self.flight.world.vehicle_body_ids)
        dev = self.flight.corridor.deviation(self.flight.positions)
        return self._renderer.render([("slot", f"{self.slot}/{self.slots}"),
                                      ("deviation", f"{dev.mean():.1f} m")])

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ---- internals ---------------------------------------------------------------------------------------------
    def _serve(self) -> np.ndarray:
        rates, _, _ = self.station.serve(self.flight.reported_state()[0])
        return np.asarray(rates, dtype=float)

    def _rewards(self, q0: np.ndarray, q: np.ndarray, v: np.ndarray, rates: np.ndarray) -> np.ndarray:
        """Per-eVTOL reward (M,) of the slot just flown, before the collision term; see RewardWeights."""
        return _total(self._reward_terms(q0, q, v, rates))

    def _reward_terms(self, q0: np.ndarray, q: np.ndarray, v: np.ndarray, rates: np.ndarray
                      ) -> dict[str, np.ndarray]:
        """The reward's terms (M,) each, by REWARD_TERMS name (penalties negative), all but the collision term."""
        f = self.flight
        world = f.world
        return reward_terms(self.weights, self.comm, q, v, f.exits, f.corridor, f.field_params,
                            np.array([float(rates.sum())]), world.obstacle_positions, world.obstacle_radii,
                            world.obstacle_active, self.count)

    def observation(self) -> np.ndarray:
        """The current observation (M, obs_dim) (`retune.observe`), flattened with `flatten_obs`."""
        obs = observe(self.flight, self.gains, self.slot, self.neighbours)
        return obs.reshape(-1) if self.flatten_obs else obs

    def _info(self, terms: dict[str, np.ndarray], sum_rate: float, arrived: np.ndarray, collided: np.ndarray,
              diverged: bool) -> dict[str, Any]:
        f = self.flight
        rewards = _total(terms)
        info = {"rewards": rewards.astype(float), "slot": self.slot, "gains": self.gains.copy(),
                "mean_deviation_m": self._slot_deviation,  # over this slot's flight
                "episode_mean_deviation_m": self._dev_sum / self._dev_n if self._dev_n else self._slot_deviation,
                "collisions": self._new_collisions,  # new in this step
                "collisions_total": len(f.world.events),
                "arrived": np.asarray(arrived, dtype=bool).copy(),     # per eVTOL: past the exit plane
                "collided": np.asarray(collided, dtype=bool).copy(),   # per eVTOL: a new contact in this step
                "diverged": bool(diverged),
                "reward_terms": {t: np.asarray(terms[t], dtype=float).copy() for t in REWARD_TERMS}}
        info.update({f"reward_{t}": float(np.sum(terms[t])) for t in REWARD_TERMS})
        if self.comm:
            info["sum_rate_bps_hz"] = float(sum_rate)
            info["rates"] = self.rates.copy()
        return info


def reward_terms(w: RewardWeights, comm: bool, q: np.ndarray, v: np.ndarray, targets: np.ndarray,
                 corridor: Corridor, p: FieldParams, sum_rates: np.ndarray, centres: np.ndarray, radii: np.ndarray,
                 active: np.ndarray, members: int) -> dict[str, np.ndarray]:
    """The reward's terms (N·M,) each for N platoons of `members` eVTOLs (rows by platoon; N = 1: one env), all but
    the collision term; `sum_rates` (N,): each platoon's SIM sum rate, bit/s/Hz; see RewardWeights."""
    n = q.shape[0] // members
    to_tar = targets - q
    d_tar = np.linalg.norm(to_tar, axis=1)
    v_tar = np.einsum("ij,ij->i", v, to_tar / np.maximum(d_tar, 1e-9)[:, None]) / p.v_max
    terms = {"target": w.alpha1 * v_tar * (1.0 + w.alpha2 * d_tar / corridor.length)}
    qq, vv = q.reshape(n, members, 3), v.reshape(n, members, 3)
    diff, d = geometry.pair_offsets(qq)
    close = d < p.d_sep
    terms["separation"] = np.zeros(n * members)
    if close.any():
        rel_v = vv[:, :, None, :] - vv[:, None, :, :]
        v_sep = np.einsum("nijk,nijk->nij", rel_v, diff / d[..., None]) / p.v_max
        terms["separation"] = np.where(close, w.beta * v_sep / (d / p.d_sep), 0.0).sum(axis=-1).reshape(-1)
    terms["rate"] = np.repeat(w.rate * np.asarray(sum_rates, dtype=float) if comm else np.zeros(n), members)
    dev = corridor.deviation(q)
    terms["deviation"] = -w.deviation * (dev / corridor.radius) ** 2
    terms["outside"] = -w.outside * ~corridor.inside(q)
    terms["clearance"] = np.zeros(n * members)
    if np.asarray(active).any():
        c = geometry.nearest_clearances(q, centres, radii, active)
        terms["clearance"] = -w.clearance * np.maximum(0.0, 1.0 - c / w.clearance_margin_m) ** 2
    return terms


def total_reward(terms: dict[str, np.ndarray]) -> np.ndarray:
    """The per-eVTOL reward: the terms summed in REWARD_TERMS order (those present)."""
    return _total(terms)


def _total(terms: dict[str, np.ndarray]) -> np.ndarray:
    """The per-eVTOL reward (M,): the terms summed in REWARD_TERMS order (those present)."""
    total = np.zeros_like(next(iter(terms.values())), dtype=float)
    for t in REWARD_TERMS:
        if t in terms:
            total = total + terms[t]
    return total


def _check_options(comm: Any, render_mode: Any, weights: Any, entry_jitter_m: Any, render_size: Any,
                   video_speedup: Any) -> None:
    """ValueError naming the keyword and its allowed values for a bad option of the env."""
    if not isinstance(comm, bool):
        raise ValueError(f"comm: must be True or False, got {comm!r}")
    if render_mode not in (None, "rgb_array"):
        raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
    if not isinstance(weights, RewardWeights):
        raise ValueError(f"weights: must be a RewardWeights, got {type(weights).__name__}")
    if isinstance(entry_jitter_m, bool) or not isinstance(entry_jitter_m, (int, float)) or not (
            0.0 <= entry_jitter_m <= 1000.0):
        raise ValueError(f"entry_jitter_m: must be a number of metres in [0, 1000], got {entry_jitter_m!r}")
    if (not isinstance(render_size, (tuple, list)) or len(render_size) != 2
            or not all(isinstance(x, int) and not isinstance(x, bool) and 16 <= x <= 4096 for x in render_size)):
        raise ValueError(f"render_size: must be (width, height), integers in 16..4096, got {render_size!r}")
    if isinstance(video_speedup, bool) or not isinstance(video_speedup, (int, float)) or not (
            0.0 < video_speedup <= 1000.0):
        raise ValueError(f"video_speedup: must be a number in (0, 1000], got {video_speedup!r}")
