"""The skin's edge graph: hand-checked edges and lengths, and the insertion shortcut against a rebuild."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from fertility_usd.core import graph, refine


def test_two_triangles_by_hand():
    pts = np.array([[0, 0, 0], [3, 0, 0], [0, 4, 0], [3, 4, 0]], float)
    tri = np.array([[0, 1, 2], [1, 3, 2]])
    e = graph.unique_edges(tri, 4)
    np.testing.assert_array_equal(e, [[0, 1], [0, 2], [1, 2], [1, 3], [2, 3]])
    g = graph.as_scipy(graph.edge_graph(pts, e, assume_unique=True))
    assert (g != g.T).nnz == 0
    assert g[1, 2] == 5.0 and g[0, 1] == 3.0 and g[2, 3] == 3.0 and g[0, 3] == 0.0
    np.testing.assert_array_equal(g.indptr, [0, 2, 5, 8, 10])


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 9), roots=st.integers(1, 40),
       clustered=st.booleans(), on_edges=st.booleans())
def test_adding_inserted_roots_equals_a_rebuild(seed, n, roots, clustered, on_edges):
    rng = np.random.default_rng(seed)
    u, v = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij")
    pts = np.stack([u, v, np.sin(3 * u) * v], -1).reshape(-1, 3)
    i = np.arange(n - 1)
    a = (i[:, None] * n + i[None, :]).ravel()
    tri = np.concatenate([np.stack([a, a + n, a + 1], 1), np.stack([a + 1, a + n, a + n + 1], 1)])
    # several roots in one triangle (more insertion rounds), and roots on edges
    root_tri = np.full(roots, rng.integers(0, len(tri))) if clustered else rng.integers(0, len(tri), roots)
    bary = rng.dirichlet(np.ones(3), roots)
    if on_edges:
        bary[::2, 2] = 0.0
        bary[::2] /= bary[::2].sum(axis=1, keepdims=True)
    ref = refine.insert_roots(pts, tri, root_tri, bary)
    e0 = graph.unique_edges(tri, len(pts))
    g0 = graph.edge_graph(pts, e0, assume_unique=True)
    e1, g1 = graph.add_vertex_edges(e0, g0, ref.points, ref.new_edges)
    e2 = graph.unique_edges(ref.triangles, len(ref.points))
    g2 = graph.edge_graph(ref.points, e2, assume_unique=True)
    np.testing.assert_array_equal(e1, e2)
    np.testing.assert_array_equal(g1.indptr, g2.indptr)
    np.testing.assert_array_equal(g1.indices, g2.indices)
    np.testing.assert_array_equal(g1.data, g2.data)


def _layout_by_full_sort(edges, n):
    """csr_layout's meaning spelled out: both directions of every edge, sorted by (row, col, edge)."""
    m = edges.shape[0]
    rows = np.concatenate([edges[:, 0], edges[:, 1]])
    cols = np.concatenate([edges[:, 1], edges[:, 0]])
    eid = np.concatenate([np.arange(m), np.arange(m)])
    order = np.lexsort((eid, cols, rows))
    return np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=n))]), cols[order], eid[order]


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 30), t=st.integers(0, 60), sorted_input=st.booleans())
def test_csr_layout_equals_the_full_sort(seed, n, t, sorted_input):
    """The half-sort path (sorted unique edges, degenerate triangles' self-loops included) and the
    general one give the matrix layout of one sort over both directions."""
    rng = np.random.default_rng(seed)
    tri = rng.integers(0, n, (t, 3))   # repeated corners: zero-length edges and self-loops
    edges = graph.unique_edges(tri, n)
    if not sorted_input and edges.shape[0] > 1:
        edges = edges[rng.permutation(edges.shape[0])]
    indptr, cols, entry = graph.csr_layout(edges, n)
    want = _layout_by_full_sort(edges, n)
    np.testing.assert_array_equal(indptr, want[0])
    np.testing.assert_array_equal(cols, want[1])
    np.testing.assert_array_equal(entry, want[2])


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 30), t=st.integers(0, 60))
def test_edges_from_the_shared_half_edge_sort_equal_unique_edges(seed, n, t):
    """The style mesh takes its edges from the half-edge sort it shares with the topology
    counts: the same array as unique_edges, self-loops of repeated corners included."""
    tri = np.random.default_rng(seed).integers(0, n, (t, 3))
    keys, sh = graph.sorted_half_edges(tri, n)
    got = graph.edges_from_half_edges(keys, sh, tri)
    want = graph.unique_edges(tri, n)
    assert got.dtype == want.dtype
    np.testing.assert_array_equal(got, want.reshape(-1, 2))


def test_component_roots_agree_with_scipy():
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    from fertility_usd.core.graph import component_roots

    rng = np.random.default_rng(7)
    for _ in range(200):
        n = int(rng.integers(1, 200))
        e = rng.integers(0, n, (int(rng.integers(0, 300)), 2))
        roots = component_roots(n, e)
        count, label = connected_components(coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)),
                                            directed=False)
        assert len(set(zip(roots.tolist(), label.tolist()))) == count == np.unique(roots).size
        assert all(r == np.flatnonzero(roots == r).min() for r in np.unique(roots))
    assert component_roots(3, np.zeros((0, 2), np.int64)).tolist() == [0, 1, 2]
    assert component_roots(4, np.array([[3, 2], [2, 1]])).tolist() == [0, 1, 1, 1]


@settings(max_examples=30, deadline=None)
@given(n=st.integers(1, 40), m=st.integers(0, 120), wide=st.booleans(), seed=st.integers(0, 2**32 - 1))
def test_edge_graph_type_holds_what_scipys_matrix_holds(n, m, wide, seed):
    """The light CSR type keeps scipy's index type and shares its arrays with as_scipy()."""
    from scipy.sparse import csr_matrix

    rng = np.random.default_rng(seed)
    rows = np.sort(rng.integers(0, n, m))
    indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=n))])
    indices = rng.integers(0, n, m)
    data = rng.random(m)
    dt = np.int64 if wide else np.int32
    ours = graph.EdgeGraph(data, indices.astype(dt), indptr.astype(dt), (n, n))
    theirs = csr_matrix((data, indices.astype(dt), indptr.astype(dt)), shape=(n, n))
    for k in ("indptr", "indices", "data"):
        a, b = getattr(ours, k), getattr(theirs, k)
        assert a.dtype == b.dtype and np.array_equal(a, b), k
    assert ours.shape == theirs.shape and ours.nnz == theirs.nnz
    again = graph.as_scipy(ours)
    for k in ("indptr", "indices", "data"):
        a, b = getattr(again, k), getattr(ours, k)
        assert a.dtype == b.dtype and np.array_equal(a, b), k
        assert b.size == 0 or np.shares_memory(a, b), k  # no copy
    assert graph.as_scipy(theirs) is theirs


def test_edge_graph_type_refuses_what_is_no_csr_matrix():
    import pytest

    with pytest.raises(ValueError, match="square"):
        graph.EdgeGraph(np.zeros(0), np.zeros(0, np.int32), np.zeros(3, np.int32), (2, 3))
    with pytest.raises(ValueError, match="do not make a CSR matrix of 2 rows"):
        graph.EdgeGraph(np.zeros(1), np.zeros(2, np.int32), np.zeros(3, np.int32), (2, 2))


def test_a_groom_imports_no_scipy_sparse(tmp_path):
    """scipy.sparse costs ~0.07 s at import and runs a subprocess (lscpu): a groom does without."""
    import os
    import subprocess
    import sys

    # the creature has an island without guides (its report names it: found without scipy too)
    sample = os.path.join(os.path.dirname(__file__), "..", "samples", "creature_groomed.usda")
    code = ("import sys; from fertility_usd import pipeline; "
            f"pipeline.groom({sample!r}, {str(tmp_path / 'fur.usdc')!r}, quiet=True); "
            "print(sorted(m for m in sys.modules if m.startswith('scipy')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == "[]"
