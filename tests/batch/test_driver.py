"""Batch evaluator: grids, case ids, process pool and Ray backends, errors, resume after SIGINT, JSONL, summaries."""

from __future__ import annotations

import csv
import importlib.util
import io
import json
import math
import multiprocessing
import os
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

import pytest

from aam_mujoco.batch import (
    GRID_JSON,
    RESULTS,
    SUMMARY,
    append_jsonl,
    flatten_numeric,
    read_results,
    run_batch,
    summarize,
    write_summary,
)
from aam_mujoco.batch.grid import CaseSpace, GridError, case_id, load_grid, parse_grid
from aam_mujoco.cli.app import main as aam

ROOT = Path(__file__).resolve().parents[2]


def main(argv: list[str]) -> int:
    """`aam batch ARGV...`."""
    return aam(["batch", *argv])

TOY_FILE = ROOT / "tests" / "helpers" / "batch_toy.py"
toy = CaseSpace.from_module(str(TOY_FILE), f"{TOY_FILE}:sleep_case")
_spec = importlib.util.spec_from_file_location("batch_toy_for_tests", TOY_FILE)
batch_toy = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(batch_toy)


def space(fn: str) -> CaseSpace:
    """The toy space with another toy case function."""
    return CaseSpace(toy.schemes, toy.parameters, toy.scenarios, f"{TOY_FILE}:{fn}")


def four_cases(fn: str = "sleep_case", **extra) -> dict:
    """A 4-case grid table: 2 schemes x 2 seeds, 0.1 s per case."""
    return {"name": "four", "scenarios": ["three_obstacles"], "schemes": ["dt", "no_comm"], "seeds": 2,
            "fixed": {"toy.sleep_s": 0.1, "twin.sync_every": 5}, **extra}


def by_id(folder: Path) -> dict[str, dict]:
    lines = [json.loads(x) for x in (folder / RESULTS).read_text().splitlines()]
    ids = [x["id"] for x in lines]
    assert len(ids) == len(set(ids)), "a case id appears more than once"
    return {x["id"]: x for x in lines}


# ------------------------------------------------------------------ execution

def test_two_workers_give_the_results_of_one(tmp_path):
    grid = parse_grid(four_cases(), toy)
    one = run_batch(grid, tmp_path / "one", workers=1)
    two = run_batch(grid, tmp_path / "two", workers=2)
    assert one.complete and two.complete and one.ran == two.ran == 4 and one.failed == two.failed == 0
    r1, r2 = by_id(tmp_path / "one"), by_id(tmp_path / "two")
    assert set(r1) == set(r2) == {c["id"] for c in grid.cases()}
    for cid, line in r1.items():
        assert line["status"] == r2[cid]["status"] == "ok"
        assert line["result"] == r2[cid]["result"]
        assert line["result"] == {"metrics": batch_toy.metrics_of(line["case"])["metrics"]}  # record = metrics
    assert {x["pid"] for x in r1.values()} == {os.getpid()}  # workers=1 runs in-process
    assert os.getpid() not in {x["pid"] for x in r2.values()}
    grid_json = json.loads((tmp_path / "two" / GRID_JSON).read_text())
    assert [c["id"] for c in grid_json["cases"]] == [c["id"] for c in grid.cases()]


def test_a_failing_case_is_recorded_and_the_others_complete(tmp_path):
    grid = parse_grid({**four_cases("failing_case"), "schemes": ["dt"], "seeds": 4}, space("failing_case"))
    assert [c["seed"] for c in grid.cases()] == [0, 1, 2, 3]  # the second case (seed 1) raises
    report = run_batch(grid, tmp_path, workers=2)
    assert report.complete and report.failed == 1
    lines = by_id(tmp_path)
    bad = [x for x in lines.values() if x["status"] == "error"]
    assert len(bad) == 1 and bad[0]["case"]["seed"] == 1 and "result" not in bad[0]
    assert bad[0]["error"] == "ValueError: toy failure for seed 1"
    assert "Traceback" in bad[0]["traceback"] and "failing_case" in bad[0]["traceback"]
    assert sorted(x["case"]["seed"] for x in lines.values() if x["status"] == "ok") == [0, 2, 3]
    again = run_batch(grid, tmp_path, workers=2)  # errors are not retried by default
    assert again.ran == 0 and again.skipped == 4 and again.failed == 1
    retried = run_batch(grid, tmp_path, workers=1, retry_failed=True)
    assert retried.ran == 1 and retried.failed == 1
    raw = (tmp_path / RESULTS).read_text().splitlines()
    assert len(raw) == 5 and json.loads(raw[-1])["case"]["seed"] == 1
    assert read_results(tmp_path)[bad[0]["id"]]["status"] == "error"
    assert main([str(_write_grid(tmp_path / "g.toml", four_cases())), "--out", str(tmp_path / "cli"),
                 "--space", str(TOY_FILE), "--case-fn", f"{TOY_FILE}:failing_case", "--workers", "1",
                 "--quiet"]) == 1  # some case failed -> exit 1


def test_progress_lines_show_done_failed_and_resumed(tmp_path):
    grid = parse_grid({**four_cases("failing_case"), "schemes": ["dt"], "seeds": 4}, space("failing_case"))
    out = io.StringIO()  # not a terminal: one line per 10 % step crossed (here: every case)
    run_batch(grid, tmp_path, workers=1, progress=out)
    lines = out.getvalue().splitlines()
    assert [line.split()[1] for line in lines] == ["1/4", "2/4", "3/4", "4/4"]
    assert lines[1].endswith("1 failed, 0 running") and lines[-1].startswith("four: 4/4 cases (100%)")
    again = io.StringIO()
    run_batch(grid, tmp_path, workers=1, progress=again)
    (line,) = again.getvalue().splitlines()
    assert line.startswith("four: 4/4 cases (100%)") and line.endswith("4 resumed, 1 failed, 0 running")


def test_a_worker_that_dies_costs_only_its_own_case(tmp_path):
    grid = parse_grid({**four_cases(), "schemes": ["dt"], "seeds": 6, "fixed": {"toy.sleep_s": 0.05}},
                      space("crashing_case"))
    report = run_batch(grid, tmp_path, workers=2)  # seed 1 kills its worker while 3 other cases are in flight
    assert report.complete and report.failed == 1
    lines = by_id(tmp_path)
    assert [x["case"]["seed"] for x in lines.values() if x["status"] == "error"] == [1]
    assert "worker process died" in next(x["error"] for x in lines.values() if x["status"] == "error")


def test_sigint_stops_cleanly_and_a_rerun_resumes(tmp_path):
    log = tmp_path / "started.log"
    table = {"name": "count", "scenarios": ["toy"], "schemes": ["dt"], "seeds": 8,
             "fixed": {"toy.sleep_s": 0.4, "toy.log": str(log)}}
    grid_file = _write_grid(tmp_path / "count.toml", table)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "aam_mujoco.cli.app", "batch", str(grid_file), "--workers", "2", "--out", str(out),
           "--space", str(TOY_FILE), "--case-fn", f"{TOY_FILE}:counting_case"]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    results = out / RESULTS
    deadline = time.monotonic() + 30
    while not (results.exists() and results.read_text().count("\n") >= 1):
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err
    assert "interrupted" in err
    first = by_id(out)
    assert 1 <= len(first) < 8 and all(x["status"] == "ok" for x in first.values())

    rerun = subprocess.run(cmd + ["--quiet"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)
    assert rerun.returncode == 0, rerun.stderr
    final = by_id(out)  # asserts each id exactly once
    grid = load_grid(grid_file, space("counting_case"))
    assert set(final) == {c["id"] for c in grid.cases()}
    for cid in first:
        assert final[cid] == first[cid]  # untouched
    starts = [line.split()[0] for line in log.read_text().splitlines()]
    for cid in first:
        assert starts.count(cid) == 1  # finished cases were not recomputed
    assert set(starts) == set(final)


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray is not installed (extra 'distributed')")
def test_ray_backend_gives_the_same_results(tmp_path):
    import ray

    grid = parse_grid(four_cases(), toy)
    run_batch(grid, tmp_path / "local", workers=1)
    report = run_batch(grid, tmp_path / "ray", workers=2, backend="ray")  # starts (and stops) a local Ray
    assert report.complete and report.failed == 0
    assert not ray.is_initialized()
    local, remote = by_id(tmp_path / "local"), by_id(tmp_path / "ray")
    assert set(local) == set(remote)
    assert all(local[i]["result"] == remote[i]["result"] for i in local)
    assert os.getpid() not in {x["pid"] for x in remote.values()}


def test_results_lines_stay_whole_with_concurrent_writers(tmp_path):
    path = tmp_path / RESULTS
    ctx = multiprocessing.get_context("spawn")
    procs = [ctx.Process(target=_writer, args=(str(path), w, 60)) for w in range(4)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(60)
        assert p.exitcode == 0
    raw = path.read_bytes()
    assert raw.endswith(b"\n")
    lines = [json.loads(x) for x in raw.splitlines()]  # every line is a whole JSON object
    assert len(lines) == 240
    for w in range(4):
        mine = [x for x in lines if x["writer"] == w]
        assert sorted(x["n"] for x in mine) == list(range(60))
        assert all(x["pad"] == "x" * x["size"] for x in mine)


def _writer(path: str, writer: int, count: int) -> None:
    for n in range(count):
        size = 1000 + (writer * 7919 + n * 104729) % 90_000  # lines up to ~90 kB, beyond a pipe buffer
        append_jsonl(path, {"id": f"{writer}-{n}", "status": "ok", "writer": writer, "n": n, "size": size,
                            "pad": "x" * size})


# ------------------------------------------------------------------ grids

def _write_grid(path: Path, table: dict) -> Path:
    def value(v):
        return json.dumps(v) if not isinstance(v, dict) else "{" + ", ".join(f"{k} = {value(x)}"
                                                                               for k, x in v.items()) + "}"

    lines = [f"{k} = {value(v)}" for k, v in table.items() if k not in ("sweep", "fixed")]
    for section in ("sweep", "fixed"):
        if section in table:
            lines.append(f"[{section}]")
            lines += [f"{json.dumps(k)} = {value(v)}" for k, v in table[section].items()]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_grid_expands_the_cartesian_product_with_stable_ids(tmp_path):
    text = """
name = "schemes"
scenarios = ["three_obstacles", "five_obstacles"]
schemes = ["dt", "predetermined", "no_comm"]
seeds = {start = 100, count = 3}
record = ["metrics"]
[sweep]
twin.sync_every = [5, 10, 15]
[fixed]
"sim.layers" = 5
"sim.thickness_m" = 5
"""
    path = tmp_path / "schemes.toml"
    path.write_text(text)
    grid = load_grid(path, toy)
    cases = grid.cases()
    assert len(cases) == 2 * 3 * 3 * 3
    assert {c["seed"] for c in cases} == {100, 101, 102}
    assert len({c["id"] for c in cases}) == len(cases)
    assert all(c["params"]["sim.thickness_m"] == 5.0 and isinstance(c["params"]["sim.thickness_m"], float)
               for c in cases)
    assert cases[0] == {"id": cases[0]["id"], "scenario": "three_obstacles", "scheme": "dt", "seed": 100,
                        "params": {"sim.layers": 5, "sim.thickness_m": 5.0, "twin.sync_every": 5}}
    # the id hashes the content only: same case in another grid (other order, float written as 5.0) -> same id
    other = parse_grid({"scenarios": ["five_obstacles", "three_obstacles"], "schemes": ["no_comm", "dt"],
                        "seeds": [101, 100], "sweep": {"twin.sync_every": [15, 5]},
                        "fixed": {"sim.thickness_m": 5.0, "sim.layers": 5}}, toy)
    assert {c["id"] for c in other.cases()} < {c["id"] for c in cases}
    assert case_id(cases[0]) == cases[0]["id"]
    assert parse_grid({**four_cases(), "seeds": [3, 1]}, toy).seeds == (3, 1)
    winds = parse_grid({**four_cases(), "sweep": {"disturbances.wind": [[0, 0, 0], [5.0, 0, 0]]}}, toy).cases()
    assert [c["params"]["disturbances.wind"] for c in winds[:4:2]] == [[0, 0, 0], [5.0, 0, 0]]
    with pytest.raises(GridError, match=r"\[sweep\] 'disturbances.wind': expected list, got float 5.0"):
        parse_grid({**four_cases(), "sweep": {"disturbances.wind": [5.0]}}, toy)
    assert parse_grid(four_cases(), toy).seeds == (0, 1)


@pytest.mark.parametrize("change, entry, allowed", [
    ({"scenarios": ["nowhere"]}, "scenarios", "three_obstacles, five_obstacles, toy"),
    ({"schemes": ["dt", "telepathy"]}, "schemes", "fixed, dqn, dt, predetermined, no_comm"),
    ({"sweep": {"sim.layerz": [1, 2]}}, "[sweep] 'sim.layerz'", "sim.atoms_per_layer (int)"),
    ({"fixed": {"wind.speed": 3.0}}, "[fixed] 'wind.speed'", "twin.sync_every (int)"),
    ({"colour": "red"}, "'colour'", "name, description, scenarios, schemes, seeds, record, sweep, fixed"),
    ({"sweep": {"twin.sync_every": ["5", "10"]}}, "[sweep] 'twin.sync_every'", "expected int, got str"),
    ({"fixed": {"sim.layers": 5.5}}, "[fixed] 'sim.layers'", "expected int, got float"),
    ({"fixed": {"sim.thickness_m": True}}, "[fixed] 'sim.thickness_m'", "expected float, got bool"),
    ({"seeds": "ten"}, "seeds", "a list of integers"),
    ({"seeds": 0}, "seeds", "count must be >= 1"),
    ({"sweep": {"twin.sync_every": 5}}, "[sweep] 'twin.sync_every'", "put a single value under [fixed]"),
    ({"sweep": {"twin.sync_every": [5]}, "fixed": {"twin.sync_every": 5}}, "[fixed]", "one section only"),
    ({"record": []}, "record", "'all' (the whole result)"),
    ({"name": "../up"}, "name", "letters, digits"),
    ({"schemes": "dt", "scenarios": 3}, "scenarios", "allowed values: three_obstacles"),
])
def test_bad_grids_fail_before_any_case_with_file_entry_and_allowed_values(tmp_path, change, entry, allowed):
    path = _write_grid(tmp_path / "bad.toml", {**four_cases("counting_case"), **change})
    with pytest.raises(GridError) as info:
        load_grid(path, space("counting_case"))
    message = str(info.value)
    assert isinstance(info.value, ValueError)
    assert message.startswith(f"{path}: {entry}:"), message
    assert allowed in message, message
    assert main([str(path), "--space", str(TOY_FILE), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    assert not (tmp_path / "out").exists()  # nothing ran, nothing was written


def test_resume_into_a_folder_of_another_grid_is_refused(tmp_path):
    run_batch(parse_grid(four_cases(), toy), tmp_path, workers=1)
    changed = parse_grid({**four_cases(), "schemes": ["dt", "fixed"]}, toy)
    with pytest.raises(GridError, match=r"schemes: \['dt', 'no_comm'\] \(in the folder\) != \['dt', 'fixed'\]"):
        run_batch(changed, tmp_path, workers=1)
    assert len(by_id(tmp_path)) == 4


def test_record_keeps_the_named_paths_and_lists_missing_ones(tmp_path):
    grid = parse_grid(four_cases(record=["metrics.sum_rate", "metrics.separation.min", "metrics.nope"],
                                 seeds=1, schemes=["dt"]), toy)
    run_batch(grid, tmp_path / "some", workers=1)
    (line,) = by_id(tmp_path / "some").values()
    full = batch_toy.metrics_of(line["case"])
    assert line["result"] == {"metrics": {"sum_rate": full["metrics"]["sum_rate"],
                                          "separation": {"min": full["metrics"]["separation"]["min"]}}}
    assert line["missing"] == ["metrics.nope"]
    run_batch(parse_grid(four_cases(record=["all"], seeds=1, schemes=["dt"]), toy), tmp_path / "all", workers=1)
    (line,) = by_id(tmp_path / "all").values()
    assert line["result"] == full and "missing" not in line
    assert set(line) >= {"id", "status", "case", "result", "wall_s", "pid", "host", "started"}


# ------------------------------------------------------------------ statistics

def test_flatten_numeric():
    flat = flatten_numeric({"a": 1, "b": {"c": 2.5, "d": [1, 2, 3], "e": [[1, 2], [3, 5]]}, "f": True, "g": "x",
                            "h": None, "i": [], "j": [{"k": 1}], "l": float("nan")})
    assert flat == {"a": 1.0, "b.c": 2.5, "b.d": 2.0, "b.e": 2.75, "f": 1.0}


def test_summary_matches_hand_computed_statistics(tmp_path):
    values = {("dt", 5): [1.0, 2.0, 3.0, 4.0], ("dt", 10): [10.0, 12.0, 17.0],
              ("no_comm", 5): [0.5, 0.5, 2.0, 3.0]}
    seed = 0
    for (scheme, sync), xs in values.items():
        for x in xs:
            case = {"scenario": "toy", "scheme": scheme, "seed": seed, "params": {"twin.sync_every": sync,
                                                                                   "sim.layers": 5}}
            case["id"] = case_id(case)
            append_jsonl(tmp_path / RESULTS, {"id": case["id"], "status": "ok", "case": case,
                                              "result": {"metrics": {"rate": x, "per_slot": [x, 3 * x],
                                                                     "name": "s"}}})
            seed += 1
    case = {"scenario": "toy", "scheme": "dt", "seed": 99, "params": {"twin.sync_every": 10, "sim.layers": 5}}
    case["id"] = case_id(case)
    append_jsonl(tmp_path / RESULTS, {"id": case["id"], "status": "error", "case": case, "error": "E: x"})
    rows = {(r.scheme, dict(r.setting)["twin.sync_every"], r.metric): r for r in summarize(tmp_path)}
    assert set(rows) == {(s, k, m) for s, k in values for m in ("metrics.rate", "metrics.per_slot")}
    for (scheme, sync), xs in values.items():
        for metric, ys in (("metrics.rate", xs), ("metrics.per_slot", [2 * x for x in xs])):
            r = rows[(scheme, sync, metric)]
            t = {4: 3.182446305284263, 3: 4.302652729749464}[len(ys)]  # t_{0.975, n-1}
            half = t * statistics.stdev(ys) / math.sqrt(len(ys))
            assert r.n == len(ys) and r.mean == pytest.approx(statistics.fmean(ys))
            assert r.std == pytest.approx(statistics.stdev(ys))
            assert (r.ci_low, r.ci_high) == (pytest.approx(r.mean - half), pytest.approx(r.mean + half))
            assert r.cases_failed == (1 if (scheme, sync) == ("dt", 10) else 0)
    path = write_summary(tmp_path)
    assert path == tmp_path / SUMMARY
    table = list(csv.DictReader(path.open()))
    assert list(table[0]) == ["scenario", "scheme", "twin.sync_every", "metric", "n", "mean", "std", "ci95_low",
                              "ci95_high", "cases_ok", "cases_failed", "cases_diverged"]  # sim.layers: no column
    row = next(r for r in table if r["scheme"] == "dt" and r["twin.sync_every"] == "5" and r["metric"] ==
               "metrics.rate")
    assert float(row["mean"]) == 2.5 and float(row["ci95_high"]) == pytest.approx(2.5 + 3.182446305284263 *
                                                                                   math.sqrt(5 / 3) / 2)


def test_summarize_command_after_a_batch(tmp_path, capsys):
    grid_file = _write_grid(tmp_path / "g.toml", {**four_cases(), "sweep": {"sim.layers": [2, 3]}, "seeds": 3,
                                                  "schemes": ["dt"], "fixed": {"toy.sleep_s": 0.0}})
    out = tmp_path / "out"
    assert main([str(grid_file), "--space", str(TOY_FILE), "--out", str(out), "--workers", "1", "--quiet"]) == 0
    assert main(["summarize", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "metrics.sum_rate" in printed and "sim.layers=2" in printed
    table = list(csv.DictReader((out / SUMMARY).open()))
    lines = by_id(out).values()
    for layers in (2, 3):
        xs = [x["result"]["metrics"]["collisions"] for x in lines if x["case"]["params"]["sim.layers"] == layers]
        row = next(r for r in table if r["sim.layers"] == str(layers) and r["metric"] == "metrics.collisions")
        assert int(row["n"]) == 3 and float(row["mean"]) == pytest.approx(statistics.fmean(xs))
    assert main(["summarize"]) == 2 and main(["summarize", str(tmp_path / "nothing")]) == 2
