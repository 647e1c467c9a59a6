"""The one set of value checks: what each accepts (brute force over the bounds), and each wording of its messages."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aam_mujoco.util.checks import check_int, check_num, check_vec3

VALUES = [-2.0, -1.0, -0.5, 0.0, 0.5, 1.0, 1.5, 2.0]


@pytest.mark.parametrize("bounds", [{"gt": 0.0}, {"ge": 0.0}, {"lt": 1.0}, {"le": 1.0}, {"gt": -1.0, "le": 1.0},
                                    {"ge": -1.0, "lt": 1.0}, {}])
@pytest.mark.parametrize("say", ["bounds", "whole", "interval"])
def test_check_num_accepts_exactly_the_values_within_the_bounds(bounds, say) -> None:
    ok = {"gt": lambda v, b: v > b, "ge": lambda v, b: v >= b, "lt": lambda v, b: v < b, "le": lambda v, b: v <= b}
    for v in VALUES:
        inside = all(ok[k](v, b) for k, b in bounds.items())
        if inside:
            assert check_num("x", v, say=say, **bounds) == v
        else:
            with pytest.raises(ValueError, match=r"^x: must be "):
                check_num("x", v, say=say, **bounds)
    for bad in (math.nan, math.inf, "1", None, True, np.bool_(True), [1.0]):
        with pytest.raises(ValueError, match=r"^x: must be a finite number"):
            check_num("x", bad, say=say, **bounds)


def test_check_num_wordings() -> None:
    with pytest.raises(ValueError, match=r"^x: must be > 0 and <= 10, got 0$"):
        check_num("x", 0.0, gt=0.0, le=10.0)
    with pytest.raises(ValueError, match=r"^x: must be a finite number, got nan$"):
        check_num("x", math.nan, gt=0.0, le=10.0)
    with pytest.raises(ValueError, match=r"^x: must be a finite number > 0 and <= 10, got 0\.0$"):
        check_num("x", 0.0, gt=0.0, le=10.0, say="whole")
    with pytest.raises(ValueError, match=r"^x: must be a finite number > 0 and <= 10, got nan$"):
        check_num("x", math.nan, gt=0.0, le=10.0, say="whole")
    with pytest.raises(ValueError, match=r"^x: must be in \[-100, 60\], got 100000$"):
        check_num("x", 1e5, ge=-100.0, le=60.0, say="interval")
    with pytest.raises(ValueError, match=r"^x: must be in \(0, 1\), got 1$"):
        check_num("x", 1.0, gt=0.0, lt=1.0, say="interval")


def test_check_int_bounds_and_types() -> None:
    assert [v for v in range(-3, 4) if _passes(lambda v: check_int("n", v, ge=-1, le=2), v)] == [-1, 0, 1, 2]
    assert check_int("n", np.int64(5), ge=0) == 5 and type(check_int("n", np.int64(5), ge=0)) is int
    for bad in (1.0, True, "1", None):
        with pytest.raises(ValueError, match=r"^n: must be an integer >= 0, got "):
            check_int("n", bad, ge=0)


def test_check_vec3_per_component_or_as_one_value() -> None:
    assert check_vec3("v", [1, 2.5, np.float64(-3)], bound=3.0) == (1.0, 2.5, -3.0)
    with pytest.raises(ValueError, match=r"^v\[1\]: must be >= -3 and <= 3, got 4$"):
        check_vec3("v", [0, 4, 0], bound=3.0)
    with pytest.raises(ValueError, match=r"^v: must be 3 numbers \[x, y, z\], got \[0, 0\]$"):
        check_vec3("v", [0, 0])
    what = "a 3-vector [x, y, z] of finite numbers in metres"
    with pytest.raises(ValueError, match=r"^v: must be a 3-vector \[x, y, z\] of finite numbers in metres, each of "
                                         r"magnitude <= 3, got \[0, 4, 0\]$"):
        check_vec3("v", [0, 4, 0], bound=3.0, what=what)
    with pytest.raises(ValueError, match=r"^v: must be a 3-vector \[x, y, z\] of finite numbers in metres, got 'o'$"):
        check_vec3("v", "o", bound=3.0, what=what)


def _passes(fn, v) -> bool:
    try:
        fn(v)
    except ValueError:
        return False
    return True
