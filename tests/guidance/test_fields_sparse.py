"""The fleet path of fields.acceleration (separation pairs from a k-d tree, geometry.close_pairs) against the
dense (M, M, 3) path, and close_pairs against brute force."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from aam_mujoco.guidance import fields
from aam_mujoco.guidance.corridor import Corridor
from aam_mujoco.guidance.fields import FieldParams
from aam_mujoco.guidance.geometry import close_pairs

CORRIDOR = Corridor([[-600.0, 0.0, 150.0], [600.0, 0.0, 150.0]], 250.0)


def test_close_pairs_is_every_pair_within_the_radius() -> None:
    rng = np.random.default_rng(1)
    q = rng.uniform(-200.0, 200.0, (150, 3))
    q[1] = q[0] + [60.0, 0.0, 0.0]                                   # exactly at the radius
    i, j = close_pairs(q, 60.0)
    got = set(zip(i.tolist(), j.tolist(), strict=True))
    d = np.linalg.norm(q[:, None] - q[None], axis=2)
    want = {(a, b) for a in range(150) for b in range(a + 1, 150) if d[a, b] <= 60.0}
    assert want <= got and all(d[a, b] <= 60.0 * (1 + 1e-8) for a, b in got) and (0, 1) in got


@pytest.mark.parametrize("seed", range(4))
def test_sparse_separation_equals_the_dense_pairs(monkeypatch: pytest.MonkeyPatch, seed: int) -> None:
    rng = np.random.default_rng(seed)
    M = 120
    ix = np.arange(M)
    q = np.stack([ix // 10 * -30.0, (ix % 10 - 4.5) * 30.0, np.full(M, 150.0)], 1) + rng.normal(0, 10, (M, 3))
    v = rng.normal(0.0, 3.0, (M, 3)) + [33.0, 0.0, 0.0]
    gains = rng.uniform(0.5, 2.0, (M, 3))
    params = dataclasses.replace(FieldParams(), c_com=0.0) if seed % 2 else FieldParams()
    if not seed % 2:
        gains[:, 2] = 0.0                                            # communication off through the gains
    sparse = fields.acceleration(q, v, gains, CORRIDOR, params)
    monkeypatch.setattr(fields, "SPARSE_FROM", 10 ** 6)
    dense = fields.acceleration(q, v, gains, CORRIDOR, params)
    np.testing.assert_allclose(sparse, dense, rtol=0.0, atol=1e-12)
    assert np.abs(fields.separation_gradient(q, gains, params)).max() > 1e-3    # the term is there
