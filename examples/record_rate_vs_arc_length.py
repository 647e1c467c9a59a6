"""Plot each eVTOL's SIM rate against its arc length along the corridor, from a flight record.

    PYTHONPATH=. .venv/bin/aam run three_obstacles --record render/three.nc
    PYTHONPATH=. .venv/bin/python examples/record_rate_vs_arc_length.py render/three.nc --out render/rate_vs_s.png

The record (docs/record.md) holds the rates per slot (``rate``, (slot, evtol)) and the positions at the slot
boundaries (``slot_position``); the station serves the positions reported at the start of each slot, so slot n's
rate belongs to boundary n. The corridor comes from the scenario stored in the record (``scenario_toml``), whose
centreline gives the arc length. Needs matplotlib (the ``figures`` extra) for the plot.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import numpy as np

import aam_mujoco
from aam_mujoco.scenario import from_dict, tomllib


def rate_against_arc_length(ds) -> tuple[np.ndarray, np.ndarray]:
    """(arc length (N, M) m, rate (N, M) bit/s/Hz) of a record's slots: the rate against where it was served."""
    if "rate" not in ds:
        raise SystemExit("the record has no rates: it was flown with --no-comm")
    scenario = from_dict(tomllib.loads(ds.attrs["scenario_toml"]), with_sim=False)
    corridor = scenario.build_corridor()
    rate = ds["rate"].values
    starts = ds["slot_position"].values[: rate.shape[0]]                    # (N, M, 3): where slot n was served
    s = np.stack([corridor.closest(q).s for q in starts])
    return s, rate


def main(argv: Sequence[str] | None = None) -> None:
    """Reads the record, plots one line per eVTOL, writes the PNG."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("record", type=Path, help="a flight record written by `aam run --record`")
    p.add_argument("--out", type=Path, default=Path("render/rate_vs_arc_length.png"), help="PNG to write")
    args = p.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with aam_mujoco.open_record(args.record) as ds:
        s, rate = rate_against_arc_length(ds)
        name = ds.attrs["scenario_name"]
    fig, ax = plt.subplots(figsize=(7, 4))
    for m in range(rate.shape[1]):
        ax.plot(s[:, m], rate[:, m], marker="o", ms=3, label=f"eVTOL {m}")
    ax.set(xlabel="arc length along the corridor (m)", ylabel="SIM rate (bit/s/Hz)", title=name)
    if rate.shape[1] <= 10:
        ax.legend()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=120, bbox_inches="tight")
    print(f"written {args.out}")


if __name__ == "__main__":
    main()
