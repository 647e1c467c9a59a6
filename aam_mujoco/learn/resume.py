"""A training run's folder: where its files are (checkpoint, logs), what a folder holds (`trained_run`), and starting
the agent of a run, new or resumed from its checkpoint (refused when the seed, the environment's layout, the
configuration or the run's setting differ; options changed on a resume are applied and recorded)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import torch

from aam_mujoco.learn.agent import DQNAgent, DQNConfig
from aam_mujoco.learn.checkpoint import load_checkpoint, read_metadata, save_checkpoint
from aam_mujoco.learn.logs import EVAL_NAME, LOG_NAME

__all__ = ["CHECKPOINT_NAME", "TRAIN_LOCK", "RunFolder", "apply_changes", "resume_note", "start_agent", "trained_run"]

CHECKPOINT_NAME = "checkpoint.pt"
TRAIN_LOCK = ".train.lock"   # held by the `aam train` running into the folder (util.io.folder_lock)


def trained_run(out_dir: str | Path) -> str | None:
    """What trained run `out_dir` holds ("checkpoint.pt", "N episodes in train_log.csv"), or None."""
    out = Path(out_dir)
    found = []
    if (out / CHECKPOINT_NAME).exists():
        found.append(CHECKPOINT_NAME)
    log = out / LOG_NAME
    if log.is_file():
        with log.open(newline="", errors="replace") as fh:
            rows = sum(1 for line in fh if line.strip()) - 1
        if rows > 0:
            found.append(f"{rows} episode(s) in {LOG_NAME}")
    return ", ".join(found) or None


def resume_note(out_dir: str | Path) -> str | None:
    """What a resume of `out_dir` does when it has no checkpoint (killed before the first one): a one-line note
    that it starts from episode 1 (and drops the episodes a log holds); None when there is a checkpoint."""
    out = Path(out_dir)
    if (out / CHECKPOINT_NAME).is_file():
        return None
    held = trained_run(out)
    dropped = f" ({held} not kept: no checkpoint holds them)" if held else ""
    return f"--resume: no {CHECKPOINT_NAME} in {out} (none was written before the run stopped); starting from " \
           f"episode 1{dropped}"



def _config_differences(a: DQNConfig, b: DQNConfig) -> list[str]:
    return [
        f"{f.name}: checkpoint {getattr(a, f.name)!r}, given {getattr(b, f.name)!r}"
        for f in fields(DQNConfig)
        if getattr(a, f.name) != getattr(b, f.name)
    ]



@dataclass(frozen=True)
class RunFolder:
    """What one `train` call does: its files, the env's layout and the loop settings."""

    out: Path
    seed: int
    episodes: int
    layout: Mapping[str, Any]
    m: int
    eval_every: int
    eval_seeds: Sequence[int]
    checkpoint_every: int
    checkpoint_replay: bool
    max_steps: int | None
    run_info: Mapping[str, Any] | None = None  # what the run trains on (scenario, reward); checked on resume
    history: list[str] = dataclasses.field(default_factory=list)  # options changed on resumes, recorded

    @property
    def checkpoint_path(self) -> Path:
        return self.out / CHECKPOINT_NAME

    @property
    def log_path(self) -> Path:
        return self.out / LOG_NAME

    @property
    def eval_path(self) -> Path:
        return self.out / EVAL_NAME

    def save(self, agent: DQNAgent, episode: int) -> None:
        """Writes the checkpoint after `episode` episodes."""
        save_checkpoint(
            self.checkpoint_path,
            agent,
            layout=self.layout,
            include_replay=self.checkpoint_replay,
            extra={"episodes": episode, "train_seed": self.seed, "M": self.m, "run_info": self.run_info,
                   "config_changes": self.history},
        )


def _check_run_info(stored: Any, given: Mapping[str, Any] | None, path: Path) -> None:
    """ValueError naming what differs between the checkpoint's run (scenario, reward) and this one."""
    if given is None or stored is None:  # nothing to compare (a checkpoint written before run_info was kept)
        return
    diffs = [f"{k}: checkpoint {stored.get(k)!r}, now {given.get(k)!r}" for k in sorted(set(stored) | set(given))
             if stored.get(k) != given.get(k)]
    if diffs:
        raise ValueError(f"{path} was trained on another setting; refusing to resume it: " + "; ".join(diffs))


def apply_changes(agent: DQNAgent, changes: Mapping[str, Any] | None, episode: int) -> list[str]:
    """Applies the DQNConfig options given on a resume that differ from the checkpoint's; returns them as
    "name: old -> new (from episode E)" (they are recorded in the next checkpoint)."""
    out = []
    for name, value in (changes or {}).items():
        old = getattr(agent.config, name)  # AttributeError: not a DQNConfig field (a caller's bug)
        if value != old:
            agent.config = dataclasses.replace(agent.config, **{name: value})
            out.append(f"{name}: {old!r} -> {value!r} (from episode {episode + 1})")
    return out


def start_agent(
    run: RunFolder, config: DQNConfig | None, resume: bool, obs_dim: int, n_actions: int, torch_threads: int | None
) -> tuple[DQNAgent, int]:
    """(agent, episodes already done): resumed from the checkpoint when asked and there is one, else a new agent
    (and the files of an older run removed)."""
    ckpt_path = run.checkpoint_path
    done = 0
    if resume and ckpt_path.is_file():
        meta = read_metadata(ckpt_path)
        stored_seed = int(meta.get("extra", {}).get("train_seed", meta["seed"]))
        if stored_seed != run.seed:
            raise ValueError(f"seed {run.seed} differs from the checkpoint's training seed {stored_seed}")
        loaded = load_checkpoint(ckpt_path, expected_layout=run.layout)
        agent = loaded.agent
        if config is not None and config != agent.config:
            raise ValueError(
                "config differs from the checkpoint's: " + "; ".join(_config_differences(agent.config, config))
            )
        _check_run_info(loaded.extra.get("run_info"), run.run_info, ckpt_path)
        run.history.extend(loaded.extra.get("config_changes") or [])
        done = int(loaded.extra.get("episodes", 0))
        if torch_threads is not None:
            torch.set_num_threads(int(torch_threads))  # process-global: only when asked
    else:
        for stale in (ckpt_path, ckpt_path.with_name(ckpt_path.name + ".json"), run.eval_path):
            stale.unlink(missing_ok=True)  # a new run must not be resumable into an old one
        agent = DQNAgent(obs_dim, n_actions, config, seed=run.seed, torch_threads=torch_threads)
    if agent.obs_dim != obs_dim or agent.n_actions != n_actions:
        raise ValueError(
            f"agent (obs_dim {agent.obs_dim}, n_actions {agent.n_actions}) does not fit the env "
            f"(obs_dim {obs_dim}, n_actions {n_actions})"
        )
    return agent, done
