"""The comparison the vector tests use: relative for large values, absolute near zero, and a
failure message that names the column, the row and both values."""

import numpy as np
import pytest
from tolerance import RERUN_ATOL, RERUN_RTOL, assert_close


def test_large_values_get_a_relative_tolerance():
    # the case seen between an AVX-512 and an AVX2 machine: slack near 1476, off by 4e-9
    assert_close([1476.0 + 4e-9], [1476.0], rtol=RERUN_RTOL, atol=RERUN_ATOL)
    with pytest.raises(AssertionError):  # a change in the math (1e-6 relative) still fails
        assert_close([1476.0 * (1 + 1e-6)], [1476.0], rtol=RERUN_RTOL, atol=RERUN_ATOL)


def test_values_near_zero_get_the_absolute_floor():
    assert_close([1e-13, -2e-10], [0.0, 0.0], rtol=RERUN_RTOL, atol=RERUN_ATOL)
    with pytest.raises(AssertionError):
        assert_close([1e-8], [0.0], rtol=RERUN_RTOL, atol=RERUN_ATOL)


def test_per_column_tolerances_and_the_message_name_the_worst_entry():
    expected = np.array([[1.0, 100.0], [2.0, 200.0], [3.0, 300.0]])
    actual = expected.copy()
    actual[1, 1] += 1e-3
    actual[2, 0] += 1e-7
    assert_close(actual, expected, rtol=0.0, atol=[1e-6, 1e-2])  # per-column atol
    with pytest.raises(AssertionError, match=r"slack: row 1: 200\.001 vs 200\.0") as err:
        assert_close(actual, expected, rtol=1e-9, atol=1e-9, columns=["u", "slack"], what="t")
    assert "u: row 2" in str(err.value) and "2 values" in str(err.value)


def test_nan_and_infinity():
    assert_close([np.inf, np.nan], [np.inf, np.nan], rtol=RERUN_RTOL, atol=RERUN_ATOL)
    for got in ([np.nan], [np.inf]):
        with pytest.raises(AssertionError):
            assert_close(got, [1.0], rtol=RERUN_RTOL, atol=RERUN_ATOL)
    with pytest.raises(AssertionError, match="shape"):
        assert_close([1.0, 2.0], [1.0], rtol=RERUN_RTOL, atol=RERUN_ATOL)
