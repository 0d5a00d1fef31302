"""The style mesh and its weights, on small hand-checked cases and on random meshes (no pxr)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial import Delaunay, cKDTree

from fertility_usd.core.crosstalk import cross_talk
from fertility_usd.core.skin import triangulate
from fertility_usd.core.style_mesh import build_style_mesh
from fertility_usd.core.weights import interpolation_weights


def jittered_sheet(n=81, seed=0, jitter=0.3):
    """A flat unit square, irregularly triangulated (Delaunay of a jittered grid, border kept)."""
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n)), -1).reshape(-1, 2)
    inner = ((g > 0) & (g < 1)).all(axis=1)
    g[inner] += rng.uniform(-jitter, jitter, (int(inner.sum()), 2)) / (n - 1)
    tri = Delaunay(g).simplices
    pts = np.c_[g, np.zeros(len(g))]
    return triangulate(pts, np.full(len(tri), 3), tri.ravel(), name="/Sheet")


def folded_sheet(n=60, gap=0.02, length=1.0, width=0.4):
    """A strip folded into a U: two long flat arms ``gap`` apart, joined by a half cylinder.

    Like an ear or two fingers: the arms are close through the air, far over the surface.
    """
    radius = gap / 2
    s = np.linspace(0, 2 * length + np.pi * radius, 4 * n)
    x = np.linspace(0, width, 12)
    S, X = np.meshgrid(s, x, indexing="ij")
    y = np.where(S < length, S, np.where(S > length + np.pi * radius, 2 * length + np.pi * radius - S, length))
    phi = np.clip((S - length) / radius, 0, np.pi)
    z = np.where(S < length, 0.0, np.where(S > length + np.pi * radius, gap, radius - radius * np.cos(phi)))
    y = np.where((S >= length) & (S <= length + np.pi * radius), length + radius * np.sin(phi), y)
    pts = np.stack([X.ravel(), y.ravel(), z.ravel()], axis=1)
    idx = np.arange(S.size).reshape(S.shape)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    quads = np.stack([a, b, c, d], axis=1)
    skin = triangulate(pts, np.full(len(quads), 4), quads.ravel(), name="/Fold")
    arm = np.where(S.ravel() < length, 0, np.where(S.ravel() > length + np.pi * radius, 1, -1))
    return skin, arm


def even_roots(n_side, seed, jitter=0.3, lo=0.0, hi=1.0):
    """Evenly spread guide roots on the unit square (a jittered grid), as groomers place them.

    Even guides matter for the continuity bound: with random guides the style mesh has slivers,
    across which weights change (continuously, but) arbitrarily fast.
    """
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(np.linspace(lo, hi, n_side), np.linspace(lo, hi, n_side)), -1).reshape(-1, 2)
    g += rng.uniform(-jitter, jitter, g.shape) * (hi - lo) / (n_side - 1)
    return np.c_[np.clip(g, 0, 1), np.zeros(len(g))]


def random_points_on(skin, n, seed):
    rng = np.random.default_rng(seed)
    area = skin.triangle_areas()
    tri = rng.choice(skin.n_triangles, n, p=area / area.sum())
    bary = rng.dirichlet([1, 1, 1], n)
    return tri, bary


def test_single_triangle_weights_are_barycentric():
    skin = triangulate([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [3], [0, 1, 2])
    style = build_style_mesh(skin, skin.points.copy())
    assert style.used.all() and style.triangles.shape == (1, 3)
    bary = np.array([[0.2, 0.3, 0.5], [1, 0, 0], [0.5, 0.5, 0.0]])
    gi, gw = interpolation_weights(style, skin, np.zeros(3, int), bary)
    dense = np.zeros((3, 3))
    np.add.at(dense, (np.repeat(np.arange(3), 3), gi.ravel()), gw.ravel())
    np.testing.assert_allclose(dense, bary, atol=1e-12)


def test_flat_sheet_matches_exact_voronoi():
    skin = jittered_sheet(n=141, seed=3)
    rng = np.random.default_rng(5)
    roots = np.c_[rng.random((300, 2)), np.zeros(300)]
    style = build_style_mesh(skin, roots)
    _, exact = cKDTree(roots).query(skin.points)
    agree = float((style.vertex_cell == exact).mean())
    assert agree >= 0.97, agree
    plain = build_style_mesh(skin, roots, straighten=False)
    assert (plain.vertex_cell == exact).mean() < agree  # the straightening is what gets us there


def test_ten_guides_in_one_triangle_are_all_used():
    skin = triangulate([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], [3, 3], [0, 1, 2, 1, 3, 2])
    rng = np.random.default_rng(0)
    bary = rng.dirichlet([2, 2, 2], 10)
    roots = bary @ skin.points[[0, 1, 2]]
    style = build_style_mesh(skin, roots)
    assert style.used.all() and not style.dropped
    assert style.stats["inserted_roots"] == 10
    # each guide is its own weight at its own root
    gi, gw = interpolation_weights(style, skin, np.zeros(10, int), bary)
    np.testing.assert_array_equal(gi[:, 0], np.arange(10))
    np.testing.assert_allclose(gw[:, 0], 1.0, atol=1e-6)


def test_duplicate_root_is_reported_with_both_indices():
    skin = jittered_sheet(n=11)
    roots = np.array([[0.2, 0.2, 0], [0.7, 0.6, 0], [0.2, 0.2, 0], [0.5, 0.9, 0]])
    style = build_style_mesh(skin, roots)
    assert [(d.index, d.reason) for d in style.dropped] == [(2, "duplicate")]
    assert "guide 0" in style.dropped[0].detail and "guide 2" in style.dropped[0].detail
    assert style.used.tolist() == [True, True, False, True]


def test_far_and_nan_roots_are_dropped_with_reasons():
    skin = jittered_sheet(n=11)
    roots = np.array([[0.2, 0.2, 0], [0.5, 0.5, 3.0], [np.nan, 0, 0], [0.8, 0.8, 0.001]])
    style = build_style_mesh(skin, roots)
    reasons = {d.index: d.reason for d in style.dropped}
    assert reasons == {1: "far from skin", 2: "not finite"}
    assert style.used.tolist() == [True, False, False, True]


def test_guide_at_query_point_gets_weight_one():
    skin = jittered_sheet(n=61, seed=1)
    rng = np.random.default_rng(2)
    roots = np.c_[rng.random((80, 2)) * 0.9 + 0.05, np.zeros(80)]
    style = build_style_mesh(skin, roots)
    gi, gw = interpolation_weights(style, skin, style.root_tri, style.root_bary)
    np.testing.assert_array_equal(gi[:, 0], np.arange(80))
    np.testing.assert_allclose(gw[:, 0], 1.0, atol=1e-6)


def test_weights_are_continuous_on_one_sheet():
    skin = jittered_sheet(n=101, seed=4)
    rng = np.random.default_rng(7)
    roots = even_roots(12, seed=7)
    style = build_style_mesh(skin, roots)
    spacing = float(np.nanmedian(style.spacing))
    # pairs of points 1e-3 spacing apart, kept inside the sheet
    p = np.c_[rng.uniform(0.01, 0.99, (20000, 2)), np.zeros(20000)]
    ang = rng.uniform(0, 2 * np.pi, 20000)
    q = p + 1e-3 * spacing * np.c_[np.cos(ang), np.sin(ang), np.zeros(20000)]
    from fertility_usd.core.closest import closest_points_on_mesh
    tp, bp, _ = closest_points_on_mesh(skin.points, skin.triangles, p)
    tq, bq, _ = closest_points_on_mesh(skin.points, skin.triangles, q)
    gp, wp = interpolation_weights(style, skin, tp, bp)
    gq, wq = interpolation_weights(style, skin, tq, bq)
    dense_p = np.zeros((20000, len(roots)))
    dense_q = np.zeros((20000, len(roots)))
    rows = np.repeat(np.arange(20000), 3)
    np.add.at(dense_p, (rows, gp.ravel()), wp.ravel())
    np.add.at(dense_q, (rows, gq.ravel()), wq.ravel())
    l1 = np.abs(dense_p - dense_q).sum(axis=1)
    assert l1.max() < 0.05, (l1.max(), np.sort(l1)[-5:])


def test_thin_fold_no_cross_talk_with_geodesic_but_with_legacy():
    skin, arm = folded_sheet(gap=0.02)
    # guides on both arms, spaced ~0.1 (5x the gap)
    rng = np.random.default_rng(0)
    verts = np.flatnonzero(arm >= 0)
    chosen = []
    for v in rng.permutation(verts):
        if all(np.linalg.norm(skin.points[v] - skin.points[c]) > 0.1 for c in chosen):
            chosen.append(v)
    roots = skin.points[chosen]
    tri, bary = random_points_on(skin, 4000, seed=1)
    results = {}
    for method in ("geodesic", "legacy"):
        style = build_style_mesh(skin, roots, method=method)
        gi, gw = interpolation_weights(style, skin, tri, bary)
        results[method] = cross_talk(skin, style, tri, bary, gi, gw, max_samples=1500).share
    assert results["geodesic"] == 0.0, results
    assert results["legacy"] > 0.05, results


def test_island_without_guides_is_reported_and_bald():
    a = jittered_sheet(n=11)
    pts = np.concatenate([a.points, a.points + [0, 0, 5]])
    tris = np.concatenate([a.triangles, a.triangles + a.n_points])
    skin = triangulate(pts, np.full(len(tris), 3), tris.ravel())
    style = build_style_mesh(skin, [[0.5, 0.5, 0], [0.2, 0.3, 0]])
    assert len(style.islands_without_guides) == 1
    assert style.islands_without_guides[0]["points"] == a.n_points
    assert (style.vertex_cell[a.n_points:] == -1).all()
    tri = np.array([0, a.n_triangles + 3])
    bary = np.full((2, 3), 1 / 3)
    gi, gw = interpolation_weights(style, skin, tri, bary)
    assert gi[0, 0] >= 0 and gi[1, 0] == -1 and gw[1].sum() == 0
    gi, gw = interpolation_weights(style, skin, tri, bary, islands="nearest")
    assert gi[1, 0] >= 0 and gw[1, 0] == 1.0


def test_polygon_skin_with_holes_and_left_handed():
    # a 2x1 quad strip, one hole, left-handed winding
    pts = [[0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 1, 0], [1, 1, 0], [2, 1, 0]]
    skin = triangulate(pts, [4, 4], [0, 3, 4, 1, 1, 4, 5, 2], hole_indices=[1], left_handed=True)
    assert skin.n_triangles == 2 and skin.skipped_faces.tolist() == [1]
    assert (skin.face_normals()[:, 2] > 0).all()


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n_points=st.integers(4, 120), n_guides=st.integers(1, 60), seed=st.integers(0, 2**31 - 1),
       dup=st.booleans())
def test_property_random_meshes(n_points, n_guides, seed, dup):
    rng = np.random.default_rng(seed)
    xy = rng.random((n_points, 2))
    try:
        tri = Delaunay(xy).simplices
    except Exception:
        return
    pts = np.c_[xy, rng.normal(0, 0.02, n_points)]
    skin = triangulate(pts, np.full(len(tri), 3), tri.ravel())
    t, b = random_points_on(skin, n_guides, seed + 1)
    roots = skin.evaluate(t, b)
    if dup and n_guides > 1:
        roots[-1] = roots[0]
    style = build_style_mesh(skin, roots)
    reported = {d.index for d in style.dropped}
    assert all(style.used[g] != (g in reported) for g in range(n_guides))
    qt, qb = random_points_on(skin, 300, seed + 2)
    gi, gw = interpolation_weights(style, skin, qt, qb)
    ok = gi[:, 0] >= 0
    assert ok.all()  # one island, at least one guide
    assert (gw >= 0).all()
    np.testing.assert_allclose(gw.sum(axis=1), 1.0, atol=1e-9)
    assert style.used[gi[gw > 0]].all()


@pytest.mark.parametrize("asset,legacy_at_least", [("hand", 0.2), ("creature_head", 0.01)])
def test_sample_assets_no_cross_talk_new_clearly_some_old(asset, legacy_at_least):
    """The samples with thin parts (fingers ~0.03 apart, thin ears, an eye island), same guides."""
    from fertility_usd import shapes

    mesh = getattr(shapes, asset)()
    guides = shapes.sample_guides(mesh, 0.1, seed=3)
    skin = triangulate(mesh.points, mesh.face_counts, mesh.face_indices, name=asset)
    tri, bary = random_points_on(skin, 3000, seed=5)
    shares = {}
    for method in ("geodesic", "legacy"):
        style = build_style_mesh(skin, guides.roots, method=method)
        assert not style.dropped
        gi, gw = interpolation_weights(style, skin, tri, bary)
        shares[method] = cross_talk(skin, style, tri, bary, gi, gw, max_samples=1500).share
    assert shares["geodesic"] == 0.0, shares
    # on the head only the ears (a small share of the skin) are thin: fewer hairs to cross
    assert shares["legacy"] > legacy_at_least, shares


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(3, 9), keep=st.floats(0.0, 1.0))
def test_islands_without_guides_are_scipys_components(seed, n, keep):
    """The unreached islands, found by our union-find, numbered and sized as scipy's
    connected_components numbers them (by least point)."""
    from types import SimpleNamespace

    from scipy.sparse.csgraph import connected_components

    from fertility_usd.core import graph as graph_mod
    from fertility_usd.core.style_mesh import _islands_without_guides

    rng = np.random.default_rng(seed)
    u, v = np.meshgrid(np.arange(n, dtype=float), np.arange(n, dtype=float), indexing="ij")
    pts = np.stack([u, v, rng.random((n, n))], -1).reshape(-1, 3)
    i = np.arange(n - 1)
    a = (i[:, None] * n + i[None, :]).ravel()
    tri = np.concatenate([np.stack([a, a + n, a + 1], 1), np.stack([a + 1, a + n, a + n + 1], 1)])
    tri = tri[rng.random(len(tri)) < keep]  # holes cut the grid into islands
    csr = graph_mod.edge_graph(pts, graph_mod.unique_edges(tri, len(pts)) if len(tri) else np.zeros((0, 2), np.int64))
    label = np.where(rng.random(len(pts)) < 0.3, 0, -1)
    ref = SimpleNamespace(n_original_points=len(pts), triangles=tri)
    got = _islands_without_guides(csr, label, ref)
    lost = np.flatnonzero(label < 0)
    lost = lost[np.isin(lost, tri.ravel())]
    want = []
    if lost.size:
        count, sub = connected_components(graph_mod.as_scipy(csr)[lost][:, lost], directed=False)
        for c in range(count):
            members = lost[sub == c]
            want.append({"component": c, "points": int(members.size), "first_point": int(members[0])})
    assert got == want
