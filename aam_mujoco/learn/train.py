"""Training loop (Alg. 4) and greedy evaluation, on any gymnasium environment of this contract:

`observation_space` Box (M, obs_dim) (one normalised row per eVTOL), `action_space` MultiDiscrete([n_actions] * M);
`step` returns the summed reward and `info["rewards"]` (M,) per-eVTOL rewards (if absent, every eVTOL gets the
summed reward), plus optional `info["mean_deviation_m"]`, `info["sum_rate_bps_hz"]` and `info["collisions"]` (new
collisions in that step) for the log. The layout stored in checkpoints is `env.unwrapped.metadata_layout()`, else
`env.unwrapped.layout`, else {M, obs_dim, n_actions} from the spaces.

Reproducibility: episode e is reset with seed `episode_seed(seed, e)`, the agent draws from its own generators and
greedy evaluation draws nothing, so a seed gives the same log (apart from wall_s). A resume continues the step
count, epsilon and the generators from the checkpoint; with `checkpoint_replay=True` the buffer is restored too and
the resumed run repeats the uninterrupted one exactly, otherwise learning pauses until the empty buffer refills.
The logs: learn/logs.py; the run folder and the resume: learn/resume.py; the convergence plot: figures/dqn.py."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from aam_mujoco.learn.agent import DQNAgent, DQNConfig
from aam_mujoco.learn.logs import EVAL_FIELDS, LOG_FIELDS, CsvLog
from aam_mujoco.learn.resume import RunFolder, apply_changes, start_agent
from aam_mujoco.util.progress import Progress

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



class TrainingInterrupted(KeyboardInterrupt):
    """Ctrl-C (SIGINT) during `train`: the agent was saved after `episode` finished episodes at `checkpoint`."""

    def __init__(self, episode: int, checkpoint: Path) -> None:
        super().__init__(f"interrupted after episode {episode}; checkpoint saved to {checkpoint}")
        self.episode, self.checkpoint = episode, checkpoint



def _check_arguments(episodes: int, eval_every: int, checkpoint_every: int, max_steps: int | None) -> None:
    if int(episodes) < 0:
        raise ValueError(f"episodes must be >= 0, got {episodes}")
    if int(eval_every) < 0:
        raise ValueError(f"eval_every must be >= 0, got {eval_every}")
    if int(checkpoint_every) < 1:
        raise ValueError(f"checkpoint_every must be >= 1, got {checkpoint_every}")
    if max_steps is not None and int(max_steps) < 1:
        raise ValueError(f"max_steps_per_episode must be None or >= 1, got {max_steps}")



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
    run: RunFolder,
    env: Any,
    env_factory: EnvFactory,
    agent: DQNAgent,
    outcome: _Outcome,
    logs: tuple[CsvLog, CsvLog | None],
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


def _episodes_saved_on_interrupt(run: RunFolder, env: Any, env_factory: EnvFactory, agent: DQNAgent, outcome: _Outcome,
                                 logs: tuple[CsvLog, CsvLog | None], bar: Progress,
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
    torch_threads: int | None = None,
    run_info: Mapping[str, Any] | None = None,
    resume_changes: Mapping[str, Any] | None = None,
) -> TrainSummary:
    """Trains a DQNAgent until `episodes` episodes in total (resumed history included) have run.

    Writes out_dir/train_log.csv (one row per episode), out_dir/checkpoint.pt every `checkpoint_every` episodes and
    at the end and out_dir/eval_log.csv (greedy episodes on `eval_seeds` every `eval_every` episodes; 0 = never).
    `resume=True` continues from out_dir/checkpoint.pt if there is one (refused if the env's layout, the seed or an
    explicitly given config differ); otherwise a new run overwrites the files. The log's convergence plot is
    aam_mujoco.figures.dqn.plot_convergence.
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
        run = RunFolder(out, int(seed), int(episodes), env_layout(env), m, int(eval_every), eval_seeds,
                        int(checkpoint_every), checkpoint_replay, max_steps_per_episode,
                        None if run_info is None else dict(run_info))
        agent, done = start_agent(run, config, resume, obs_dim, n_actions, torch_threads)
        changes = apply_changes(agent, resume_changes, done) if resume and done > 0 else []
        run.history.extend(changes)
        keep = done if resume and done > 0 else None
        log = CsvLog(run.log_path, LOG_FIELDS, keep)
        eval_log = CsvLog(run.eval_path, EVAL_FIELDS, keep) if eval_every else None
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

    return TrainSummary(
        episodes=outcome.episode,
        steps=agent.steps,
        updates=agent.updates,
        epsilon=agent.epsilon,
        returns=tuple(outcome.returns),
        out_dir=out,
        log_path=run.log_path,
        checkpoint_path=run.checkpoint_path,
        eval_results=tuple(outcome.last_eval),
        stopped_early=outcome.stopped,
        wall_s=time.perf_counter() - t_start,
        config_changes=tuple(changes),
    )
