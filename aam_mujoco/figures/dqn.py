"""The dqn_convergence figure: each committed training log's mean deviation per episode and its trailing moving
average."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np

from ..paths import assets_dir
from .common import PAPER, Drawn, FiguresError
from .context import Context
from .plotting import new_figure
from .registry import figure

__all__ = ["dqn_convergence", "moving_average", "read_log", "training_logs"]


def training_logs(folder: Path) -> dict[str, Path]:
    """name -> log file: folder/*.csv (name: the stem) and folder/*/train_log.csv (name: the subfolder)."""
    logs: dict[str, Path] = {}
    if folder.is_dir():
        for path in sorted(folder.glob("*.csv")):
            logs[path.stem] = path
        for path in sorted(folder.glob("*/train_log.csv")):
            logs.setdefault(path.parent.name, path)
    return logs


def read_log(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(episode, mean_deviation_m) columns of a training log."""
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        missing = [c for c in ("episode", "mean_deviation_m") if c not in (reader.fieldnames or [])]
        if missing:
            raise FiguresError(f"training log {path}: no column {', '.join(missing)} (columns: "
                               f"{', '.join(reader.fieldnames or [])})")
        episodes, devs = [], []
        for line, row in enumerate(reader, start=2):
            try:
                episodes.append(int(row["episode"]))
                devs.append(float(row["mean_deviation_m"]))
            except (TypeError, ValueError):
                raise FiguresError(f"training log {path}, line {line}: episode and mean_deviation_m must be numbers, "
                                   f"got {row.get('episode')!r}, {row.get('mean_deviation_m')!r}") from None
    if not episodes:
        raise FiguresError(f"training log {path}: no episode rows")
    return np.asarray(episodes), np.asarray(devs, dtype=float)


def moving_average(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over the last `window` values (over all values so far for the first window − 1)."""
    x = np.asarray(values, dtype=float)
    c = np.concatenate([[0.0], np.cumsum(x)])
    idx = np.arange(1, len(x) + 1)
    lo = np.maximum(idx - window, 0)
    return (c[idx] - c[lo]) / (idx - lo)


@figure("dqn_convergence")
def dqn_convergence(ctx: Context) -> Drawn:
    """Mean deviation per episode and its moving average, one curve per training log."""
    folder = ctx.settings.logs_dir or assets_dir() / "policies"
    logs = training_logs(folder)
    if not logs:
        raise FiguresError(f"no DQN training log in {folder} (<name>.csv or <name>/train_log.csv with columns "
                           f"episode, mean_deviation_m): train a policy with `aam train` and commit its log there; "
                           f"the convergence figure is not drawn without one")
    w = ctx.settings.moving_average
    header = ["log", "episode", "mean_deviation_m", "moving_average_m"]
    rows: list[list[Any]] = []
    headline: dict[str, Any] = {"logs": {}, "window": w, "paper": PAPER["dqn_convergence"]}
    fig, axes = new_figure(1, 1, (8.0, 4.5))
    ax = axes[0, 0]
    for i, (name, path) in enumerate(logs.items()):
        ep, dev = read_log(path)
        ma = moving_average(dev, w)
        rows += [[name, int(e), float(d), float(m)] for e, d, m in zip(ep, dev, ma, strict=True)]
        ax.plot(ep, dev, color=f"C{i}", lw=0.7, alpha=0.35)
        ax.plot(ep, ma, color=f"C{i}", lw=2.0, label=f"{name} (moving average, {w} episodes)")
        at50 = ma[ep <= 50][-1] if np.any(ep <= 50) and ep.max() >= 50 else None
        headline["logs"][name] = {"file": str(path), "episodes": int(len(ep)), "first_m": float(dev[0]),
                                  "moving_average_at_50_m": None if at50 is None else float(at50),
                                  "final_moving_average_m": float(ma[-1]), "min_moving_average_m": float(ma.min())}
    ax.set_xlabel("training episode")
    ax.set_ylabel("mean distance deviation (m)")
    ax.set_title("DQN-based CPF flight control: convergence")
    ax.grid(alpha=0.3)
    ax.legend()
    return Drawn(fig, header, rows, headline)

