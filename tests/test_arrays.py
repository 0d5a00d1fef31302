"""core.arrays: the small helpers, against numpy's own answers (no pxr)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from fertility_usd.core.arrays import first_of_each, sorted_unique, surely_finite


@pytest.mark.parametrize("values, expected", [
    ([], True),
    ([0.0, -0.0, 1.5], True),
    ([1.0, np.nan], False),
    ([np.inf, 1.0], False),
    ([np.inf, -np.inf], False),           # inf - inf: NaN, still not finite
    ([1e308, 1e308], False),              # only the sum overflows: "not sure", the caller looks
])
def test_surely_finite_hand_cases(values, expected):
    assert surely_finite(np.array(values, np.float64)) is expected


@settings(max_examples=200, deadline=None)
@given(arrays(np.float32, st.integers(0, 40), elements=st.floats(width=32, allow_nan=True, allow_infinity=True)))
def test_surely_finite_never_vouches_for_a_non_finite_value(a):
    # float32 values summed in float64 never overflow: the answer is exact there
    assert surely_finite(a) == bool(np.isfinite(a).all())


@given(st.lists(st.integers(-5, 5), max_size=30))
def test_sorted_unique_and_first_of_each_are_numpys(keys):
    k = np.array(keys, np.int64)
    assert np.array_equal(sorted_unique(k), np.unique(k))
    u, first = first_of_each(k)
    nu, nfirst = np.unique(k, return_index=True)
    assert np.array_equal(u, nu) and np.array_equal(first, nfirst)
