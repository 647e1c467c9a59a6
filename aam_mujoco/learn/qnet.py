"""Q-network shared by the eVTOLs and the 27-way gain-adjustment action code (paper Sec. "DQN Framework", errata 13).

Action code: for each eVTOL one joint adjustment of the field gains (k_tar, k_sep, k_com), each by one of
{-GAIN_STEP, 0, +GAIN_STEP}. The index is a = 9*i_tar + 3*i_sep + i_com with i in {0: -0.06, 1: 0, 2: +0.06}, so
a = 13 is "no change" and the 27 codes are all distinct.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
from numpy.typing import ArrayLike
from torch import nn

GAIN_STEP = 0.06
N_GAINS = 3
N_CHOICES = 3
N_ACTIONS = N_CHOICES**N_GAINS  # 27
NO_CHANGE_ACTION = 13
_PLACE = np.array([9, 3, 1], dtype=np.int64)
_ACTIVATIONS = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU, "silu": nn.SiLU}


def action_choices(actions: ArrayLike) -> np.ndarray:
    """Splits action codes (...,) into per-gain choice indices (..., 3) in {0, 1, 2} (order k_tar, k_sep, k_com)."""
    a = np.asarray(actions)
    if a.size and not np.issubdtype(a.dtype, np.integer):
        if not np.all(np.equal(np.mod(a, 1), 0)):
            raise ValueError(f"actions must be integers in [0, {N_ACTIONS}), got dtype {a.dtype}")
    a = a.astype(np.int64)
    if a.size and (a.min() < 0 or a.max() >= N_ACTIONS):
        raise ValueError(f"actions must lie in [0, {N_ACTIONS}), got range [{a.min()}, {a.max()}]")
    return (a[..., None] // _PLACE) % N_CHOICES


def decode_actions(actions: ArrayLike, step: float = GAIN_STEP) -> np.ndarray:
    """Action codes (...,) -> gain deltas (..., 3) in {-step, 0, +step}, columns (k_tar, k_sep, k_com)."""
    return (action_choices(actions) - 1).astype(np.float64) * float(step)


def encode_actions(deltas: ArrayLike, step: float = GAIN_STEP, atol: float = 1e-9) -> np.ndarray:
    """Gain deltas (..., 3), each in {-step, 0, +step} (within atol), -> action codes (...,) int64."""
    d = np.asarray(deltas, dtype=np.float64)
    if d.ndim == 0 or d.shape[-1] != N_GAINS:
        raise ValueError(f"deltas must have a last axis of length {N_GAINS} (k_tar, k_sep, k_com), got {d.shape}")
    units = d / float(step)
    choice = np.rint(units)
    if not np.all(np.abs(units - choice) * float(step) <= atol) or np.any(np.abs(choice) > 1):
        raise ValueError(f"deltas must each be one of -{step}, 0, +{step}; got values {np.unique(d).tolist()}")
    return ((choice.astype(np.int64) + 1) * _PLACE).sum(axis=-1)


def _init_linear(layer: nn.Linear, generator: torch.Generator) -> None:
    """PyTorch's default nn.Linear initialisation, drawn from `generator` instead of the global RNG."""
    nn.init.kaiming_uniform_(layer.weight, a=math.sqrt(5), generator=generator)
    bound = 1.0 / math.sqrt(layer.in_features) if layer.in_features > 0 else 0.0
    nn.init.uniform_(layer.bias, -bound, bound, generator=generator)


def _linear(n_in: int, n_out: int, generator: torch.Generator) -> nn.Linear:
    # skip_init builds on the meta device, so torch's global RNG is not consumed.
    layer = torch.nn.utils.skip_init(nn.Linear, n_in, n_out)
    _init_linear(layer, generator)
    return layer


class QNetwork(nn.Module):
    """MLP Q(s, .) for one eVTOL's observation: (..., obs_dim) -> (..., n_actions); optionally dueling.

    Dueling: Q = V(s) + A(s, a) - mean_a A(s, a) on a shared trunk. Initialisation uses PyTorch's default
    nn.Linear scheme drawn from `generator` (default: a private generator seeded 0), never the global RNG.
    """

    def __init__(
        self,
        obs_dim: int,
        n_actions: int = N_ACTIONS,
        hidden_sizes: Sequence[int] = (128, 128),
        dueling: bool = False,
        activation: str = "relu",
        generator: torch.Generator | None = None,
    ) -> None:
        super().__init__()
        if int(obs_dim) < 1:
            raise ValueError(f"obs_dim must be >= 1, got {obs_dim}")
        if int(n_actions) < 1:
            raise ValueError(f"n_actions must be >= 1, got {n_actions}")
        hidden = tuple(int(h) for h in hidden_sizes)
        if any(h < 1 for h in hidden):
            raise ValueError(f"hidden_sizes must be positive integers, got {tuple(hidden_sizes)}")
        if activation not in _ACTIVATIONS:
            raise ValueError(f"activation must be one of {sorted(_ACTIVATIONS)}, got {activation!r}")
        if generator is None:
            generator = torch.Generator().manual_seed(0)
        self.obs_dim = int(obs_dim)
        self.n_actions = int(n_actions)
        self.hidden_sizes = hidden
        self.dueling = bool(dueling)
        layers: list[nn.Module] = []
        width = self.obs_dim
        for h in hidden:
            layers += [_linear(width, h, generator), _ACTIVATIONS[activation]()]
            width = h
        self.trunk = nn.Sequential(*layers)
        if self.dueling:
            self.value_head = _linear(width, 1, generator)
            self.advantage_head = _linear(width, self.n_actions, generator)
        else:
            self.head = _linear(width, self.n_actions, generator)

    @property
    def output_layer(self) -> nn.Linear:
        """The final linear layer of a non-dueling network (the advantage head of a dueling one)."""
        return self.advantage_head if self.dueling else self.head

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Q-values (..., n_actions) for observations (..., obs_dim)."""
        z = self.trunk(obs)
        if self.dueling:
            adv = self.advantage_head(z)
            return self.value_head(z) + adv - adv.mean(dim=-1, keepdim=True)
        return self.head(z)
