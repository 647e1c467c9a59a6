"""aam_mujoco.util.progress: plain lines at 10 % steps on a non-terminal stream, a tqdm bar on a terminal, silence."""

from __future__ import annotations

import io

import pytest

from aam_mujoco.util.progress import Progress, format_duration


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_plain_stream_gets_a_line_at_each_10_percent_step():
    out = io.StringIO()
    with Progress(20, "run", stream=out) as bar:
        for _ in range(20):
            bar.update()
    lines = out.getvalue().splitlines()
    assert len(lines) == 10
    assert [line.split()[1] for line in lines] == [f"{n}/20" for n in range(2, 21, 2)]
    assert lines[0].startswith("run: 2/20 slots (10%), elapsed ") and "ETA" in lines[0]
    assert lines[-1].startswith("run: 20/20 slots (100%)") and "ETA 0s" in lines[-1]


def test_small_totals_print_one_line_per_crossed_step():
    out = io.StringIO()
    bar = Progress(3, "train", unit="episode", stream=out)
    for i in range(3):
        bar.update(1, note=f"return {i}")
    bar.close()
    bar.close()  # closing twice is harmless
    lines = out.getvalue().splitlines()
    assert len(lines) == 3
    assert lines[0].startswith("train: 1/3 episodes (33%)") and lines[0].endswith(", return 0")
    assert lines[2].startswith("train: 3/3 episodes (100%)") and lines[2].endswith(", return 2")


def test_close_before_the_end_prints_where_it_stopped():
    out = io.StringIO()
    with Progress(100, "batch", unit="case", stream=out, initial=40) as bar:
        bar.update(5, "1 failed")  # 45 %: no new 10 % step
        bar.update(0, "0 running")
    lines = out.getvalue().splitlines()
    assert len(lines) == 1 and lines[0].startswith("batch: 45/100 cases (45%)") and lines[0].endswith("0 running")
    quiet = io.StringIO()
    with Progress(0, "nothing", stream=quiet):
        pass
    assert quiet.getvalue().splitlines() == ["nothing: 0/0 slots, elapsed 0s, ETA 0s"]


def test_disabled_prints_nothing(capsys):
    out = io.StringIO()
    with Progress(10, "x", enabled=False, stream=out) as bar:
        bar.update(10, "done")
    with Progress(10, "y", enabled=False) as bar:
        bar.update(10)
    assert out.getvalue() == "" and capsys.readouterr() == ("", "")


def test_default_stream_is_stderr(capsys):
    with Progress(2, "z") as bar:
        bar.update(2)
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.startswith("z: 2/2 slots (100%)")


def test_terminal_gets_a_tqdm_bar_with_the_note():
    out = _Tty()
    with Progress(4, "run", stream=out) as bar:
        for _ in range(4):
            bar.update(1, note="dev 1.5 m")
    text = out.getvalue()
    assert "\r" in text and "run" in text and "4/4" in text and "dev 1.5 m" in text and "100%" in text


def test_bad_totals_and_durations():
    with pytest.raises(ValueError, match=">= 0"):
        Progress(-1, "x")
    assert [format_duration(s) for s in (3.2, 123, 3723)] == ["3s", "2m03s", "1h02m03s"]
