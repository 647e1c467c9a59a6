"""The GL backend probe: a MUJOCO_GL that cannot render here (a bogus value, glfw without a display, osmesa
without libOSMesa) is found in a subprocess before any work and reported in one line naming the backends that
work here; the backend that works passes. Each probe is a real fresh process (MUJOCO_GL is read at import)."""

from __future__ import annotations

import pytest

from aam_mujoco.cli.common import UsageError, check_video_backend
from aam_mujoco.viz import gl


@pytest.fixture
def headless(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.delenv("PYOPENGL_PLATFORM", raising=False)
    return monkeypatch


def _working() -> list[str]:
    return [b for b in gl.BACKENDS if gl.probe_backend(b) is None]


@pytest.mark.parametrize("backend", ["bogus", "glfw", "osmesa"])
def test_a_backend_that_cannot_render_is_one_line_naming_those_that_can(headless, backend) -> None:
    if gl.probe_backend(backend) is None:
        pytest.skip(f"{backend} renders on this machine")
    working = _working()
    headless.setenv("MUJOCO_GL", backend)
    with pytest.raises(UsageError) as info:
        check_video_backend("out.mp4")
    text = str(info.value)
    assert "\n" not in text
    assert text.startswith(f"--video out.mp4: MUJOCO_GL={backend!r} cannot render here (")
    assert "Traceback" not in text
    if working:
        assert f"backends that work here: {', '.join(working)}" in text
    else:
        assert "no backend works here" in text


def test_the_working_backend_passes_and_no_video_probes_nothing(headless, monkeypatch) -> None:
    working = _working()
    if not working:
        pytest.skip("no GL backend renders on this machine")
    headless.setenv("MUJOCO_GL", working[0])
    check_video_backend("out.mp4")
    assert gl.check_backend() == working[0]
    monkeypatch.setattr(gl, "probe_backend", lambda b: pytest.fail("probed without a video"))
    check_video_backend(None)
