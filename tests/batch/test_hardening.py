"""Hardening of batches: a diverged case keeps its metrics and is counted in the summary; SIGTERM or SIGKILL to a
batch's parent leaves no worker behind and keeps every finished case."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from aam_mujoco.batch import RESULTS, run_batch, summarize, write_summary
from aam_mujoco.batch.executors import die_with_parent, run_one
from aam_mujoco.batch.grid import CaseSpace, parse_grid

ROOT = Path(__file__).resolve().parents[2]
TOY_FILE = ROOT / "tests" / "helpers" / "batch_toy.py"
toy = CaseSpace.from_module(str(TOY_FILE), f"{TOY_FILE}:diverging_case")


def _lines(out: Path) -> dict[str, dict]:
    raw = [json.loads(x) for x in (out / RESULTS).read_text().splitlines() if x.strip()]
    return {x["id"]: x for x in raw}


def test_a_diverged_case_keeps_its_metrics_and_is_counted(tmp_path) -> None:
    table = {"name": "div", "scenarios": ["toy"], "schemes": ["dt", "fixed"], "seeds": 3,
             "fixed": {"toy.sleep_s": 0.0}}
    grid = parse_grid(table, toy)
    report = run_batch(grid, tmp_path, workers=1)
    assert report.complete and report.failed == 0 and report.diverged == 2
    lines = _lines(tmp_path)
    diverged = [x for x in lines.values() if x["status"] == "diverged"]
    assert len(diverged) == 2 and all("sum_rate" in x["result"]["metrics"] for x in diverged)
    assert all(x["message"] == "toy divergence" for x in diverged)
    rows = [r for r in summarize(tmp_path) if r.metric == "metrics.sum_rate"]
    assert {(r.scheme, r.n, r.cases_ok, r.cases_failed, r.cases_diverged) for r in rows} == \
        {("dt", 2, 2, 0, 1), ("fixed", 2, 2, 0, 1)}  # statistics over the cases that flew to the end
    header = (write_summary(tmp_path, summarize(tmp_path))).read_text().splitlines()[0]
    assert header.endswith("cases_ok,cases_failed,cases_diverged")
    again = run_batch(grid, tmp_path, workers=1, retry_failed=True)
    assert again.ran == 0 and again.diverged == 2  # a divergence is a result, not a failure to retry


def test_run_one_records_the_outcome_a_case_function_reports() -> None:
    case = {"id": "x", "scenario": "toy", "scheme": "dt", "seed": 1, "params": {"toy.sleep_s": 0.0}}
    line = run_one(case, f"{TOY_FILE}:diverging_case")
    assert line["status"] == "diverged" and "metrics" in line["result"]
    assert run_one({**case, "seed": 0}, f"{TOY_FILE}:diverging_case")["status"] == "ok"


def test_run_case_turns_a_divergence_into_a_diverged_result(monkeypatch) -> None:
    import numpy as np

    import aam_mujoco.batch.cases as cases
    from aam_mujoco.flight.step import DivergenceError

    class Partial:
        slot_positions = np.zeros((2, 3, 3))
        rates = None

        def to_dict(self, series: bool = True) -> dict:
            return {"status": "diverged", "message": "boom", "metrics": {"mean_deviation_m": 3.0}}

    def fly(scenario, scheme, seed):
        raise DivergenceError("boom", Partial())

    monkeypatch.setattr(cases, "_fly", fly)
    out = cases.run_case({"scenario": "no_obstacles", "scheme": "fixed", "seed": 0, "params": {}})
    assert out["status"] == "diverged" and out["metrics"]["mean_deviation_m"] == 3.0


# ------------------------------------------------------------------------------------------------ fault tests
def _children() -> dict[int, int]:
    """pid -> parent pid of every process."""
    out = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            out[int(entry)] = int(stat.rsplit(")", 1)[1].split()[1])
    return out


def _descendants(pid: int) -> set[int]:
    parents = _children()
    found, frontier = set(), {pid}
    while frontier:
        frontier = {c for c, p in parents.items() if p in frontier} - found
        found |= frontier
    return found


def _alive(pid: int) -> bool:
    """Whether a process exists and is not a zombie."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _start_batch(tmp_path: Path, backend: str = "local") -> tuple[subprocess.Popen, Path, Path, list[str]]:
    log = tmp_path / "started.log"
    grid = tmp_path / "g.toml"
    grid.write_text(f'name = "fault"\nscenarios = ["toy"]\nschemes = ["dt"]\nseeds = 12\n'
                    f'[fixed]\n"toy.sleep_s" = 0.6\n"toy.log" = "{log}"\n')
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "aam_mujoco.cli.app", "batch", str(grid), "--workers", "2", "--out", str(out),
           "--space", str(TOY_FILE), "--case-fn", f"{TOY_FILE}:counting_case", "--quiet", "--backend", backend]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not ((out / RESULTS).exists() and (out / RESULTS).read_text().count("\n") >= 2):
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.02)
    return proc, out, log, cmd


def _wait_gone(pids: set[int], timeout: float = 10.0) -> set[int]:
    deadline = time.monotonic() + timeout
    while any(_alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.05)
    return {p for p in pids if _alive(p)}


@pytest.mark.parametrize("backend", ["local", pytest.param("ray", marks=pytest.mark.slow)])
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_killing_the_parent_leaves_no_worker_and_keeps_every_finished_case(tmp_path, sig, backend) -> None:
    if backend == "ray":
        pytest.importorskip("ray")
    proc, out, log, cmd = _start_batch(tmp_path, backend)
    workers = _descendants(proc.pid)  # local: the forkserver and the pool's workers; ray: the local Ray instance
    worker_pids = {int(line.split()[1]) for line in log.read_text().splitlines()}
    assert worker_pids and worker_pids <= workers
    before = _lines(out)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == (130 if sig == signal.SIGTERM else -signal.SIGKILL), err
    assert _wait_gone(workers) == set()  # no orphaned worker, no forkserver, nothing of Ray
    after = _lines(out)
    assert all(after[i] == before[i] for i in before)  # nothing lost or rewritten
    assert all(x["status"] == "ok" for x in after.values()) and len(after) < 12
    started_first = log.read_text().splitlines()
    rerun = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120,
                           env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert rerun.returncode == 0, rerun.stderr
    rerun_ids = [line.split()[0] for line in log.read_text().splitlines()[len(started_first):]]
    assert not set(rerun_ids) & set(after)  # every case kept by the killed run is not flown again
    assert len(_lines(out)) == 12


def test_die_with_parent_is_requested_on_linux() -> None:
    if not sys.platform.startswith("linux"):
        pytest.skip("prctl is Linux only")
    code = "from aam_mujoco.batch.executors import die_with_parent; import sys; sys.exit(0 if die_with_parent() else 1)"
    assert subprocess.run([sys.executable, "-c", code], cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)},
                          timeout=60).returncode == 0
    assert callable(die_with_parent)
