"""Q-network shared by the eVTOLs (paper Sec. "DQN Framework"); the 27-way action code is
`aam_mujoco.flight.retune`'s."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn

_ACTIVATIONS = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU, "silu": nn.SiLU}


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
        n_actions: int,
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
