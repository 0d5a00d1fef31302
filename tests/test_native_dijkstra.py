"""The C multi-source Dijkstra (native/dijkstra.c) against scipy's, bit for bit, ties included."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import warnings

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import Delaunay

from fertility_usd.core import geodesic, graph, native


@pytest.fixture(autouse=True)
def kernels():
    if native.library() is None:
        if os.environ.get("CI") == "true":
            pytest.fail(native.status())
        pytest.skip(native.status())


def scipy_forest(g, seeds):
    d, p, s = dijkstra(g, directed=True, indices=np.asarray(seeds, np.int64), min_only=True,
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
@given(n=st.integers(1, 80), density=st.floats(0, 5), levels=st.integers(1, 4), scale=st.sampled_from([1.0, 0.1, 1e-3]),
       symmetric=st.booleans(), wide=st.booleans(), n_seeds=st.integers(1, 8), seed=st.integers(0, 2**31 - 1))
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


def test_groom_same_bytes_with_and_without_kernels(tmp_path, samples_dir):
    pytest.importorskip("pxr")
    from installed import exe  # noqa: PLC0415

    asset = os.path.join(samples_dir, "hand.usda")
    for name, env in (("numpy", "0"), ("native", "1")):
        (tmp_path / name).mkdir()
        shutil.copy(asset, tmp_path / name / "hand.usda")
        proc = subprocess.run([exe(), "groom", str(tmp_path / name / "hand.usda"), "-o",
                               str(tmp_path / name / "fur.usdc"), "-q"], capture_output=True, text=True,
                              timeout=600, env=dict(os.environ, FERTILITY_NATIVE=env))
        assert proc.returncode == 0, proc.stderr
    files = sorted(p.relative_to(tmp_path / "numpy") for p in (tmp_path / "numpy").rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(tmp_path / "native") for p in (tmp_path / "native").rglob("*")
                           if p.is_file())
    for f in files:
        assert _sha(tmp_path / "numpy" / f) == _sha(tmp_path / "native" / f), f
