"""The `aam` command end to end: run (metrics, JSON, video), sim, train and run --policy, and bad input."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from aam_mujoco.cli import main
from aam_mujoco.comm import slot_objective
from aam_mujoco.paths import scenario_path


def test_run_writes_json_with_metrics(tmp_path, capsys) -> None:
    out = tmp_path / "r.json"
    assert main(["run", "no_obstacles", "--slots", "2", "--json", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "mean deviation" in printed and "sum rate" in printed
    data = json.loads(out.read_text())
    assert data["metrics"]["collisions"] == 0 and len(data["metrics"]["arrived"]) == 3


def test_bad_scenario_stops_before_physics_naming_file_and_field(tmp_path, capsys) -> None:
    bad = tmp_path / "bad.toml"
    text = scenario_path("three_obstacles").read_text().replace("radius = 150.0", "radius = -150.0")
    bad.write_text(text)
    assert main(["run", str(bad), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "bad.toml" in err and "corridor.radius" in err
    unknown = tmp_path / "unknown.toml"
    unknown.write_text(scenario_path("no_obstacles").read_text().replace("[time]", "[time]\nslotz = 3"))
    assert main(["run", str(unknown), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "unknown.toml" in err and "slotz" in err and "slots" in err  # names the key and the allowed ones


def test_missing_scenario_lists_shipped_ones(capsys) -> None:
    assert main(["run", "nowhere", "--quiet"]) == 2
    assert "three_obstacles" in capsys.readouterr().err


def test_sim_compares_the_four_schemes(tmp_path, capsys) -> None:
    out = tmp_path / "sim.json"
    assert main(["sim", "--scenario", "three_obstacles", "--slots", "4", "--restarts", "1", "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    for scheme in ("joint", "phase_only", "power_only", "mimo"):
        assert scheme in printed
    assert "objective: sum_rate" in printed and "objective: proportional_fair (the station's)" in printed
    data = json.loads(out.read_text())
    for objective in ("sum_rate", "proportional_fair"):          # joint is at least as good as either block alone
        d = data[objective]
        score = {k: slot_objective(np.array(d[k]["rates"]), objective=objective).sum() for k in d}
        assert score["joint"] >= max(score["phase_only"], score["power_only"]) - 1e-9
    # the sum-rate optimum has the larger sum; proportional fairness serves every eVTOL in every slot
    assert data["sum_rate"]["joint"]["total"] >= data["proportional_fair"]["joint"]["total"] - 1e-9
    assert np.min(data["proportional_fair"]["joint"]["rates"]) > 0.0


def test_sim_positions_file(tmp_path, capsys) -> None:
    pos = np.array([[[-100.0, 0.0, 100.0], [0.0, 30.0, 100.0], [100.0, -30.0, 100.0]]])
    path = tmp_path / "pos.npy"
    np.save(path, pos)
    assert main(["sim", "--positions", str(path), "--restarts", "0"]) == 0
    bad = tmp_path / "bad.csv"
    bad.write_text("1,2\n")
    assert main(["sim", "--positions", str(bad)]) == 2
    assert "3 columns" in capsys.readouterr().err


def test_train_then_fly_the_policy(tmp_path) -> None:
    out = tmp_path / "train"
    assert main(["train", "no_obstacles", "--episodes", "2", "--out", str(out), "--quiet"]) == 0
    assert (out / "train_log.csv").exists() and (out / "checkpoint.pt").exists()
    res = tmp_path / "policy_run.json"
    assert main(["run", "no_obstacles", "--slots", "3", "--policy", str(out / "checkpoint.pt"), "--json", str(res),
                 "--quiet", "--no-comm"]) == 0
    data = json.loads(res.read_text())
    assert data["scheme"] == "dqn"
    gains = np.array(data["slot_series"]["gains"])
    assert gains.shape == (3, 3, 3)


def test_policy_with_another_layout_is_refused(tmp_path, capsys) -> None:
    from aam_mujoco import retune
    from aam_mujoco.learn import DQNAgent, save_checkpoint

    layout = retune.layout(3)
    layout["obs_dim"] = 99
    agent = DQNAgent(99, retune.N_ACTIONS, seed=0)
    path = save_checkpoint(tmp_path / "foreign.pt", agent, layout=layout)
    assert main(["run", "no_obstacles", "--policy", str(path), "--quiet"]) == 2
    assert "obs_dim" in capsys.readouterr().err


@pytest.mark.slow
def test_console_script_runs_from_another_directory(tmp_path) -> None:
    exe = [sys.executable, "-m", "aam_mujoco.cli", "run", "no_obstacles", "--slots", "1", "--quiet", "--no-comm"]
    done = subprocess.run(exe, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "arrived" in done.stdout


def test_run_twin_scheme_and_bad_sync_period(tmp_path, capsys) -> None:
    out = tmp_path / "dt.json"
    assert main(["run", "three_obstacles", "--scheme", "dt", "--sync-every", "2", "--slots", "4", "--json", str(out),
                 "--quiet"]) == 0
    data = json.loads(out.read_text())
    assert data["scheme"] == "dt" and data["twin"]["totals"]["syncs"] >= 1
    assert main(["run", "three_obstacles", "--scheme", "dt", "--sync-every", "0", "--quiet"]) == 2
    assert "argument --sync-every: must be an integer >= 1, got 0" in capsys.readouterr().err


def test_sim_refuses_zero_slots(capsys) -> None:
    assert main(["sim", "--scenario", "three_obstacles", "--slots", "0"]) == 2
    assert "argument --slots: must be an integer >= 1, got 0" in capsys.readouterr().err


def test_twin_compare_passes_its_options_to_compare_schemes(monkeypatch, capsys) -> None:
    import aam_mujoco.twin as twin

    calls = []

    def fake_compare(scenarios, seeds, **kwargs):
        calls.append((scenarios, seeds, kwargs))
        return {"seeds": list(seeds), "value": np.float64(1.5)}

    monkeypatch.setattr(twin, "compare_schemes", fake_compare)
    monkeypatch.setattr(twin, "format_comparison", lambda res: f"TABLE {res['seeds']}")
    assert main(["twin", "compare", "--seeds", "2", "--scenarios", "no_obstacles", "--policy", "fixed",
                 "--sync-every", "5", "--slots", "4"]) == 0
    assert capsys.readouterr().out.strip() == "TABLE [0, 1]"
    scenarios, seeds, kwargs = calls[-1]
    assert scenarios == ["no_obstacles"] and seeds == (0, 1)
    assert kwargs == {"disturbances": twin.COMPARE_DISTURBANCES, "policy": None, "policy_no_comm": "auto",
                      "objective": None, "sync_every": 5, "slots": 4, "progress": True}
    assert main(["twin", "compare", "--seeds", "1", "--no-disturbances", "--json",
                 "--objective", "proportional_fair"]) == 0
    assert json.loads(capsys.readouterr().out) == {"seeds": [0], "value": 1.5}
    scenarios, _, kwargs = calls[-1]
    assert scenarios == ["three_obstacles", "five_obstacles"] and kwargs["disturbances"] is None
    assert kwargs["progress"] is False and kwargs["objective"] == "proportional_fair"
