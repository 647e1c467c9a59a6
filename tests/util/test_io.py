"""util/io: temporary names within NAME_MAX (brute force over name lengths and multi-byte characters), names too long
refused, one file through symlinks and hard links, outputs over inputs, write errors named by the output."""

from __future__ import annotations

import errno
import os
from pathlib import Path

import pytest

from aam_mujoco.util import io
from aam_mujoco.util.io import (
    OutputPathError,
    check_distinct,
    check_output_file,
    name_max,
    same_file,
    temp_file_for,
    temp_prefix,
    write_bytes_atomic,
)


def _temps(folder: Path) -> list[str]:
    return [p.name for p in folder.iterdir() if p.name.startswith(".")]


@pytest.mark.parametrize("char", ["a", "é", "日", "😀"])
@pytest.mark.parametrize("suffix", ["", ".mp4", ".nc"])
def test_every_temporary_name_fits_255_bytes(char, suffix) -> None:
    width = len(char.encode())
    for n in range(1, 255 // width + 1):                     # every legal name of this character
        name = char * n
        prefix = temp_prefix(name, suffix, 255)
        full = len(os.fsencode(prefix)) + 8 + len(os.fsencode(suffix))
        assert full <= 255, (n, prefix)
        prefix.encode()                                      # no half character left by the cut
        if len(os.fsencode(f".{name}.")) + 8 + len(suffix) <= 255:
            assert prefix == f".{name}."                     # short names keep the plain pattern


def test_long_names_that_differ_only_at_the_end_get_different_prefixes() -> None:
    a, b = "x" * 249 + "a.json", "x" * 249 + "b.json"
    assert temp_prefix(a) != temp_prefix(b)


def test_a_250_character_name_is_written_and_leaves_no_temporary(tmp_path) -> None:
    path = tmp_path / ("r" * 245 + ".json")
    assert len(path.name) == 250
    tmp = temp_file_for(path, suffix=".nc")
    assert len(os.fsencode(tmp.name)) <= name_max(tmp_path)
    tmp.unlink()
    write_bytes_atomic(path, b"{}")
    assert path.read_bytes() == b"{}" and _temps(tmp_path) == []


def test_a_name_beyond_name_max_is_refused_before_work(tmp_path) -> None:
    limit = os.pathconf(tmp_path, "PC_NAME_MAX")
    assert name_max(tmp_path) == limit
    check_output_file(tmp_path / ("n" * limit))
    with pytest.raises(OutputPathError, match=f"{limit + 1} bytes.*{limit} bytes"):
        check_output_file(tmp_path / ("n" * (limit + 1)))
    with pytest.raises(OutputPathError, match="bytes"):     # in a folder still to be made, too
        check_output_file(tmp_path / "new" / ("é" * 128))
    assert list(tmp_path.iterdir()) == []


def test_same_file_through_symlinks_and_hard_links(tmp_path) -> None:
    a = tmp_path / "a"
    a.write_text("x")
    (tmp_path / "sym").symlink_to(a)
    (tmp_path / "chain").symlink_to(tmp_path / "sym")
    os.link(a, tmp_path / "hard")
    (tmp_path / "other").write_text("x")
    for name in ("a", "sym", "chain", "hard"):
        assert same_file(a, tmp_path / name), name
    assert not same_file(a, tmp_path / "other")
    assert not same_file(a, tmp_path / "missing")
    assert same_file(tmp_path / "missing", tmp_path / "sub" / ".." / "missing")   # not yet there: by path


def test_check_distinct_names_both_options_and_lets_devices_be_shared(tmp_path) -> None:
    scen = tmp_path / "s.toml"
    scen.write_text("x")
    os.link(scen, tmp_path / "h.json")
    with pytest.raises(OutputPathError, match=r"--json .*h\.json: is the input SCENARIO .*s\.toml"):
        check_distinct({"SCENARIO": scen}, {"--json": tmp_path / "h.json"})
    with pytest.raises(OutputPathError, match=r"--video .*same: is the output --json"):
        check_distinct({}, {"--json": tmp_path / "same", "--video": tmp_path / "same"})
    check_distinct({"SCENARIO": scen}, {"--json": "/dev/null", "--video": "/dev/null", "--record": None})
    check_distinct({"SCENARIO": scen}, {"--json": tmp_path / "a.json", "--video": tmp_path / "a.mp4"})


def test_a_full_disk_is_an_oserror_naming_the_output_and_the_old_file_stays(tmp_path, monkeypatch) -> None:
    path = tmp_path / "out.json"
    path.write_text("old")

    def full(fd: int) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(io.os, "fsync", full)
    with pytest.raises(OSError) as err:
        write_bytes_atomic(path, b"new" * 1000)
    assert err.value.errno == errno.ENOSPC and err.value.filename == str(path)
    assert path.read_text() == "old" and _temps(tmp_path) == []


def test_dev_full_is_enospc() -> None:
    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full here")
    with pytest.raises(OSError) as err:
        write_bytes_atomic("/dev/full", b"x")
    assert err.value.errno == errno.ENOSPC and err.value.filename == "/dev/full"
