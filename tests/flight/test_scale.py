"""Fleet scale: the 100-eVTOL benchmark scenario (grid formation), and the Ray scale-out path on a two-node cluster."""

from __future__ import annotations

import dataclasses
import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from aam_mujoco.flight.runner import run
from aam_mujoco.scenario import ScenarioError, load

ROOT = Path(__file__).resolve().parents[2]
FLEET = ROOT / "benchmarks" / "scenarios" / "fleet100.toml"


def test_fleet_scenario_is_a_ten_by_ten_grid():
    scenario = load(FLEET)
    assert scenario.platoon.count == 100 and scenario.platoon.formation == "grid"
    assert scenario.sim.antennas == 100 and scenario.sim.atoms_per_layer >= 100
    entry, exit_ = scenario.entry_exit()
    rows = np.round(entry[:, 0] - entry[:, 0].min(), 6)
    assert sorted(set(rows.tolist())) == [30.0 * r for r in range(10)]
    assert np.all(np.ptp(entry[:10, 1:], axis=0) == [270.0, 0.0])
    np.testing.assert_allclose(exit_[:, 0], 450.0)
    gaps = np.linalg.norm(entry[:, None] - entry[None], axis=2) + np.eye(100) * 1e9
    assert gaps.min() == pytest.approx(30.0)


def test_grid_too_wide_for_the_corridor_is_refused_naming_the_field():
    scenario = load(FLEET)
    narrow = dataclasses.replace(scenario.corridor, radius=120.0)
    with pytest.raises(ScenarioError, match=r"platoon\.spacing: .* outside the corridor radius 120 m.*grid of 100"):
        scenario.replace(corridor=narrow)


@pytest.mark.slow
def test_hundred_evtols_fly_to_the_end_without_contact_and_render(tmp_path):
    """The whole fleet100 flight headless with its video (small frames): every eVTOL arrives, no contact."""
    scenario = load(FLEET)
    scenario = scenario.replace(render=dataclasses.replace(scenario.render, width=320, height=180, fps=10))
    video = tmp_path / "fleet100.mp4"
    result = run(scenario, comm=False, video=video)
    m = result.metrics
    assert result.status == "ok" and m["collisions"] == 0 and all(m["arrived"])
    assert m["min_separation_m"] > scenario.platoon.safety_separation
    assert m["time_outside_corridor_s"] == 0.0
    assert video.stat().st_size > 10_000


@pytest.mark.slow
@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray is not installed (extra 'distributed')")
def test_two_node_ray_cluster_gives_the_local_results(tmp_path):
    """`backend="ray", address=...` on a two-node ray.cluster_utils.Cluster: the same results as the local backend."""
    import ray
    from ray.cluster_utils import Cluster

    sys.path.insert(0, str(ROOT / "tests"))
    from aam_mujoco.batch import run_batch
    from aam_mujoco.batch.grid import parse_grid
    from tests.batch.test_driver import by_id, four_cases, toy

    grid = parse_grid(four_cases(), toy)
    run_batch(grid, tmp_path / "local", workers=1)
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
    try:
        cluster.add_node(num_cpus=1)
        cluster.wait_for_nodes()
        report = run_batch(grid, tmp_path / "ray", workers=2, backend="ray", address=cluster.address)
        assert report.complete and report.failed == 0
        assert not ray.is_initialized()                      # the executor joined and left the cluster
    finally:
        cluster.shutdown()
    local, remote = by_id(tmp_path / "local"), by_id(tmp_path / "ray")
    assert set(local) == set(remote)
    assert all(local[i]["result"] == remote[i]["result"] for i in local)
