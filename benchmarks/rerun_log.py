"""Writing the Rerun recording of a flight record (aam_mujoco.viz.rerun_log.write_rerun, every series as columns)
for 100 eVTOLs over 30 s at 20 Hz, against the baseline measured in the same run: the eVTOL poses and trail
alone logged row by row (one `rr.log` per eVTOL and sample, the way a per-step logger writes them).

The record is synthetic (tests/helpers/records.py: the fleet100 scenario's lanes flown at entry speed), the shape
of a real one (schema 1); the writer reads nothing else. Run from the repository root:

    python benchmarks/rerun_log.py [--quick] [--json] [--seconds 30]
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import rerun as rr

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))   # the repository root: tests.helpers

from aam_mujoco.viz.rerun_log import TIMELINE, airframe_box, write_rerun  # noqa: E402
from tests.helpers.records import synthetic_record  # noqa: E402

SCENARIO = str(Path(__file__).resolve().parent / "scenarios" / "fleet100.toml")


def row_by_row(ds, path: Path) -> float:
    """Seconds to log the poses and trail points of `ds` one `rr.log` per eVTOL and sample into `path`."""
    pos = ds["position"].values.astype(np.float32)
    quat = ds["attitude"].values[:, :, [1, 2, 3, 0]]
    t0 = time.perf_counter()
    rec = rr.RecordingStream("aam-bench", recording_id="rows")
    rec.save(path)
    for i, t in enumerate(ds["time"].values):
        rec.set_time(TIMELINE, duration=float(t))
        for m in range(pos.shape[1]):
            rec.log(f"world/evtols/{m}", rr.Transform3D(translation=pos[i, m], quaternion=quat[i, m]))
        rec.log("world/trails", rr.Points3D(pos[i]))
    rec.flush()
    rec.disconnect()
    return time.perf_counter() - t0


def columnar(ds, path: Path) -> float:
    """Seconds of write_rerun(ds, path): the whole recording, every series as columns."""
    t0 = time.perf_counter()
    write_rerun(ds, path)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="a 10 s record (under a minute)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--seconds", type=float, default=30.0, help="flight seconds of the record")
    args = ap.parse_args()
    seconds = 10.0 if args.quick else args.seconds
    ds = synthetic_record(SCENARIO, seconds=seconds, slot_s=2.0)
    airframe_box()  # the asset's compile and the imports, once, untimed (as in any process after its first call)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        write_rerun(synthetic_record(seconds=1.0), folder / "warm.rrd")
        best = min(columnar(ds, folder / "flight.rrd") for _ in range(3))
        size = (folder / "flight.rrd").stat().st_size
        base = row_by_row(ds, folder / "rows.rrd")
    out = {"machine": f"{platform.machine()} {platform.processor() or ''}".strip(), "rerun_sdk": rr.__version__,
           "evtols": ds.sizes["evtol"], "samples": ds.sizes["time"], "seconds": seconds,
           "columnar_s": best, "rrd_mb": size / 1e6, "row_by_row_poses_s": base,
           "row_by_row_over_columnar": base / best}
    if args.json:
        print(json.dumps(out))
        return
    print(f"record: {out['evtols']} eVTOLs, {out['samples']} samples ({seconds:g} s at 20 Hz), rerun-sdk "
          f"{out['rerun_sdk']}")
    print(f"  write_rerun (everything, columns, best of 3)   {best:7.3f} s   {size / 1e6:6.1f} MB")
    print(f"  baseline: poses and trail only, row by row     {base:7.3f} s   ({base / best:.1f}x the whole columnar "
          "write)")


if __name__ == "__main__":
    main()
