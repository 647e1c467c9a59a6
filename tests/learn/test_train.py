"""Training loop on the toy env: files, reproducibility, resume, evaluation, policy adapter, and learning."""

import csv
import io
import itertools
import sys

import numpy as np
import pytest
import torch

from aam_mujoco.flight.retune import GainPolicy
from aam_mujoco.learn import CheckpointError, DQNConfig, evaluate, load_checkpoint, train
from aam_mujoco.learn.logs import LOG_FIELDS

try:
    from tests.helpers.toy_envs import LIMIT, GainTargetEnv, optimal_actions
except ImportError:  # tests/ imported as a package
    from tests.helpers.toy_envs import LIMIT, GainTargetEnv, optimal_actions

FAST = DQNConfig(
    batch_size=16, learning_starts=10, hidden_sizes=(32, 32), eps_decay_steps=60, target_update_interval=20
)


@pytest.fixture(autouse=True)
def one_torch_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _without_wall(rows):
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


def test_short_run_writes_log_and_checkpoint(tmp_path):
    s = train(GainTargetEnv, 4, tmp_path, config=FAST, seed=0, progress=False)
    rows = _rows(tmp_path / "train_log.csv")
    assert list(rows[0]) == list(LOG_FIELDS)
    assert [int(r["episode"]) for r in rows] == [1, 2, 3, 4]
    steps = [int(r["steps"]) for r in rows]
    assert steps == sorted(steps) and steps[-1] == s.steps > 0
    assert all(r["mean_deviation_m"] and r["sum_rate_bps_hz"] and r["return"] for r in rows)
    assert float(rows[-1]["epsilon"]) == pytest.approx(s.epsilon)
    assert rows[-1]["loss"] != "" and s.updates > 0
    assert s.episodes == 4 and len(s.returns) == 4 and not s.stopped_early
    assert s.checkpoint_path.is_file() and (tmp_path / "checkpoint.pt.json").is_file()
    assert load_checkpoint(s.checkpoint_path).agent.steps == s.steps
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint.pt", "checkpoint.pt.json", "train_log.csv"]


def test_no_comm_variant_leaves_the_rate_column_empty(tmp_path):
    train(lambda: GainTargetEnv(comm=False), 2, tmp_path, config=FAST, progress=False)
    assert all(r["sum_rate_bps_hz"] == "" for r in _rows(tmp_path / "train_log.csv"))


def test_same_seed_same_log_and_evaluation_does_not_perturb_training(tmp_path):
    a = train(GainTargetEnv, 5, tmp_path / "a", config=FAST, seed=3, progress=False)
    b = train(GainTargetEnv, 5, tmp_path / "b", config=FAST, seed=3, progress=False, eval_every=2)
    c = train(GainTargetEnv, 5, tmp_path / "c", config=FAST, seed=4, progress=False)
    la, lb, lc = (_without_wall(_rows(s.log_path)) for s in (a, b, c))
    assert la == lb
    assert la != lc
    ev = _rows(tmp_path / "b" / "eval_log.csv")
    assert [int(r["episode"]) for r in ev] == [2, 2, 2, 4, 4, 4]
    assert len(b.eval_results) == 3


def test_resume_continues_steps_and_epsilon_and_matches_an_uninterrupted_run(tmp_path):
    full = train(GainTargetEnv, 6, tmp_path / "full", config=FAST, seed=1, progress=False, checkpoint_replay=True)
    part = train(GainTargetEnv, 3, tmp_path / "part", config=FAST, seed=1, progress=False, checkpoint_replay=True)
    assert part.steps < full.steps
    rest = train(GainTargetEnv, 6, tmp_path / "part", seed=1, progress=False, resume=True, checkpoint_replay=True)
    rows = _rows(rest.log_path)
    assert [int(r["episode"]) for r in rows] == [1, 2, 3, 4, 5, 6]
    assert int(rows[3]["steps"]) > part.steps == int(rows[2]["steps"])
    assert (rest.steps, rest.updates, rest.epsilon) == (full.steps, full.updates, full.epsilon)
    assert _without_wall(rows) == _without_wall(_rows(full.log_path))
    assert len(rest.returns) == 3


def test_resume_without_replay_still_continues_the_counters(tmp_path):
    first = train(GainTargetEnv, 2, tmp_path, config=FAST, seed=0, progress=False)
    again = train(GainTargetEnv, 3, tmp_path, config=FAST, seed=0, progress=False, resume=True)
    rows = _rows(again.log_path)
    assert len(rows) == 3 and int(rows[2]["steps"]) == again.steps > first.steps
    assert float(rows[2]["epsilon"]) < float(rows[1]["epsilon"])
    assert train(GainTargetEnv, 3, tmp_path, seed=0, progress=False, resume=True).returns == ()


def test_resume_drops_log_rows_written_after_the_last_checkpoint(tmp_path):
    def crash_at_5(row):
        if row["episode"] == 5:
            raise RuntimeError("simulated crash")

    with pytest.raises(RuntimeError, match="simulated"):
        train(
            GainTargetEnv,
            8,
            tmp_path / "r",
            config=FAST,
            seed=2,
            progress=False,
            checkpoint_every=2,
            checkpoint_replay=True,
            on_episode=crash_at_5,
        )
    assert len(_rows(tmp_path / "r" / "train_log.csv")) == 5  # episode 5 logged, checkpoint at 4
    assert load_checkpoint(tmp_path / "r" / "checkpoint.pt").extra["episodes"] == 4
    train(GainTargetEnv, 6, tmp_path / "r", seed=2, progress=False, resume=True, checkpoint_replay=True)
    ref = train(GainTargetEnv, 6, tmp_path / "ref", config=FAST, seed=2, progress=False, checkpoint_replay=True)
    assert _without_wall(_rows(tmp_path / "r" / "train_log.csv")) == _without_wall(_rows(ref.log_path))


def test_resume_refuses_another_layout_seed_or_config(tmp_path):
    train(GainTargetEnv, 1, tmp_path, config=FAST, progress=False)
    with pytest.raises(CheckpointError, match="obs_dim: checkpoint 6, environment 8"):
        train(lambda: GainTargetEnv(obs_dim=8), 2, tmp_path, progress=False, resume=True)
    with pytest.raises(ValueError, match="seed"):
        train(GainTargetEnv, 2, tmp_path, seed=5, progress=False, resume=True)
    with pytest.raises(ValueError, match="batch_size: checkpoint 16, given 64"):
        train(GainTargetEnv, 2, tmp_path, config=DQNConfig(), progress=False, resume=True)


def test_on_episode_can_stop_early_and_a_fresh_run_overwrites(tmp_path):
    s = train(GainTargetEnv, 10, tmp_path, config=FAST, progress=False, on_episode=lambda row: row["episode"] >= 2)
    assert s.stopped_early and s.episodes == 2 and load_checkpoint(s.checkpoint_path).extra["episodes"] == 2
    s2 = train(GainTargetEnv, 1, tmp_path, config=FAST, progress=False)
    assert len(_rows(s2.log_path)) == 1 and load_checkpoint(s2.checkpoint_path).extra["episodes"] == 1


def test_evaluate_is_greedy_reproducible_and_leaves_the_agent_alone(tmp_path):
    s = train(GainTargetEnv, 3, tmp_path, config=FAST, progress=False)
    agent = load_checkpoint(s.checkpoint_path).agent
    state = agent.rng.bit_generator.state
    r1 = evaluate(GainTargetEnv, agent, [11, 12])
    r2 = evaluate(GainTargetEnv, agent, [11, 12])
    assert r1 == r2 and [r["seed"] for r in r1] == [11, 12]
    assert set(r1[0]) >= {"return", "steps", "mean_deviation_m", "sum_rate_bps_hz", "collisions", "terminated"}
    assert agent.rng.bit_generator.state == state and agent.steps == s.steps and len(agent.replay) == 0


def test_progress_plain_lines_off_a_tty_and_a_bar_on_one(tmp_path, monkeypatch, capsys):
    train(GainTargetEnv, 1, tmp_path / "a", config=FAST, progress=True)
    err = capsys.readouterr().err.splitlines()  # not a terminal: one line per 10 % step (aam_mujoco.util.progress)
    assert len(err) == 1 and err[0].startswith("train: 1/1 episodes (100%)") and " eps " in err[0]
    train(GainTargetEnv, 1, tmp_path / "q", config=FAST, progress=False)
    assert capsys.readouterr().err == ""

    class Tty(io.StringIO):
        def isatty(self):
            return True

    fake = Tty()
    monkeypatch.setattr(sys, "stderr", fake)
    train(GainTargetEnv, 2, tmp_path / "b", config=FAST, progress=True)
    assert "2/2" in fake.getvalue() and "eps" in fake.getvalue()


def test_the_agent_learns_the_known_optimal_action(tmp_path):
    """Greedy policy after ~1400 updates moves every gain towards its target in > 90 % of all states."""
    cfg = DQNConfig(
        gamma=0.5,
        lr=3e-3,
        batch_size=128,
        learning_starts=100,
        hidden_sizes=(64, 64),
        target_update_interval=100,
        eps_decay_steps=1000,
        eps_end=0.05,
    )
    env = GainTargetEnv()
    s = train(
        GainTargetEnv, 10_000, tmp_path, config=cfg, seed=0, progress=False, on_episode=lambda row: row["steps"] >= 1500
    )
    assert s.stopped_early and s.updates >= 1300
    policy = GainPolicy.from_checkpoint(s.checkpoint_path, expected_layout=env.metadata_layout())
    offsets = np.array(list(itertools.product(range(-4, 5), repeat=3)))  # every state's offset, 729
    targets = np.random.default_rng(1).integers(-2, 3, size=offsets.shape)
    obs = np.zeros((len(offsets), 6), np.float32)
    obs[:, :3] = offsets / LIMIT
    obs[:, 3:6] = (targets + offsets) / (2 * LIMIT)
    accuracy = float(np.mean(policy(obs) == optimal_actions(offsets)))
    assert accuracy > 0.9, accuracy
    actions = policy(obs)  # the action code (actions -> gain changes) is aam_mujoco.flight.retune's, not the learner's
    assert actions.shape == (729,) and set(np.unique(actions).tolist()) <= set(range(env.action_space.nvec[0]))
    # and the greedy episodes do better than a first, untrained episode
    trained = evaluate(GainTargetEnv, policy.agent, [900_001, 900_002])
    assert all(r["terminated"] for r in trained)
    assert np.mean([r["return"] for r in trained]) > float(_rows(s.log_path)[0]["return"])
