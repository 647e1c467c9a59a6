"""Training loop (Alg. 4), greedy evaluation, the convergence figure and a policy adapter.

Environment contract: a gymnasium env with `observation_space` Box of shape (M, obs_dim) (one normalised row per
eVTOL) and `action_space` MultiDiscrete([n_actions] * M); `step` returns the summed reward and `info["rewards"]`
(M,) per-eVTOL rewards (if absent, every eVTOL gets the summed reward), plus optional `info["mean_deviation_m"]`,
`info["sum_rate_bps_hz"]` and `info["collisions"]` (new collisions in that step) for the log. The layout stored in
checkpoints is `env.unwrapped.metadata_layout()`, else `env.unwrapped.layout`, else {M, obs_dim, n_actions} from
the spaces.

Per-episode log columns (out_dir/train_log.csv): episode (1-based, continues on resume), steps (agent's total
environment steps at the episode's end), return (sum over steps of the summed reward), mean_deviation_m and
sum_rate_bps_hz (means over the episode's steps; empty if the env never reports them), collisions (sum over
steps), epsilon (after the episode), loss (mean loss of the episode's updates; empty if none), wall_s (the
episode's wall-clock seconds). Each line is flushed and fsync'ed when written.

Reproducibility: episode e is reset with seed `episode_seed(seed, e)`, the agent draws from its own generators and
greedy evaluation draws nothing, so a seed gives the same log (apart from wall_s) and evaluating does not change
training. A resume continues the step count, epsilon and the generators from the checkpoint; with
`checkpoint_replay=True` the buffer is restored too and the resumed run repeats the uninterrupted one exactly,
otherwise it restarts from an empty buffer (learning pauses until it refills to a batch and `learning_starts`,
which is counted in total steps and has already passed).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import os
import time
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, TextIO

import numpy as np
import torch

from aam_mujoco.learn.agent import DQNAgent, DQNConfig
from aam_mujoco.learn.checkpoint import load_checkpoint, read_metadata, save_checkpoint
from aam_mujoco.util.io import write_bytes_atomic, write_text_atomic
from aam_mujoco.util.progress import Progress

LOG_FIELDS = ("episode", "steps", "return", "mean_deviation_m", "sum_rate_bps_hz", "collisions", "epsilon", "loss",
              "wall_s")
EVAL_FIELDS = ("episode", "seed", "return", "steps", "mean_deviation_m", "sum_rate_bps_hz", "collisions")
LOG_NAME = "train_log.csv"
EVAL_NAME = "eval_log.csv"
CHECKPOINT_NAME = "checkpoint.pt"
CONVERGENCE_NAME = "convergence.png"
DEFAULT_EVAL_SEEDS = (900_001, 900_002, 900_003)

EnvFactory = Callable[[], Any]


@dataclass(frozen=True)
class TrainSummary:
    """Outcome of `train`: totals over the whole run (resumed history included) and where the files are."""

    episodes: int
    steps: int
    updates: int
    epsilon: float
    returns: tuple[float, ...]  # the episodes run by this call
    out_dir: Path
    log_path: Path
    checkpoint_path: Path
    convergence_path: Path | None  # None when matplotlib is missing
    eval_results: tuple[dict[str, Any], ...]  # the last evaluation, if any
    stopped_early: bool
    wall_s: float
    config_changes: tuple[str, ...] = ()  # options changed on this resume, as "name: old -> new"


def space_dims(env: Any) -> tuple[int, int, int]:
    """(M, obs_dim, n_actions) from the env's spaces; ValueError unless Box (M, obs_dim) and MultiDiscrete([n]*M)."""
    obs_shape = tuple(getattr(env.observation_space, "shape", None) or ())
    if len(obs_shape) != 2:
        raise ValueError(f"observation_space must have shape (M, obs_dim), got {obs_shape}")
    nvec = np.asarray(getattr(env.action_space, "nvec", []))
    m, obs_dim = int(obs_shape[0]), int(obs_shape[1])
    if nvec.shape != (m,) or nvec.size == 0 or np.any(nvec != nvec.flat[0]):
        raise ValueError(f"action_space must be MultiDiscrete([n_actions] * {m}), got {env.action_space}")
    return m, obs_dim, int(nvec.flat[0])


def env_layout(env: Any) -> dict[str, Any]:
    """The environment's observation/action layout (see the module docstring for where it is looked up)."""
    m, obs_dim, n_actions = space_dims(env)
    base = getattr(env, "unwrapped", env)
    fn = getattr(base, "metadata_layout", None)
    layout = fn() if callable(fn) else getattr(base, "layout", None)
    if layout is None:
        return {"M": m, "obs_dim": obs_dim, "n_actions": n_actions}
    if not isinstance(layout, Mapping):
        raise ValueError(f"the environment's layout must be a mapping, got {type(layout).__name__}")
    return dict(layout)


def episode_seed(seed: int, episode: int) -> int:
    """The reset seed of training episode `episode` (1-based) of a run with `seed`."""
    return int(np.random.SeedSequence([int(seed), int(episode)]).generate_state(1)[0])


def _mean(values: list[float]) -> float:
    return float(np.mean(values)) if values else math.nan


def run_episode(
    env: Any,
    agent: DQNAgent,
    seed: int | None,
    learn: bool,
    max_steps: int | None = None,
    updates_per_step: int = 1,
) -> dict[str, Any]:
    """One episode: epsilon-greedy with learning (`learn=True`, one `observe` and `updates_per_step` updates per
    step) or greedy without touching the agent. Returns the episode's statistics."""
    m = space_dims(env)[0]
    obs, _ = env.reset(seed=seed)
    ret, steps, collisions = 0.0, 0, 0
    deviations: list[float] = []
    rates: list[float] = []
    losses: list[float] = []
    terminated = truncated = False
    while not (terminated or truncated):
        actions = agent.act(obs, greedy=not learn)
        next_obs, reward, terminated, truncated, info = env.step(actions)
        terminated, truncated = bool(terminated), bool(truncated)
        steps += 1
        if max_steps is not None and steps >= max_steps:
            truncated = True
        if learn:
            rewards = info.get("rewards")
            rewards = np.full(m, float(reward)) if rewards is None else np.asarray(rewards, dtype=np.float64)
            agent.observe(obs, actions, rewards, next_obs, terminated, truncated)
            for _ in range(updates_per_step):
                loss = agent.update()
                if loss is not None:
                    losses.append(loss)
        ret += float(reward)
        if info.get("mean_deviation_m") is not None:
            deviations.append(float(info["mean_deviation_m"]))
        if info.get("sum_rate_bps_hz") is not None:
            rates.append(float(info["sum_rate_bps_hz"]))
        collisions += int(info.get("collisions", 0) or 0)
        obs = next_obs
    return {
        "seed": seed,
        "return": ret,
        "steps": steps,
        "mean_deviation_m": _mean(deviations),
        "sum_rate_bps_hz": _mean(rates),
        "collisions": collisions,
        "terminated": terminated,
        "truncated": truncated,
        "loss": _mean(losses),
    }


def evaluate(
    env_factory: EnvFactory, agent: DQNAgent, seeds: Iterable[int], max_steps: int | None = None
) -> list[dict[str, Any]]:
    """Greedy episodes on the given (held-out) reset seeds; one dict per seed (seed, return, steps,
    mean_deviation_m, sum_rate_bps_hz, collisions, terminated, truncated). The agent is not changed."""
    env = env_factory()
    try:
        out = []
        for s in seeds:
            r = run_episode(env, agent, int(s), learn=False, max_steps=max_steps)
            r.pop("loss")
            out.append(r)
        return out
    finally:
        env.close()


class GainPolicy:
    """Greedy policy adapter: `policy(obs (M, obs_dim)) -> actions (M,)` (aam_mujoco.flight.retune turns actions into
    gains)."""

    def __init__(self, agent: DQNAgent) -> None:
        self.agent = agent

    @classmethod
    def from_checkpoint(cls, path: str | Path, expected_layout: Mapping[str, Any] | None = None) -> GainPolicy:
        """The greedy policy of a saved agent (refused if its layout differs from `expected_layout`)."""
        return cls(load_checkpoint(path, expected_layout).agent)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self.agent.act(obs, greedy=True)


# -- logging ---------------------------------------------------------------------------------------------------
def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, (bool, np.bool_)):
        return str(int(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    f = float(value)
    return repr(f) if math.isfinite(f) else ""


class _CsvLog:
    """Append-only CSV with a fixed header; each row is flushed and fsync'ed."""

    def __init__(self, path: Path, columns: Sequence[str], keep_episodes: int | None) -> None:
        """keep_episodes None: start a new file; an int: keep existing rows with episode <= it (resume)."""
        self.path = path
        self.columns = tuple(columns)
        header = ",".join(self.columns) + "\n"
        if keep_episodes is None or not path.is_file():
            write_text_atomic(path, header)
        else:
            rows, cut = _read_log(path, self.columns)
            kept = [r for r in rows[1:] if int(r[0]) <= keep_episodes]
            if cut or len(kept) != len(rows) - 1:  # a row cut mid-write, or rows after the checkpoint: drop them
                buf = io.StringIO()
                csv.writer(buf, lineterminator="\n").writerows([rows[0], *kept])
                write_text_atomic(path, buf.getvalue())
        self._fh: TextIO = path.open("a", newline="")

    def write(self, row: Mapping[str, Any]) -> None:
        self._fh.write(",".join(_cell(row.get(c)) for c in self.columns) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        self._fh.close()


def _read_log(path: Path, columns: Sequence[str]) -> tuple[list[list[str]], bool]:
    """The rows of a log to resume (header first) and whether its last line was cut mid-row (then dropped: it is
    the episode being written when the run stopped). ValueError for a damaged header or row elsewhere."""
    with path.open(newline="") as fh:
        text = fh.read()
    cut = bool(text) and not text.endswith("\n")
    if cut:
        text = text[: text.rfind("\n") + 1]
    rows = [r for r in csv.reader(io.StringIO(text)) if r]
    if not rows or tuple(rows[0]) != tuple(columns):
        raise ValueError(f"{path}: header {rows[0] if rows else []} is not {list(columns)}; cannot resume")
    for line, row in enumerate(rows[1:], start=2):
        if len(row) != len(columns) or not row[0].isdigit():
            raise ValueError(f"{path}: line {line} is damaged ({','.join(row)[:60]!r}); cannot resume (repair or "
                             f"delete the line, or start again with --overwrite)")
    return rows, cut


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


class TrainingInterrupted(KeyboardInterrupt):
    """Ctrl-C (SIGINT) during `train`: the agent was saved after `episode` finished episodes at `checkpoint`."""

    def __init__(self, episode: int, checkpoint: Path) -> None:
        super().__init__(f"interrupted after episode {episode}; checkpoint saved to {checkpoint}")
        self.episode, self.checkpoint = episode, checkpoint


# -- convergence figure ----------------------------------------------------------------------------------------
def moving_average(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over the last `window` finite values (NaN where the window holds none)."""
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
    """Mean distance deviation (and return) against episode, with a `window`-episode moving average, as a PNG.
    Returns None (with a warning) when matplotlib is not installed."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        warnings.warn("matplotlib is not installed: convergence.png skipped", RuntimeWarning, stacklevel=2)
        return None
    with Path(log_path).open(newline="") as fh:
        rows = list(csv.DictReader(fh))

    def column(name: str) -> np.ndarray:
        return np.array([float(r[name]) if r.get(name) else np.nan for r in rows], dtype=np.float64)

    ep = column("episode")
    fig = Figure(figsize=(7.0, 5.0), dpi=110)
    FigureCanvasAgg(fig)
    ax_dev, ax_ret = fig.subplots(2, 1, sharex=True)
    for ax, name, label in (
        (ax_dev, "mean_deviation_m", "mean distance deviation (m)"),
        (ax_ret, "return", "episode return"),
    ):
        y = column(name)
        ax.plot(ep, y, color="0.7", lw=0.8, label="per episode")
        ax.plot(ep, moving_average(y, window), color="C0", lw=1.8, label=f"moving average ({window})")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    ax_dev.legend(loc="upper right")
    ax_dev.set_title("DQN training convergence")
    ax_ret.set_xlabel("episode")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return write_bytes_atomic(out_path, buf.getvalue())


# -- training --------------------------------------------------------------------------------------------------
def _config_differences(a: DQNConfig, b: DQNConfig) -> list[str]:
    return [
        f"{f.name}: checkpoint {getattr(a, f.name)!r}, given {getattr(b, f.name)!r}"
        for f in fields(DQNConfig)
        if getattr(a, f.name) != getattr(b, f.name)
    ]


def _check_arguments(episodes: int, eval_every: int, checkpoint_every: int, max_steps: int | None) -> None:
    if int(episodes) < 0:
        raise ValueError(f"episodes must be >= 0, got {episodes}")
    if int(eval_every) < 0:
        raise ValueError(f"eval_every must be >= 0, got {eval_every}")
    if int(checkpoint_every) < 1:
        raise ValueError(f"checkpoint_every must be >= 1, got {checkpoint_every}")
    if max_steps is not None and int(max_steps) < 1:
        raise ValueError(f"max_steps_per_episode must be None or >= 1, got {max_steps}")


@dataclass(frozen=True)
class _Run:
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


def _apply_changes(agent: DQNAgent, changes: Mapping[str, Any] | None, episode: int) -> list[str]:
    """Applies the DQNConfig options given on a resume that differ from the checkpoint's; returns them as
    "name: old -> new (from episode E)" (they are recorded in the next checkpoint)."""
    out = []
    for name, value in (changes or {}).items():
        old = getattr(agent.config, name)  # AttributeError: not a DQNConfig field (a caller's bug)
        if value != old:
            agent.config = dataclasses.replace(agent.config, **{name: value})
            out.append(f"{name}: {old!r} -> {value!r} (from episode {episode + 1})")
    return out


def _start_agent(
    run: _Run, config: DQNConfig | None, resume: bool, obs_dim: int, n_actions: int, torch_threads: int | None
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


def _progress_note(row: Mapping[str, Any]) -> str:
    dev = row.get("mean_deviation_m")
    dev_txt = f" dev {dev:.2f} m" if dev is not None and math.isfinite(dev) else ""
    return f"return {row['return']:.3g}{dev_txt} eps {row['epsilon']:.3f}"


@dataclass
class _Outcome:
    """The loop's result: the last episode, this call's returns, the last evaluation, whether it stopped early."""

    episode: int
    returns: list[float]
    last_eval: list[dict[str, Any]]
    stopped: bool = False


def _episodes(
    run: _Run,
    env: Any,
    env_factory: EnvFactory,
    agent: DQNAgent,
    outcome: _Outcome,
    logs: tuple[_CsvLog, _CsvLog | None],
    bar: Progress,
    on_episode: Callable[[dict[str, Any]], bool | None] | None,
) -> None:
    """Runs the remaining episodes (updating `outcome` as it goes), logging, evaluating and checkpointing."""
    log, eval_log = logs
    while outcome.episode < run.episodes:
        ep = outcome.episode + 1
        t0 = time.perf_counter()
        r = run_episode(
            env,
            agent,
            episode_seed(run.seed, ep),
            learn=True,
            max_steps=run.max_steps,
            updates_per_step=agent.config.updates_per_step,
        )
        row = {
            "episode": ep,
            "steps": agent.steps,
            "return": r["return"],
            "mean_deviation_m": r["mean_deviation_m"],
            "sum_rate_bps_hz": r["sum_rate_bps_hz"],
            "collisions": r["collisions"],
            "epsilon": agent.epsilon,
            "loss": r["loss"],
            "wall_s": time.perf_counter() - t0,
        }
        log.write(row)
        outcome.episode = ep  # finished: an interrupt from here on keeps it
        outcome.returns.append(r["return"])
        if eval_log is not None and ep % run.eval_every == 0:
            outcome.last_eval = evaluate(env_factory, agent, run.eval_seeds, max_steps=run.max_steps)
            for e in outcome.last_eval:
                eval_log.write({"episode": ep, **e})
        bar.update(1, _progress_note(row))
        stop = bool(on_episode(dict(row))) if on_episode is not None else False
        if ep % run.checkpoint_every == 0 or ep == run.episodes or stop:
            run.save(agent, ep)
        if stop:
            outcome.stopped = True
            break


def _episodes_saved_on_interrupt(run: _Run, env: Any, env_factory: EnvFactory, agent: DQNAgent, outcome: _Outcome,
                                 logs: tuple[_CsvLog, _CsvLog | None], bar: Progress,
                                 on_episode: Callable[[dict[str, Any]], bool | None] | None) -> None:
    """`_episodes`; on Ctrl-C, saves the agent after the last finished episode and raises TrainingInterrupted."""
    try:
        _episodes(run, env, env_factory, agent, outcome, logs, bar, on_episode)
    except KeyboardInterrupt:
        run.save(agent, outcome.episode)  # the episodes finished since the last save are kept
        raise TrainingInterrupted(outcome.episode, run.checkpoint_path) from None


def train(
    env_factory: EnvFactory,
    episodes: int,
    out_dir: str | Path,
    config: DQNConfig | None = None,
    seed: int = 0,
    resume: bool = False,
    progress: bool = True,
    eval_every: int = 0,
    on_episode: Callable[[dict[str, Any]], bool | None] | None = None,
    *,
    eval_seeds: Sequence[int] = DEFAULT_EVAL_SEEDS,
    checkpoint_every: int = 10,
    checkpoint_replay: bool = False,
    max_steps_per_episode: int | None = None,
    ma_window: int = 10,
    torch_threads: int | None = None,
    run_info: Mapping[str, Any] | None = None,
    resume_changes: Mapping[str, Any] | None = None,
) -> TrainSummary:
    """Trains a DQNAgent until `episodes` episodes in total (resumed history included) have run.

    Writes out_dir/train_log.csv (one row per episode), out_dir/checkpoint.pt every `checkpoint_every` episodes and
    at the end, out_dir/eval_log.csv (greedy episodes on `eval_seeds` every `eval_every` episodes; 0 = never) and
    out_dir/convergence.png. `resume=True` continues from out_dir/checkpoint.pt if there is one (refused if the
    env's layout, the seed or an explicitly given config differ); otherwise a new run overwrites the files.
    `on_episode(row)` is called after every episode with the log row; a truthy return stops training early.
    `progress`: a progress bar on stderr (see aam_mujoco.util.progress). `run_info` (JSON-able: scenario, reward) is
    stored and a resume with another is refused; `resume_changes` (DQNConfig fields) are applied on a resume and
    recorded. Ctrl-C saves the agent after the last finished episode and raises TrainingInterrupted.
    """
    _check_arguments(episodes, eval_every, checkpoint_every, max_steps_per_episode)
    t_start = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    env = env_factory()
    try:
        m, obs_dim, n_actions = space_dims(env)
        run = _Run(out, int(seed), int(episodes), env_layout(env), m, int(eval_every), eval_seeds,
                   int(checkpoint_every), checkpoint_replay, max_steps_per_episode,
                   None if run_info is None else dict(run_info))
        agent, done = _start_agent(run, config, resume, obs_dim, n_actions, torch_threads)
        changes = _apply_changes(agent, resume_changes, done) if resume and done > 0 else []
        run.history.extend(changes)
        keep = done if resume and done > 0 else None
        log = _CsvLog(run.log_path, LOG_FIELDS, keep)
        eval_log = _CsvLog(run.eval_path, EVAL_FIELDS, keep) if eval_every else None
        bar = Progress(run.episodes, "train", unit="episode", enabled=progress, initial=done)
        outcome = _Outcome(done, [], [])
        try:
            _episodes_saved_on_interrupt(run, env, env_factory, agent, outcome, (log, eval_log), bar, on_episode)
            if not run.checkpoint_path.is_file():  # episodes == 0 on a new run: save the untrained agent
                run.save(agent, outcome.episode)
        finally:
            bar.close()
            log.close()
            if eval_log is not None:
                eval_log.close()
    finally:
        env.close()

    png = plot_convergence(run.log_path, out / CONVERGENCE_NAME, window=ma_window)
    return TrainSummary(
        episodes=outcome.episode,
        steps=agent.steps,
        updates=agent.updates,
        epsilon=agent.epsilon,
        returns=tuple(outcome.returns),
        out_dir=out,
        log_path=run.log_path,
        checkpoint_path=run.checkpoint_path,
        convergence_path=png,
        eval_results=tuple(outcome.last_eval),
        stopped_early=outcome.stopped,
        wall_s=time.perf_counter() - t_start,
        config_changes=tuple(changes),
    )
