"""The Rerun recording of a flight record, read back through Rerun's own reader (rerun.chunk.RrdReader): one entity
per eVTOL and obstacle, the logged poses equal the record's (to float32, Rerun's storage), the spheres appear when
the record says, the filter arrows, station links, plots and events against values computed here, bad records
refused with one line."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("rerun")

from rerun.chunk import RrdReader  # noqa: E402

from aam_mujoco.util.io import OutputPathError  # noqa: E402
from aam_mujoco.viz.rerun_log import (  # noqa: E402
    TIMELINE,
    RecordError,
    RerunOptions,
    airframe_box,
    check_record,
    event_line,
    rate_colours,
    write_rerun,
)
from tests.helpers import records  # noqa: E402

BOX = RerunOptions(airframe_half_size=(4.0, 4.0, 1.3))  # skips compiling the asset where the box is not the point


def _read(path) -> dict[str, list]:
    """Entity path -> its chunks."""
    out: dict[str, list] = {}
    for chunk in RrdReader(path).stream():
        out.setdefault(chunk.entity_path, []).append(chunk)
    return out


def _rows(chunks: dict, entity: str, component: str, static: bool = False) -> tuple[np.ndarray, list[np.ndarray]]:
    """(times s (K,), one array per row) of `component` logged at `entity` on the sim_time timeline, time-sorted."""
    times, rows = [], []
    for chunk in chunks[entity]:
        batch = chunk.to_record_batch()
        if chunk.is_static != static or component not in batch.schema.names:
            continue
        if not static:
            times += (np.asarray(batch.column(TIMELINE).cast("int64").to_numpy()) / 1e9).tolist()
        rows += [np.array(r) for r in batch.column(component).to_pylist()]
    order = np.argsort(times, kind="stable") if times else np.arange(len(rows))
    return np.asarray(times)[order] if times else np.zeros(0), [rows[i] for i in order]


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    ds = records.synthetic_record()
    path = tmp_path_factory.mktemp("rerun") / "flight.rrd"
    assert write_rerun(ds, path, BOX) == path
    return ds, _read(path)


def test_one_entity_path_per_evtol_and_per_obstacle(written) -> None:
    ds, chunks = written
    evtols = {p for p in chunks if re.fullmatch(r"/world/evtols/\d+", p)}
    obstacles = {p for p in chunks if re.fullmatch(r"/world/obstacles/[^/]+", p)}
    assert evtols == {f"/world/evtols/{m}" for m in range(ds.sizes["evtol"])}
    assert obstacles == {f"/world/obstacles/{name}" for name in ds["obstacle"].values.tolist()}


def test_logged_poses_equal_the_records_at_every_time(written) -> None:
    ds, chunks = written
    pos, quat = ds["position"].values, ds["attitude"].values
    for m in range(ds.sizes["evtol"]):
        times, trans = _rows(chunks, f"/world/evtols/{m}", "Transform3D:translation")
        _, rot = _rows(chunks, f"/world/evtols/{m}", "Transform3D:quaternion")
        np.testing.assert_array_equal(np.round(times * 1e9), np.round(ds["time"].values * 1e9))
        np.testing.assert_array_equal(np.stack(trans)[:, 0], pos[:, m].astype(np.float32))
        np.testing.assert_array_equal(np.stack(rot)[:, 0], quat[:, m][:, [1, 2, 3, 0]])  # Rerun: x, y, z, w
    _, trail = _rows(chunks, "/world/trails", "Points3D:positions")
    np.testing.assert_array_equal(np.stack(trail), pos.astype(np.float32))


def test_an_obstacle_sphere_appears_when_the_record_says_and_moves_with_its_centre(written) -> None:
    ds, chunks = written
    last = ds["obstacle"].values.tolist()[-1]
    times, spheres = _rows(chunks, f"/world/obstacles/{last}/sphere", "Ellipsoids3D:half_sizes")
    first = ds["time"].values[ds["time"].values >= records.APPEARS][0]
    assert times.tolist() == [0.0, pytest.approx(first)]
    assert spheres[0].size == 0                                                 # absent until it appears
    np.testing.assert_array_equal(spheres[1], np.full((1, 3), ds["obstacle_radius"].values[-1], np.float32))
    _, centres = _rows(chunks, f"/world/obstacles/{last}", "Transform3D:translation")
    np.testing.assert_array_equal(np.stack(centres)[:, 0], ds["obstacle_position"].values[:, -1].astype(np.float32))


def test_filter_arrows_are_the_corrections_where_the_filter_acted(written) -> None:
    ds, chunks = written
    times, vectors = _rows(chunks, "/world/filter", "Arrows3D:vectors")
    _, origins = _rows(chunks, "/world/filter", "Arrows3D:origins")
    t = ds["time"].values
    on = (t >= records.CORRECTION_FROM) & (t < records.CORRECTION_TO)
    assert [len(v) for v in vectors] == on.astype(int).tolist()
    for i in np.flatnonzero(on):
        np.testing.assert_allclose(vectors[i][0], BOX.arrow_scale_s2 * records.CORRECTION, rtol=1e-6, atol=1e-6)
        np.testing.assert_array_equal(origins[i][0], ds["position"].values[i, records.CORRECTED].astype(np.float32))


def test_station_links_end_at_each_evtol_coloured_by_its_slots_rate(written) -> None:
    ds, chunks = written
    _, strips = _rows(chunks, "/world/links/0", "LineStrips3D:strips")
    _, colours = _rows(chunks, "/world/links/0", "LineStrips3D:colors")
    rate, starts, t = ds["rate"].values, ds["slot_start"].values, ds["time"].values
    for i in (0, 25, len(t) - 1):
        slot = max(k for k in range(len(starts)) if starts[k] <= t[i])       # the slot that holds t[i]
        ends = np.array([s[1] for s in strips[i]])
        np.testing.assert_array_equal(ends, ds["position"].values[i].astype(np.float32))
        want = rate_colours(rate[slot], rate.max())
        np.testing.assert_array_equal(colours[i], (want.astype(np.uint32) << np.uint32([24, 16, 8, 0])).sum(axis=1))


def test_rate_colours_run_from_red_to_green() -> None:
    out = rate_colours(np.array([0.0, 0.5, 1.0, 2.0, np.nan]), top=1.0)
    assert out[0].tolist() == [255, 0, 38, 255] and out[1].tolist() == [255, 255, 38, 255]
    assert out[2].tolist() == out[3].tolist() == [0, 255, 38, 255] and out[4].tolist() == out[0].tolist()
    assert rate_colours(np.array([0.0, 0.0]), top=0.0).tolist() == [[255, 0, 38, 255]] * 2   # every rate 0


def test_deviation_plot_is_the_distance_to_the_straight_centreline(written) -> None:
    ds, chunks = written
    _, rows = _rows(chunks, "/plots/deviation", "Scalars:scalars")
    pos = ds["position"].values  # three_obstacles: the centreline is y = 0, z = 100 m
    np.testing.assert_allclose(np.stack(rows), np.hypot(pos[..., 1], pos[..., 2] - 100.0), rtol=1e-12, atol=1e-9)


def test_separation_plot_is_the_brute_force_nearest_neighbour(written) -> None:
    ds, chunks = written
    _, rows = _rows(chunks, "/plots/separation", "Scalars:scalars")
    pos = ds["position"].values
    m = pos.shape[1]
    brute = [[min(math.dist(p[a], p[b]) for b in range(m) if b != a) for a in range(m)] for p in pos]
    np.testing.assert_allclose(np.stack(rows), brute, rtol=1e-12)


def test_gain_rate_and_filter_plots_hold_the_records_series(written) -> None:
    ds, chunks = written
    times, gains = _rows(chunks, "/plots/gains/k_sep", "Scalars:scalars")
    np.testing.assert_array_equal(times, ds["slot_start"].values)
    np.testing.assert_array_equal(np.stack(gains), ds["gains"].values[:, :, 1])
    np.testing.assert_array_equal(np.stack(_rows(chunks, "/plots/rate", "Scalars:scalars")[1]), ds["rate"].values)
    _, activity = _rows(chunks, "/plots/filter/activity", "Scalars:scalars")
    activity = np.stack(activity)
    np.testing.assert_array_equal(activity[:, 0], (ds["filter_correction"].values > 0).sum(axis=1))
    assert activity[:, 1].sum() == 1                                            # the one fallback sample


def test_events_are_text_log_entries_at_their_times(written) -> None:
    _, chunks = written
    times, text = _rows(chunks, "/events", "TextLog:text")
    _, level = _rows(chunks, "/events", "TextLog:level")
    assert times.tolist() == [e["time"] for e in records.EVENTS]
    assert [str(x[0]) for x in text] == ["contact: vehicle 0, other sphere1, closing_speed_mps 2.5",
                                      "arrival: vehicle 2"]
    assert [str(x[0]) for x in level] == ["WARN", "INFO"]
    assert event_line({"kind": "sync", "time": "soon"}) == (0.0, "sync", "INFO")


def test_the_tube_rings_lie_on_the_corridor_wall(written) -> None:
    _, chunks = written
    _, rings = _rows(chunks, "/world/corridor/rings", "LineStrips3D:strips", static=True)
    points = np.concatenate([np.array(r.tolist(), dtype=float) for r in rings[0]])
    assert len(rings[0]) == math.ceil(1600.0 / BOX.ring_spacing_m) + 1          # a ring every 100 m of 1600 m
    np.testing.assert_allclose(np.hypot(points[:, 1], points[:, 2] - 100.0), 150.0, rtol=1e-6)
    assert points[:, 0].min() == pytest.approx(-800.0) and points[:, 0].max() == pytest.approx(800.0)


def test_a_record_without_rates_draws_grey_links_and_no_rate_plot(tmp_path) -> None:
    path = tmp_path / "nocomm.rrd"
    write_rerun(records.synthetic_record(comm=False, seconds=1.0), path, BOX)
    chunks = _read(path)
    assert "/plots/rate" not in chunks and "/plots/power" not in chunks
    _, colours = _rows(chunks, "/world/links/0", "LineStrips3D:colors")
    assert {int(c) for row in colours for c in row} == {0x969696FF}


def test_bad_records_are_refused_with_one_line(tmp_path) -> None:
    ds = records.synthetic_record(seconds=0.5)
    cases = {"schema_version 2": ds.assign_attrs(schema_version=2), "lacks filter_correction, gains":
             ds.drop_vars(["filter_correction", "gains"]), "has dims ('evtol', 'time')":
             ds.assign(filter_fallback=ds["filter_fallback"].transpose())}
    for text, bad in cases.items():
        with pytest.raises(RecordError, match=re.escape(text)) as err:
            check_record(bad)
        assert "\n" not in str(err.value)
    broken = ds.assign_attrs(scenario_toml="[corridor\n")
    with pytest.raises(RecordError, match="does not give a scenario"):
        write_rerun(broken, tmp_path / "broken.rrd", BOX)
    assert list(tmp_path.iterdir()) == []                                       # nothing left, not even a temporary
    (tmp_path / "folder.rrd").mkdir()
    with pytest.raises(OutputPathError, match="is a folder"):
        write_rerun(ds, tmp_path / "folder.rrd", BOX)


def test_options_are_checked() -> None:
    for bad in ({"trail_s": 0.0}, {"ring_points": 2}, {"arrow_scale_s2": math.inf}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            RerunOptions(**bad)


_MJCF = """<mujoco><worldbody><body name="craft" pos="5 5 5" quat="0.7071068 0.7071068 0 0"><freejoint/>
  <geom type="box" size="1 0.5 0.2" pos="0.5 0 0" euler="0 0 90"/>
  <body pos="0 0 1"><geom type="sphere" size="0.3"/></body>
  <geom type="sphere" size="0.1" pos="9 9 9" contype="0" conaffinity="0"/>
</body></worldbody></mujoco>"""


def test_airframe_box_bounds_the_collision_geoms_in_the_body_frame() -> None:
    mujoco = pytest.importorskip("mujoco")
    half, centre = airframe_box(mujoco.MjModel.from_xml_string(_MJCF), "craft")
    # the box turned 90 deg: x in [0, 1], y in [-1, 1], z in [-0.2, 0.2]; the child's sphere: z in [0.7, 1.3]
    np.testing.assert_allclose(half, [0.65, 1.0, 0.75], atol=1e-6)
    np.testing.assert_allclose(centre, [0.35, 0.0, 0.55], atol=1e-6)
    shipped_half, _ = airframe_box()
    assert 3.0 < shipped_half[0] < 6.0 and shipped_half[2] < shipped_half[0]   # about 8 m across, flatter than wide


def test_importing_viz_does_not_import_rerun() -> None:
    code = "import sys, aam_mujoco.viz, aam_mujoco.viz.rerun_log; assert 'rerun' not in sys.modules, 'rerun'"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_the_events_json_attribute_must_be_json(tmp_path) -> None:
    ds = records.synthetic_record(seconds=0.5).assign_attrs(events_json="{not json")
    with pytest.raises(RecordError, match="events_json"):
        write_rerun(ds, tmp_path / "x.rrd", BOX)
    assert json.loads(records.synthetic_record(seconds=0.5).attrs["events_json"]) == records.EVENTS
