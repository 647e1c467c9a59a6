"""DQN agent (Alg. 4): one Q-network shared by the M eVTOLs, experience replay, target network, epsilon-greedy.

`DQNConfig` holds every learning setting (none of these numbers is given by the paper; the defaults are ordinary
DQN choices), `epsilon_at` the exploration schedule and `DQNAgent` the learner; its docstring states the learning
conventions (per-eVTOL transitions, the bootstrap through truncations, loss, target network, randomness).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from numpy.typing import ArrayLike

from aam_mujoco.learn.buffer import Batch, ReplayBuffer
from aam_mujoco.learn.qnet import QNetwork

_LOSSES = ("huber", "mse")
_TARGET_UPDATES = ("hard", "polyak")
_EPS_SCHEDULES = ("linear", "exponential")


@dataclass(frozen=True)
class DQNConfig:
    """DQN hyperparameters (stored in checkpoints). Step counts are environment steps unless noted."""

    gamma: float = 0.95  # discount factor
    lr: float = 5e-4  # Adam learning rate
    adam_eps: float = 1e-8
    batch_size: int = 64  # per-eVTOL transitions per minibatch
    buffer_capacity: int = 100_000  # per-eVTOL transitions
    learning_starts: int = 200  # no update before this many environment steps
    updates_per_step: int = 1  # gradient updates per environment step (used by `train`)
    hidden_sizes: tuple[int, ...] = (128, 128)
    dueling: bool = False
    activation: str = "relu"
    double_dqn: bool = False
    loss: str = "huber"  # "huber" or "mse"
    huber_delta: float = 1.0
    grad_clip_norm: float | None = 10.0  # max global L2 norm of the gradient; None: no clipping
    target_update: str = "hard"  # "hard" (copy every target_update_interval updates) or "polyak"
    target_update_interval: int = 500  # gradient updates between hard copies (C)
    tau: float = 0.005  # Polyak coefficient
    eps_start: float = 1.0
    eps_end: float = 0.05
    eps_decay_steps: int = 5_000
    eps_schedule: str = "linear"  # "linear" or "exponential"
    reward_scale: float = 1.0  # rewards are multiplied by this in the target (stored unscaled)

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden_sizes", tuple(int(h) for h in self.hidden_sizes))
        if self.grad_clip_norm is not None:
            object.__setattr__(self, "grad_clip_norm", float(self.grad_clip_norm))
        checks = [
            ("gamma", 0.0 <= self.gamma <= 1.0, "in [0, 1]"),
            ("lr", self.lr > 0, "> 0"),
            ("adam_eps", self.adam_eps > 0, "> 0"),
            ("batch_size", self.batch_size >= 1, ">= 1"),
            ("buffer_capacity", self.buffer_capacity >= 1, ">= 1"),
            ("learning_starts", self.learning_starts >= 0, ">= 0"),
            ("updates_per_step", self.updates_per_step >= 0, ">= 0"),
            ("hidden_sizes", all(h >= 1 for h in self.hidden_sizes), "positive integers"),
            ("activation", self.activation in ("relu", "tanh", "elu", "silu"), "one of relu, tanh, elu, silu"),
            ("loss", self.loss in _LOSSES, f"one of {_LOSSES}"),
            ("huber_delta", self.huber_delta > 0, "> 0"),
            ("grad_clip_norm", self.grad_clip_norm is None or self.grad_clip_norm > 0, "None or > 0"),
            ("target_update", self.target_update in _TARGET_UPDATES, f"one of {_TARGET_UPDATES}"),
            ("target_update_interval", self.target_update_interval >= 1, ">= 1"),
            ("tau", 0.0 < self.tau <= 1.0, "in (0, 1]"),
            ("eps_start", 0.0 <= self.eps_start <= 1.0, "in [0, 1]"),
            ("eps_end", 0.0 <= self.eps_end <= 1.0, "in [0, 1]"),
            ("eps_decay_steps", self.eps_decay_steps >= 1, ">= 1"),
            ("eps_schedule", self.eps_schedule in _EPS_SCHEDULES, f"one of {_EPS_SCHEDULES}"),
            ("reward_scale", math.isfinite(self.reward_scale), "finite"),
        ]
        for name, ok, allowed in checks:
            if not ok:
                raise ValueError(f"DQNConfig.{name} must be {allowed}, got {getattr(self, name)!r}")

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict (tuples as lists)."""
        d = dataclasses.asdict(self)
        d["hidden_sizes"] = list(self.hidden_sizes)
        return d

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> DQNConfig:
        """Inverse of `to_dict`; an unknown key raises ValueError naming it (missing keys take the defaults)."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown DQNConfig field(s) {unknown}; allowed: {sorted(known)}")
        return cls(**dict(data))


def epsilon_at(config: DQNConfig, step: int) -> float:
    """The exploration probability after `step` environment steps (calls to `observe`), from eps_start to eps_end:
    linear eps_end + (eps_start - eps_end) * max(0, 1 - t / eps_decay_steps), or exponential with time constant
    eps_decay_steps, eps_end + (eps_start - eps_end) * exp(-t / eps_decay_steps)."""
    t = max(int(step), 0)
    span = config.eps_start - config.eps_end
    if config.eps_schedule == "linear":
        return float(config.eps_end + span * max(0.0, 1.0 - t / config.eps_decay_steps))
    return float(config.eps_end + span * math.exp(-t / config.eps_decay_steps))


class DQNAgent:
    """DQN with a network shared across eVTOLs. `act` -> (M,) actions, `observe` stores M transitions,
    `update` performs one gradient step on a replay minibatch.

    - Each eVTOL is one decision maker with its own row of the observation, its own action (one of 27 gain
      adjustments) and its own reward `info["rewards"][i]`; all share one network, and every environment step
      stores M per-eVTOL transitions in the replay buffer.
    - Target (paper Eq. for y[j]): y = r if s' is terminal, else r + gamma * max_a' Q_target(s', a'). Only
      *termination* stops the bootstrap. A *truncation* (time limit, episode cut short) is not a terminal state of
      the task, so the learner bootstraps through it. Double DQN (optional): the online network picks a', the
      target network values it.
    - Loss: Huber (delta configurable) or MSE (the paper's Eq.), mean over the minibatch; Adam; optional
      gradient-norm clipping.
    - Target network: hard copy every `target_update_interval` gradient updates, or Polyak averaging
      theta_target <- (1 - tau) theta_target + tau theta after every update.
    - Exploration (`epsilon_at`) is drawn per eVTOL: each row explores independently with probability eps.
    - Randomness: a `numpy.random.SeedSequence(seed)` gives three streams: a private `torch.Generator` for the
      network initialisation (layers are built on the meta device, so torch's global RNG is neither read nor
      advanced), a numpy Generator for exploration and one for replay sampling. Nothing else in torch is random
      here (no dropout), so CPU runs with the same seed and thread count repeat exactly. The only process-global
      setting is the optional `torch_threads` (torch.set_num_threads), left unchanged by default.
    """

    def __init__(
        self,
        obs_dim: int,
        n_actions: int,
        config: DQNConfig | None = None,
        seed: int = 0,
        torch_threads: int | None = None,
    ) -> None:
        config = DQNConfig() if config is None else config
        if not isinstance(config, DQNConfig):
            raise ValueError(f"config must be a DQNConfig, got {type(config).__name__}")
        if int(seed) < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed}")
        if torch_threads is not None:
            if int(torch_threads) < 1:
                raise ValueError(f"torch_threads must be None or >= 1, got {torch_threads}")
            torch.set_num_threads(int(torch_threads))  # process-global: only when asked
        self.obs_dim = int(obs_dim)
        self.n_actions = int(n_actions)
        self.config = config
        self.seed = int(seed)
        ss_torch, ss_explore, ss_replay = np.random.SeedSequence(self.seed).spawn(3)
        gen = torch.Generator().manual_seed(int(ss_torch.generate_state(1, dtype=np.uint64)[0]))
        net_kw = dict(
            hidden_sizes=config.hidden_sizes, dueling=config.dueling, activation=config.activation, generator=gen
        )
        self.q_net = QNetwork(self.obs_dim, self.n_actions, **net_kw)
        self.target_net = QNetwork(self.obs_dim, self.n_actions, **net_kw)
        self.target_net.load_state_dict(self.q_net.state_dict())
        self.target_net.requires_grad_(False)
        self._optimizer: torch.optim.Adam | None = None      # made on first use: see `optimizer`
        self._optimizer_state: dict | None = None
        self.rng = np.random.default_rng(ss_explore)
        self.replay = ReplayBuffer(config.buffer_capacity, self.obs_dim, np.random.default_rng(ss_replay))
        self._steps = 0
        self._updates = 0

    # -- the optimizer ----------------------------------------------------------------------------------------
    @property
    def optimizer(self) -> torch.optim.Adam:
        """Adam over the online network, made on first use (with the state a checkpoint deferred): making one
        imports torch's compiler stack, seconds per process that an agent which only acts never needs."""
        if self._optimizer is None:
            # The fused CPU kernel is several times faster than the per-tensor loop for these small nets.
            self._optimizer = torch.optim.Adam(self.q_net.parameters(), lr=self.config.lr, eps=self.config.adam_eps,
                                               fused=True)
            if self._optimizer_state is not None:
                state, self._optimizer_state = self._optimizer_state, None
                self._optimizer.load_state_dict(state)
        return self._optimizer

    def defer_optimizer_state(self, state: Mapping[str, Any]) -> None:
        """Keeps an Adam state_dict (a checkpoint's) to load when the optimizer is first used; ValueError if it
        is not shaped like one."""
        if not isinstance(state, Mapping) or not {"state", "param_groups"} <= set(state):
            raise ValueError("optimizer state must be an Adam state_dict with 'state' and 'param_groups'")
        if self._optimizer is not None:
            self._optimizer.load_state_dict(dict(state))
        else:
            self._optimizer_state = dict(state)

    # -- counters ---------------------------------------------------------------------------------------------
    @property
    def steps(self) -> int:
        """Environment steps observed so far (drives epsilon and learning_starts)."""
        return self._steps

    @property
    def updates(self) -> int:
        """Gradient updates performed so far (drives the hard target copy)."""
        return self._updates

    @property
    def epsilon(self) -> float:
        """Current exploration probability."""
        return epsilon_at(self.config, self._steps)

    # -- acting -----------------------------------------------------------------------------------------------
    def _obs_array(self, obs: ArrayLike, name: str = "obs") -> np.ndarray:
        o = np.asarray(obs, dtype=np.float32)
        if o.ndim == 1:
            o = o[None]
        if o.ndim != 2 or o.shape[1] != self.obs_dim:
            raise ValueError(f"{name} must have shape (M, {self.obs_dim}), got {np.shape(obs)}")
        return o

    def q_values(self, obs: ArrayLike) -> np.ndarray:
        """Q-values (M, n_actions) of the online network for observations (M, obs_dim)."""
        o = self._obs_array(obs)
        with torch.inference_mode():
            return self.q_net(torch.from_numpy(o)).numpy()

    def act(self, obs: ArrayLike, greedy: bool = False) -> np.ndarray:
        """Actions (M,) int64 for observations (M, obs_dim): argmax Q, or epsilon-greedy per eVTOL."""
        q = self.q_values(obs)
        actions = q.argmax(axis=-1).astype(np.int64)
        if not greedy:
            m = actions.shape[0]
            explore = self.rng.random(m) < self.epsilon
            random_actions = self.rng.integers(0, self.n_actions, size=m)
            actions = np.where(explore, random_actions, actions).astype(np.int64)
        return actions

    # -- learning ---------------------------------------------------------------------------------------------
    def observe(
        self,
        obs: ArrayLike,
        actions: ArrayLike,
        rewards: ArrayLike,
        next_obs: ArrayLike,
        terminated: bool | ArrayLike,
        truncated: bool | ArrayLike = False,
    ) -> None:
        """Stores the M per-eVTOL transitions of one environment step and advances `steps`.

        `terminated` (scalar or (M,)) marks s' terminal: no bootstrap. `truncated` is accepted so that callers pass
        the environment's flags through unchanged; it does not stop the bootstrap (time limits are not terminal).
        """
        o = self._obs_array(obs)
        o2 = self._obs_array(next_obs, "next_obs")
        m = o.shape[0]
        if o2.shape != o.shape:
            raise ValueError(f"next_obs must have shape {o.shape}, got {o2.shape}")
        a = np.asarray(actions)
        if a.shape != (m,) or not np.issubdtype(a.dtype, np.integer):
            raise ValueError(f"actions must be an integer array of shape ({m},), got {a.dtype} {a.shape}")
        if a.min() < 0 or a.max() >= self.n_actions:
            raise ValueError(f"actions must lie in [0, {self.n_actions}), got range [{a.min()}, {a.max()}]")
        r = np.asarray(rewards, dtype=np.float64)
        if r.shape not in ((m,), ()):
            raise ValueError(f"rewards must have shape ({m},) (one per eVTOL), got {r.shape}")
        if not np.all(np.isfinite(r)):
            raise ValueError(f"rewards must be finite, got {r.tolist()}")
        for name, flag in (("terminated", terminated), ("truncated", truncated)):
            if np.shape(flag) not in ((), (m,)):
                raise ValueError(f"{name} must be a bool or an array of shape ({m},), got shape {np.shape(flag)}")
        term = np.broadcast_to(np.asarray(terminated, dtype=bool), (m,))
        self.replay.add(o, a, r, o2, term)
        self._steps += 1

    def td_targets(self, batch: Batch) -> torch.Tensor:
        """y (B,) float32: r if terminated, else r + gamma * Q_target(s', a') (a' = argmax of the target network,
        or of the online network under Double DQN); rewards multiplied by reward_scale."""
        cfg = self.config
        next_obs = torch.as_tensor(batch.next_obs, dtype=torch.float32)
        rewards = torch.as_tensor(batch.rewards, dtype=torch.float32) * cfg.reward_scale
        not_done = 1.0 - torch.as_tensor(batch.terminated, dtype=torch.float32)
        with torch.no_grad():
            q_next = self.target_net(next_obs)
            if cfg.double_dqn:
                best = self.q_net(next_obs).argmax(dim=-1, keepdim=True)
                v_next = q_next.gather(-1, best).squeeze(-1)
            else:
                v_next = q_next.max(dim=-1).values
            return rewards + cfg.gamma * not_done * v_next

    def _loss(self, batch: Batch) -> torch.Tensor:
        y = self.td_targets(batch)
        obs = torch.as_tensor(batch.obs, dtype=torch.float32)
        actions = torch.as_tensor(batch.actions, dtype=torch.int64)
        q = self.q_net(obs).gather(-1, actions[:, None]).squeeze(-1)
        if self.config.loss == "huber":
            return F.huber_loss(q, y, delta=self.config.huber_delta)
        return F.mse_loss(q, y)

    def loss_on(self, batch: Batch) -> float:
        """The loss on `batch` without changing anything."""
        with torch.no_grad():
            return float(self._loss(batch))

    def train_on_batch(self, batch: Batch) -> float:
        """One Adam step on `batch` (then the target update); returns the loss before the step."""
        loss = self._loss(batch)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if self.config.grad_clip_norm is not None:
            torch.nn.utils.clip_grad_norm_(self.q_net.parameters(), self.config.grad_clip_norm)
        self.optimizer.step()
        self._updates += 1
        self._update_target()
        return float(loss.detach())

    def update(self) -> float | None:
        """One gradient step on a replay minibatch; None before `learning_starts` steps or a full first batch."""
        if self._steps < self.config.learning_starts or len(self.replay) < self.config.batch_size:
            return None
        return self.train_on_batch(self.replay.sample(self.config.batch_size))

    def sync_target(self) -> None:
        """Copies the online network into the target network."""
        self.target_net.load_state_dict(self.q_net.state_dict())

    def _update_target(self) -> None:
        cfg = self.config
        if cfg.target_update == "polyak":
            with torch.no_grad():
                for p_t, p in zip(self.target_net.parameters(), self.q_net.parameters(), strict=True):
                    p_t.lerp_(p, cfg.tau)
        elif self._updates % cfg.target_update_interval == 0:
            self.sync_target()
