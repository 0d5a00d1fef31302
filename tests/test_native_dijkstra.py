"""The C multi-source Dijkstra (native/dijkstra.c) against scipy's, bit for bit, ties included."""

from __future__ import annotations

import hashlib
import os
import warnings

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import Delaunay

from fertility_usd.core import geodesic, graph, native


pytestmark = pytest.mark.usefixtures("kernels")  # tests/conftest.py: skip, or fail under CI, without them


def scipy_forest(g, seeds):
    d, p, s = dijkstra(graph.as_scipy(g), directed=True, indices=np.asarray(seeds, np.int64), min_only=True,
                       return_predecessors=True)
    return d, p.astype(np.int64), s.astype(np.int64)


def assert_same(g, seeds):
    want = scipy_forest(g, seeds)
    got = geodesic.shortest_forest(g, seeds)
    assert got[0].dtype == np.float64 and got[1].dtype == np.int64 and got[2].dtype == np.int64
    assert got[0].tobytes() == want[0].tobytes()
    assert np.array_equal(got[1], want[1])
    assert np.array_equal(got[2], want[2])


def random_graph(rng, n, m, weights, symmetric, wide):
    r = rng.integers(0, n, m)
    c = rng.integers(0, n, m)
    w = weights(m)
    if symmetric:
        r, c, w = np.r_[r, c], np.r_[c, r], np.r_[w, w]
    g = sp.csr_matrix((w, (r, c)), shape=(n, n))  # duplicates summed; explicit zeros kept
    if wide:
        g.indptr = g.indptr.astype(np.int64)
        g.indices = g.indices.astype(np.int64)
    return g


@settings(max_examples=400, deadline=None)
@given(n=st.integers(1, 80), density=st.floats(0, 5), levels=st.integers(1, 4),
       scale=st.sampled_from([1.0, 0.1, 1e-3]), symmetric=st.booleans(), wide=st.booleans(),
       n_seeds=st.integers(1, 8), seed=st.integers(0, 2**31 - 1))
def test_small_integer_weights_many_ties(n, density, levels, scale, symmetric, wide, n_seeds, seed):
    # weights from {0, 1, ..., levels-1} x scale: equal distances everywhere, zero-weight
    # edges, self loops, several parts, repeated seeds
    rng = np.random.default_rng(seed)
    g = random_graph(rng, n, int(density * n), lambda m: rng.integers(0, levels, m) * scale, symmetric, wide)
    assert_same(g, rng.integers(0, n, n_seeds))


def test_one_vertex_and_no_edges():
    g = sp.csr_matrix((1, 1))
    assert_same(g, [0])
    assert_same(g, [0, 0])
    g = sp.csr_matrix((5, 5))
    assert_same(g, [3, 1])
    assert_same(sp.csr_matrix(([2.0], ([0], [0])), shape=(1, 1)), [0])  # a self loop


def test_disconnected_parts_and_unreached_markers():
    # two triangles; seeds in one only: the other keeps scipy's -9999 and inf
    r = [0, 1, 2, 3, 4, 5]
    c = [1, 2, 0, 4, 5, 3]
    g = sp.csr_matrix((np.ones(12), (r + c, c + r)), shape=(7, 7))
    assert_same(g, [0])
    d, p, s = geodesic.shortest_forest(g, [0])
    assert np.isinf(d[3:]).all() and (p[3:] == -9999).all() and (s[3:] == -9999).all() and p[0] == -9999


def test_tie_goes_to_the_higher_vertex_first():
    # vertex 2 is 1 from both seeds 0 and 1: scipy scans the higher seed first (its heap is a
    # max-heap of (-dist, vertex)), so 2 belongs to seed 1
    g = sp.csr_matrix((np.ones(4), ([0, 2, 1, 2], [2, 0, 2, 1])), shape=(3, 3))
    assert_same(g, [0, 1])
    assert geodesic.shortest_forest(g, [0, 1])[2][2] == 1


def test_inf_and_nan_weights_are_read_as_scipy_reads_them():
    rng = np.random.default_rng(1)
    for _ in range(50):
        n = 30
        w = rng.integers(1, 3, 90).astype(float)
        w[rng.random(90) < 0.2] = np.inf
        w[rng.random(90) < 0.2] = np.nan
        g = sp.csr_matrix((w, (rng.integers(0, n, 90), rng.integers(0, n, 90))), shape=(n, n))
        assert_same(g, rng.integers(0, n, 3))


def test_negative_weights_and_bad_seeds_are_scipys_answer():
    g = sp.csr_matrix((np.array([1.0, -0.5]), ([0, 1], [1, 2])), shape=(3, 3))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert_same(g, [0])
    assert any("negative" in str(w.message) for w in caught)
    with pytest.raises(ValueError):
        geodesic.shortest_forest(g, [3])


def test_not_csr_and_float32_weights():
    rng = np.random.default_rng(2)
    g = random_graph(rng, 40, 120, lambda m: rng.integers(0, 3, m).astype(np.float32), True, False)
    assert_same(g, [1, 5])
    assert_same(g.tocoo(), [1, 5])
    assert_same(g.tocsc(), [1, 5])


def mesh_graph(n_points, seed):
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0, 1, (n_points, 2))
    tri = Delaunay(xy).simplices.astype(np.int64)
    pts = np.column_stack([xy, 0.1 * np.sin(3 * xy[:, 0]) * np.cos(2 * xy[:, 1])])
    return graph.edge_graph(pts, graph.unique_edges(tri, pts.shape[0]))


def grid_graph(k):
    # a regular grid with unit edges: exact ties all over the cell borders
    i = np.arange(k * k).reshape(k, k)
    e = np.concatenate([np.stack([i[:, :-1].ravel(), i[:, 1:].ravel()], 1),
                        np.stack([i[:-1].ravel(), i[1:].ravel()], 1),
                        np.stack([i[:-1, :-1].ravel(), i[1:, 1:].ravel()], 1)])
    pts = np.column_stack([(np.arange(k * k) % k).astype(float), (np.arange(k * k) // k).astype(float),
                           np.zeros(k * k)])
    return graph.edge_graph(pts, e)


def test_skin_graphs():
    rng = np.random.default_rng(3)
    for seed in range(4):
        g = mesh_graph(3000, seed)
        assert_same(g, rng.choice(g.shape[0], 60, replace=False))
    g = grid_graph(120)
    seeds = rng.choice(g.shape[0], 200, replace=False)
    assert_same(g, seeds)
    source, dist, _ = geodesic.colour_tree(g, seeds)
    assert geodesic.has_exact_ties(g, source, dist)  # the ties this test is about are there


def test_colour_tree_and_local_recolouring_unchanged(monkeypatch):
    # colour_tree's and recolour_local's answers with the kernel and with scipy alone
    g = mesh_graph(2000, 7)
    rng = np.random.default_rng(5)
    seeds = rng.choice(g.shape[0], 40, replace=False)
    native_tree = geodesic.colour_tree(g, seeds)
    native_local = geodesic.recolour_local(g, seeds[1:], *native_tree)
    monkeypatch.setenv("FERTILITY_NATIVE", "0")
    numpy_tree = geodesic.colour_tree(g, seeds)
    numpy_local = geodesic.recolour_local(g, seeds[1:], *numpy_tree)
    for a, b in zip(native_tree, numpy_tree):
        assert a.dtype == b.dtype and a.tobytes() == b.tobytes()
    assert (native_local is None) == (numpy_local is None)
    if native_local is not None:
        for a, b in zip(native_local[:3], numpy_local[:3]):
            assert a.tobytes() == b.tobytes()


def _sha(path):
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


# --- the snap's nearest mesh points (native/dijkstra.c fu_grid_knn) and closest_points_on_mesh


def tree_query(points, queries, k):
    from fertility_usd.core.closest import point_tree  # noqa: PLC0415

    return point_tree(points).query(queries, k=k)


def assert_grid_is_the_tree(points, queries, k):
    from fertility_usd.core.closest import _NearestPoints  # noqa: PLC0415

    search = _NearestPoints(np.ascontiguousarray(points, np.float64))
    assert search._grid is not None
    got = search.query(queries, k)
    want = tree_query(points, queries, k)
    assert got[0].tobytes() == np.asarray(want[0]).tobytes()
    assert np.array_equal(got[1], want[1])
    # unordered: the same distances and the same set of points in every row
    d, i = search.query(queries, k, ordered=False)
    assert d.tobytes() == np.asarray(want[0]).tobytes()
    assert np.array_equal(np.sort(i.reshape(len(queries), k), axis=1),
                          np.sort(np.asarray(want[1]).reshape(len(queries), k), axis=1))
    tree = search.tree()
    assert np.array_equal(search.mins, tree.mins) and np.array_equal(search.maxes, tree.maxes)


@settings(max_examples=150, deadline=None)
@given(n=st.integers(1, 3000), nq=st.integers(0, 200), k=st.sampled_from([1, 2, 8]), lattice=st.booleans(),
       flat=st.booleans(), spread=st.sampled_from([1e-3, 1.0, 1e3]), seed=st.integers(0, 2**31 - 1))
def test_grid_nearest_points_are_the_trees(n, nq, k, lattice, flat, spread, seed):
    # lattice points (exact ties everywhere), duplicates, flat sets, queries off the set
    rng = np.random.default_rng(seed)
    if lattice:
        pts = rng.integers(0, 6, (n, 3)).astype(float) * spread
        q = rng.integers(-2, 8, (nq, 3)) * spread * 0.5
    else:
        pts = rng.normal(size=(n, 3)) * spread
        q = rng.normal(size=(nq, 3)) * spread * rng.choice([0.5, 1.0, 5.0])
    if flat:
        pts[:, 2] = 0.0
    if nq and rng.random() < 0.3:
        q[: nq // 2] = pts[rng.integers(0, n, nq // 2)]  # on points
    assert_grid_is_the_tree(pts, q, min(k, n))


def test_grid_awkward_sets():
    assert_grid_is_the_tree(np.zeros((1, 3)), np.array([[1.0, 2, 3], [0, 0, 0]]), 1)
    assert_grid_is_the_tree(np.ones((50, 3)), np.array([[1.0, 2, 3], [1, 1, 1]]), 8)  # all one point
    pts = np.random.default_rng(0).normal(size=(2000, 3))
    assert_grid_is_the_tree(pts, np.array([[1e6, 0, 0], [0, 0, 0]]), 8)  # far: the tree answers
    from fertility_usd.core.closest import _NearestPoints  # noqa: PLC0415

    with pytest.raises(ValueError, match="finite"):  # as the tree refuses them
        _NearestPoints(pts).query(np.array([[np.nan, 0, 0]]), 1)
    # a dense cluster and one far outlier: the cluster fills a cell or two, so the search meets
    # too many points and leaves the queries to the tree
    crowded = np.concatenate([np.random.default_rng(1).normal(size=(20000, 3)) * 1e-3, [[1e3, 1e3, 1e3]]])
    assert_grid_is_the_tree(crowded, crowded[:50] + 1e-4, 8)


def sphere_mesh(k, seed):
    # a cube sphere: every query's nearest points and fans as on the bench skin
    rng = np.random.default_rng(seed)
    u = np.linspace(-1, 1, k + 1)
    faces, pts = [], []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            a, b = np.meshgrid(u, u, indexing="ij")
            p = np.zeros(a.shape + (3,))
            p[..., axis] = sign
            p[..., (axis + 1) % 3] = a
            p[..., (axis + 2) % 3] = b
            base = sum(x.shape[0] for x in pts)
            pts.append(p.reshape(-1, 3))
            i = np.arange((k + 1) ** 2).reshape(k + 1, k + 1) + base
            q = np.stack([i[:-1, :-1], i[1:, :-1], i[1:, 1:], i[:-1, 1:]], -1).reshape(-1, 4)
            faces.append(np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]]))
    pts = np.concatenate(pts)
    pts /= np.linalg.norm(pts, axis=1, keepdims=True)
    tri = np.concatenate(faces)
    return pts + rng.normal(scale=1e-4, size=pts.shape), tri  # seams keep duplicate points nearby


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_closest_points_on_mesh_same_bits_with_and_without_kernels(seed, monkeypatch):
    from fertility_usd.core.closest import closest_points_on_mesh  # noqa: PLC0415

    pts, tri = sphere_mesh(40, seed)
    rng = np.random.default_rng(seed)
    t = rng.integers(0, tri.shape[0], 600)
    w = rng.dirichlet([1, 1, 1], 600)
    on = np.einsum("ij,ijk->ik", w, pts[tri[t]])
    queries = np.concatenate([on, on * rng.uniform(0.9, 1.1, (600, 1)), pts[rng.integers(0, len(pts), 50)],
                              rng.normal(size=(50, 3)) * 3, [[0.0, 0.0, 0.0]]])
    got = closest_points_on_mesh(pts, tri, queries)
    monkeypatch.setenv("FERTILITY_NATIVE", "0")
    want = closest_points_on_mesh(pts, tri, queries)
    for a, b in zip(got, want):
        assert a.tobytes() == b.tobytes()


def test_marked_triangles_is_flatnonzero():
    lib = native.library()
    rng = np.random.default_rng(6)
    for n_tri in (0, 1, 1000):
        tri = rng.integers(0, 300, (n_tri, 3)).astype(np.int64)
        mark = rng.random(300) < 0.05
        out = np.empty(n_tri, np.int64)
        m = lib.fu_marked_triangles(n_tri, native.ptr(tri, np.int64), native.ptr(mark.view(np.uint8), np.uint8),
                                    native.ptr(out, np.int64))
        want = np.flatnonzero(mark[tri[:, 0]] | mark[tri[:, 1]] | mark[tri[:, 2]]) if n_tri else np.zeros(0, int)
        assert np.array_equal(out[:m], want)


@pytest.mark.parametrize("kind", ["normal", "zeros", "signed_zeros", "one"])
def test_skin_bounding_size_same_bits(kind, monkeypatch):
    from fertility_usd.core.skin import triangulate  # noqa: PLC0415

    rng = np.random.default_rng(8)
    pts = rng.normal(size=(500, 3)) * 7.3
    if kind == "zeros":
        pts[:, 1] = 0.0
    if kind == "signed_zeros":
        pts[:, 2] = np.where(rng.random(500) < 0.5, 0.0, -0.0)
    if kind == "one":
        pts = pts[:3]
    tri = rng.integers(0, pts.shape[0], (200, 3))
    tri = tri[(tri[:, 0] != tri[:, 1]) & (tri[:, 1] != tri[:, 2]) & (tri[:, 0] != tri[:, 2])]
    if kind == "one":
        tri = np.array([[0, 1, 2]])
    counts = np.full(tri.shape[0], 3)
    got = triangulate(pts, counts, tri.ravel()).bounding_size()
    monkeypatch.setenv("FERTILITY_NATIVE", "0")
    want = triangulate(pts, counts, tri.ravel()).bounding_size()
    assert np.float64(got).tobytes() == np.float64(want).tobytes()


@settings(max_examples=60, deadline=None)
@given(n=st.integers(3, 300), seed=st.integers(0, 2**31 - 1), with_tables=st.booleans(),
       lift=st.sampled_from([0.0, 0.05, 1.0]))
def test_closest_points_on_mesh_awkward_meshes_same_bits(n, seed, with_tables, lift):
    # degenerate triangles (repeated corners, zero area), stray points, queries on vertices and
    # edges (ties between the triangles of a fan), lifted off the surface (the later passes)
    from fertility_usd.core.closest import closest_points_on_mesh, mesh_tables  # noqa: PLC0415

    rng = np.random.default_rng(seed)
    pts = np.column_stack([rng.integers(0, 5, (n, 2)).astype(float), np.zeros(n)])
    pts[:, 2] = rng.choice([0.0, 0.5], n)
    tri = rng.integers(0, n, (max(1, n), 3))
    if n > 3:
        tri[: n // 10, 2] = tri[: n // 10, 1]  # segments
    q = np.concatenate([pts[rng.integers(0, n, 20)], (pts[tri[:10, 0]] + pts[tri[:10, 1]]) / 2,
                        rng.uniform(-1, 6, (20, 3))])
    q[:, 2] += lift * rng.random(q.shape[0])
    tables = mesh_tables(pts, tri) if with_tables else None
    got = closest_points_on_mesh(pts, tri, q, tables=tables)
    before = os.environ.get("FERTILITY_NATIVE")
    os.environ["FERTILITY_NATIVE"] = "0"
    try:
        want = closest_points_on_mesh(pts, tri, q, tables=tables)
    finally:
        if before is None:
            del os.environ["FERTILITY_NATIVE"]
        else:
            os.environ["FERTILITY_NATIVE"] = before
    for a, b in zip(got, want):
        assert a.tobytes() == b.tobytes()


def test_markers_outside_32_bits_are_refused_for_scipy():
    """The heap entries hold ids and markers in 32 bits: the kernel says no (-5) and the caller
    runs scipy, rather than truncate a marker."""
    lib = native.library()
    g = sp.csr_matrix((np.array([1.0]), ([0], [1])), shape=(2, 2))
    seeds = np.array([0], np.int64)
    dist, pred, source = np.empty(2), np.empty(2, np.int64), np.empty(2, np.int64)
    args = (2, native.ptr(g.indptr, g.indptr.dtype), native.ptr(g.indices, g.indices.dtype), g.indptr.dtype.itemsize,
            native.ptr(g.data, np.float64), 1, native.ptr(seeds, np.int64), native.ptr(dist, np.float64),
            native.ptr(pred, np.int64), native.ptr(source, np.int64))
    assert lib.fu_dijkstra(*args, 1 << 40, -1) == -5
    assert lib.fu_dijkstra(*args, -1, -(1 << 40)) == -5
    assert lib.fu_dijkstra(*args, -9999, -9999) == 0
    assert dist.tolist() == [0.0, 1.0] and pred.tolist() == [-9999, 0] and source.tolist() == [0, 0]
