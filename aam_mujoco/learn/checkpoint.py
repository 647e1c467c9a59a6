"""DQN checkpoints: tensors via torch.save of plain state dicts, metadata as an embedded JSON string.

File format (one file, written atomically: temporary file in the same folder + os.replace):
    torch.save({
        "format": "aam_mujoco.learn.dqn", "format_version": 1,
        "meta_json": str,            # JSON: config, layout, obs_dim, n_actions, seed, steps, updates, epsilon,
                                     #       numpy generator states, versions, replay_size, extra
        "q_net": state_dict, "target_net": state_dict, "optimizer": Adam state_dict,
        "replay": ReplayBuffer.state_dict() or None,   # optional, off by default
    })
A copy of the metadata is written next to it as `<path>.json` for people and tools (informational; the embedded
copy is authoritative). Loading uses only `torch.load(..., weights_only=True)`: no user object is ever unpickled.
"""

from __future__ import annotations

import io
import json
import platform
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from aam_mujoco._version import __version__
from aam_mujoco.learn.agent import DQNAgent, DQNConfig
from aam_mujoco.util.io import write_bytes_atomic, write_text_atomic

FORMAT = "aam_mujoco.learn.dqn"
FORMAT_VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: unreadable, of another format, or of another observation/action layout."""


@dataclass(frozen=True)
class LoadedCheckpoint:
    """What `load_checkpoint` returns: the restored agent, the stored layout and the metadata."""

    agent: DQNAgent
    layout: dict[str, Any] | None
    metadata: dict[str, Any]
    extra: dict[str, Any] = field(default_factory=dict)


def _jsonable(value: Any, name: str) -> Any:
    """A JSON round trip (tuples become lists), raising ValueError naming `name` if it is not JSON-able."""
    try:
        return json.loads(json.dumps(value, allow_nan=False))
    except (TypeError, ValueError) as exc:
        raise ValueError(
            f"{name} must be JSON-serialisable (plain dicts, lists, str, int, finite float): {exc}"
        ) from exc


def layout_differences(stored: Any, expected: Any, prefix: str = "") -> list[str]:
    """Field-by-field differences between two JSON-able layouts, as 'path: checkpoint X, environment Y' lines."""
    where = prefix or "layout"
    if isinstance(stored, Mapping) and isinstance(expected, Mapping):
        out: list[str] = []
        for key in sorted(set(stored) | set(expected), key=str):
            path = f"{prefix}.{key}" if prefix else str(key)
            if key not in expected:
                out.append(f"{path}: in the checkpoint ({stored[key]!r}), absent in the environment")
            elif key not in stored:
                out.append(f"{path}: absent in the checkpoint, environment has {expected[key]!r}")
            else:
                out += layout_differences(stored[key], expected[key], path)
        return out
    if isinstance(stored, list) and isinstance(expected, list):
        if len(stored) != len(expected):
            return [
                f"{where}: checkpoint has {len(stored)} entries {stored!r}, environment {len(expected)} {expected!r}"
            ]
        out = []
        for i, (s, e) in enumerate(zip(stored, expected, strict=True)):
            out += layout_differences(s, e, f"{where}[{i}]")
        return out
    if stored != expected or isinstance(stored, bool) != isinstance(expected, bool):
        return [f"{where}: checkpoint {stored!r}, environment {expected!r}"]
    return []


def _versions() -> dict[str, str]:
    return {
        "python": platform.python_version(),
        "torch": torch.__version__,
        "numpy": np.__version__,
        "aam_mujoco": __version__,
    }


def save_checkpoint(
    path: str | Path,
    agent: DQNAgent,
    layout: Mapping[str, Any] | None = None,
    include_replay: bool = False,
    extra: Mapping[str, Any] | None = None,
) -> Path:
    """Writes `agent` (networks, optimiser, config, counters, generator states; the replay buffer only if
    `include_replay`) plus the environment `layout` and JSON-able `extra` to `path`, atomically."""
    path = Path(path)
    meta = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "created_unix": time.time(),
        "versions": _versions(),
        "obs_dim": agent.obs_dim,
        "n_actions": agent.n_actions,
        "seed": agent.seed,
        "config": agent.config.to_dict(),
        "layout": None if layout is None else _jsonable(dict(layout), "layout"),
        "steps": agent.steps,
        "updates": agent.updates,
        "epsilon": agent.epsilon,
        "rng": {"explore": agent.rng.bit_generator.state, "replay": agent.replay.rng_state()},
        "replay_size": len(agent.replay),
        "replay_included": bool(include_replay),
        "extra": {} if extra is None else _jsonable(dict(extra), "extra"),
    }
    meta_json = json.dumps(meta, indent=1, allow_nan=False)
    payload = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "meta_json": meta_json,
        "q_net": agent.q_net.state_dict(),
        "target_net": agent.target_net.state_dict(),
        "optimizer": agent.optimizer.state_dict(),
        "replay": agent.replay.state_dict() if include_replay else None,
    }
    buf = io.BytesIO()
    torch.save(payload, buf)
    write_bytes_atomic(path, buf.getvalue())
    write_text_atomic(path.with_name(path.name + ".json"), meta_json + "\n")
    return path


def read_metadata(path: str | Path) -> dict[str, Any]:
    """The checkpoint's metadata (weights-only load; no agent is built)."""
    return _read(Path(path))[1]


def _read(path: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # weights-only unpickler refusal, truncated file, not a torch file
        raise CheckpointError(
            f"{path}: not a readable weights-only DQN checkpoint ({type(exc).__name__}: {exc})"
        ) from exc
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not an {FORMAT} checkpoint")
    if payload.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(
            f"{path}: checkpoint format_version {payload.get('format_version')!r}, this code reads {FORMAT_VERSION}"
        )
    try:
        meta = json.loads(payload["meta_json"])
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{path}: metadata missing or not valid JSON ({exc})") from exc
    return payload, meta


def load_checkpoint(path: str | Path, expected_layout: Mapping[str, Any] | None = None) -> LoadedCheckpoint:
    """Restores an agent from `path`. With `expected_layout`, a checkpoint of another observation/action layout
    (or one that stores none) is refused with a CheckpointError listing every differing field."""
    path = Path(path)
    payload, meta = _read(path)
    stored = meta.get("layout")
    if expected_layout is not None:
        expected = _jsonable(dict(expected_layout), "expected_layout")
        if stored is None:
            raise CheckpointError(f"{path}: the checkpoint stores no layout; the environment's is {expected!r}")
        diffs = layout_differences(stored, expected)
        if diffs:
            raise CheckpointError(
                f"{path}: checkpoint is for another observation/action layout; differing fields: "
                + "; ".join(diffs)
            )
    try:
        config = DQNConfig.from_dict(meta["config"])
        agent = DQNAgent(int(meta["obs_dim"]), int(meta["n_actions"]), config, seed=int(meta["seed"]))
        agent.q_net.load_state_dict(payload["q_net"])
        agent.target_net.load_state_dict(payload["target_net"])
        agent.defer_optimizer_state(payload["optimizer"])
        agent.rng.bit_generator.state = meta["rng"]["explore"]
        agent.replay.set_rng_state(meta["rng"]["replay"])
        if payload.get("replay") is not None:
            agent.replay.load_state_dict(payload["replay"])
        agent._steps = int(meta["steps"])
        agent._updates = int(meta["updates"])
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise CheckpointError(
            f"{path}: checkpoint contents do not restore a DQNAgent ({type(exc).__name__}: {exc})"
        ) from exc
    return LoadedCheckpoint(agent=agent, layout=stored, metadata=meta, extra=dict(meta.get("extra") or {}))
