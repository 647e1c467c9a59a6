"""Hardening of training: a trained folder is never overwritten by mistake, Ctrl-C saves the checkpoint, a log cut
mid-row is repaired, and a resume checks the scenario and applies (and records) changed options."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from aam_mujoco.cli.app import main
from aam_mujoco.learn import DQNConfig, TrainingInterrupted, load_checkpoint, read_metadata, train, trained_run
from aam_mujoco.learn.logs import LOG_FIELDS
from aam_mujoco.util.paths import scenario_path

try:
    from tests.helpers.toy_envs import GainTargetEnv
except ImportError:  # tests/ imported as a package
    from tests.helpers.toy_envs import GainTargetEnv

FAST = DQNConfig(batch_size=16, learning_starts=10, hidden_sizes=(32, 32), eps_decay_steps=60,
                 target_update_interval=20)


def _rows(path: Path) -> list[dict]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def _one_line_err(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    return err


class InterruptingEnv(GainTargetEnv):
    """Raises KeyboardInterrupt (as Ctrl-C would) at its `at`-th step."""

    def __init__(self, at: int) -> None:
        super().__init__()
        self.at, self.calls = at, 0

    def step(self, action):
        self.calls += 1
        if self.calls == self.at:
            raise KeyboardInterrupt
        return super().step(action)


def test_ctrl_c_saves_the_finished_episodes_and_resume_goes_on(tmp_path) -> None:
    with pytest.raises(TrainingInterrupted) as exc:  # a KeyboardInterrupt: callers that catch that still work
        train(lambda: InterruptingEnv(at=30), 10, tmp_path, config=FAST, seed=0, progress=False,
              checkpoint_every=100)
    done = exc.value.episode
    assert 1 <= done < 10 and isinstance(exc.value, KeyboardInterrupt)
    assert load_checkpoint(tmp_path / "checkpoint.pt").extra["episodes"] == done
    assert [int(r["episode"]) for r in _rows(tmp_path / "train_log.csv")] == list(range(1, done + 1))
    rest = train(GainTargetEnv, done + 2, tmp_path, seed=0, progress=False, resume=True)
    assert rest.episodes == done + 2 and len(rest.returns) == 2


def test_a_log_row_cut_mid_write_is_dropped_on_resume(tmp_path) -> None:
    train(GainTargetEnv, 3, tmp_path, config=FAST, seed=0, progress=False)
    log = tmp_path / "train_log.csv"
    with log.open("a") as fh:
        fh.write("4,40,1.5,")  # the process died while writing episode 4's row
    train(GainTargetEnv, 5, tmp_path, seed=0, progress=False, resume=True)
    rows = list(csv.reader(log.open(newline="")))
    assert [r[0] for r in rows[1:]] == ["1", "2", "3", "4", "5"]
    assert all(len(r) == len(LOG_FIELDS) for r in rows)


def test_a_damaged_row_inside_the_log_is_refused(tmp_path) -> None:
    train(GainTargetEnv, 3, tmp_path, config=FAST, seed=0, progress=False)
    log = tmp_path / "train_log.csv"
    lines = log.read_text().splitlines(keepends=True)
    lines[2] = "garbage\n"
    log.write_text("".join(lines))
    with pytest.raises(ValueError, match="line 3 is damaged"):
        train(GainTargetEnv, 5, tmp_path, seed=0, progress=False, resume=True)


def test_resume_checks_the_run_and_applies_and_records_changed_options(tmp_path) -> None:
    info = {"scenario": "a", "comm": True}
    train(GainTargetEnv, 2, tmp_path, config=FAST, seed=0, progress=False, run_info=info)
    with pytest.raises(ValueError, match="scenario: checkpoint 'a', now 'b'"):
        train(GainTargetEnv, 3, tmp_path, seed=0, progress=False, resume=True, run_info={**info, "scenario": "b"})
    s = train(GainTargetEnv, 3, tmp_path, seed=0, progress=False, resume=True, run_info=info,
              resume_changes={"eps_decay_steps": 500})
    assert s.config_changes == ("eps_decay_steps: 60 -> 500 (from episode 3)",)
    meta = read_metadata(tmp_path / "checkpoint.pt")
    assert meta["config"]["eps_decay_steps"] == 500
    assert meta["extra"]["config_changes"] == list(s.config_changes)
    assert meta["extra"]["run_info"] == info


def test_trained_run_describes_what_a_folder_holds(tmp_path) -> None:
    assert trained_run(tmp_path) is None
    train(GainTargetEnv, 2, tmp_path, config=FAST, seed=0, progress=False)
    assert trained_run(tmp_path) == "checkpoint.pt, 2 episode(s) in train_log.csv"


# ------------------------------------------------------------------------------------------------ aam train
def test_train_refuses_a_folder_holding_a_trained_run(tmp_path, capsys, monkeypatch) -> None:
    import aam_mujoco.learn as learn

    monkeypatch.setattr(learn, "train", lambda *a, **k: pytest.fail("trained"))
    (tmp_path / "checkpoint.pt").write_bytes(b"precious")
    assert main(["train", "no_obstacles", "--out", str(tmp_path), "--quiet"]) == 2
    assert "--resume" in _one_line_err(capsys) and (tmp_path / "checkpoint.pt").read_bytes() == b"precious"
    assert main(["train", "no_obstacles", "--out", str(tmp_path), "--resume", "--overwrite"]) == 2
    assert "conflict" in _one_line_err(capsys)
    afile = tmp_path / "file"
    afile.write_text("")
    assert main(["train", "no_obstacles", "--out", str(afile)]) == 2
    assert "not a folder" in _one_line_err(capsys)


def test_train_ctrl_c_is_one_line_and_exit_130(tmp_path, capsys, monkeypatch) -> None:
    import aam_mujoco.learn as learn

    def interrupted(*a, **k):
        raise TrainingInterrupted(4, tmp_path / "checkpoint.pt")

    monkeypatch.setattr(learn, "train", interrupted)
    assert main(["train", "no_obstacles", "--out", str(tmp_path), "--quiet"]) == 130
    err = _one_line_err(capsys)
    assert "after episode 4" in err and "--resume" in err


def _short(tmp_path: Path, name: str) -> Path:
    path = tmp_path / f"{name}.toml"
    path.write_text(scenario_path(name).read_text().replace("slots = 30", "slots = 2"))
    return path


def test_train_resume_refuses_another_scenario_or_seed_and_records_options(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    a, b = _short(tmp_path, "no_obstacles"), _short(tmp_path, "three_obstacles")  # both: 3 eVTOLs
    assert main(["train", str(a), "--episodes", "1", "--out", str(out), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["train", str(b), "--episodes", "2", "--out", str(out), "--resume", "--quiet"]) == 2
    assert "scenario: checkpoint 'no_obstacles', now 'three_obstacles'" in _one_line_err(capsys)
    assert main(["train", str(a), "--episodes", "2", "--out", str(out), "--resume", "--no-comm", "--quiet"]) == 2
    assert "comm: checkpoint True, now False" in _one_line_err(capsys)
    assert main(["train", str(a), "--episodes", "2", "--out", str(out), "--resume", "--seed", "3", "--quiet"]) == 2
    assert "seed 3" in _one_line_err(capsys)
    assert main(["train", str(a), "--episodes", "2", "--out", str(out), "--resume", "--eps-decay-steps", "77",
                 "--quiet"]) == 0
    assert "eps_decay_steps: 200 -> 77" in capsys.readouterr().err
    assert read_metadata(out / "checkpoint.pt")["config"]["eps_decay_steps"] == 77


def test_resume_after_a_kill_before_the_first_checkpoint_says_the_logged_episodes_are_dropped(tmp_path) -> None:
    from aam_mujoco.learn.resume import resume_note

    (tmp_path / "train_log.csv").write_text(",".join(LOG_FIELDS) + "\n" + "1,2,3,4,5,6,7,8,9\n" * 3)
    note = resume_note(tmp_path)                          # killed after 3 episodes, the first checkpoint at 10
    assert note is not None and "\n" not in note and "no checkpoint.pt" in note
    assert "starting from episode 1" in note and "3 episode(s) in train_log.csv not kept" in note


def test_a_policy_for_another_platoon_is_one_line(tmp_path, capsys) -> None:
    text = scenario_path("no_obstacles").read_text()
    assert "\ncount = 3\n" in text and "\nantennas = 3\n" in text
    four = tmp_path / "four.toml"
    four.write_text(text.replace("\ncount = 3\n", "\ncount = 4\n").replace("\nantennas = 3\n", "\nantennas = 4\n"))
    policy = scenario_path("three_obstacles").parents[1] / "assets" / "policies" / "three_obstacles.pt"
    assert main(["run", str(four), "--policy", str(policy), "--slots", "1", "--quiet"]) == 2
    err = _one_line_err(capsys)
    assert str(policy) in err and "M: checkpoint 3, environment 4" in err
