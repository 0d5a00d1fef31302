"""core.curves: flat curve sets, validation, arc-length resampling."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from hypothesis.extra.numpy import arrays

from fertility_usd.core.curves import (BSPLINE_PHANTOMS, CurveSet, arc_lengths, dense_arc, has_pinned_ends,
                                       pin_ends, resample, resample_dense, sample_dense_at, unpin_ends,
                                       validate_guides)
from fertility_usd.errors import InputError


def test_offsets_and_curve_access():
    c = CurveSet(np.arange(18, dtype=float).reshape(6, 3), [2, 3, 1])
    np.testing.assert_array_equal(c.offsets, [0, 2, 5])
    np.testing.assert_array_equal(c.curve(1), np.arange(6, 15).reshape(3, 3))
    with pytest.raises(InputError, match="add up"):
        CurveSet(np.zeros((4, 3)), [2, 3])


def test_arc_lengths_and_resample_by_hand():
    c = CurveSet([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 0, 0], [0, 0, 3]], [3, 2])
    np.testing.assert_allclose(arc_lengths(c), [2.0, 3.0])
    r = resample(c, 5)
    np.testing.assert_allclose(r[0], [[0, 0, 0], [.5, 0, 0], [1, 0, 0], [1, .5, 0], [1, 1, 0]])
    np.testing.assert_allclose(r[1], [[0, 0, 0], [0, 0, .75], [0, 0, 1.5], [0, 0, 2.25], [0, 0, 3]])


def test_resample_degenerate_curves():
    c = CurveSet([[5, 5, 5], [1, 1, 1], [1, 1, 1]], [1, 2])
    r = resample(c, 4)
    np.testing.assert_allclose(r[0], np.full((4, 3), 5.0))
    np.testing.assert_allclose(r[1], np.ones((4, 3)))
    with pytest.raises(InputError):
        resample(CurveSet(np.zeros((2, 3)), [2, 0]), 4)
    with pytest.raises(InputError):
        resample(c, 1)


def test_validate_guides_reasons():
    pts = np.array([[0, 0, 0], [np.nan, 0, 0], [1, 1, 0], [5, 5, 5], [0, 0, 0], [0, 0, 0],
                    [0, 0, 0], [0, 0, 1]], float)
    usable, reasons = validate_guides(CurveSet(pts, [3, 1, 2, 2]))
    np.testing.assert_array_equal(usable, [False, False, False, True])
    assert [i for i, _ in reasons] == [0, 1, 2]
    assert "NaN" in reasons[0][1] and "at least 2" in reasons[1][1] and "zero length" in reasons[2][1]


def _reference(points, counts, n):
    out, o = [], 0
    for c in counts:  # per-curve reference implementation (test only)
        p = points[o:o + c]
        o += c
        s = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
        t = np.linspace(0, s[-1], n)
        out.append(np.stack([np.interp(t, s, p[:, k]) for k in range(3)], axis=1))
    return np.array(out)


@settings(max_examples=60, deadline=None)
@given(counts=st.lists(st.integers(2, 12), min_size=1, max_size=20), n=st.integers(2, 20),
       data=st.data())
def test_resample_matches_per_curve_reference(counts, n, data):
    P = sum(counts)
    pts = data.draw(arrays(np.float64, (P, 3), elements=st.floats(-10, 10, allow_nan=False)))
    pts = pts + np.arange(P)[:, None] * 1e-3   # no zero-length curves
    got = resample(CurveSet(pts, counts), n)
    np.testing.assert_allclose(got, _reference(pts, counts, n), atol=1e-7)
    np.testing.assert_allclose(got[:, 0], pts[np.cumsum(counts) - counts], atol=1e-9)
    np.testing.assert_allclose(got[:, -1], pts[np.cumsum(counts) - 1], atol=1e-7)


@settings(max_examples=40, deadline=None)
@given(pts=arrays(np.float64, (5, 7, 3), elements=st.floats(-5, 5, allow_nan=False)),
       n=st.integers(2, 30))
def test_resample_dense_matches_flat(pts, n):
    pts = pts + np.arange(7)[None, :, None] * 1e-3
    dense = resample_dense(pts, n)
    flat = resample(CurveSet(pts.reshape(-1, 3), np.full(5, 7)), n)
    np.testing.assert_allclose(dense, flat, atol=1e-7)
    # evenly spaced: on a straight curve every new segment has the same length
    line = np.linspace(0, 1, 7)[None, :, None] * np.array([1.0, 2.0, 3.0])
    seg = np.linalg.norm(np.diff(resample_dense(line, n), axis=1), axis=2)
    np.testing.assert_allclose(seg, seg[:, :1].repeat(n - 1, axis=1), rtol=1e-9)


def test_sample_dense_at_and_arc():
    p = np.array([[[0, 0, 0], [1, 0, 0], [1, 1, 0]]], float)
    np.testing.assert_allclose(dense_arc(p), [[0, 1, 2]])
    np.testing.assert_allclose(sample_dense_at(p, np.array([[0.0, 0.25, 0.75, 1.0]])),
                               [[[0, 0, 0], [.5, 0, 0], [1, .5, 0], [1, 1, 0]]])


def _bspline_start_end(control):
    """Start and end of the uniform cubic B-spline over ``control (K, 3)`` (what a reader that
    ignores ``pinned`` draws): ``(P0 + 4 P1 + P2) / 6`` and ``(P[-3] + 4 P[-2] + P[-1]) / 6``."""
    return (control[0] + 4 * control[1] + control[2]) / 6, (control[-3] + 4 * control[-2] + control[-1]) / 6


def test_pin_ends_by_hand():
    pts = np.arange(2 * 3 * 3, dtype=np.float32).reshape(2, 3, 3)
    out = pin_ends(pts)
    assert BSPLINE_PHANTOMS == 2 and out.shape == (2, 7, 3) and out.dtype == np.float32
    np.testing.assert_array_equal(out[0, :, 0], [0, 0, 0, 3, 6, 6, 6])
    np.testing.assert_array_equal(out[1, :, 2], [11, 11, 11, 14, 17, 17, 17])
    w = np.array([[0.4, 0.2, 0.1]])
    np.testing.assert_array_equal(pin_ends(w), [[0.4, 0.4, 0.4, 0.2, 0.1, 0.1, 0.1]])
    np.testing.assert_array_equal(pin_ends(w, 1), [[0.4, 0.4, 0.2, 0.1, 0.1]])
    assert pin_ends(w, 0) is w
    np.testing.assert_array_equal(unpin_ends(out), pts)
    np.testing.assert_array_equal(has_pinned_ends(out), [True, True])
    np.testing.assert_array_equal(has_pinned_ends(pts), [False, False])
    bad = out.copy()
    bad[1, -2, 0] += 1
    np.testing.assert_array_equal(has_pinned_ends(bad), [True, False])
    with pytest.raises(InputError, match="K >= 5"):
        unpin_ends(np.zeros((3, 4, 3)))
    # the point of it: the plain bspline over the pinned control points starts at the root, ends at the tip
    start, end = _bspline_start_end(out[0].astype(np.float64))
    np.testing.assert_array_equal(start, pts[0, 0])
    np.testing.assert_array_equal(end, pts[0, -1])
    start, _ = _bspline_start_end(pts[0].astype(np.float64))
    assert np.linalg.norm(start - pts[0, 0]) > 1  # without the phantom points: off the root


@settings(max_examples=50, deadline=None)
@given(arrays(np.float32, st.tuples(st.integers(0, 6), st.integers(1, 7), st.just(3)),
              elements=st.floats(-1e3, 1e3, width=32)),
       st.integers(0, 3))
def test_pin_ends_round_trip(pts, repeat):
    out = pin_ends(pts, repeat)
    assert out.shape == (pts.shape[0], pts.shape[1] + 2 * repeat, 3)
    np.testing.assert_array_equal(unpin_ends(out, repeat), pts)
    assert has_pinned_ends(out, repeat).all()
    if repeat:
        np.testing.assert_array_equal(out[:, :repeat + 1], np.repeat(pts[:, :1], repeat + 1, axis=1))
        np.testing.assert_array_equal(out[:, -repeat - 1:], np.repeat(pts[:, -1:], repeat + 1, axis=1))
