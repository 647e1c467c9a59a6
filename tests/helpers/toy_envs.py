"""Small gymnasium environments with the layout of the aam_mujoco DQN environments, for the learn tests.

GainTargetEnv: each of M eVTOLs holds gains (k_tar, k_sep, k_com) on the 0.06 grid and has a hidden target gain
vector on the same grid. Its observation row is [offset / LIMIT (3), (gain - 1) / (2 * LIMIT * step) (3), zeros];
an action adjusts the three gains by {-0.06, 0, +0.06} (the retune action code); the reward is the decrease of the
L1 offset in grid steps. The optimal action is known in closed form: move every gain one step towards its target,
keep those already on target (`optimal_actions`). The episode terminates when every eVTOL is on target and is
truncated after `horizon` steps.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from aam_mujoco.flight.retune import GAIN_STEP, N_ACTIONS, decode_actions

LIMIT = 5  # |offset| <= LIMIT grid steps


def optimal_actions(offsets: np.ndarray) -> np.ndarray:
    """Optimal action codes (...,) for integer offsets (..., 3) = (gain - target) / step."""
    choice = np.where(offsets > 0, 0, np.where(offsets < 0, 2, 1))
    return (choice * np.array([9, 3, 1])).sum(axis=-1).astype(np.int64)


class GainTargetEnv(gym.Env):
    """Keep-the-gains-on-target toy task; spaces Box (M, obs_dim) and MultiDiscrete([27] * M)."""

    metadata = {"render_modes": []}
    FIELDS = ("off_tar", "off_sep", "off_com", "k_tar", "k_sep", "k_com")

    def __init__(self, m: int = 3, obs_dim: int = 6, horizon: int = 12, init_span: int = 4, comm: bool = True):
        if obs_dim < len(self.FIELDS):
            raise ValueError(f"obs_dim must be >= {len(self.FIELDS)}, got {obs_dim}")
        self.m, self.obs_dim, self.horizon, self.init_span, self.comm = m, obs_dim, horizon, init_span, comm
        self.observation_space = spaces.Box(-1.0, 1.0, shape=(m, obs_dim), dtype=np.float32)
        self.action_space = spaces.MultiDiscrete([N_ACTIONS] * m)
        self.offsets = np.zeros((m, 3), dtype=np.int64)
        self.targets = np.zeros((m, 3), dtype=np.int64)
        self.t = 0

    def metadata_layout(self) -> dict:
        fields = list(self.FIELDS) + [f"pad{i}" for i in range(self.obs_dim - len(self.FIELDS))]
        return {
            "name": "toy_gain_target",
            "M": self.m,
            "obs_dim": self.obs_dim,
            "obs_fields": fields,
            "n_actions": N_ACTIONS,
            "action": "a = 9*i_tar + 3*i_sep + i_com, i in {0: -0.06, 1: 0, 2: +0.06}",
            "gain_step": GAIN_STEP,
        }

    def observation(self) -> np.ndarray:
        obs = np.zeros((self.m, self.obs_dim), dtype=np.float32)
        obs[:, :3] = self.offsets / LIMIT
        obs[:, 3:6] = (self.targets + self.offsets) / (2 * LIMIT)
        return obs

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.targets = self.np_random.integers(-2, 3, size=(self.m, 3))
        self.offsets = self.np_random.integers(-self.init_span, self.init_span + 1, size=(self.m, 3))
        self.t = 0
        return self.observation(), {}

    def step(self, action):
        units = np.rint(decode_actions(action) / GAIN_STEP).astype(np.int64)
        before = np.abs(self.offsets).sum(axis=1)
        self.offsets = np.clip(self.offsets + units, -LIMIT, LIMIT)
        after = np.abs(self.offsets).sum(axis=1)
        rewards = (before - after).astype(np.float64)
        self.t += 1
        terminated = bool(np.all(self.offsets == 0))
        truncated = self.t >= self.horizon and not terminated
        info = {
            "rewards": rewards,
            "mean_deviation_m": float(10.0 * after.mean()),
            "collisions": int(np.sum(np.abs(self.offsets[:, 1]) == LIMIT)),
        }
        if self.comm:
            info["sum_rate_bps_hz"] = float(np.log2(1.0 + 10.0 / (1.0 + np.abs(self.offsets[:, 2]))).sum())
        return self.observation(), float(rewards.sum()), terminated, truncated, info
