"""The gain-retuning contract (Alg. 4): gain envelope, action code, observation layout, checkpoint policy (GainPolicy).

Every eVTOL's composite-field gains (k_tar, k_sep, k_com) are retuned once per slot. A discrete action is, per eVTOL,
one of the 27 joint adjustments of the three gains by {−GAIN_STEP, 0, +GAIN_STEP} (errata 13), encoded as
a = 9 i_tar + 3 i_sep + i_com with i in {0: −step, 1: 0, 2: +step}, so a = 13 is "no change". Continuous adjustments
(the dm_control ``_fields`` tasks) are fractions of GAIN_STEP in [−1, 1]. Gains stay in [GAIN_MIN, GAIN_MAX].

The gains stay inside the envelope in which the shipped scenarios were shown safe with any gain schedule (the
point-mass sweep over [0.5, 2]^3 in tests/scenario/test_scenario.py): a learned policy retunes, it cannot unlock unsafe
fields (an earlier range of [0.1, 3] let a policy starve the separation field under gusts).

The gymnasium env, the scenario runner, the digital twin and the checkpoints all use this module: nothing else
turns actions into gains or a checkpoint into a policy.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from aam_mujoco.guidance import fields, geometry

if TYPE_CHECKING:
    from aam_mujoco.flight.step import Flight
    from aam_mujoco.guidance.corridor import Corridor
    from aam_mujoco.guidance.fields import FieldParams
    from aam_mujoco.learn import DQNAgent
    from aam_mujoco.scenario import Scenario

__all__ = ["GAIN_STEP", "GAIN_MIN", "GAIN_MAX", "N_GAINS", "N_ACTIONS", "NO_CHANGE_ACTION", "ACTION_DELTAS",
           "NEAREST_OBSTACLES", "NO_OBSTACLE_CLEARANCE", "OBS_FIELDS", "ENV_ID", "action_choices",
           "decode_actions", "encode_actions", "validate_actions", "apply_actions", "apply_adjustments",
           "observation_size", "layout", "observe", "observe_batch", "check_neighbours", "NEIGHBOUR_FIELDS",
           "MAX_NEIGHBOURS", "GainPolicy", "RetunePolicy"]

GAIN_STEP = 0.06
GAIN_MIN = 0.5
GAIN_MAX = 2.0
N_GAINS = 3
N_CHOICES = 3
N_ACTIONS = N_CHOICES**N_GAINS  # 27
NO_CHANGE_ACTION = 13
NEAREST_OBSTACLES = 2
NO_OBSTACLE_CLEARANCE = 5.0  # in corridor radii: what "no obstacle" reads as in an observation
ENV_ID = "aam_mujoco/CorridorFields-v0"
_PLACE = np.array([9, 3, 1], dtype=np.int64)

OBS_FIELDS = ("target_offset[3]", "neighbour_offsets_from_target[3*(M-1)]", "centreline_offset[3]",
              "velocity[3]", f"nearest_obstacles[{NEAREST_OBSTACLES}x(offset[3],clearance)]", "gains[3]",
              "progress", "slot_fraction")
"""The fields of one eVTOL's observation row, in order."""


# ---------------------------------------------------------------------------------------------------- action code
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


ACTION_DELTAS = decode_actions(np.arange(N_ACTIONS))
"""(27, 3) gain adjustments, row a for action code a."""


def validate_actions(actions: ArrayLike, count: int) -> np.ndarray:
    """The actions of `count` eVTOLs as an int64 array (count,); ValueError naming the allowed values otherwise."""
    a = np.asarray(actions)
    if a.size != count:
        raise ValueError(f"actions must hold one code per eVTOL ({count}), got shape {a.shape}")
    if a.size and not np.issubdtype(a.dtype, np.integer):
        if not (np.all(np.isfinite(a)) and np.all(np.equal(np.mod(a, 1), 0))):
            raise ValueError(f"actions must be integers in 0..{N_ACTIONS - 1}, got {a.reshape(-1).tolist()}")
    a = a.astype(np.int64).reshape(count)
    if ((a < 0) | (a >= N_ACTIONS)).any():
        raise ValueError(f"actions must be in 0..{N_ACTIONS - 1}, got {a.tolist()}")
    return a


def apply_actions(gains: ArrayLike, actions: ArrayLike) -> np.ndarray:
    """New gains (M,3): clip(gains + ACTION_DELTAS[actions], GAIN_MIN, GAIN_MAX); the actions are validated."""
    g = np.asarray(gains, dtype=float)
    a = validate_actions(actions, g.shape[0])
    return np.clip(g + ACTION_DELTAS[a], GAIN_MIN, GAIN_MAX)


def apply_adjustments(gains: ArrayLike, adjustments: ArrayLike) -> np.ndarray:
    """New gains (M,3) from continuous adjustments (M,3) in units of GAIN_STEP, each clipped to [-1, 1]."""
    g = np.asarray(gains, dtype=float)
    a = np.asarray(adjustments, dtype=float).reshape(g.shape)
    return np.clip(g + GAIN_STEP * np.clip(a, -1.0, 1.0), GAIN_MIN, GAIN_MAX)


# ---------------------------------------------------------------------------------------------------- observation
NEIGHBOUR_FIELDS = ("target_offset[3]", "nearest_others_from_target[3K]", "others_mask[K]", "centreline_offset[3]",
                    "velocity[3]", "nearest_obstacles[Kx(offset[3],clearance)]", "obstacles_mask[K]", "gains[3]",
                    "progress", "slot_fraction")
"""The fields of one row with ``neighbours=K``: the K nearest others and obstacles, zero-padded, with their masks."""
MAX_NEIGHBOURS = 16


def observation_size(count: int, neighbours: int | None = None) -> int:
    """Length of one eVTOL's observation row for a platoon of `count` (with `neighbours` K: 14 + 9 K, any count)."""
    if neighbours is not None:
        return 3 + 4 * neighbours + 3 + 3 + 5 * neighbours + 3 + 2
    return 3 + 3 * (count - 1) + 3 + 3 + 4 * NEAREST_OBSTACLES + 3 + 2


def check_neighbours(neighbours: Any) -> int | None:
    """`neighbours` (None or an int in 1..MAX_NEIGHBOURS); ValueError naming the allowed values otherwise."""
    if neighbours is not None and (isinstance(neighbours, bool) or not isinstance(neighbours, int)
                                   or not 1 <= neighbours <= MAX_NEIGHBOURS):
        raise ValueError(f"neighbours: must be None or an integer in 1..{MAX_NEIGHBOURS}, got {neighbours!r}")
    return neighbours


def layout(count: int, *, flatten_obs: bool = False, neighbours: int | None = None) -> dict[str, Any]:
    """The observation and action layout for a platoon of `count` eVTOLs (stored in checkpoints, compared on load);
    the options add their keys only when set, so the default layout is the shipped policies'."""
    out = {"env": ENV_ID, "M": count, "obs_dim": observation_size(count, neighbours),
           "obs_fields": list(OBS_FIELDS if neighbours is None else NEIGHBOUR_FIELDS),
           "n_actions": N_ACTIONS, "gain_step": GAIN_STEP, "gain_range": [GAIN_MIN, GAIN_MAX],
           "nearest_obstacles": NEAREST_OBSTACLES if neighbours is None else neighbours}
    if flatten_obs:
        out["flatten_obs"] = True
    if neighbours is not None:
        out["neighbours"] = neighbours
    return out


def observe(flight: Flight, gains: np.ndarray, slot: int, neighbours: int | None = None) -> np.ndarray:
    """The normalised observation (M, obs_dim) of a flight's current state (see OBS_FIELDS), float32.

    Per eVTOL: its target (look-ahead point on its lane) relative to it, the other eVTOLs relative to that target
    (the paper's state), its centreline offset / radius, velocity / V_max, the two nearest present obstacles
    (offset / radius and surface clearance / radius; "none" reads as clearance 5), gains − 1, progress s / length
    and the slot fraction; with `neighbours` K the rows of NEIGHBOUR_FIELDS."""
    f, world = flight, flight.world
    return observe_batch(f.positions, f.velocities, gains, np.array([slot / f.scenario.time.slots]), f.corridor,
                         f.field_params, f.lanes, world.obstacle_positions, world.obstacle_radii,
                         world.obstacle_active, f.count, neighbours)


def observe_batch(q: np.ndarray, v: np.ndarray, gains: np.ndarray, slot_fractions: np.ndarray, corridor: Corridor,
                  params: FieldParams, lanes: np.ndarray, centres: np.ndarray, radii: np.ndarray,
                  active: np.ndarray, members: int, neighbours: int | None = None) -> np.ndarray:
    """`observe` for N platoons of `members` eVTOLs flown side by side (the batched world): q, v, gains (N·M, 3),
    lanes (N·M, 2), each platoon's slot fraction (N,), obstacles shared; (N·M, obs_dim) float32, rows by platoon.
    `neighbours` K: the rows of NEIGHBOUR_FIELDS (the K nearest others and obstacles, zero-padded, masked)."""
    m = members
    n = q.shape[0] // m
    cp = corridor.closest(q)
    scale = params.lookahead_m
    targets = fields.target_points(q, corridor, params, lanes=lanes, closest=cp)
    k_obs = NEAREST_OBSTACLES if neighbours is None else neighbours
    nearest = geometry.nearest_obstacles(q, centres, radii, active, k_obs, corridor.radius, NO_OBSTACLE_CLEARANCE)
    qq, tt = q.reshape(n, m, 3), targets.reshape(n, m, 1, 3)
    if neighbours is None:
        others = [((qq[:, geometry.other_indices(m)] - tt) / scale).reshape(n * m, 3 * (m - 1))]
        obstacles = [nearest.reshape(n * m, 4 * k_obs)]
    else:
        others = _nearest_others(qq, tt, scale, neighbours)
        present = min(int(np.count_nonzero(active)), k_obs)
        mask = np.zeros((n * m, k_obs))
        mask[:, :present] = 1.0
        obstacles = [nearest.reshape(n * m, 4 * k_obs), mask]
    parts = [(targets - q) / scale,
             *others,
             cp.offset / corridor.radius,
             v / params.v_max,
             *obstacles,
             np.asarray(gains, dtype=float) - 1.0,
             (cp.s / corridor.length)[:, None],
             np.repeat(np.asarray(slot_fractions, dtype=float), m)[:, None]]
    obs = np.concatenate(parts, axis=1)
    return np.clip(obs, -10.0, 10.0).astype(np.float32)


def _nearest_others(qq: np.ndarray, tt: np.ndarray, scale: float, k: int) -> list[np.ndarray]:
    """The K nearest others of each eVTOL relative to its target (N·M, 3K), zero-padded, and their mask (N·M, K)."""
    n, m = qq.shape[:2]
    offsets = np.zeros((n, m, k, 3))
    mask = np.zeros((n, m, k))
    if m > 1:
        _, d = geometry.pair_offsets(qq)
        order = np.argsort(d, axis=-1, kind="stable")[..., : min(k, m - 1)]       # the nearest first, not oneself
        j = order.shape[-1]
        picked = np.take_along_axis(qq[:, None, :, :], order[..., None], axis=2)
        offsets[:, :, :j] = (picked - tt) / scale
        mask[:, :, :j] = 1.0
    return [offsets.reshape(n * m, 3 * k), mask.reshape(n * m, k)]


# ---------------------------------------------------------------------------------------------------- policy
ObsPolicy = Callable[[np.ndarray], np.ndarray]
"""A policy on observations: obs (M, obs_dim) -> actions (M,) in 0..26."""


class GainPolicy:
    """A trained agent's greedy policy: `policy(obs (M, obs_dim)) -> actions (M,)` in 0..26 (turned into gains by
    `apply_actions`)."""

    def __init__(self, agent: DQNAgent) -> None:
        self.agent = agent

    @classmethod
    def from_checkpoint(cls, path: str | Path, expected_layout: Mapping[str, Any] | None = None) -> GainPolicy:
        """The greedy policy of a saved agent (refused if its layout differs from `expected_layout`)."""
        from aam_mujoco.learn import load_checkpoint  # torch: loaded only when a checkpoint is flown

        return cls(load_checkpoint(path, expected_layout).agent)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self.agent.act(obs, greedy=True)


class RetunePolicy:
    """The gains of each slot from a policy on observations (a runner policy: (flight, gains, slot) -> gains).

    ``policy``: None (the gains are kept: the fixed initial gains, "CPF without DQN"), a DQN checkpoint path
    (loaded with ``GainPolicy.from_checkpoint``; refused with the differing fields unless its layout is this
    scenario's), or any callable ``obs (M, obs_dim) -> actions (M,)`` (a ``GainPolicy``, a rule)."""

    def __init__(self, policy: None | str | Path | ObsPolicy, scenario: Scenario) -> None:
        self.count = scenario.platoon.count
        self.policy: ObsPolicy | None
        if policy is None:
            self.policy = None
            self.description = "fixed initial gains (CPF without DQN)"
        elif isinstance(policy, (str, Path)):
            path = Path(policy)
            if not path.is_file():
                raise FileNotFoundError(f"policy checkpoint {path} does not exist")
            self.policy = GainPolicy.from_checkpoint(path, expected_layout=layout(self.count))
            self.description = f"DQN checkpoint {path}"
        elif callable(policy):
            self.policy = policy
            self.description = f"policy {type(policy).__name__}"
        else:
            raise ValueError(f"policy: must be None, a checkpoint path, a GainPolicy or a callable obs -> actions, "
                             f"got {type(policy).__name__}")

    def actions(self, obs: np.ndarray) -> np.ndarray:
        """The policy's actions (M,) for observations (M, obs_dim), validated."""
        if self.policy is None:
            return np.full(self.count, NO_CHANGE_ACTION, dtype=np.int64)
        return validate_actions(self.policy(obs), self.count)

    def __call__(self, flight: Flight, gains: np.ndarray, slot: int) -> np.ndarray:
        """The gains (M,3) for `slot`, from the flight's state at its start and the current `gains`."""
        if self.policy is None:
            return gains
        return apply_actions(gains, self.actions(observe(flight, gains, slot)))
