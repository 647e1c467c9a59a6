"""The dqn_convergence figure: each policy's mean deviation per episode and its trailing moving average, as the
mean over its training seeds with a ± 1 std band when per-seed logs exist, and its training time.

Logs: ``<folder>/logs/<name>.seed<k>.csv`` (or ``<folder>/<name>.seed<k>.csv``), one per training seed; without
them the single ``<folder>/<name>.csv`` (or ``<folder>/<name>/train_log.csv``) as one seed. The training time of a
seed is the sum of its episodes' ``wall_s`` (the training loop writes each episode's wall-clock seconds there).
``plot_convergence`` is the plot of one training log that `aam train` writes beside it."""

from __future__ import annotations

import csv
import re
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from aam_mujoco.figures.common import PAPER, SERIES_COLOURS, SERIES_MARKERS, Drawn, FiguresError
from aam_mujoco.figures.context import Context
from aam_mujoco.figures.plotting import markevery, new_figure, png_bytes
from aam_mujoco.figures.registry import figure
from aam_mujoco.util.io import write_bytes_atomic
from aam_mujoco.util.paths import assets_dir

__all__ = ["dqn_convergence", "moving_average", "plot_convergence", "read_log", "seed_logs", "training_logs"]

_SEED = re.compile(r"^(?P<name>.+)\.seed(?P<seed>\d+)$")


def training_logs(folder: Path) -> dict[str, Path]:
    """name -> single log file: folder/*.csv (name: the stem; per-seed files excluded) and folder/*/train_log.csv
    (name: the subfolder)."""
    logs: dict[str, Path] = {}
    if folder.is_dir():
        for path in sorted(folder.glob("*.csv")):
            if not _SEED.match(path.stem):
                logs[path.stem] = path
        for path in sorted(folder.glob("*/train_log.csv")):
            logs.setdefault(path.parent.name, path)
    return logs


def seed_logs(folder: Path) -> dict[str, dict[int, Path]]:
    """name -> {seed: log file} of the per-seed logs folder/logs/<name>.seed<k>.csv and folder/<name>.seed<k>.csv."""
    found: dict[str, dict[int, Path]] = {}
    for sub in (folder / "logs", folder):
        if not sub.is_dir():
            continue
        for path in sorted(sub.glob("*.seed*.csv")):
            match = _SEED.match(path.stem)
            if match:
                found.setdefault(match["name"], {}).setdefault(int(match["seed"]), path)
    return {name: dict(sorted(seeds.items())) for name, seeds in sorted(found.items())}


def all_logs(folder: Path) -> dict[str, dict[int | None, Path]]:
    """name -> {seed: file}: the per-seed logs where a policy has them, else its single log (seed None)."""
    out: dict[str, dict[int | None, Path]] = {name: {None: path} for name, path in training_logs(folder).items()}
    out.update(seed_logs(folder))
    return dict(sorted(out.items()))


def read_log(path: Path) -> tuple[np.ndarray, np.ndarray, float | None]:
    """(episode, mean_deviation_m) columns of a training log and its training time (sum of wall_s, s; None without
    that column)."""
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        missing = [c for c in ("episode", "mean_deviation_m") if c not in (reader.fieldnames or [])]
        if missing:
            raise FiguresError(f"training log {path}: no column {', '.join(missing)} (columns: "
                               f"{', '.join(reader.fieldnames or [])})")
        has_wall = "wall_s" in (reader.fieldnames or [])
        episodes, devs, wall = [], [], 0.0
        for line, row in enumerate(reader, start=2):
            try:
                episodes.append(int(row["episode"]))
                devs.append(float(row["mean_deviation_m"]))
                wall += float(row["wall_s"]) if has_wall and row["wall_s"] not in ("", None) else 0.0
            except (TypeError, ValueError):
                raise FiguresError(f"training log {path}, line {line}: episode, mean_deviation_m and wall_s must be "
                                   f"numbers, got {row.get('episode')!r}, {row.get('mean_deviation_m')!r}, "
                                   f"{row.get('wall_s')!r}") from None
    if not episodes:
        raise FiguresError(f"training log {path}: no episode rows")
    return np.asarray(episodes), np.asarray(devs, dtype=float), wall if has_wall else None


def moving_average(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean (N,) over the last `window` values (over all values so far for the first window − 1); NaN
    values are left out of the mean (NaN where the window holds none)."""
    x = np.asarray(values, dtype=np.float64)
    finite = np.isfinite(x)
    csum = np.concatenate([[0.0], np.cumsum(np.where(finite, x, 0.0))])
    ccnt = np.concatenate([[0], np.cumsum(finite)])
    hi = np.arange(1, x.size + 1)
    lo = np.maximum(hi - max(int(window), 1), 0)
    cnt = ccnt[hi] - ccnt[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(cnt > 0, (csum[hi] - csum[lo]) / np.maximum(cnt, 1), np.nan)


def plot_convergence(log_path: str | Path, out_path: str | Path, window: int = 10) -> Path | None:
    """One training log's mean distance deviation and return against episode, each with its `window`-episode moving
    average, as a PNG at `out_path` (what `aam train` writes). None, with a RuntimeWarning, without matplotlib."""
    try:
        fig, axes = new_figure(2, 1, (7.0, 5.0), sharex=True)
    except FiguresError:
        warnings.warn(f"matplotlib is not installed: {Path(out_path).name} skipped", RuntimeWarning, stacklevel=2)
        return None
    with Path(log_path).open(newline="") as fh:
        rows = list(csv.DictReader(fh))

    def column(name: str) -> np.ndarray:
        return np.array([float(r[name]) if r.get(name) else np.nan for r in rows], dtype=np.float64)

    ep = column("episode")
    ax_dev, ax_ret = axes[:, 0]
    for ax, name, label in ((ax_dev, "mean_deviation_m", "mean distance deviation (m)"),
                            (ax_ret, "return", "episode return")):
        y = column(name)
        ax.plot(ep, y, color="0.7", lw=0.8, label="per episode")
        ax.plot(ep, moving_average(y, window), color="C0", lw=1.8, label=f"moving average ({window})")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    ax_dev.legend(loc="upper right")
    ax_dev.set_title("DQN training convergence")
    ax_ret.set_xlabel("episode")
    return write_bytes_atomic(out_path, png_bytes(fig))


def _policy(name: str, files: dict[int | None, Path], window: int) -> dict[str, Any]:
    """A policy's seeds: episodes common to all, per-seed deviation and moving average, their mean and std."""
    logs = {seed: read_log(path) for seed, path in files.items()}
    n = min(len(ep) for ep, _, _ in logs.values())
    episodes = next(iter(logs.values()))[0][:n]
    for seed, (ep, _, _) in logs.items():
        if not np.array_equal(ep[:n], episodes):
            raise FiguresError(f"training log {files[seed]}: its episodes differ from those of {name}'s other seeds")
    dev = np.stack([d[:n] for _, d, _ in logs.values()])
    ma = np.stack([moving_average(d, window) for d in dev])
    std = ma.std(axis=0, ddof=1) if len(logs) > 1 else np.full(n, np.nan)
    times = [w for _, _, w in logs.values()]
    return {"seeds": list(logs), "files": [str(p) for p in files.values()], "episodes": episodes, "dev": dev,
            "ma": ma, "mean": ma.mean(axis=0), "std": std, "times": times}


def _draw(policies: dict[str, dict[str, Any]], window: int) -> Any:
    """(a) moving average, mean over seeds with a ± 1 std band; (b) training time per policy (mean, seeds)."""
    fig, axes = new_figure(1, 2, (12.0, 4.5), width_ratios=(3, 1))
    ax, bx = axes[0]
    for i, (name, p) in enumerate(policies.items()):
        colour, marker = SERIES_COLOURS[i % len(SERIES_COLOURS)], SERIES_MARKERS[i % len(SERIES_MARKERS)]
        ep, k = p["episodes"], len(p["seeds"])
        if k == 1:
            ax.plot(ep, p["dev"][0], color=colour, lw=0.7, alpha=0.3)
        else:
            ax.fill_between(ep, p["mean"] - p["std"], p["mean"] + p["std"], color=colour, alpha=0.2, lw=0)
        seeds = "1 seed" if k == 1 else f"mean ± std over {k} seeds"
        ax.plot(ep, p["mean"], color=colour, lw=2.0, marker=marker, ms=4, markevery=markevery(len(ep)),
                label=f"{name} ({seeds})")
        times = [t for t in p["times"] if t is not None]
        if times:
            minutes = np.asarray(times) / 60.0
            bx.bar(i, minutes.mean(), color=colour, alpha=0.6)
            bx.plot(np.full(len(minutes), i), minutes, ls="none", marker=marker, color="k", ms=4)
    ax.set_xlabel("training episode")
    ax.set_ylabel(f"mean distance deviation, moving average of {window} (m)")
    ax.set_title("(a) DQN-based CPF flight control: convergence")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    bx.set_xticks(range(len(policies)), list(policies), rotation=30, ha="right", fontsize=8)
    bx.set_ylabel("training time (min; bar: mean, dots: seeds)")
    bx.set_title("(b) training time per policy")
    bx.grid(alpha=0.3, axis="y")
    return fig


@figure("dqn_convergence")
def dqn_convergence(ctx: Context) -> Drawn:
    """Moving average of the mean deviation per episode (mean ± std over seeds) and the training time, per policy."""
    folder = ctx.settings.logs_dir or assets_dir() / "policies"
    logs = all_logs(folder)
    if not logs:
        raise FiguresError(f"no DQN training log in {folder} (<name>.csv, <name>/train_log.csv or "
                           f"logs/<name>.seed<k>.csv with columns episode, mean_deviation_m): train a policy with "
                           f"`aam train` and commit its log there; the convergence figure is not drawn without one")
    w = ctx.settings.moving_average
    policies = {name: _policy(name, files, w) for name, files in logs.items()}
    header = ["log", "seed", "episode", "mean_deviation_m", "moving_average_m", "moving_average_mean_m",
              "moving_average_std_m", "n_seeds"]
    rows: list[list[Any]] = []
    headline: dict[str, Any] = {"logs": {}, "window": w, "paper": PAPER["dqn_convergence"]}
    for name, p in policies.items():
        ep, mean, k = p["episodes"], p["mean"], len(p["seeds"])
        for s, seed in enumerate(p["seeds"]):
            rows += [[name, seed, int(e), float(d), float(m), float(a), float(b), k]
                     for e, d, m, a, b in zip(ep, p["dev"][s], p["ma"][s], mean, p["std"], strict=True)]
        at50 = mean[ep <= 50][-1] if np.any(ep <= 50) and ep.max() >= 50 else None
        times = [t for t in p["times"] if t is not None]
        headline["logs"][name] = {
            "files": p["files"], "seeds": p["seeds"], "episodes": int(len(ep)), "first_m": float(mean[0]),
            "moving_average_at_50_m": None if at50 is None else float(at50),
            "final_moving_average_m": float(mean[-1]), "min_moving_average_m": float(mean.min()),
            "final_moving_average_std_m": None if k == 1 else float(p["std"][-1]),
            "train_time_s": {"mean": float(np.mean(times)), "per_seed": times} if times else None}
    return Drawn(_draw(policies, w), header, rows, headline)
