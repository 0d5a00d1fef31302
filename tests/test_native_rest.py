"""The compiled style mesh passes (native/rest.c: border straightening, crossing edges, triangles of
three cells, style edges, the refined graph's insertions, the CSR gather) against numpy, bit for bit."""

from __future__ import annotations

import dataclasses
import hashlib
import os
import pathlib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fertility_usd.core import geodesic, graph, native
from fertility_usd.core import style_mesh as sm
from fertility_usd.core.skin import triangulate

pytestmark = pytest.mark.skipif(native.library() is None and os.environ.get("CI") != "true", reason=native.status())


def _both(monkeypatch, f, threads=None):
    """``f()`` on numpy and on the kernels (with ``threads`` workers)."""
    with monkeypatch.context() as m:
        m.setenv("FERTILITY_NATIVE", "0")
        want = f()
    with monkeypatch.context() as m:
        if threads is not None:
            m.setenv("FERTILITY_THREADS", str(threads))
        got = f()
    return want, got


def _same(a, b, path=""):
    if isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape, path
        assert a.tobytes() == b.tobytes(), path
    elif hasattr(a, "indptr"):
        for k in ("indptr", "indices", "data"):
            _same(getattr(a, k), getattr(b, k), f"{path}.{k}")
        assert a.shape == b.shape, path
    elif isinstance(a, (tuple, list)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _same(x, y, f"{path}[{i}]")
    elif isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for k in a:
            _same(a[k], b[k], f"{path}.{k}")
    else:
        assert a == b, path


def _same_style(a, b):
    for f in dataclasses.fields(a):
        if f.name != "timings":
            _same(getattr(a, f.name), getattr(b, f.name), f.name)


def _grid(n, seed, jitter=0.0, offset=(0.0, 0.0)):
    """An ``n x n`` grid of quads, split into triangles, points optionally jittered."""
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(np.arange(n, dtype=float), np.arange(n, dtype=float)), -1).reshape(-1, 2)
    g += rng.uniform(-jitter, jitter, g.shape)
    pts = np.c_[g + np.asarray(offset), np.zeros(len(g))]
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    tri = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return pts, tri


def _skin(pts, tri):
    return triangulate(pts, np.full(len(tri), 3), np.asarray(tri).ravel(), name="/Skin")


def _roots_in(pts, tri, rng, k, kinds):
    """``k`` roots on the skin: inside triangles (several in one), on edges, on corners."""
    out = []
    for _ in range(k):
        t = tri[rng.integers(0, len(tri))]
        kind = kinds[rng.integers(0, len(kinds))]
        if kind == "corner":
            b = np.eye(3)[rng.integers(0, 3)]
        elif kind == "edge":
            b = np.zeros(3)
            i, j = rng.choice(3, 2, replace=False)
            b[i] = rng.uniform(0.1, 0.9)
            b[j] = 1 - b[i]
        else:
            b = rng.dirichlet(np.ones(3))
        out.append(b @ pts[t])
    return np.array(out).reshape(-1, 3)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.integers(3, 14), k=st.integers(1, 30), seed=st.integers(0, 2**31), jitter=st.sampled_from([0.0, 0.3]),
       crowd=st.integers(0, 6), island=st.booleans(), threads=st.sampled_from([1, 2]))
def test_style_mesh_is_numpys(n, k, seed, jitter, crowd, island, threads):
    rng = np.random.default_rng(seed)
    pts, tri = _grid(n, seed, jitter)
    if island:   # a second sheet no guide stands on
        p2, t2 = _grid(3, seed, 0.0, offset=(n + 5.0, 0.0))
        tri = np.concatenate([tri, t2 + len(pts)])
        pts = np.concatenate([pts, p2])
    roots = _roots_in(pts, tri[: 2 * (n - 1) ** 2], rng, k, ["inside", "edge", "corner"])
    if crowd:    # several roots in one triangle
        t = tri[rng.integers(0, 2 * (n - 1) ** 2)]
        roots = np.concatenate([roots, rng.dirichlet(np.ones(3), crowd) @ pts[t]])
    mp = pytest.MonkeyPatch()
    try:
        want, got = _both(mp, lambda: sm.build_style_mesh(_skin(pts, tri), roots), threads)
    finally:
        mp.undo()
    _same_style(want, got)


def test_lone_guide_and_island(monkeypatch):
    pts, tri = _grid(5, 0)
    p2, t2 = _grid(4, 0, offset=(20.0, 0.0))
    pts2 = np.concatenate([pts, p2])
    tri2 = np.concatenate([tri, t2 + len(pts)])
    for roots in (np.array([[1.3, 1.6, 0.0]]), np.array([[1.3, 1.6, 0.0], [21.5, 1.2, 0.0]]),
                  np.array([[1.3, 1.6, 0.0], [2.0, 2.0, 0.0], [3.0, 2.0, 0.0], [21.5, 1.2, 0.0]])):
        want, got = _both(monkeypatch, lambda: sm.build_style_mesh(_skin(pts2, tri2), roots))
        _same_style(want, got)
    want, got = _both(monkeypatch, lambda: sm.build_style_mesh(_skin(pts, tri), np.array([[1.3, 1.6, 0.0]])))
    _same_style(want, got)
    assert got.lone_guides.tolist() == [0]


def test_degenerate_triangles(monkeypatch):
    pts, tri = _grid(6, 1, 0.2)
    pts = np.concatenate([pts, pts[[3, 3, 7]], [[2.5, 0.0, 0.0]]])   # repeated points, a collinear one
    n = len(pts)
    tri = np.concatenate([tri, [[n - 4, n - 3, n - 2], [0, 1, n - 1], [2, n - 4, 3]]])
    rng = np.random.default_rng(3)
    roots = _roots_in(pts, tri[:50], rng, 12, ["inside", "edge", "corner"])
    want, got = _both(monkeypatch, lambda: sm.build_style_mesh(_skin(pts, tri), roots))
    _same_style(want, got)


def _random_graph(rng, n, m):
    e = rng.integers(0, n, (m, 2))
    e = e[e[:, 0] != e[:, 1]]
    e = graph._dedupe_pairs(e, n) if e.size else np.zeros((0, 2), np.int64)
    pts = rng.integers(0, 4, (n, 3)).astype(float)   # integer points: many equal lengths, ties
    return e, pts


@settings(max_examples=150, deadline=None)
@given(n=st.integers(1, 60), m=st.integers(0, 200), s=st.integers(1, 8), seed=st.integers(0, 2**31),
       given_border=st.booleans(), rounds=st.sampled_from([0, 1, 3, 12]), stretch=st.sampled_from([1.0, 1.5, 3.0]))
def test_straighten_is_numpys(n, m, s, seed, given_border, rounds, stretch):
    rng = np.random.default_rng(seed)
    e, pts = _random_graph(rng, n, m)
    csr = graph.edge_graph(pts, e, assume_unique=True)
    seeds = rng.integers(0, n, s)
    label = rng.integers(-1, s, n)
    dist = rng.integers(0, 5, n).astype(float)
    border = e[geodesic.crossing_edges(e, label)] if given_border else None
    mp = pytest.MonkeyPatch()
    try:
        want, got = _both(mp, lambda: geodesic.straighten_borders(csr, pts, pts[seeds], label, dist, border=border,
                                                                  max_stretch=stretch, max_rounds=rounds))
    finally:
        mp.undo()
    _same(want, got)


@settings(max_examples=100, deadline=None)
@given(n=st.integers(1, 50), m=st.integers(0, 150), seed=st.integers(0, 2**31), wide=st.booleans())
def test_crossing_rows_cell_pairs_three_cells(n, m, seed, wide):
    rng = np.random.default_rng(seed)
    e, _ = _random_graph(rng, n, m)
    e = e.astype(np.int64 if wide else np.int32)
    g = int(rng.integers(1, 6))
    cell = rng.integers(-1, g, n)
    tri = rng.integers(0, n, (int(rng.integers(0, 80)), 3))
    t0 = int(rng.integers(0, tri.shape[0] + 1))
    mp = pytest.MonkeyPatch()
    try:
        for threads in (1, 2):
            _same(*_both(mp, lambda: geodesic.crossing_rows(e, cell)))
            _same(*_both(mp, lambda: sm._cell_pairs(e.astype(np.int64), cell, g)))
            _same(*_both(mp, lambda: sm._three_cells(cell, tri, t0), threads))
    finally:
        mp.undo()


@settings(max_examples=100, deadline=None)
@given(n_old=st.integers(1, 40), extra=st.integers(0, 10), m=st.integers(0, 120), k=st.integers(0, 40),
       seed=st.integers(0, 2**31), threads=st.sampled_from([1, 2]))
def test_add_vertex_edges_is_numpys(n_old, extra, m, k, seed, threads):
    rng = np.random.default_rng(seed)
    e, pts = _random_graph(rng, n_old, m)
    n = n_old + extra
    pts = np.concatenate([pts, rng.normal(size=(extra, 3))])
    csr = graph.edge_graph(pts[:n_old], e, assume_unique=True)
    new = np.stack([rng.integers(0, n, k), rng.integers(n_old, n, k)], 1) if extra else np.zeros((0, 2), np.int64)
    mp = pytest.MonkeyPatch()
    try:
        for merged in (True, False):
            _same(*_both(mp, lambda: graph.add_vertex_edges(e, csr, pts, new, merged=merged), threads))
        layout, lengths = graph.csr_layout(e, n_old), graph.edge_lengths(pts[:n_old], e)
        want, got = _both(mp, lambda: graph.add_vertex_edges_to_layout(e, layout, lengths, pts, new), threads)
        _same(want, got)
        _same(want, graph.add_vertex_edges(e, csr, pts, new, merged=False))
    finally:
        mp.undo()


def test_big_csr_paths(monkeypatch):
    # sizes past the blocks' thresholds: two threads on the gather and on the insertion
    pts, tri = _grid(420, 2, 0.3)
    edges = graph.unique_edges(tri, len(pts))
    n_old = len(pts)
    rng = np.random.default_rng(0)
    new_pts = np.concatenate([pts, rng.normal(size=(500, 3))])
    new = np.stack([rng.integers(0, n_old + 500, 1500), rng.integers(n_old, n_old + 500, 1500)], 1)
    for threads in (1, 2):
        def f():
            layout, lengths = graph.csr_layout(edges, n_old), graph.edge_lengths(pts, edges)
            csr0 = graph.graph_from_layout(layout, lengths)
            return (csr0, graph.add_vertex_edges(edges, csr0, new_pts, new, merged=False),
                    graph.add_vertex_edges_to_layout(edges, layout, lengths, new_pts, new))
        _same(*_both(monkeypatch, f, threads))
        label = rng.integers(-1, 40, n_old)
        for e in (edges, edges.astype(np.int32)):
            _same(*_both(monkeypatch, lambda: geodesic.crossing_rows(e, label), threads))
    # a border past the straightening's block size: round 1 in two blocks
    csr = graph.edge_graph(pts, edges, assume_unique=True)
    seeds = rng.choice(n_old, 6000, replace=False)
    label, dist = geodesic.colour_vertices(csr, seeds)
    border = edges[geodesic.crossing_edges(edges, label)]
    assert border.shape[0] >= 1 << 16
    for threads in (1, 2):
        want, got = _both(monkeypatch, lambda: geodesic.straighten_borders(csr, pts, pts[seeds], label, dist,
                                                                           border=border), threads)
        _same(want, got)
        assert got[1].size > 100


def test_hand_cases():
    # a path 0-1-2-3, seeds at 0 and 3, vertex 2 closer to seed 0 in a straight line than its path says
    pts = np.array([[0.0, 0, 0], [1, 0, 0], [1.4, 0, 0], [3, 0, 0]])
    e = np.array([[0, 1], [1, 2], [2, 3]])
    csr = graph.edge_graph(pts, e, assume_unique=True)
    label, moved = geodesic.straighten_borders(csr, pts, pts[[0, 3]], np.array([0, 1, 1, 1]),
                                               np.array([0.0, 2.0, 1.5, 0.0]))
    assert label.tolist() == [0, 0, 0, 1] and moved.tolist() == [1, 2]
    assert sm._cell_pairs(np.zeros((0, 2), np.int64), np.zeros(3, np.int64), 1).shape == (0, 2)
    three, tc = sm._three_cells(np.array([0, 1, 2, -1]), np.array([[0, 1, 2], [0, 1, 3], [2, 1, 0]]), 2)
    assert three.tolist() == [0, 2] and tc.tolist() == [[0, 1, 2], [0, 1, -1]]
    got = graph.add_vertex_edges(e, csr, np.concatenate([pts, [[0.5, 0, 0]]]), np.array([[0, 4], [1, 4]]))[1]
    assert got.indptr.tolist() == [0, 2, 5, 7, 8, 10] and got.indices.tolist() == [1, 4, 0, 2, 4, 1, 3, 2, 0, 1]


def _hashes(folder):
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(pathlib.Path(folder).rglob("*")) if p.is_file()}
