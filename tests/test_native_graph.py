"""The compiled edge-graph kernels (core.graph: CSR layout by counting, edge lengths) against numpy."""

import os

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from fertility_usd.core import graph, native

pytestmark = pytest.mark.skipif(native.library() is None and os.environ.get("CI") != "true", reason=native.status())


def _numpy(monkeypatch, f):
    with monkeypatch.context() as m:
        m.setenv("FERTILITY_NATIVE", "0")
        return f()


@settings(max_examples=120, deadline=None)
@given(n=st.integers(1, 120), t=st.integers(1, 300), seed=st.integers(0, 2**31), scale=st.floats(-6, 6))
def test_layout_and_lengths_are_numpys(n, t, seed, scale):
    rng = np.random.default_rng(seed)
    tri = rng.integers(0, n, (t, 3))              # repeated corners give self-loop edges too
    edges = graph.unique_edges(tri, n)
    points = rng.normal(size=(n, 3)) * 10.0 ** scale
    points[rng.integers(0, n)] = points[0]        # a zero-length edge, floored
    mp = pytest.MonkeyPatch()
    try:
        want = _numpy(mp, lambda: graph.csr_layout(edges, n))
        want_len = _numpy(mp, lambda: graph.edge_lengths(points, edges))
    finally:
        mp.undo()
    got = graph.csr_layout(edges, n)
    for a, b in zip(got, want):
        assert a.dtype == b.dtype and np.array_equal(a, b)
    assert graph.edge_lengths(points, edges).tobytes() == want_len.tobytes()


def test_unsorted_edges_take_the_general_path(monkeypatch):
    edges = np.array([[2, 3], [0, 1], [1, 2]])
    got = graph.csr_layout(edges, 4)
    want = _numpy(monkeypatch, lambda: graph.csr_layout(edges, 4))
    assert all(np.array_equal(a, b) for a, b in zip(got, want))
    indptr, cols, entry = got
    assert indptr.tolist() == [0, 1, 3, 5, 6] and cols.tolist() == [1, 0, 2, 1, 3, 2]


def test_hand_case():
    # a triangle and a self-loop: row 1 holds (0, 1) below it, then (1, 1) twice (both halves), then (1, 2)
    indptr, cols, entry = graph.csr_layout(np.array([[0, 1], [0, 2], [1, 1], [1, 2]]), 3)
    assert indptr.tolist() == [0, 2, 6, 8]
    assert cols.tolist() == [1, 2, 0, 1, 1, 2, 0, 1]
    assert entry.tolist() == [0, 1, 0, 2, 2, 3, 1, 3]


@settings(max_examples=80, deadline=None)
@given(n=st.integers(1, 100), t=st.integers(1, 300), seed=st.integers(0, 2**31), loops=st.booleans())
def test_edges_from_half_edges_are_numpys(n, t, seed, loops):
    rng = np.random.default_rng(seed)
    tri = rng.integers(0, n, (t, 3))
    if not loops:
        tri = tri[(tri[:, 0] != tri[:, 1]) & (tri[:, 1] != tri[:, 2]) & (tri[:, 0] != tri[:, 2])]
    keys, sh = graph.sorted_half_edges(tri, n)
    got = graph.edges_from_half_edges(keys, sh, tri)
    mp = pytest.MonkeyPatch()
    try:
        want = _numpy(mp, lambda: graph.edges_from_half_edges(keys, sh, tri))
    finally:
        mp.undo()
    assert got.dtype == want.dtype and np.array_equal(got, want)
    assert np.array_equal(got, graph.unique_edges(tri, n).reshape(-1, 2))
