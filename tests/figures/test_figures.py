"""`aam figures`: every figure family with tiny settings, its CSV against a direct computation, batch resume and
--from-batch, missing inputs reported (never faked), the grid files, the CLI and a missing matplotlib."""

from __future__ import annotations

import csv
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from aam_mujoco.cli.app import main as aam
from aam_mujoco.figures import (
    FIGURES,
    FiguresError,
    FigureSettings,
    make_figures,
    moving_average,
    run_figures,
)

THIS = Path(__file__).resolve()
TOY_FN = f"{THIS}:toy_case"
TOY_SLOTS = 30
SCHEME_INDEX = {"fixed": 0, "dqn": 1, "dt": 2, "predetermined": 3, "no_comm": 4}
LOG_HEADER = "episode,steps,return,mean_deviation_m,sum_rate_bps_hz,collisions,epsilon,loss,wall_s"
DQN_HEADER = ["log", "seed", "episode", "mean_deviation_m", "moving_average_m", "moving_average_mean_m",
              "moving_average_std_m", "n_seeds"]


def toy_case(case: dict) -> dict:
    """A stand-in for batch.cases.run_case (no MuJoCo): seeded rates, trajectory and metrics of the run_case shape."""
    params = case["params"]
    f = int(params.get("twin.sync_every", TOY_SLOTS))
    rng = np.random.default_rng([int(case["seed"]), SCHEME_INDEX[case["scheme"]], f,
                                 len(case["scenario"])])
    rates = rng.uniform(0.0, 2.0, (TOY_SLOTS, 3))
    pos = np.cumsum(rng.normal(size=(TOY_SLOTS + 1, 3, 3)), axis=0)
    syncs = len(range(f, TOY_SLOTS, f)) if case["scheme"] == "dt" else 0
    return {"metrics": {"sum_rate_bps_hz": float(rates.sum(axis=1).mean()),
                        "mean_deviation_m": float(rng.uniform(1.0, 10.0)), "collisions": 0,
                        "electric_energy_j": rng.uniform(5e6, 8e6, 3).tolist()},
            "trajectory": {"slot_positions": pos.tolist(), "rates": rates.tolist()}, "slot_s": 2.0,
            "twin": {"policy": "toy", "totals": {"syncs": syncs}}}


def read_csv(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        return list(reader.fieldnames or []), list(reader)


def num(cell: str) -> float:
    return float("nan") if cell == "" else float(cell)


def summary(out: Path) -> dict:
    return json.loads((out / "figures.json").read_text())


def assert_png(path: Path) -> None:
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# ------------------------------------------------------------------------------------------------- settings
def test_bad_settings_name_the_field() -> None:
    for kwargs, field in (({"seeds": 0}, "seeds"), ({"atoms_sweep": (5,)}, "atoms_sweep"),
                          ({"spacing_sweep": (-0.01,)}, "spacing_sweep"), ({"workers": 0}, "workers"),
                          ({"sim_configs": ((5, 4), (5, 4))}, "sim_configs"), ({"sync_every": (0,)}, "sync_every")):
        with pytest.raises(ValueError, match=field):
            FigureSettings(**kwargs)
    with pytest.raises(ValueError, match="allowed: sim_optimisation"):
        make_figures("unused", only=["fig9"])
    assert FigureSettings.quick().seeds == 2 and FigureSettings().seeds is None  # full: the grid files' 10 seeds


def test_every_figure_has_one_registered_builder() -> None:
    from aam_mujoco.figures import builder, figure
    from aam_mujoco.figures.registry import registered

    assert registered() == FIGURES
    assert builder("schemes_five").__name__ == "schemes_five"
    with pytest.raises(ValueError, match="unknown figure 'fig9'"):
        figure("fig9")
    with pytest.raises(ValueError, match="registered twice"):
        figure("sync_frequency")(lambda ctx: None)


def test_moving_average_is_the_trailing_mean() -> None:
    x = np.array([5.0, 1.0, 3.0, 8.0, 2.0, 7.0])
    expected = [np.mean(x[max(0, i - 2):i + 1]) for i in range(len(x))]
    np.testing.assert_allclose(moving_average(x, 3), expected, rtol=0, atol=1e-12)
    y = np.array([np.nan, 4.0, np.nan, np.nan, np.nan, 6.0])                 # empty log cells are left out
    expected = [np.nanmean(y[max(0, i - 2):i + 1]) if np.isfinite(y[max(0, i - 2):i + 1]).any() else np.nan
                for i in range(len(y))]
    np.testing.assert_allclose(moving_average(y, 3), expected, rtol=0, atol=1e-12)


def test_plot_convergence_draws_one_training_log_and_skips_without_matplotlib(tmp_path, monkeypatch) -> None:
    from aam_mujoco.figures.dqn import plot_convergence

    log = tmp_path / "train_log.csv"
    log.write_text(LOG_HEADER + "\n" + "".join(f"{e},{10 * e},{-e},{20.0 / e},,0,0.5,,0.1\n" for e in range(1, 6)))
    out = plot_convergence(log, tmp_path / "convergence.png", window=3)   # an empty rate column is fine
    assert out == tmp_path / "convergence.png"
    assert_png(out)
    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)
    with pytest.warns(RuntimeWarning, match="matplotlib is not installed: x.png skipped"):
        assert plot_convergence(log, tmp_path / "x.png") is None
    assert not (tmp_path / "x.png").exists()


# ------------------------------------------------------------------------------------------------- SIM family
def test_sim_figures_match_a_direct_compare_schemes(tmp_path) -> None:
    from aam_mujoco.comm import SimChannel, compare_sim_schemes
    from aam_mujoco.scenario import load
    from aam_mujoco.util.paths import scenario_path

    settings = FigureSettings(sim_slots=3, restarts=0, sim_configs=((3, 4), (5, 4)), layers_sweep=(3, 5),
                              atoms_sweep=(4,), spacing_sweep=(0.01,), spacing_layers=(3,))
    names = ["sim_optimisation", "sim_vs_mimo", "rate_vs_config"]
    made = make_figures(tmp_path, settings=settings, only=names)
    assert sorted(made) == sorted(names)
    for png, _ in made.values():
        assert_png(png)

    sc = load(scenario_path("three_obstacles"))
    q = sc.lane_positions(np.linspace(0.0, sc.build_corridor().length, 3))  # the centreline trajectory, 3 slots

    def joint(objective: str = "sum_rate", **changes) -> object:
        return compare_sim_schemes(SimChannel(dataclasses.replace(sc.sim, **changes)), q, restarts=0, seed=0,
                                   objective=objective)

    base = joint()
    head, rows = read_csv(tmp_path / "sim_optimisation.csv")
    assert head == ["panel", "x", "joint_bps_hz", "phase_only_bps_hz", "power_only_bps_hz",
                    "joint_proportional_fair_bps_hz"]
    it = [r for r in rows if r["panel"] == "iteration"]
    sl = [r for r in rows if r["panel"] == "slot"]
    assert [int(r["x"]) for r in sl] == [0, 1, 2]
    for k in ("joint", "phase_only", "power_only"):
        res = base.results[k]
        assert [float(r[f"{k}_bps_hz"]) for r in sl] == res.slot_sum_rates.tolist()
        assert float(it[-1][f"{k}_bps_hz"]) == pytest.approx(res.slot_sum_rates.mean(), abs=1e-12)
        assert float(it[0][f"{k}_bps_hz"]) == pytest.approx(res.history[0].mean(), abs=1e-12)
    fair = joint("proportional_fair")
    assert [float(r["joint_proportional_fair_bps_hz"]) for r in sl] == fair.results["joint"].slot_sum_rates.tolist()
    headline = summary(tmp_path)["figures"]["sim_optimisation"]["headline"]
    final = headline["final_bps_hz"]
    assert final == {k: float(base.results[k].slot_sum_rates.mean()) for k in ("joint", "phase_only", "power_only",
                                                                                 "mimo")}
    assert headline["proportional_fair"]["min_rate_bps_hz"]["joint"] == float(fair.results["joint"].rates.min())

    head, rows = read_csv(tmp_path / "sim_vs_mimo.csv")
    assert head == ["slot", "L3_K4_bps_hz", "L5_K4_bps_hz", "mimo_bps_hz"]
    assert [float(r["L3_K4_bps_hz"]) for r in rows] == joint(layers=3).results["joint"].slot_sum_rates.tolist()
    assert [float(r["L5_K4_bps_hz"]) for r in rows] == base.results["joint"].slot_sum_rates.tolist()
    assert [float(r["mimo_bps_hz"]) for r in rows] == base.results["mimo"].slot_sum_rates.tolist()

    head, rows = read_csv(tmp_path / "rate_vs_config.csv")
    assert head == ["panel", "layers", "atoms_per_layer", "thickness_m", "spacing_m", "sum_rate_bps_hz",
                    "proportional_fair_sum_bps_hz"]
    assert [(r["panel"], int(r["layers"]), int(r["atoms_per_layer"])) for r in rows] == [
        ("layers", 3, 4), ("layers", 5, 4), ("atoms", 5, 4), ("spacing", 3, 4)]
    spacing = rows[-1]
    assert float(spacing["thickness_m"]) == pytest.approx(0.03) and float(spacing["spacing_m"]) == 0.01
    assert float(spacing["sum_rate_bps_hz"]) == pytest.approx(
        joint(layers=3, thickness=0.03).results["joint"].slot_sum_rates.mean(), abs=1e-12)
    assert float(rows[1]["sum_rate_bps_hz"]) == final["joint"]  # L=5, K=4, 0.05 m is fig 1's configuration
    assert float(rows[1]["proportional_fair_sum_bps_hz"]) == pytest.approx(fair.results["joint"].slot_sum_rates.mean(),
                                                                           abs=1e-12)
    entry = summary(tmp_path)["figures"]["rate_vs_config"]
    assert entry["status"] == "ok" and entry["columns"] == head


# ------------------------------------------------------------------------------------------------- DQN logs
def write_log(path: Path, deviations: list[float], wall_s: float = 0.1) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = [LOG_HEADER] + [f"{i + 1},{25 * (i + 1)},1.0,{d!r},2.0,0,0.5,,{wall_s!r}"
                            for i, d in enumerate(deviations)]
    path.write_text("\n".join(lines) + "\n")


def write_seed_logs(folder: Path, name: str = "three_obstacles", seeds: int = 3,
                    episodes: int = 40) -> list[list[float]]:
    """Per-seed logs folder/logs/<name>.seed<k>.csv (seed k: wall_s = 0.5 (k + 1) s per episode)."""
    rng = np.random.default_rng(11)
    devs = [(30.0 * np.exp(-np.arange(episodes) / 10.0) + 5.0 + rng.normal(0, 1.0, episodes)).tolist()
            for _ in range(seeds)]
    for k, dev in enumerate(devs):
        write_log(folder / "logs" / f"{name}.seed{k}.csv", dev, wall_s=0.5 * (k + 1))
    return devs


def test_dqn_convergence_over_seeds_has_a_band_and_the_training_time(tmp_path) -> None:
    devs = write_seed_logs(tmp_path)
    write_log(tmp_path / "three_obstacles.csv", [50.0] * 5)  # superseded by the seed logs
    write_log(tmp_path / "no_obstacles.csv", [20.0, 10.0, 5.0], wall_s=2.0)  # no seed logs: the single CSV
    out = tmp_path / "out"
    make_figures(out, settings=FigureSettings(logs_dir=tmp_path, moving_average=5), only=["dqn_convergence"])
    head, rows = read_csv(out / "dqn_convergence.csv")
    assert head == DQN_HEADER
    mine = [r for r in rows if r["log"] == "three_obstacles"]
    assert sorted({int(r["seed"]) for r in mine}) == [0, 1, 2] and {r["n_seeds"] for r in mine} == {"3"}
    ma = np.array([moving_average(np.array(d), 5) for d in devs])
    first_seed = [r for r in mine if r["seed"] == "0"]
    np.testing.assert_allclose([float(r["moving_average_mean_m"]) for r in first_seed], ma.mean(axis=0), atol=1e-9)
    np.testing.assert_allclose([float(r["moving_average_std_m"]) for r in first_seed], ma.std(axis=0, ddof=1),
                               atol=1e-9)
    logs = summary(out)["figures"]["dqn_convergence"]["headline"]["logs"]
    assert logs["three_obstacles"]["seeds"] == [0, 1, 2]
    assert logs["three_obstacles"]["train_time_s"]["per_seed"] == pytest.approx([20.0, 40.0, 60.0])  # 40 x wall_s
    assert logs["three_obstacles"]["final_moving_average_m"] == pytest.approx(ma.mean(axis=0)[-1], abs=1e-9)
    assert logs["no_obstacles"]["seeds"] == [None] and logs["no_obstacles"]["train_time_s"]["mean"] == 6.0


def test_dqn_convergence_plots_the_committed_logs(tmp_path) -> None:
    rng = np.random.default_rng(3)
    a = (40.0 * np.exp(-np.arange(60) / 15.0) + 4.0 + rng.normal(0, 0.5, 60)).tolist()
    b = (30.0 - 0.2 * np.arange(20)).tolist()
    write_log(tmp_path / "logs" / "no_obstacles.csv", a)
    write_log(tmp_path / "logs" / "run2" / "train_log.csv", b)
    out = tmp_path / "out"
    made = make_figures(out, settings=FigureSettings(logs_dir=tmp_path / "logs", moving_average=10),
                        only=["dqn_convergence"])
    assert list(made) == ["dqn_convergence"]
    head, rows = read_csv(out / "dqn_convergence.csv")
    assert head == DQN_HEADER
    assert {r["seed"] for r in rows} == {""} and {r["n_seeds"] for r in rows} == {"1"}
    for name, dev in (("no_obstacles", a), ("run2", b)):
        mine = [r for r in rows if r["log"] == name]
        assert [int(r["episode"]) for r in mine] == list(range(1, len(dev) + 1))
        assert [float(r["mean_deviation_m"]) for r in mine] == dev
        expect = [np.mean(dev[max(0, i - 9):i + 1]) for i in range(len(dev))]
        np.testing.assert_allclose([float(r["moving_average_m"]) for r in mine], expect, rtol=0, atol=1e-9)
    head_line = summary(out)["figures"]["dqn_convergence"]["headline"]["logs"]
    assert head_line["no_obstacles"]["final_moving_average_m"] == pytest.approx(np.mean(a[-10:]), abs=1e-9)
    assert head_line["no_obstacles"]["moving_average_at_50_m"] == pytest.approx(np.mean(a[40:50]), abs=1e-9)
    assert head_line["run2"]["moving_average_at_50_m"] is None  # 20 episodes: no value at 50 is invented


def test_missing_training_log_is_reported_not_faked(tmp_path, capsys) -> None:
    out = tmp_path / "out"
    made = make_figures(out, settings=FigureSettings(logs_dir=tmp_path / "empty"), only=["dqn_convergence"])
    assert made == {}
    assert not (out / "dqn_convergence.png").exists() and not (out / "dqn_convergence.csv").exists()
    entry = summary(out)["figures"]["dqn_convergence"]
    assert entry["status"] == "error" and "no DQN training log" in entry["error"] and "empty" in entry["error"]
    assert aam(["figures", "--out", str(out), "--only", "dqn_convergence", "--logs", str(tmp_path / "empty"),
                "--quiet"]) == 1
    assert "dqn_convergence: NOT MADE: no DQN training log" in capsys.readouterr().out
    write_log(tmp_path / "logs" / "x.csv", [10.0, 9.0, 8.0])
    assert aam(["figures", "--out", str(out), "--only", "dqn_convergence", "--logs", str(tmp_path / "logs"),
                "--quiet"]) == 0
    assert_png(out / "dqn_convergence.png")


# ------------------------------------------------------------------------------------------------- trajectories
def test_trajectories_with_and_without_dqn(tmp_path) -> None:
    from aam_mujoco.flight import retune
    from aam_mujoco.flight.retune import RetunePolicy
    from aam_mujoco.flight.runner import run
    from aam_mujoco.learn import DQNAgent, save_checkpoint
    from aam_mujoco.scenario import load
    from aam_mujoco.util.paths import scenario_path

    missing = make_figures(tmp_path / "a", settings=FigureSettings(policy=tmp_path / "none.pt", flight_slots=1),
                           only=["trajectories_dqn"])
    assert missing == {}
    assert "aam train" in summary(tmp_path / "a")["figures"]["trajectories_dqn"]["error"]

    layout = retune.layout(3)
    ckpt = save_checkpoint(tmp_path / "p.pt", DQNAgent(layout["obs_dim"], layout["n_actions"], seed=0),
                           layout=layout)
    out = tmp_path / "b"
    made = make_figures(out, settings=FigureSettings(policy=ckpt, flight_slots=2), only=["trajectories_dqn"])
    assert_png(made["trajectories_dqn"][0])
    head, rows = read_csv(out / "trajectories_dqn.csv")
    assert head == ["scheme", "time_s"] + [f"{a}{i}_m" for i in range(3) for a in "xyz"]
    sc = load(scenario_path("three_obstacles"))
    direct = {"fixed": run(sc, slots=2), "dqn": run(sc, slots=2, policy=RetunePolicy(ckpt, sc))}
    for scheme, r in direct.items():
        mine = [x for x in rows if x["scheme"] == scheme]
        assert [float(x["time_s"]) for x in mine] == r.times.tolist()
        got = np.array([[float(x[c]) for c in head[2:]] for x in mine])
        np.testing.assert_array_equal(got, r.positions.reshape(len(r.times), -1))
    head_line = summary(out)["figures"]["trajectories_dqn"]["headline"]
    assert head_line["fixed"]["mean_deviation_m"] == direct["fixed"].metrics["mean_deviation_m"]


# ------------------------------------------------------------------------------------------------- batch family
def toy_cases(grid_name: str, settings: FigureSettings) -> list[dict]:
    """The grid's cases as the figures run them, each with the toy result."""
    from aam_mujoco.batch import cases
    from aam_mujoco.batch.grid import CaseSpace, load_grid
    from aam_mujoco.util.paths import scenarios_dir

    space = CaseSpace(cases.SCHEMES, cases.PARAMETERS, tuple(cases.scenario_names()), TOY_FN)
    grid = load_grid(scenarios_dir() / "grids" / f"{grid_name}.toml", space)
    grid = dataclasses.replace(grid, seeds=tuple(range(settings.seeds)))
    if grid_name == "sync_frequency":
        grid = dataclasses.replace(grid, sweep=(("twin.sync_every", settings.sync_every),))
    return [{**c, "result": toy_case(c)} for c in grid.cases()]


def test_batch_figures_from_the_grid_resume_and_from_batch(tmp_path) -> None:
    settings = FigureSettings(seeds=2, sync_every=(30, 10, 6), workers=1, case_fn=TOY_FN)
    names = ["schemes_three", "schemes_five", "sync_frequency"]
    out = tmp_path / "run"
    made = make_figures(out, settings=settings, only=names)
    assert sorted(made) == sorted(names)

    schemes = toy_cases("schemes", settings)
    for fig, scenario in (("schemes_three", "three_obstacles"), ("schemes_five", "five_obstacles")):
        head, rows = read_csv(out / f"{fig}.csv")
        assert head == (["scheme", "slot", "time_s", "sum_rate_mean_bps_hz", "sum_rate_std_bps_hz", "n_seeds",
                         "trajectory_seed"] + [f"{a}{i}_m" for i in range(3) for a in "xyz"])
        head_line = summary(out)["figures"][fig]["headline"]
        for scheme in ("dt", "predetermined", "no_comm"):
            mine = [r for r in rows if r["scheme"] == scheme]
            assert [int(r["slot"]) for r in mine] == list(range(TOY_SLOTS + 1))
            runs = sorted((c for c in schemes if c["scenario"] == scenario and c["scheme"] == scheme),
                          key=lambda c: c["seed"])
            assert [c["seed"] for c in runs] == [0, 1] and all(c["params"]["twin.sync_every"] == 10 for c in runs)
            sums = np.array([np.sum(c["result"]["trajectory"]["rates"], axis=1) for c in runs])
            np.testing.assert_allclose([num(r["sum_rate_mean_bps_hz"]) for r in mine[:-1]], sums.mean(axis=0),
                                       rtol=0, atol=1e-12)
            np.testing.assert_allclose([num(r["sum_rate_std_bps_hz"]) for r in mine[:-1]],
                                       sums.std(axis=0, ddof=1), rtol=0, atol=1e-12)
            assert mine[-1]["sum_rate_mean_bps_hz"] == "" and mine[-1]["n_seeds"] == "2"
            traj = np.array([[float(r[c]) for c in head[7:]] for r in mine])
            np.testing.assert_array_equal(traj, np.reshape(runs[0]["result"]["trajectory"]["slot_positions"],
                                                           (TOY_SLOTS + 1, 9)))
            rates = [c["result"]["metrics"]["sum_rate_bps_hz"] for c in runs]
            assert head_line[scheme]["sum_rate_bps_hz"]["mean"] == pytest.approx(np.mean(rates), abs=1e-12)
            assert head_line[scheme]["sum_rate_bps_hz"]["std"] == pytest.approx(np.std(rates, ddof=1), abs=1e-12)

    head, rows = read_csv(out / "sync_frequency.csv")
    assert head == ["syncs", "sync_every", "sum_rate_mean_bps_hz", "sum_rate_std_bps_hz", "mean_deviation_mean_m",
                    "mean_deviation_std_m", "n_seeds"]
    assert [(int(r["syncs"]), int(r["sync_every"])) for r in rows] == [(0, 30), (2, 10), (4, 6)]
    sync_cases = toy_cases("sync_frequency", settings)
    for r in rows:
        runs = [c for c in sync_cases if c["params"]["twin.sync_every"] == int(r["sync_every"])]
        dev = [c["result"]["metrics"]["mean_deviation_m"] for c in runs]
        assert float(r["mean_deviation_mean_m"]) == pytest.approx(np.mean(dev), abs=1e-12)
        assert float(r["mean_deviation_std_m"]) == pytest.approx(np.std(dev, ddof=1), abs=1e-12)
    by_syncs = summary(out)["figures"]["sync_frequency"]["headline"]["by_syncs"]
    assert [by_syncs[k]["syncs_recorded"] for k in ("0", "2", "4")] == [[0], [2], [4]]

    results = sorted((out / "batch").glob("*/results.jsonl"))
    assert len(results) == 2
    lines_before = [len(p.read_text().splitlines()) for p in results]
    assert lines_before == [12, 6]  # schemes: 2 scenarios x 3 schemes x 2 seeds; sync: 3 values x 2 seeds
    # dt on three_obstacles every 10 slots is a case of both grids: flown once, its lines (wall_s, pid, started
    # included) copied into the second grid's folder
    by_id = [{json.loads(x)["id"]: x for x in p.read_text().splitlines()} for p in results]
    shared = set(by_id[0]) & set(by_id[1])
    assert len(shared) == 2 and all(by_id[0][i] == by_id[1][i] for i in shared)
    csv_before = {n: (out / f"{n}.csv").read_text() for n in names}
    make_figures(out, settings=settings, only=names)  # resumes: every case is done, nothing runs again
    assert [len(p.read_text().splitlines()) for p in results] == lines_before
    assert {n: (out / f"{n}.csv").read_text() for n in names} == csv_before

    other = tmp_path / "read"
    made = make_figures(other, settings=FigureSettings(case_fn="unused.module:nothing"), from_batch=out / "batch",
                        only=names)
    assert sorted(made) == sorted(names) and not (other / "batch").exists()
    assert {n: (other / f"{n}.csv").read_text() for n in names} == csv_before
    assert make_figures(tmp_path / "none", from_batch=tmp_path / "empty_dir", only=["sync_frequency"]) == {}


def test_grid_files_validate_and_carry_the_twin_comparison_settings() -> None:
    from aam_mujoco.batch.cases import apply_overrides
    from aam_mujoco.batch.grid import CaseSpace, load_grid
    from aam_mujoco.scenario import load
    from aam_mujoco.twin import COMPARE_DISTURBANCES, sync_every_for, syncs_for
    from aam_mujoco.util.paths import scenario_path, scenarios_dir

    space = CaseSpace.from_module()
    schemes = load_grid(scenarios_dir() / "grids" / "schemes.toml", space)
    sync = load_grid(scenarios_dir() / "grids" / "sync_frequency.toml", space)
    assert schemes.schemes == ("dt", "predetermined", "no_comm") and len(schemes.seeds) == len(sync.seeds) == 10
    assert schemes.fixed["twin.sync_every"] == 10
    for grid in (schemes, sync):
        assert {"metrics", "trajectory"} <= set(grid.record)
        for name in grid.scenarios:
            sc = apply_overrides(load(scenario_path(name)), dict(grid.fixed))
            assert sc.disturbances == COMPARE_DISTURBANCES
    values = dict(sync.sweep)["twin.sync_every"]
    assert [len(syncs_for(f, 30)) for f in values] == [0, 1, 2, 3, 4, 5]
    assert sync_every_for(2, 30) in values and sync_every_for(4, 30) in values
    assert set(FigureSettings.quick().sync_every) == {30, sync_every_for(2, 30), sync_every_for(4, 30)}


# ------------------------------------------------------------------------------------------------- matplotlib
def test_missing_matplotlib_fails_with_the_install_hint(tmp_path, monkeypatch, capsys) -> None:
    for mod in ("matplotlib", "matplotlib.figure", "matplotlib.backends.backend_agg"):
        monkeypatch.setitem(sys.modules, mod, None)
    with pytest.raises(FiguresError, match=r"pip install aam-mujoco\[figures\]"):
        run_figures(tmp_path, only=["sim_optimisation"])
    assert aam(["figures", "--out", str(tmp_path), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install aam-mujoco[figures]" in err[0]


# ------------------------------------------------------------------------------------------------- style
CHEAP = {"case_fn": TOY_FN, "workers": 1, "sim_slots": 3, "restarts": 0, "sim_configs": ((3, 4), (5, 4)),
         "layers_sweep": (3, 5), "atoms_sweep": (4,), "spacing_sweep": (0.01, 0.05), "spacing_layers": (3,),
         "flight_slots": 1}
"""--quick less its cost: the toy batch case (the figures' logic, not the physics, is under test here; the real
case function is tested in test_batch), 3 SIM slots, no restarts, 1-slot flights."""
GEOMETRY_LABELS = {"corridor boundary", "centreline", "ground", "obstacle"}


@pytest.fixture(scope="module")
def drawn(tmp_path_factory) -> dict:
    """Every figure's Drawn (figure objects) with the cheap --quick settings, seed logs for dqn_convergence."""
    from aam_mujoco.figures import builder
    from aam_mujoco.figures.context import Context

    folder = tmp_path_factory.mktemp("style")
    write_seed_logs(folder)
    settings = FigureSettings.quick(logs_dir=folder, **CHEAP)
    ctx = Context(out=folder / "out", settings=settings, from_batch=None, progress=None)
    return {name: builder(name)(ctx) for name in FIGURES}


def _series(ax) -> list:
    """The labelled data lines of an axes (not the corridor, centreline, ground or obstacles)."""
    return [ln for ln in ax.get_lines() if not ln.get_label().startswith("_") and ln.get_label() not in GEOMETRY_LABELS]


def test_plan_and_side_views_are_equal_aspect_with_a_ground_line(drawn) -> None:
    from matplotlib.colors import to_hex

    from aam_mujoco.figures.common import GEOMETRY_COLOURS

    views = [(ax, "xz" if ax.get_ylabel() == "z (m)" else "xy") for name in ("trajectories_dqn", "schemes_three",
                                                                             "schemes_five")
             for ax in drawn[name].figure.axes if ax.get_xlabel() == "x (m)"]
    assert sorted(v for _, v in views) == ["xy"] * 8 + ["xz"] * 2
    for ax, view in views:
        ax.figure.canvas.draw()  # applies the aspect
        assert ax.get_aspect() == 1.0
        (x0, y0), (x1, y1) = ax.transData.transform([[0.0, 0.0], [100.0, 100.0]])
        assert x1 - x0 == pytest.approx(y1 - y0, rel=1e-9)  # 100 m across is 100 m up: a sphere is a circle
        if view == "xz":
            ground = [ln for ln in ax.get_lines() if ln.get_label() == "ground"]
            assert len(ground) == 1 and list(ground[0].get_ydata()) == [0.0, 0.0]
            assert ax.get_ylim()[0] < 0.0  # the ground line is inside the view
            corridor = [ln for ln in ax.get_lines() if to_hex(ln.get_color()) in
                        {to_hex(GEOMETRY_COLOURS["corridor"]), to_hex(GEOMETRY_COLOURS["centreline"])}]
            assert len(corridor) == 3
            y = np.concatenate([np.asarray(ln.get_ydata(), dtype=float) for ln in corridor])
            assert np.isnan(y).any() and np.nanmin(y) >= 0.0  # three_obstacles' tube reaches 50 m below ground


def test_panel_letters_are_unique_and_colours_and_markers_distinct(drawn) -> None:
    import re

    from matplotlib.colors import to_hex

    from aam_mujoco.figures.common import EVTOL_COLOURS, SERIES_COLOURS

    assert not {to_hex(c) for c in EVTOL_COLOURS} & {to_hex(c) for c in SERIES_COLOURS}
    for name, d in drawn.items():
        letters = [m for ax in d.figure.axes for m in re.findall(r"^\((\w)\)", ax.get_title())]
        assert len(letters) == len(set(letters)), (name, letters)
        if len(d.figure.axes) > 1 and name != "dqn_convergence":
            assert len(letters) == len(d.figure.axes), name
        evtol, schemes = set(), set()
        for ax in d.figure.axes:
            lines = _series(ax)
            for ln in lines:
                (evtol if ln.get_label().startswith("eVTOL") else schemes).add(to_hex(ln.get_color()))
            markers = [ln.get_marker() for ln in lines]
            assert all(m not in ("", "None", None) for m in markers), (name, ax.get_title(), markers)
            assert len(markers) == len(set(markers)), (name, ax.get_title(), markers)
        assert not evtol & schemes, name


def test_spread_bands_wherever_there_are_seeds(drawn) -> None:
    from matplotlib.collections import PolyCollection

    def bands(ax) -> int:
        return sum(isinstance(c, PolyCollection) for c in ax.collections)

    assert bands(drawn["schemes_three"].figure.axes[0]) == 3  # one per scheme
    assert bands(drawn["schemes_five"].figure.axes[0]) == 3
    assert all(bands(ax) == 1 for ax in drawn["sync_frequency"].figure.axes)
    assert bands(drawn["dqn_convergence"].figure.axes[0]) == 1  # the 3 seeds of the one policy
    assert drawn["dqn_convergence"].headline["logs"]["three_obstacles"]["train_time_s"]["mean"] > 0.0


def test_format_is_honoured_and_named_in_the_index(tmp_path, capsys) -> None:
    write_log(tmp_path / "logs" / "x.csv", [10.0, 9.0, 8.0])
    magic = {"png": b"\x89PNG", "pdf": b"%PDF", "svg": b"<?xml"}
    for fmt in ("pdf", "svg", "png"):
        out = tmp_path / fmt
        assert aam(["figures", "--out", str(out), "--only", "dqn_convergence", "--logs", str(tmp_path / "logs"),
                    "--format", fmt, "--quiet"]) == 0
        entry = summary(out)["figures"]["dqn_convergence"]
        assert entry["image"] == f"dqn_convergence.{fmt}" and entry["format"] == fmt
        assert (out / entry["image"]).read_bytes().startswith(magic[fmt])
        assert sorted(p.name for p in out.iterdir()) == sorted([entry["image"], "dqn_convergence.csv",
                                                                 "figures.json"])
    assert aam(["figures", "--out", str(tmp_path / "x"), "--format", "jpg", "--quiet"]) == 2
    assert "--format" in capsys.readouterr().err
    with pytest.raises(ValueError, match="format"):
        run_figures(tmp_path / "y", only=["dqn_convergence"], fmt="gif")


# ------------------------------------------------------------------------------------------------- end to end
@pytest.mark.slow
def test_quick_run_makes_every_figure_whose_inputs_exist(tmp_path) -> None:
    """The --quick run as `aam figures --quick` makes it (committed logs and policy, every figure family), with the
    cheap settings: the toy batch case and tiny SIM sweeps; the DQN and fixed flights are real (1 slot)."""
    from aam_mujoco.batch.cases import policy_path
    from aam_mujoco.figures.dqn import all_logs
    from aam_mujoco.util.paths import assets_dir

    out = tmp_path / "figs"
    report = run_figures(out, quick=True, settings=FigureSettings.quick(**CHEAP))
    expected_missing = set()
    if not all_logs(assets_dir() / "policies"):
        expected_missing.add("dqn_convergence")
    if policy_path("three_obstacles") is None:
        expected_missing.add("trajectories_dqn")
    assert set(report.errors) == expected_missing
    assert set(report.made) == set(FIGURES) - expected_missing
    data = summary(out)
    assert data["quick"] is True and data["settings"]["seeds"] == 2
    for name, (png, path) in report.made.items():
        assert_png(png)
        assert data["figures"][name]["image"] == png.name
        head, rows = read_csv(path)
        assert head == data["figures"][name]["columns"] and rows
