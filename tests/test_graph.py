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
    g = graph.edge_graph(pts, e, assume_unique=True)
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
