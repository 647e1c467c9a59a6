"""Shared fixtures and helpers of the test suite.

The tests mirror the package (tests/<package>/test_<module>.py); every folder is a package, so the helpers are
imported as `tests.helpers.pointmass`, `tests.helpers.toy_envs`, `tests.helpers.batch_toy` and `tests.golden.record`
(the repository root is put on sys.path below, whatever pytest's import mode).
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

from aam_mujoco.scenario import Scenario, load

TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


@pytest.fixture
def one_torch_thread():
    """Small nets are faster on one thread on the shared 2-core machine; restore the process setting after."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="session")
def three() -> Scenario:
    """The shipped three_obstacles scenario."""
    return load("three_obstacles")


@pytest.fixture(scope="session")
def appearing() -> Scenario:
    """The shipped appearing_obstacle scenario."""
    return load("appearing_obstacle")
