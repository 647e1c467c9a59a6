"""The retuning contract: the action code (errata 13: 27 joint adjustments of (k_tar, k_sep, k_com) by
{-0.06, 0, +0.06}), the gain envelope, the observation layout and the one checkpoint/observation policy."""

import itertools

import numpy as np
import pytest

from aam_mujoco.flight.retune import (
    ACTION_DELTAS,
    GAIN_MAX,
    GAIN_MIN,
    GAIN_STEP,
    N_ACTIONS,
    NO_CHANGE_ACTION,
    RetunePolicy,
    action_choices,
    apply_actions,
    apply_adjustments,
    decode_actions,
    encode_actions,
    layout,
    observation_size,
    observe,
)
from aam_mujoco.flight.step import Flight
from aam_mujoco.guidance import geometry
from aam_mujoco.scenario import load


def test_decode_matches_the_documented_index_formula():
    values = {0: -0.06, 1: 0.0, 2: 0.06}
    for i_tar, i_sep, i_com in itertools.product(range(3), repeat=3):
        a = 9 * i_tar + 3 * i_sep + i_com
        np.testing.assert_allclose(decode_actions(a), [values[i_tar], values[i_sep], values[i_com]], atol=0, rtol=0)
        np.testing.assert_array_equal(action_choices(a), [i_tar, i_sep, i_com])


def test_all_27_distinct_deltas_in_the_allowed_set_and_round_trip():
    assert GAIN_STEP == 0.06 and N_ACTIONS == 27
    codes = np.arange(N_ACTIONS)
    deltas = decode_actions(codes)
    assert deltas.shape == (27, 3)
    assert len({tuple(row) for row in deltas}) == 27
    assert set(np.unique(deltas).tolist()) == {-0.06, 0.0, 0.06}
    np.testing.assert_array_equal(encode_actions(deltas), codes)
    assert encode_actions(deltas).dtype == np.int64
    np.testing.assert_array_equal(decode_actions(NO_CHANGE_ACTION), [0.0, 0.0, 0.0])


def test_batched_shapes_and_float_noise_tolerance():
    a = np.array([[0, 13, 26], [5, 7, 9]])
    d = decode_actions(a)
    assert d.shape == (2, 3, 3)
    np.testing.assert_array_equal(encode_actions(d + 1e-12), a)


@pytest.mark.parametrize("bad", [-1, 27, 3.5])
def test_decode_rejects_out_of_range(bad):
    with pytest.raises(ValueError, match="actions"):
        decode_actions([0, bad])


def test_encode_rejects_values_off_the_grid():
    with pytest.raises(ValueError, match="deltas"):
        encode_actions([[0.06, 0.03, 0.0]])
    with pytest.raises(ValueError, match="deltas"):
        encode_actions([[0.12, 0.0, 0.0]])
    with pytest.raises(ValueError, match="last axis"):
        encode_actions([0.06, 0.0])


def test_action_table_is_the_decoded_code():
    np.testing.assert_array_equal(ACTION_DELTAS, decode_actions(np.arange(N_ACTIONS)))
    assert np.all(ACTION_DELTAS[NO_CHANGE_ACTION] == 0)


def test_apply_actions_adds_the_table_row_and_clips_to_the_envelope():
    g0 = np.array([[GAIN_MIN, 1.0, GAIN_MAX], [1.0, 1.0, 1.0], [GAIN_MAX - 0.01, GAIN_MIN + 0.01, 1.0]])
    actions = np.array([0, NO_CHANGE_ACTION, 26])   # all -step, no change, all +step
    want = np.clip(g0 + np.array([[-GAIN_STEP] * 3, [0.0] * 3, [GAIN_STEP] * 3]), GAIN_MIN, GAIN_MAX)
    np.testing.assert_array_equal(apply_actions(g0, actions), want)
    assert apply_actions(g0, actions).min() >= GAIN_MIN and apply_actions(g0, actions).max() <= GAIN_MAX


@pytest.mark.parametrize("bad, match", [([0, 13], "one code per eVTOL"), ([0, 13, 27], "0..26"),
                                        ([0, -1, 3], "0..26"), ([0.5, 1, 2], "integers")])
def test_apply_actions_refuses_bad_actions(bad, match):
    with pytest.raises(ValueError, match=match):
        apply_actions(np.ones((3, 3)), bad)


def test_apply_adjustments_scales_by_the_step_and_clips():
    g = apply_adjustments(np.ones((2, 3)), [[1.0, -1.0, 0.5], [5.0, -5.0, 0.0]])
    np.testing.assert_allclose(g, [[1.06, 0.94, 1.03], [1.06, 0.94, 1.0]])
    assert apply_adjustments(np.full((1, 3), GAIN_MAX), [[1.0, 1.0, 1.0]]).max() == GAIN_MAX


def test_layout_and_observation_size():
    for m in (1, 3, 5):
        lay = layout(m)
        assert lay["M"] == m and lay["obs_dim"] == observation_size(m) == 3 + 3 * (m - 1) + 3 + 3 + 8 + 3 + 2
        assert lay["n_actions"] == N_ACTIONS and lay["gain_range"] == [GAIN_MIN, GAIN_MAX]


def test_observation_rows_against_the_flight_state():
    """Each block of the observation, recomputed from the flight's state and the geometry."""
    sc = load("three_obstacles")
    f = Flight(sc, seed=0)
    f.fly_slot(sc.gains())
    gains = np.full((3, 3), 1.2)
    obs = observe(f, gains, 4).astype(float)
    q, v = f.positions, f.velocities
    cp = f.corridor.closest(q)
    assert obs.shape == (3, observation_size(3)) and observe(f, gains, 4).dtype == np.float32
    tol = dict(rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(obs[:, 9:12], cp.offset / f.corridor.radius, **tol)
    np.testing.assert_allclose(obs[:, 12:15], v / sc.fields.v_max, **tol)
    w = f.world
    c = geometry.obstacle_clearances(q, w.obstacle_positions, w.obstacle_radii)
    nearest = np.sort(c, axis=1)[:, :2] / f.corridor.radius
    np.testing.assert_allclose(obs[:, [18, 22]], np.clip(nearest, -1, 5), **tol)
    np.testing.assert_allclose(obs[:, 23:26], gains - 1.0, **tol)
    np.testing.assert_allclose(obs[:, 26], cp.s / f.corridor.length, **tol)
    np.testing.assert_allclose(obs[:, 27], 4 / sc.time.slots, **tol)


def test_retune_policy_from_callables_none_and_bad_input():
    sc = load("three_obstacles")
    f = Flight(sc, disturbances=False)
    calls = []

    def policy(obs: np.ndarray) -> np.ndarray:
        calls.append(obs.copy())
        return np.array([26, 0, 13])

    g0 = np.full((3, 3), 1.98)
    np.testing.assert_array_equal(RetunePolicy(policy, sc)(f, g0, 0), apply_actions(g0, [26, 0, 13]))
    assert calls[0].shape == (3, observation_size(3))
    assert RetunePolicy(None, sc)(f, g0, 0) is g0
    with pytest.raises(ValueError, match="0..26"):
        RetunePolicy(lambda obs: np.array([27, 0, 0]), sc)(f, g0, 0)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        RetunePolicy("/nonexistent/policy.pt", sc)
    with pytest.raises(ValueError, match="policy"):
        RetunePolicy(3.0, sc)
