"""The training logs: train_log.csv (one row per episode) and eval_log.csv (one row per greedy evaluation episode),
append-only CSV whose rows are flushed and fsync'ed as written; on a resume, the rows after the checkpoint and a row
cut mid-write are dropped. LOG_FIELDS and EVAL_FIELDS name the columns, in order."""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from aam_mujoco.util.io import write_text_atomic

__all__ = ["EVAL_FIELDS", "EVAL_NAME", "LOG_FIELDS", "LOG_NAME", "CsvLog", "read_log"]

LOG_FIELDS = ("episode", "steps", "return", "mean_deviation_m", "sum_rate_bps_hz", "collisions", "epsilon", "loss",
              "wall_s")
"""train_log.csv: episode (1-based, continues on resume), steps (the agent's total environment steps at the
episode's end), return (sum over steps of the summed reward), mean_deviation_m and sum_rate_bps_hz (means over the
episode's steps; empty if the env never reports them), collisions (sum over steps), epsilon (after the episode),
loss (mean loss of the episode's updates; empty if none), wall_s (the episode's wall-clock seconds)."""
EVAL_FIELDS = ("episode", "seed", "return", "steps", "mean_deviation_m", "sum_rate_bps_hz", "collisions")
"""eval_log.csv: one row per greedy episode on a held-out seed, after training episode `episode`."""
LOG_NAME = "train_log.csv"
EVAL_NAME = "eval_log.csv"


def _cell(value: Any) -> str:
    """A value as a CSV cell: integers as such, floats by repr, None and non-finite as empty."""
    if value is None:
        return ""
    if isinstance(value, (bool, np.bool_)):
        return str(int(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    f = float(value)
    return repr(f) if math.isfinite(f) else ""


class CsvLog:
    """Append-only CSV with a fixed header; each row is flushed and fsync'ed."""

    def __init__(self, path: Path, columns: Sequence[str], keep_episodes: int | None) -> None:
        """keep_episodes None: start a new file; an int: keep existing rows with episode <= it (resume)."""
        self.path = path
        self.columns = tuple(columns)
        header = ",".join(self.columns) + "\n"
        if keep_episodes is None or not path.is_file():
            write_text_atomic(path, header)
        else:
            rows, cut = read_log(path, self.columns)
            kept = [r for r in rows[1:] if int(r[0]) <= keep_episodes]
            if cut or len(kept) != len(rows) - 1:  # a row cut mid-write, or rows after the checkpoint: drop them
                buf = io.StringIO()
                csv.writer(buf, lineterminator="\n").writerows([rows[0], *kept])
                write_text_atomic(path, buf.getvalue())
        self._fh: TextIO = path.open("a", newline="")

    def write(self, row: Mapping[str, Any]) -> None:
        self._fh.write(",".join(_cell(row.get(c)) for c in self.columns) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        self._fh.close()


def read_log(path: Path, columns: Sequence[str]) -> tuple[list[list[str]], bool]:
    """The rows of a log to resume (header first) and whether its last line was cut mid-row (then dropped: it is
    the episode being written when the run stopped). ValueError for a damaged header or row elsewhere."""
    with path.open(newline="") as fh:
        text = fh.read()
    cut = bool(text) and not text.endswith("\n")
    if cut:
        text = text[: text.rfind("\n") + 1]
    rows = [r for r in csv.reader(io.StringIO(text)) if r]
    if not rows or tuple(rows[0]) != tuple(columns):
        raise ValueError(f"{path}: header {rows[0] if rows else []} is not {list(columns)}; cannot resume")
    for line, row in enumerate(rows[1:], start=2):
        if len(row) != len(columns) or not row[0].isdigit():
            raise ValueError(f"{path}: line {line} is damaged ({','.join(row)[:60]!r}); cannot resume (repair or "
                             f"delete the line, or start again with --overwrite)")
    return rows, cut
