"""The `aam` command end to end: run (metrics, JSON, video), sim, train and run --policy, and bad input."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from aam_mujoco._version import __version__
from aam_mujoco.cli.app import build_parser, main
from aam_mujoco.cli.reports import ALWAYS, RUN_JSON_KEYS, RUN_JSON_SCHEMA_VERSION, run_json_markdown
from aam_mujoco.comm import slot_objective
from aam_mujoco.util.paths import scenario_path
from aam_mujoco.util.record import open_record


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


def test_load_positions_reads_npy_and_csv_rows_as_slots_evtols_xyz(tmp_path) -> None:
    from aam_mujoco.cli.sim import load_positions

    pos = np.arange(2 * 3 * 3, dtype=float).reshape(2, 3, 3)          # (N, M, 3)
    np.save(tmp_path / "p.npy", pos)
    np.testing.assert_array_equal(load_positions(tmp_path / "p.npy"), pos)
    rows = "\n".join(",".join(str(v) for v in slot.ravel()) for slot in pos)   # row n: x0,y0,z0,x1,...
    (tmp_path / "p.csv").write_text(rows + "\n")
    np.testing.assert_array_equal(load_positions(tmp_path / "p.csv"), pos)
    np.save(tmp_path / "flat.npy", np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"flat\.npy: positions need 3 columns per eVTOL, got 2"):
        load_positions(tmp_path / "flat.npy")
    np.save(tmp_path / "four.npy", np.zeros((2, 3, 4)))
    with pytest.raises(ValueError, match=r"four\.npy: positions must have shape \(N, M, 3\) or \(N, 3M\)"):
        load_positions(tmp_path / "four.npy")


def test_train_then_fly_the_policy(tmp_path, capsys) -> None:
    out = tmp_path / "train"
    assert main(["train", "no_obstacles", "--episodes", "2", "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out  # a table like aam run's, not a dataclass repr
    assert "TrainSummary(" not in printed
    rows = dict(line.split(None, 1) if " " in line else (line, "") for line in printed.strip().splitlines())
    assert rows["episodes"].startswith("2 (2 run now)") and rows["checkpoint"].strip() == str(out / "checkpoint.pt")
    assert (out / "train_log.csv").exists() and (out / "checkpoint.pt").exists()
    assert rows["convergence"].split()[-1] == str(out / "convergence.png")          # "convergence plot  PATH"
    assert (out / "convergence.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    res, rec = tmp_path / "policy_run.json", tmp_path / "policy_run.nc"
    assert main(["run", "no_obstacles", "--slots", "3", "--policy", str(out / "checkpoint.pt"), "--json", str(res),
                 "--record", str(rec), "--quiet", "--no-comm"]) == 0
    data = json.loads(res.read_text())
    assert data["scheme"] == "dqn" and data["record"] == str(rec)
    with open_record(rec) as ds:
        assert ds.attrs["scheme"] == "dqn" and ds["gains"].shape == (3, 3, 3)


def test_policy_with_another_layout_is_refused(tmp_path, capsys) -> None:
    from aam_mujoco.flight import retune
    from aam_mujoco.learn import DQNAgent, save_checkpoint

    layout = retune.layout(3)
    layout["obs_dim"] = 99
    agent = DQNAgent(99, retune.N_ACTIONS, seed=0)
    path = save_checkpoint(tmp_path / "foreign.pt", agent, layout=layout)
    assert main(["run", "no_obstacles", "--policy", str(path), "--quiet"]) == 2
    assert "obs_dim" in capsys.readouterr().err


@pytest.mark.slow
def test_console_script_runs_from_another_directory(tmp_path) -> None:
    exe = [sys.executable, "-m", "aam_mujoco.cli.app", "run", "no_obstacles", "--slots", "1", "--quiet", "--no-comm"]
    done = subprocess.run(exe, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "arrived" in done.stdout


def test_run_twin_scheme_and_bad_sync_period(tmp_path, capsys) -> None:
    out = tmp_path / "dt.json"
    assert main(["run", "three_obstacles", "--scheme", "dt", "--sync-every", "2", "--slots", "4", "--json", str(out),
                 "--quiet"]) == 0
    data = json.loads(out.read_text())
    assert data["scheme"] == "dt" and data["twin"]["totals"]["syncs"] >= 1
    assert set(data) == {key for key, _, _ in RUN_JSON_KEYS}  # a twin run has every documented key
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


def test_version(capsys) -> None:
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"aam {__version__}" == "aam 0.1.0"


def _parsers(parser: argparse.ArgumentParser, name: str = "aam"):
    """Every (name, parser) of the command, subcommands included, and each subcommand's help in its parent."""
    yield name, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help for a in action._choices_actions}
            for sub_name, sub in action.choices.items():
                assert helps.get(sub_name), f"{name} {sub_name}: no help in {name} --help"
                yield from _parsers(sub, f"{name} {sub_name}")


def test_every_option_has_help_and_every_default_is_shown() -> None:
    names = []
    for name, parser in _parsers(build_parser()):
        names.append(name)
        text = parser.format_help()
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                continue
            assert action.help and action.help.strip(), f"{name} {action.option_strings or action.dest}: no help"
            if action.option_strings and action.default not in (None, False, argparse.SUPPRESS):
                assert f"(default: {action.default})" in " ".join(text.split()), (name, action.dest)
        assert "exit codes:" in text
    assert {"aam run", "aam train", "aam sim", "aam batch", "aam figures", "aam twin compare"} <= set(names)


def test_defaults_appear_in_help(capsys) -> None:
    assert main(["train", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "(default: 300)" in text and "(default: 0)" in text and "(default: False)" not in text
    assert main(["batch", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "(default: local)" in text and "(default: aam_mujoco.batch.cases)" in text


def test_run_json_carries_versions_and_documented_keys_and_no_series_is_a_no_op(tmp_path, capsys) -> None:
    full, short, rec = tmp_path / "full.json", tmp_path / "short.json", tmp_path / "run.nc"
    args = ["run", "no_obstacles", "--slots", "1", "--no-comm", "--quiet"]
    assert main([*args, "--json", str(full), "--record", str(rec)]) == 0
    assert capsys.readouterr().err == ""
    assert main([*args, "--json", str(short), "--no-series"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--no-series is a no-op" in err[0]
    data, brief = json.loads(full.read_text()), json.loads(short.read_text())
    assert data["schema_version"] == brief["schema_version"] == RUN_JSON_SCHEMA_VERSION == 2
    assert data["aam_version"] == brief["aam_version"] == __version__
    assert set(data) == set(brief) == {k for k, when, _ in RUN_JSON_KEYS if when == ALWAYS}
    assert data["record"] == str(rec) and brief["record"] is None and brief["metrics"] == data["metrics"]
    assert "slot_series" not in data and "step_series" not in data
    with open_record(rec) as ds:
        assert ds.sizes["time"] == 40 and ds.sizes["slot"] == 1 and "rate" not in ds


def test_record_options_are_checked_before_the_flight(tmp_path, capsys) -> None:
    args = ["run", "no_obstacles", "--slots", "1", "--no-comm", "--quiet"]
    assert main([*args, "--record-rate", "physics"]) == 2                      # no --record
    assert "--record-rate physics needs --record" in capsys.readouterr().err
    assert main([*args, "--scheme", "dt", "--record", str(tmp_path / "a.nc"), "--record-rate", "physics"]) == 2
    assert main([*args, "--record", str(tmp_path)]) == 2                      # a folder
    assert "--record" in capsys.readouterr().err and not list(tmp_path.iterdir())
    fine = tmp_path / "fine.nc"
    assert main([*args, "--record", str(fine), "--record-rate", "physics"]) == 0
    with open_record(fine) as ds:
        assert ds.attrs["record_rate"] == "physics" and ds.sizes["time"] == 200


def test_run_json_docs_are_generated_from_the_table() -> None:
    page = Path(__file__).resolve().parents[2] / "docs" / "run-json.md"
    assert page.read_text() == run_json_markdown(), "regenerate: python -m aam_mujoco.cli.reports"
