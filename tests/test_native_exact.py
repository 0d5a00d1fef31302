"""The snap's exact pass in compiled kernels (native/exact.c): the longest edges of the reach and
the grid's ball query, against numpy and the k-d tree, bit for bit; the pass itself on meshes
whose long thin triangles (pole fans, slivers) send lifted queries to it."""

from __future__ import annotations

import hashlib
import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fertility_usd.core import closest


pytestmark = pytest.mark.usefixtures("kernels")  # tests/conftest.py: skip, or fail under CI, without them


def numpy_path(fn, *args, **kwargs):
    before = os.environ.get("FERTILITY_NATIVE")
    os.environ["FERTILITY_NATIVE"] = "0"
    try:
        return fn(*args, **kwargs)
    finally:
        if before is None:
            del os.environ["FERTILITY_NATIVE"]
        else:
            os.environ["FERTILITY_NATIVE"] = before


def uv_sphere(segments, rings, seed=0, jitter=0.0):
    """A UV sphere as Blender makes it: quads between rings, triangle fans at the poles (long
    thin triangles there when ``segments`` is large)."""
    rng = np.random.default_rng(seed)
    th = np.pi * np.arange(1, rings) / rings
    ph = 2 * np.pi * np.arange(segments) / segments
    t, p = np.meshgrid(th, ph, indexing="ij")
    pts = np.column_stack([np.sin(t).ravel() * np.cos(p).ravel(), np.sin(t).ravel() * np.sin(p).ravel(),
                           np.cos(t).ravel()])
    pts = np.concatenate([pts, [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]])
    top, bottom = pts.shape[0] - 2, pts.shape[0] - 1
    idx = np.arange((rings - 1) * segments).reshape(rings - 1, segments)
    nxt = np.roll(idx, -1, axis=1)
    quads_a = np.stack([idx[:-1], idx[1:], nxt[1:]], -1).reshape(-1, 3)
    quads_b = np.stack([idx[:-1], nxt[1:], nxt[:-1]], -1).reshape(-1, 3)
    fan_top = np.stack([np.full(segments, top), idx[0], nxt[0]], -1)
    fan_bottom = np.stack([np.full(segments, bottom), nxt[-1], idx[-1]], -1)
    tri = np.concatenate([fan_top, quads_a, quads_b, fan_bottom]).astype(np.int64)
    if jitter:
        pts = pts + rng.normal(scale=jitter, size=pts.shape)
    return np.ascontiguousarray(pts), tri


def pole_queries(pts, tri, n, seed, lift=(1e-4, 0.05)):
    """Points on random triangles near the poles (and some anywhere), lifted along the radius."""
    rng = np.random.default_rng(seed)
    z = np.abs(pts[tri].mean(axis=1)[:, 2])
    polar = np.flatnonzero(z >= np.quantile(z, 0.9))
    t = np.concatenate([rng.choice(polar, n - n // 4), rng.integers(0, tri.shape[0], n // 4)])
    w = rng.dirichlet([0.3, 0.3, 0.3], t.size)
    on = np.einsum("ij,ijk->ik", w, pts[tri[t]])
    return on * (1.0 + rng.uniform(*lift, (t.size, 1)))


def count_exact_rows(monkeypatch):
    seen = []
    for name in ("_exact_pass_few", "_exact_pass"):
        f = getattr(closest, name)

        def spy(*a, _f=f, **k):
            seen.append(a[3].size)
            return _f(*a, **k)
        monkeypatch.setattr(closest, name, spy)
    return seen


def assert_same_snap(pts, tri, q, tables=None):
    got = closest.closest_points_on_mesh(pts, tri, q, tables=tables)
    want = numpy_path(closest.closest_points_on_mesh, pts, tri, q, tables=tables)
    for a, b in zip(got, want):
        assert a.tobytes() == b.tobytes()
    return got


# --- the longest edges and reaches (fu_longest_edge2, fu_centroid_reach) ----------------------

@settings(max_examples=150, deadline=None)
@given(n=st.integers(0, 60), t=st.integers(0, 200), seed=st.integers(0, 2**31 - 1),
       scale=st.sampled_from([1.0, 1e-6, 1e6]), lattice=st.booleans(), threads=st.sampled_from(["1", "2"]))
def test_longest_edge2_and_centroid_reach_are_numpys(n, t, seed, scale, lattice, threads):
    rng = np.random.default_rng(seed)
    n = max(n, 1)
    pts = (rng.integers(-3, 4, (n, 3)).astype(float) if lattice else rng.normal(size=(n, 3))) * scale
    tri = rng.integers(0, n, (t, 3)).astype(np.int64)
    if t > 2:
        tri[: t // 3, 2] = tri[: t // 3, 1]  # segments and points: zero edges, ties
        tri[0] = tri[0, 0]
    before = os.environ.get("FERTILITY_THREADS")
    os.environ["FERTILITY_THREADS"] = threads
    try:
        got = closest._longest_edge2(pts, tri)
        got_c = closest._centroid_reach(pts, tri)
    finally:
        if before is None:
            del os.environ["FERTILITY_THREADS"]
        else:
            os.environ["FERTILITY_THREADS"] = before
    want = numpy_path(closest._longest_edge2, pts, tri)
    assert got.shape == (t,) and got.tobytes() == want.tobytes()
    want_c = numpy_path(closest._centroid_reach, pts, tri)
    assert got_c[0].shape == (t, 3) and got_c[1].shape == (t,)
    assert got_c[0].tobytes() == want_c[0].tobytes() and got_c[1].tobytes() == want_c[1].tobytes()
    if t:  # (the median of no triangles is numpy's warning)
        got, want = closest._reach(pts, tri), numpy_path(closest._reach, pts, tri)
        assert np.array_equal(got[0], want[0]) and np.float64(got[1]).tobytes() == np.float64(want[1]).tobytes()


def test_longest_edge2_blocks_and_not_finite(monkeypatch):
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(500, 3))
    pts[7] = [np.nan, 0, 0]
    pts[8] = [np.inf, 0, 0]
    tri = rng.integers(0, 500, (5000, 3)).astype(np.int64)
    monkeypatch.setattr(closest, "_EDGE_BLOCK", 333)  # many blocks, on both workers
    for threads in ("1", "2"):
        monkeypatch.setenv("FERTILITY_THREADS", threads)
        got = closest._longest_edge2(pts, tri)
        want = numpy_path(closest._longest_edge2, pts, tri)
        assert got.tobytes() == want.tobytes()
        assert np.isnan(got).any()
        with np.errstate(invalid="ignore"):  # inf - inf: numpy's warning
            got_c, want_c = closest._centroid_reach(pts, tri), numpy_path(closest._centroid_reach, pts, tri)
        assert got_c[0].tobytes() == want_c[0].tobytes() and got_c[1].tobytes() == want_c[1].tobytes()
    big, reach = closest._reach(pts, tri)
    want = numpy_path(closest._reach, pts, tri)
    assert np.array_equal(big, want[0]) and np.float64(reach).tobytes() == np.float64(want[1]).tobytes()


def test_reach_median_even_and_odd():
    # np.median's mean of the two middle values (even T) decides which triangles are big
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [9, 0, 0], [0, 30, 0]], float)
    for tri in ([[0, 1, 2], [0, 3, 2], [0, 1, 4], [0, 3, 4]], [[0, 1, 2], [0, 3, 2], [0, 1, 4]]):
        tri = np.array(tri, np.int64)
        got = closest._reach(pts, tri)
        want = numpy_path(closest._reach, pts, tri)
        assert np.array_equal(got[0], want[0]) and got[1] == want[1]


# --- the ball query (fu_grid_ball) -----------------------------------------------------------

def tree_ball(pts, q, r):
    return [np.asarray(f, np.int64) for f in closest.point_tree(pts).query_ball_point(q, r)]


def assert_ball_is_trees(pts, q, r):
    search = closest._NearestPoints(np.ascontiguousarray(pts, np.float64))
    assert search._grid is not None
    start, ids = search.ball(q, r)
    want = tree_ball(pts, q, r)
    assert start.shape == (q.shape[0] + 1,) and start[0] == 0 and start[-1] == ids.size
    for i, f in enumerate(want):
        assert np.array_equal(ids[start[i]:start[i + 1]], f), i


@settings(max_examples=150, deadline=None)
@given(n=st.integers(1, 400), nq=st.integers(0, 30), seed=st.integers(0, 2**31 - 1),
       lattice=st.booleans(), flat=st.booleans(), rscale=st.sampled_from([0.0, 1e-3, 0.1, 0.5, 3.0]))
def test_grid_ball_is_the_trees(n, nq, seed, lattice, flat, rscale):
    rng = np.random.default_rng(seed)
    pts = rng.integers(0, 6, (n, 3)).astype(float) / 5 if lattice else rng.random((n, 3))
    if flat:
        pts[:, 2] = 0.0
    q = np.concatenate([rng.uniform(-0.5, 1.5, (nq, 3)), pts[rng.integers(0, n, min(nq, 5))]])
    r = rng.random(q.shape[0]) * rscale
    assert_ball_is_trees(pts, q, r)


def test_grid_ball_border_and_awkward_rows():
    rng = np.random.default_rng(4)
    pts = rng.random((300, 3))
    q = rng.random((20, 3))
    # radius exactly a point's distance (and one ulp either side): the tree decides those
    d = np.linalg.norm(pts[rng.integers(0, 300, 20)] - q, axis=1)
    for r in (d, np.nextafter(d, 0), np.nextafter(d, 2)):
        assert_ball_is_trees(pts, q, r)
    lattice = rng.integers(0, 4, (200, 3)).astype(float)  # many points at one distance
    assert_ball_is_trees(lattice, np.array([[1.5, 1.5, 1.5], [0.0, 0.0, 0.0]]), np.array([np.sqrt(0.75), 1.0]))
    assert_ball_is_trees(pts, np.array([[0.5, 0.5, 0.5], [9.0, 9.0, 9.0], [0.5, 0.5, 0.5]]),
                         np.array([np.inf, 0.1, 0.2]))
    search = closest._NearestPoints(pts)
    for bad in ([np.nan, 0, 0], [np.inf, 0, 0]):  # left to the tree, which refuses them
        q2 = np.array([[0.5, 0.5, 0.5], bad])
        with pytest.raises(ValueError):
            closest.point_tree(pts).query_ball_point(q2, [0.3, 0.3])
        with pytest.raises(ValueError):
            search.ball(q2, np.array([0.3, 0.3]))
    start, ids = search.ball(np.zeros((0, 3)), np.zeros(0))
    assert start.tolist() == [0] and ids.size == 0
    # more ids than the first guess of room
    start, ids = search.ball(np.full((2, 3), 0.5), np.array([5.0, 5.0]))
    assert np.array_equal(ids, np.tile(np.arange(300), 2))


# --- the exact pass on skins with long thin triangles ---------------------------------------

@settings(max_examples=40, deadline=None)
@given(segments=st.integers(3, 120), rings=st.integers(2, 12), seed=st.integers(0, 2**31 - 1),
       jitter=st.sampled_from([0.0, 1e-4]), with_tables=st.booleans(),
       lift=st.sampled_from([(1e-4, 0.05), (0.0, 1e-6), (0.05, 0.5)]), many=st.booleans())
def test_exact_pass_on_pole_fans_same_bits(segments, rings, seed, jitter, with_tables, lift, many):
    pts, tri = uv_sphere(segments, rings, seed, jitter)
    q = pole_queries(pts, tri, 40, seed, lift)
    tables = closest.mesh_tables(pts, tri) if with_tables else None
    few = closest.FEW_EXACT
    closest.FEW_EXACT = -1 if many else few  # many: every exact row through _exact_pass
    try:
        assert_same_snap(pts, tri, q, tables)
    finally:
        closest.FEW_EXACT = few


@settings(max_examples=40, deadline=None)
@given(n=st.integers(4, 200), seed=st.integers(0, 2**31 - 1), big=st.integers(0, 3))
def test_exact_pass_on_slivers_same_bits(n, seed, big):
    # slivers between random points on a line and a far point, plus a few huge triangles (the
    # big ones, tested against every row)
    rng = np.random.default_rng(seed)
    pts = np.column_stack([rng.random(n), rng.random(n) * 1e-3, rng.random(n) * 1e-3])
    pts = np.concatenate([pts, [[0.5, 0.3, 0.0], [50, 0, 0], [0, 50, 0], [0, 0, 50]]])
    tri = np.column_stack([rng.integers(0, n, n), rng.integers(0, n, n), np.full(n, n)]).astype(np.int64)
    tri = np.concatenate([tri, np.tile([[n + 1, n + 2, n + 3]], (big, 1))]).astype(np.int64)
    q = np.concatenate([rng.random((30, 3)) * [1, 0.4, 0.1], rng.normal(size=(5, 3))])
    assert_same_snap(pts, tri, q)


def test_bench_like_uv_sphere_reaches_the_exact_pass_without_a_tree(monkeypatch):
    pts, tri = uv_sphere(256, 128, jitter=1e-6)
    q = pole_queries(pts, tri, 200, 11)
    rows = count_exact_rows(monkeypatch)
    want = numpy_path(closest.closest_points_on_mesh, pts, tri, q)
    assert rows and 0 < rows[-1] <= closest.FEW_EXACT
    rows.clear()

    def no_tree(points):
        raise AssertionError("a k-d tree was built")
    monkeypatch.setattr(closest, "point_tree", no_tree)
    got = closest.closest_points_on_mesh(pts, tri, q)
    assert rows and 0 < rows[-1] <= closest.FEW_EXACT
    for a, b in zip(got, want):
        assert a.tobytes() == b.tobytes()
    tables = closest.mesh_tables(pts, tri)
    for a, b in zip(closest.closest_points_on_mesh(pts, tri, q, tables=tables), want):
        assert a.tobytes() == b.tobytes()


def test_many_exact_rows_without_a_tree(monkeypatch):
    # more rows than FEW_EXACT: _exact_pass, its centroids searched on a grid
    pts, tri = uv_sphere(256, 64, jitter=1e-6)
    q = pole_queries(pts, tri, 3000, 12)
    rows = count_exact_rows(monkeypatch)
    want = numpy_path(closest.closest_points_on_mesh, pts, tri, q)
    assert rows and rows[-1] > closest.FEW_EXACT
    monkeypatch.setattr(closest, "_centroid_tree", lambda c: pytest.fail("a k-d tree was built"))
    monkeypatch.setattr(closest, "point_tree", lambda p: pytest.fail("a k-d tree was built"))
    got = closest.closest_points_on_mesh(pts, tri, q)
    for a, b in zip(got, want):
        assert a.tobytes() == b.tobytes()


def test_exact_pass_with_a_given_tree_is_the_same(monkeypatch):
    pts, tri = uv_sphere(64, 16)
    q = pole_queries(pts, tri, 50, 5)
    tree = closest.point_tree(pts)
    want = closest.closest_points_on_mesh(pts, tri, q)
    for a, b in zip(closest.closest_points_on_mesh(pts, tri, q, tree=tree), want):
        assert a.tobytes() == b.tobytes()


# --- a groom, end to end ---------------------------------------------------------------------

def _sha(path):
    return hashlib.sha256(open(path, "rb").read()).hexdigest()
