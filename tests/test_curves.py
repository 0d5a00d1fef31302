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


# --------------------------------------------------------------------------------------------
# cubic guides evaluated as UsdGeomBasisCurves defines them (points computed by hand)

from fertility_usd.core.curves import (CurveBasis, basis_weights, cubic_count_problems,  # noqa: E402
                                       cubic_polyline, resample_cubic, resample_basis, segment_counts,
                                       start_points)

A, B, C = np.array([0.0, 0, 0]), np.array([1.0, 2, 0]), np.array([3.0, 2, 1])


def test_basis_weights_by_hand():
    np.testing.assert_allclose(basis_weights("bezier", 0.5), np.array([1, 3, 3, 1]) / 8)
    np.testing.assert_allclose(basis_weights("bezier", [0.0, 1.0]), [[1, 0, 0, 0], [0, 0, 0, 1]])
    np.testing.assert_allclose(basis_weights("bspline", [0.0, 1.0]), np.array([[1, 4, 1, 0], [0, 1, 4, 1]]) / 6,
                               atol=1e-15)
    np.testing.assert_allclose(basis_weights("catmullRom", [0.0, 0.5, 1.0]),
                               [[0, 1, 0, 0], np.array([-1, 9, 9, -1]) / 16, [0, 0, 1, 0]], atol=1e-15)


def _poly(points, counts, form, k=1, phantoms="reflect"):
    line, u = cubic_polyline(CurveSet(np.asarray(points, float), counts), form, per_segment=k, phantoms=phantoms)
    return line.points, u


def test_bezier_nonperiodic_two_segments_vstep_3():
    P = np.arange(21, dtype=float).reshape(7, 3) ** 1.5
    pts, u = _poly(P, [7], CurveBasis("cubic", "bezier", "nonperiodic"), k=2)
    np.testing.assert_allclose(u, [0, .5, 1, 1.5, 2])
    np.testing.assert_allclose(pts, [P[0], (P[0] + 3 * P[1] + 3 * P[2] + P[3]) / 8, P[3],
                                     (P[3] + 3 * P[4] + 3 * P[5] + P[6]) / 8, P[6]])
    # pinned means nothing to a bezier: the same curve
    np.testing.assert_allclose(_poly(P, [7], CurveBasis("cubic", "bezier", "pinned"), k=2)[0], pts)


def test_bezier_periodic_closes_on_its_first_point():
    P = np.array([[0, 0, 0], [1, 0, 0], [2, 1, 0], [2, 2, 0], [1, 3, 0], [0, 2, 0]], float)
    pts, _ = _poly(P, [6], CurveBasis("cubic", "bezier", "periodic"), k=2)
    np.testing.assert_allclose(pts, [P[0], (P[0] + 3 * P[1] + 3 * P[2] + P[3]) / 8, P[3],
                                     (P[3] + 3 * P[4] + 3 * P[5] + P[0]) / 8, P[0]])


def test_bspline_pinned_reflected_phantoms():
    pts, _ = _poly([A, B, C], [3], CurveBasis("cubic", "bspline", "pinned"))
    # P[-1] = 2A - B, P[3] = 2C - B: the curve starts at A, ends at C
    np.testing.assert_allclose(pts, [A, (A + 4 * B + C) / 6, C], atol=1e-15)


def test_bspline_pinned_repeated_ends_as_hydra_draws():
    pts, _ = _poly([A, B, C], [3], CurveBasis("cubic", "bspline", "pinned"), phantoms="repeat")
    np.testing.assert_allclose(pts, [A, (5 * A + B) / 6, (A + 4 * B + C) / 6, (B + 5 * C) / 6, C], atol=1e-15)


def test_catmull_rom_pinned_and_nonperiodic():
    pts, _ = _poly([A, B, C], [3], CurveBasis("cubic", "catmullRom", "pinned"), k=2)
    mid = (-(2 * A - B) + 9 * A + 9 * B - C) / 16
    np.testing.assert_allclose(pts[:3], [A, mid, B], atol=1e-15)
    np.testing.assert_allclose(pts[-1], C, atol=1e-15)
    rep, _ = _poly([A, B, C], [3], CurveBasis("cubic", "catmullRom", "pinned"), k=2, phantoms="repeat")
    np.testing.assert_allclose(rep[1], (8 * A + 9 * B - C) / 16, atol=1e-15)
    D = np.array([4.0, 0, 0])
    pts, _ = _poly([A, B, C, D, A], [5], CurveBasis("cubic", "catmullRom", "nonperiodic"))
    np.testing.assert_allclose(pts, [B, C, D], atol=1e-15)  # through the inner points only
    # periodic: windows [A B C D], [B C D A], [C D A B], [D A B C]: through B, C, D, A, back to B
    pts, _ = _poly([A, B, C, D], [4], CurveBasis("cubic", "catmullRom", "periodic"), k=2)
    np.testing.assert_allclose(pts[::2], [B, C, D, A, B], atol=1e-15)
    np.testing.assert_allclose(pts[1], (-A + 9 * B + 9 * C - D) / 16, atol=1e-15)


def test_bspline_nonperiodic_and_periodic():
    D = np.array([0.0, 5, 5])
    pts, _ = _poly([A, B, C, D], [4], CurveBasis("cubic", "bspline", "nonperiodic"))
    np.testing.assert_allclose(pts, [(A + 4 * B + C) / 6, (B + 4 * C + D) / 6])
    pts, _ = _poly([A, B, C, D], [4], CurveBasis("cubic", "bspline", "periodic"))
    np.testing.assert_allclose(pts, [(A + 4 * B + C) / 6, (B + 4 * C + D) / 6, (C + 4 * D + A) / 6,
                                     (D + 4 * A + B) / 6, (A + 4 * B + C) / 6])
    s = start_points(CurveSet(np.array([A, B, C, D]), [4]), CurveBasis("cubic", "bspline", "nonperiodic"))
    np.testing.assert_allclose(s[0], (A + 4 * B + C) / 6)
    s = start_points(CurveSet(np.array([A, B, C, D]), [4]), CurveBasis("cubic", "bspline", "pinned"))
    np.testing.assert_array_equal(s[0], A)


def test_vertex_count_rules_and_segments():
    def ok(basis, wrap, counts):
        good, why = cubic_count_problems(counts, CurveBasis("cubic", basis, wrap))
        return good.tolist(), [i for i, _ in why]

    assert ok("bezier", "nonperiodic", [4, 5, 7, 3]) == ([True, False, True, False], [1, 3])
    assert ok("bezier", "periodic", [6, 4, 3]) == ([True, False, True], [1])
    assert ok("bspline", "pinned", [1, 2]) == ([False, True], [0])
    assert ok("catmullRom", "nonperiodic", [3, 4]) == ([False, True], [0])
    assert ok("bezier", "pinned", [4, 5])[0] == [True, False]
    _, why = cubic_count_problems([5], CurveBasis("cubic", "bezier", "nonperiodic"))
    assert "cubic bezier nonperiodic with 5 points" in why[0][1] and "4 + 3k" in why[0][1]
    # USD's own table of segment counts
    np.testing.assert_array_equal(segment_counts([4, 7, 10], CurveBasis("cubic", "bezier", "nonperiodic")), [1, 2, 3])
    np.testing.assert_array_equal(segment_counts([5, 4, 6, 7], CurveBasis("cubic", "bspline", "nonperiodic")), [2, 1, 3, 4])
    np.testing.assert_array_equal(segment_counts([6, 9], CurveBasis("cubic", "bezier", "periodic")), [2, 3])
    np.testing.assert_array_equal(segment_counts([2, 7], CurveBasis("cubic", "catmullRom", "pinned")), [1, 6])
    with pytest.raises(InputError, match="hermite"):
        CurveBasis("cubic", "hermite").check("/G")


def test_resample_cubic_even_arc_length_on_the_curve():
    # a straight bezier whose handles crowd the start: even parameters are uneven along x,
    # even arc lengths are x = 0, 0.75, 1.5, 2.25, 3
    P = np.array([[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0], [3, 0, 0]], float)
    r = resample_cubic(CurveSet(P, [4]), CurveBasis("cubic", "bezier"), 5)
    np.testing.assert_allclose(r[0][:, 0], [0, .75, 1.5, 2.25, 3], atol=1e-6)
    np.testing.assert_allclose(resample_cubic(CurveSet(P, [4]), CurveBasis("cubic", "bezier"), 5,
                                              per_segment=512)[0][:, 0], [0, .75, 1.5, 2.25, 3], atol=1e-6)
    # a quarter circle (bspline pinned through 9 points on it): every point is on the cubic
    # (a fine polyline of it), evenly spaced along it
    th = np.linspace(0, np.pi / 2, 9)
    Q = np.stack([np.cos(th), np.sin(th), 0 * th], 1)
    form = CurveBasis("cubic", "bspline", "pinned")
    r = resample_cubic(CurveSet(Q, [9]), form, 7)[0]
    fine, _ = cubic_polyline(CurveSet(Q, [9]), form, per_segment=2000)
    a, b = fine.points[:-1], fine.points[1:]
    f = np.clip(np.einsum("rsk,sk->rs", r[:, None] - a[None], b - a) / np.einsum("sk,sk->s", b - a, b - a), 0, 1)
    d = np.linalg.norm(a[None] + f[..., None] * (b - a)[None] - r[:, None], axis=2).min(axis=1)
    assert d.max() < 5e-9  # the fine polyline sags ~1.2e-9 off the curve
    s = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(fine.points, axis=0), axis=1))])
    at = s[np.linalg.norm(fine.points[None] - r[:, None], axis=2).argmin(axis=1)]
    np.testing.assert_allclose(np.diff(at), s[-1] / 6, rtol=2e-3)


def test_linear_form_is_the_polyline_resample_bit_for_bit():
    rng = np.random.default_rng(3)
    c = CurveSet(rng.normal(size=(17, 3)), [5, 7, 5])
    a = resample_basis(c, CurveBasis("linear", "bspline", "pinned"), 9)
    assert a.tobytes() == resample(c, 9).tobytes()


def test_drawn_polylines_keep_the_curve_order():
    from fertility_usd.core.curves import drawn_polylines

    P = np.arange(36, dtype=float).reshape(12, 3)
    c = CurveSet(P, [4, 2, 5, 1])   # cubic bezier, linear, cubic bezier (5: no curve), linear
    forms = [CurveBasis("cubic", "bezier"), CurveBasis("linear")]
    d = drawn_polylines(c, forms, [0, 1, 0, 1], per_segment=2)
    np.testing.assert_array_equal(d.counts, [3, 2, 5, 1])
    np.testing.assert_allclose(d.curve(0), [P[0], (P[0] + 3 * P[1] + 3 * P[2] + P[3]) / 8, P[3]])
    np.testing.assert_array_equal(d.curve(1), P[4:6])
    np.testing.assert_array_equal(d.curve(2), P[6:11])
    np.testing.assert_array_equal(d.curve(3), P[11:])


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), form=st.sampled_from(
    [("bezier", "nonperiodic", 7), ("bezier", "periodic", 6), ("bspline", "pinned", 5), ("bspline", "nonperiodic", 6),
     ("bspline", "periodic", 5), ("catmullRom", "pinned", 4), ("catmullRom", "nonperiodic", 7),
     ("catmullRom", "periodic", 5)]), n=st.integers(2, 24))
def test_resample_cubic_against_a_fine_polyline(seed, form, n):
    """Random guide-like curves (wandering, rising) of every form: the points match the even
    arc-length points of a 2048-per-segment polyline of the same curve to 1e-4 of the length."""
    basis, wrap, count = form
    rng = np.random.default_rng(seed)
    if wrap == "periodic":  # loops: noisy circles
        th = 2 * np.pi * np.arange(count) / count
        pts = np.stack([np.cos(th), np.sin(th), 0 * th], 1)[None] + rng.normal(size=(3, count, 3)) * 0.1
    else:
        pts = np.cumsum(rng.normal(size=(3, count, 3)) * 0.3 + [0, 0, 1], axis=1)
    c = CurveSet(pts.reshape(-1, 3), [count] * 3)
    f = CurveBasis("cubic", basis, wrap)
    got = resample_cubic(c, f, n)
    fine, _ = cubic_polyline(c, f, per_segment=2048)
    want = resample(fine, n)
    L = arc_lengths(fine)
    assert (np.linalg.norm(got - want, axis=2).max(axis=1) <= 1e-4 * L).all()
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


@settings(max_examples=60, deadline=None)
@given(counts=st.lists(st.integers(1, 7), min_size=1, max_size=12), seed=st.integers(0, 2**31 - 1),
       n_points=st.integers(2, 9), edit=st.integers(0, 40))
def test_resample_rows_and_kept_leading_guides_are_the_whole_values(counts, seed, n_points, edit):
    """resample(rows=) gives the rows of the whole call, bit for bit; and guide shapes made again
    after an edit of one guide's points keep the rows before it and equal a whole resample."""
    from types import SimpleNamespace

    from fertility_usd.core.curves import resample
    from fertility_usd.pipeline import guide_shapes

    rng = np.random.default_rng(seed)
    counts = np.asarray(counts)
    pts = rng.normal(size=(counts.sum(), 3))
    cs = CurveSet(pts, counts)
    whole = resample(cs, n_points)
    rows = np.flatnonzero(rng.random(counts.size) < 0.5)
    assert np.array_equal(resample(cs, n_points, rows=rows).view(np.uint64), whole[rows].view(np.uint64))

    G = counts.size
    used = rng.random(G) < 0.8
    style = SimpleNamespace(used=used, root_tri=np.zeros(G, np.int64), root_bary=np.tile([1.0, 0, 0], (G, 1)))
    skin = SimpleNamespace(smooth_normals_at=lambda t, b: np.tile([0.0, 0, 1], (t.size, 1)))
    b = SimpleNamespace(style=style, guide_counts=counts, points_per_curve=n_points, guide_bases=None)
    before = guide_shapes(b, skin, pts)
    pts2 = pts.copy()
    pts2[edit % pts.shape[0]] += rng.normal(size=3)
    again = guide_shapes(b, skin, pts2, before)
    fresh = guide_shapes(b, skin, pts2)
    assert np.array_equal(again.offsets.view(np.uint64), fresh.offsets.view(np.uint64))
