"""Experience replay: a preallocated numpy ring buffer of per-eVTOL transitions (s, a, r, s', terminated)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from numpy.typing import ArrayLike


@dataclass(frozen=True)
class Batch:
    """A minibatch of B transitions (numpy arrays). `terminated` is 1.0 where s' is terminal (no bootstrap)."""

    obs: np.ndarray  # (B, obs_dim) float32
    actions: np.ndarray  # (B,) int64
    rewards: np.ndarray  # (B,) float32
    next_obs: np.ndarray  # (B, obs_dim) float32
    terminated: np.ndarray  # (B,) float32 in {0, 1}

    def __len__(self) -> int:
        return int(self.actions.shape[0])


class ReplayBuffer:
    """Fixed-capacity ring buffer; the oldest transitions are overwritten once it is full.

    Storage is allocated once (float32 observations, int64 actions, float32 rewards and terminal flags).
    `sample` draws indices uniformly *with replacement* from the stored transitions with the buffer's own
    `numpy.random.Generator`, so a given seed and insertion history give the same batches.
    Only termination is stored: a transition cut by a time limit (truncation) is stored as non-terminal and the
    learner bootstraps through it.
    """

    def __init__(self, capacity: int, obs_dim: int, seed: int | np.random.Generator | None = 0) -> None:
        if int(capacity) < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        if int(obs_dim) < 1:
            raise ValueError(f"obs_dim must be >= 1, got {obs_dim}")
        self.capacity = int(capacity)
        self.obs_dim = int(obs_dim)
        self.rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        self._obs = np.zeros((self.capacity, self.obs_dim), dtype=np.float32)
        self._next_obs = np.zeros((self.capacity, self.obs_dim), dtype=np.float32)
        self._actions = np.zeros(self.capacity, dtype=np.int64)
        self._rewards = np.zeros(self.capacity, dtype=np.float32)
        self._terminated = np.zeros(self.capacity, dtype=np.float32)
        self._pos = 0  # next slot to write
        self._size = 0

    def __len__(self) -> int:
        return self._size

    @property
    def full(self) -> bool:
        """True once `capacity` transitions have been stored (writes now overwrite the oldest)."""
        return self._size == self.capacity

    @property
    def position(self) -> int:
        """Index of the slot the next transition is written to."""
        return self._pos

    def add(
        self,
        obs: ArrayLike,
        actions: ArrayLike,
        rewards: ArrayLike,
        next_obs: ArrayLike,
        terminated: ArrayLike,
    ) -> None:
        """Stores N transitions: obs/next_obs (N, obs_dim), actions/rewards (N,), terminated (N,) or a scalar."""
        o = np.asarray(obs, dtype=np.float32)
        o2 = np.asarray(next_obs, dtype=np.float32)
        if o.ndim == 1:
            o, o2 = o[None], o2[None]
        if o.ndim != 2 or o.shape[1] != self.obs_dim:
            raise ValueError(f"obs must have shape (N, {self.obs_dim}), got {np.shape(obs)}")
        if o2.shape != o.shape:
            raise ValueError(f"next_obs must have shape {o.shape}, got {np.shape(next_obs)}")
        n = o.shape[0]
        a = np.broadcast_to(np.asarray(actions, dtype=np.int64), (n,))
        r = np.broadcast_to(np.asarray(rewards, dtype=np.float32), (n,))
        d = np.broadcast_to(np.asarray(terminated, dtype=np.float32), (n,))
        if n > self.capacity:  # only the newest `capacity` rows survive
            keep = slice(n - self.capacity, n)
            o, o2, a, r, d = o[keep], o2[keep], a[keep], r[keep], d[keep]
            n = self.capacity
        idx = (self._pos + np.arange(n)) % self.capacity
        self._obs[idx] = o
        self._next_obs[idx] = o2
        self._actions[idx] = a
        self._rewards[idx] = r
        self._terminated[idx] = d
        self._pos = int((self._pos + n) % self.capacity)
        self._size = min(self._size + n, self.capacity)

    def indices(self, batch_size: int) -> np.ndarray:
        """Draws `batch_size` storage indices uniformly with replacement (advances the buffer's generator)."""
        if self._size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        if int(batch_size) < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        return self.rng.integers(0, self._size, size=int(batch_size))

    def get(self, idx: ArrayLike) -> Batch:
        """The transitions at storage indices `idx` (copies)."""
        i = np.asarray(idx, dtype=np.int64)
        return Batch(self._obs[i], self._actions[i], self._rewards[i], self._next_obs[i], self._terminated[i])

    def sample(self, batch_size: int) -> Batch:
        """A uniformly drawn minibatch of `batch_size` transitions."""
        return self.get(self.indices(batch_size))

    def rng_state(self) -> dict[str, Any]:
        """The sampling generator's state (JSON-able)."""
        return self.rng.bit_generator.state

    def set_rng_state(self, state: dict[str, Any]) -> None:
        """Restores the sampling generator's state (from `rng_state`)."""
        self.rng.bit_generator.state = state

    def state_dict(self) -> dict[str, Any]:
        """Stored rows (physical layout) and the write position, as tensors and ints (weights_only-loadable)."""
        n = self._size
        return {
            "capacity": self.capacity,
            "obs_dim": self.obs_dim,
            "position": self._pos,
            "obs": torch.from_numpy(self._obs[:n].copy()),
            "next_obs": torch.from_numpy(self._next_obs[:n].copy()),
            "actions": torch.from_numpy(self._actions[:n].copy()),
            "rewards": torch.from_numpy(self._rewards[:n].copy()),
            "terminated": torch.from_numpy(self._terminated[:n].copy()),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restores `state_dict()` output. Same capacity: an exact copy (sampling continues identically);
        another capacity: the newest transitions are re-added oldest first."""
        if int(state["obs_dim"]) != self.obs_dim:
            raise ValueError(f"replay obs_dim {state['obs_dim']} does not match this buffer's {self.obs_dim}")
        n = int(state["actions"].shape[0])
        pos = int(state["position"])
        cap = int(state["capacity"])
        if n > cap or not 0 <= pos < max(cap, 1):
            raise ValueError(f"replay state is inconsistent: size {n}, position {pos}, capacity {cap}")
        arrays = [state[k].numpy() for k in ("obs", "actions", "rewards", "next_obs", "terminated")]
        if cap == self.capacity:
            for dst, src in zip(
                (self._obs, self._actions, self._rewards, self._next_obs, self._terminated), arrays, strict=True
            ):
                dst[:n] = src
            self._pos, self._size = pos, n
            return
        order = (pos - n + np.arange(n)) % cap if n == cap else np.arange(n)
        self._pos = 0
        self._size = 0
        if n:
            self.add(*(a[order] for a in arrays))
