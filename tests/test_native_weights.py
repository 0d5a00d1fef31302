"""The weights kernels (weights.c) against their numpy counterparts, bit for bit.

``FERTILITY_NATIVE=0`` is read at every call, so each test runs the same function twice, numpy
first, and compares the bytes: the closest point on prims (``TrianglePrims.closest``), the
per-point closest prims (``_vertex_prims_into``), the per-hair weights
(``interpolation_weights``, whose rare rows stay in numpy beside the kernel's) and a groom.
"""

from __future__ import annotations

import hashlib
import os
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial import Delaunay

from fertility_usd.core import native
from fertility_usd.core import weights as W
from fertility_usd.core.closest import TrianglePrims
from fertility_usd.core.skin import triangulate
from fertility_usd.core.style_mesh import build_style_mesh

pytestmark = pytest.mark.skipif(native.library() is None and os.environ.get("CI") != "true",
                                reason=native.status())


def both(monkeypatch, fn):
    """``fn()`` with numpy, then with the kernels."""
    monkeypatch.setenv("FERTILITY_NATIVE", "0")
    ref = fn()
    monkeypatch.delenv("FERTILITY_NATIVE")
    assert native.library() is not None, native.status()
    return ref, fn()


def same(a, b):
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def awkward_prims(rng, n):
    """Triangles, segments ``(a, b, b)``, points ``(a, a, a)``, ``(a, a, c)``, flat and tiny ones,
    with integer coordinates (exact ties and signed zeros) beside random ones."""
    a = rng.normal(size=(n, 3))
    b = rng.normal(size=(n, 3))
    c = rng.normal(size=(n, 3))
    kind = rng.integers(0, 8, n)
    ints = rng.integers(-2, 3, (3, n, 3)).astype(np.float64)
    a = np.where((kind == 6)[:, None], ints[0], a)
    b = np.where((kind == 6)[:, None], ints[1], b)
    c = np.where((kind == 6)[:, None], ints[2], c)
    b = np.where((kind == 5)[:, None], a, b)                       # (a, a, c)
    c = np.where((kind == 1)[:, None], b, c)                       # segment
    b = np.where((kind == 2)[:, None], a, b)
    c = np.where((kind == 2)[:, None], a, c)                       # point
    c = np.where((kind == 3)[:, None], 0.5 * (a + b), c)           # flat
    b = np.where((kind == 4)[:, None], a + 1e-9 * (b - a), b)      # tiny
    c = np.where((kind == 4)[:, None], a + 1e-9 * (c - a), c)
    b = np.where((kind == 7)[:, None], a - np.abs(b - a), b)       # edges of negative components
    c = np.where((kind == 7)[:, None], a - np.abs(c - a), c)
    return a, b, c


def awkward_points(rng, a, b, c, prim):
    """Points on the prims' corners, edges, interiors, off them, far away, and a few NaN."""
    n = prim.shape[0]
    first = prim if prim.ndim == 1 else prim[:, 0]
    kind = rng.integers(0, 7, n)
    p = rng.normal(size=(n, 3)) * 2
    p = np.where((kind == 0)[:, None], a[first], p)
    p = np.where((kind == 1)[:, None], b[first], p)
    p = np.where((kind == 2)[:, None], 0.5 * (b[first] + c[first]), p)
    p = np.where((kind == 3)[:, None], (a[first] + b[first] + c[first]) / 3 + rng.normal(size=(n, 3)) * 1e-3, p)
    p = np.where((kind == 4)[:, None], rng.integers(-2, 3, (n, 3)).astype(np.float64), p)
    p = np.where((kind == 5)[:, None], 1e6 * rng.normal(size=(n, 3)), p)
    p[rng.random(n) < 0.01] = np.nan
    return p


@pytest.mark.parametrize("k", [None, 1, 3, 7])
def test_closest_on_prims_matches_numpy(monkeypatch, k):
    rng = np.random.default_rng(11 + (k or 0))
    a, b, c = awkward_prims(rng, 400)
    table = TrianglePrims(a, b, c)
    n = 5000
    prim = rng.integers(-400, 400, n if k is None else (n, k))     # negative: from the end, as np.take
    p = awkward_points(rng, a, b, c, np.where(prim < 0, prim + 400, prim))
    with np.errstate(invalid="ignore"):
        (b0, d0), (b1, d1) = both(monkeypatch, lambda: table.closest(p, prim))
    assert same(b0, b1) and same(d0, d1)
    # both branches of each clip and of each region test ran
    assert (d0 == 0).any() and (b0 == 0).any() and (b0 == 1).any() and np.isnan(b0).any()


def test_closest_on_prims_edge_cases(monkeypatch):
    table = TrianglePrims(np.zeros((2, 3)), [[1.0, 0, 0], [0, 0, 0]], [[0, 1.0, 0], [0, 0, 0]])
    for p, prim in [(np.zeros((0, 3)), np.zeros(0, np.int64)), (np.zeros((0, 3)), np.zeros((0, 4), np.int64)),
                    (np.array([[0.25, 0.25, 1.0]]), np.array([0])), (np.array([[-0.0, -0.0, -0.0]]), np.array([[0, 1]])),
                    (np.array([[2.0, 2.0, 0.0]]), np.array([1], np.int32))]:
        (b0, d0), (b1, d1) = both(monkeypatch, lambda: table.closest(p, prim))
        assert same(b0, b1) and same(d0, d1)
    with pytest.raises(IndexError):
        table.closest(np.zeros((1, 3)), np.array([2]))


def ring_style(rng, n_points, n_cells, n_prims):
    """A stand-in style mesh: random rings (empty, short, long beyond the kernel's width and its
    four-prim lanes, with
    repeated prims: equal distances) and skin points without a cell."""
    size = rng.choice([0, 1, 2, 5, 6, 6, 6, 7, 12, 30, 70], n_cells)  # 70: past the kernel's lanes
    ring_ptr = np.concatenate([[0], np.cumsum(size)]).astype(np.int64)
    ring_prims = rng.integers(0, n_prims, int(size.sum()))
    dup = rng.random(ring_prims.size) < 0.2
    ring_prims[1:][dup[1:]] = ring_prims[:-1][dup[1:]]
    cell = rng.integers(-1, n_cells, n_points)
    return SimpleNamespace(vertex_cell=cell, ring_ptr=ring_ptr, ring_prims=ring_prims)


@pytest.mark.parametrize("threads", [1, 2])
def test_vertex_prims_match_numpy(monkeypatch, threads):
    rng = np.random.default_rng(5)
    a, b, c = awkward_prims(rng, 300)
    table = TrianglePrims(a, b, c)
    style = ring_style(rng, 4000, 120, 300)
    pts = awkward_points(rng, a, b, c, rng.integers(0, 300, 4000))
    pts[:50] = np.round(pts[:50])                                    # ties on integer grids
    skin = SimpleNamespace(points=pts, n_points=pts.shape[0])

    def run(vertices):
        out = np.full(skin.n_points, -7, np.int64)
        W._vertex_prims_into(out, vertices, style, skin, table, threads, chunk=333)
        return out

    for vertices in (None, rng.choice(4000, 900, replace=False), np.zeros(0, np.int64), np.array([17])):
        ref, got = both(monkeypatch, lambda: run(vertices))
        assert same(ref, got)
        if vertices is None:        # every kind of row ran: no cell, an empty ring, a found prim
            assert (ref == -1).any() and (ref >= 0).any()
        else:                       # only the rows asked for were written
            assert (np.delete(ref, vertices) == -7).all()


def jittered_sheet(n, seed):
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n)), -1).reshape(-1, 2)
    inner = ((g > 0) & (g < 1)).all(axis=1)
    g[inner] += rng.uniform(-0.3, 0.3, (int(inner.sum()), 2)) / (n - 1)
    tri = Delaunay(g).simplices
    pts = np.c_[g, 0.05 * np.sin(4 * g[:, 0]) * np.cos(3 * g[:, 1])]
    return triangulate(pts, np.full(len(tri), 3), tri.ravel(), name="/Sheet")


def queries(rng, skin, n):
    """Points on the skin: random, on corners and on edges (exact 0 and 1 barycentrics)."""
    tri = rng.integers(0, skin.n_triangles, n)
    bary = rng.dirichlet([1, 1, 1], n)
    kind = rng.integers(0, 4, n)
    corner = np.eye(3)[rng.integers(0, 3, n)]
    bary = np.where((kind == 1)[:, None], corner, bary)
    edge = rng.random(n)
    bary = np.where((kind == 2)[:, None], np.stack([edge, 1 - edge, np.zeros(n)], axis=1), bary)
    return tri, bary


def weights_both(monkeypatch, style, skin, tri, bary, threads, chunk, vertex_prim=None, **kw):
    def run():
        for key in ("_vertex_prim", "_prim_table"):
            style.__dict__.pop(key, None)
        if vertex_prim is not None:
            style.__dict__["_vertex_prim"] = vertex_prim
        pts = np.empty((tri.size, 3))
        gi, gw = W.interpolation_weights(style, skin, tri, bary, threads=threads, chunk=chunk, points_out=pts, **kw)
        vp = style.__dict__.get("_vertex_prim")
        return gi, gw, pts, vp

    ref, got = both(monkeypatch, run)
    for r, g in zip(ref, got):
        assert (r is None and g is None) or same(r, g)
    return ref


@pytest.mark.parametrize("threads,chunk", [(1, 65536), (2, 997), (1, 1)])
def test_weights_match_numpy_on_a_sheet(monkeypatch, threads, chunk):
    rng = np.random.default_rng(3)
    skin = jittered_sheet(31, 1)
    t, b = queries(rng, skin, 60)
    roots = skin.evaluate(t, b)
    roots[7] = roots[3] + 1e-4                               # two roots close together
    t2, b2 = queries(rng, skin, 4000 if chunk > 1 else 300)
    gi, gw, _, _ = weights_both(monkeypatch, build_style_mesh(skin, roots), skin, t2, b2, threads, chunk)
    assert (gi >= 0).all()


def test_weights_rare_rows_beside_the_kernels(monkeypatch):
    """Corners without a prim (the numpy rows of an island's edge) and bald rows, mixed in
    every block with the kernel's; an island without guides; one row; no rows."""
    rng = np.random.default_rng(8)
    a = jittered_sheet(21, 2)
    pts = np.concatenate([a.points, a.points + [0, 0, 5]])
    tris = np.concatenate([a.triangles, a.triangles + a.n_points])
    skin = triangulate(pts, np.full(len(tris), 3), tris.ravel())
    t, b = queries(rng, a, 40)
    roots = a.evaluate(t, b)
    roots[5] = roots[2] + 1e-4
    style = build_style_mesh(skin, roots)
    assert style.extra_tri.size
    vp = W._vertex_prims(style, skin, W._prim_table(style, np.where(np.isfinite(style.roots), style.roots, 0.0)), 1)
    vp = vp.copy()
    vp[rng.random(vp.size) < 0.05] = -1
    qt, qb = queries(rng, skin, 5000)
    for threads, chunk in ((1, 65536), (2, 513)):
        gi, gw, _, _ = weights_both(monkeypatch, style, skin, qt, qb, threads, chunk, vertex_prim=vp)
    assert (gi[:, 0] < 0).any() and (gi[:, 0] >= 0).any()
    weights_both(monkeypatch, style, skin, qt[:1], qb[:1], 1, 65536)
    weights_both(monkeypatch, style, skin, qt, qb, 2, 777, islands="nearest")
    weights_both(monkeypatch, style, skin, qt[:0], qb[:0], 1, 65536)


def test_weights_legacy_and_many_roots_per_triangle(monkeypatch):
    """Six roots in a triangle: split triangles (their numpy rows beside the kernel's); legacy
    (numpy rows, the kernel's closest points)."""
    rng = np.random.default_rng(4)
    skin = jittered_sheet(9, 3)
    t = np.repeat(np.arange(5), 6)                          # six roots in each of five triangles
    roots = skin.evaluate(t, rng.dirichlet([1, 1, 1], t.size))
    qt, qb = queries(rng, skin, 3000)
    weights_both(monkeypatch, build_style_mesh(skin, roots), skin, qt, qb, 2, 1000)
    weights_both(monkeypatch, build_style_mesh(skin, roots, method="legacy"), skin, qt, qb, 2, 1000)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(n_points=st.integers(4, 80), n_guides=st.integers(1, 40), seed=st.integers(0, 2**31 - 1),
       dup=st.booleans())
def test_property_random_meshes_match_numpy(monkeypatch, n_points, n_guides, seed, dup):
    rng = np.random.default_rng(seed)
    xy = rng.random((n_points, 2))
    try:
        tri = Delaunay(xy).simplices
    except Exception:
        return
    skin = triangulate(np.c_[xy, rng.normal(0, 0.02, n_points)], np.full(len(tri), 3), tri.ravel())
    t, b = queries(rng, skin, n_guides)
    roots = skin.evaluate(t, b)
    if dup and n_guides > 1:
        roots[-1] = roots[0]
    qt, qb = queries(rng, skin, 400)
    weights_both(monkeypatch, build_style_mesh(skin, roots), skin, qt, qb, int(rng.integers(1, 3)), 97)


def sha(path):
    return hashlib.sha256(open(path, "rb").read()).hexdigest()
