"""Action code of the DQN (errata 13): 27 joint adjustments of (k_tar, k_sep, k_com) by {-0.06, 0, +0.06}."""

import itertools

import numpy as np
import pytest

from aam_mujoco.learn import GAIN_STEP, N_ACTIONS, NO_CHANGE_ACTION, action_choices, decode_actions, encode_actions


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
