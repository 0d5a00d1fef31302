"""core.geodesic.recolour_local: the local recolouring equals a whole colouring, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import Delaunay

from fertility_usd.core import geodesic, graph


def _mesh(n_points, seed):
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0, 1, (n_points, 2))
    tri = Delaunay(xy).simplices.astype(np.int64)
    pts = np.column_stack([xy, 0.1 * np.sin(3 * xy[:, 0]) * np.cos(2 * xy[:, 1])])
    return pts, tri


def _graph(pts, tri):
    return graph.edge_graph(pts, graph.unique_edges(tri, pts.shape[0]))


def _ring(g, v):
    return np.unique(np.concatenate([g.indices[g.indptr[x]:g.indptr[x + 1]] for x in np.atleast_1d(v)]))


@settings(max_examples=150, deadline=None)
@given(n=st.integers(30, 400), n_seeds=st.integers(1, 25), mesh_seed=st.integers(0, 2**31 - 1),
       edit_seed=st.integers(0, 2**31 - 1), removed=st.integers(0, 3), added=st.integers(0, 3),
       moved_points=st.integers(0, 2), inserted=st.booleans())
def test_local_recolouring_equals_the_whole_one(n, n_seeds, mesh_seed, edit_seed, removed, added, moved_points,
                                                inserted):
    pts, tri = _mesh(n, mesh_seed)
    rng = np.random.default_rng(edit_seed)
    g0 = _graph(pts, tri)
    V = pts.shape[0]
    seeds0 = rng.choice(V, size=min(n_seeds, V), replace=False)
    source, dist, pred = geodesic.colour_tree(g0, seeds0)

    # the edit: seeds removed and added (a root moving is both), points moved, a vertex inserted
    keep = np.ones(seeds0.size, bool)
    keep[rng.choice(seeds0.size, size=min(removed, seeds0.size - 1), replace=False)] = False
    seeds = seeds0[keep]
    dirty = []
    for v in rng.choice(V, size=moved_points, replace=False):
        pts = pts.copy()
        pts[v, :2] += rng.normal(scale=0.3 / np.sqrt(n), size=2)
        dirty.append(np.concatenate([[v], _ring(g0, v)]))  # every edge at v changed length
    if inserted:
        t = int(rng.integers(tri.shape[0]))
        a, b, c = tri[t]
        w = rng.dirichlet([1, 1, 1])
        pts = np.concatenate([pts, (w[0] * pts[a] + w[1] * pts[b] + w[2] * pts[c])[None]])
        new = V
        tri = np.concatenate([np.delete(tri, t, axis=0), [[a, b, new], [b, c, new], [c, a, new]]])
        source, dist, pred = (np.append(source, -1), np.append(dist, np.inf), np.append(pred, -1))
        dirty.append(np.array([a, b, c, new]))
        V += 1
    free = np.setdiff1d(np.arange(V), seeds)
    seeds = np.concatenate([seeds, rng.choice(free, size=min(added, free.size), replace=False)])
    rng.shuffle(seeds)
    g1 = _graph(pts, tri)
    dirty = np.unique(np.concatenate(dirty)) if dirty else np.zeros(0, np.int64)

    local = geodesic.recolour_local(g1, seeds, source, dist, pred, dirty, max_share=1.0)
    # in place, with the region reported: the same answer in the caller's arrays
    mine = (source.copy(), dist.copy(), pred.copy())
    rep = {}
    again = geodesic.recolour_local(g1, seeds, *mine, dirty, max_share=1.0, overwrite=True, report=rep)
    assert again is not None and all(a is b for a, b in zip(again[:3], mine))
    for a, b in zip(again[:3], local[:3]):
        assert np.array_equal(a, b)
    outside = np.setdiff1d(np.arange(V), rep["region"])
    assert np.array_equal(mine[0][outside], source[outside]) and np.array_equal(rep["before"][1], dist[rep["region"]])
    whole_source, whole_dist, _ = geodesic.colour_tree(g1, seeds)
    assert local is not None  # random points: no exact ties
    ls, ld, lp, m = local
    assert np.array_equal(ld.view(np.uint64), whole_dist.view(np.uint64))
    assert np.array_equal(ls, whole_source)
    # the predecessors form a shortest-path forest: the next edit can start from them
    has = lp >= 0
    w = np.asarray(graph.as_scipy(g1)[lp[has], np.flatnonzero(has)]).ravel()
    assert np.array_equal(ld[lp[has]] + w, ld[has])
    assert np.array_equal(ls[lp[has]], ls[has])
    labels = geodesic.labels_of(ls, seeds, V)
    assert np.array_equal(labels, geodesic.colour_vertices(g1, seeds)[0])


def test_a_small_edit_recolours_a_small_region():
    pts, tri = _mesh(20000, 1)
    g = _graph(pts, tri)
    rng = np.random.default_rng(2)
    seeds = rng.choice(pts.shape[0], 400, replace=False)
    source, dist, pred = geodesic.colour_tree(g, seeds)
    moved = seeds.copy()
    moved[17] = _ring(g, seeds[17])[0]       # one seed moves to a neighbouring vertex
    ls, ld, lp, m = geodesic.recolour_local(g, moved, source, dist, pred)
    assert m < 0.02 * pts.shape[0]
    ws, wd, _ = geodesic.colour_tree(g, moved)
    assert np.array_equal(ls, ws) and np.array_equal(ld, wd)


def test_exact_ties_and_large_regions_give_none():
    # a regular grid with two seeds placed symmetrically: vertices on the bisector tie exactly
    n = 9
    xy = np.stack(np.meshgrid(np.arange(n), np.arange(n), indexing="ij"), -1).reshape(-1, 2).astype(float)
    pts = np.column_stack([xy, np.zeros(len(xy))])
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    tri = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    g = _graph(pts, tri)
    seeds = np.array([idx[0, 4], idx[8, 4]])
    source, dist, pred = geodesic.colour_tree(g, np.array([idx[0, 4]]))
    assert geodesic.recolour_local(g, seeds, source, dist, pred, max_share=1.0) is None
    whole = geodesic.colour_tree(g, seeds)
    assert geodesic.has_exact_ties(g, *whole[:2])
    pts2, tri2 = _mesh(400, 3)
    assert not geodesic.has_exact_ties(_graph(pts2, tri2), *geodesic.colour_tree(_graph(pts2, tri2), [0, 5, 9])[:2])
    g2 = _graph(pts2, tri2)
    s0 = np.array([0, 1, 2])
    src, dd, pp = geodesic.colour_tree(g2, s0)
    assert geodesic.recolour_local(g2, s0[:2], src, dd, pp, max_share=0.01) is None


STYLE_FIELDS = ("roots", "root_tri", "root_bary", "used", "triangles", "edges", "loose_edges", "lone_guides",
                "vertex_cell", "prims", "ring_ptr", "ring_prims", "tri_cells", "extra_tri", "extra_cell", "spacing",
                "root_vertex")


def _sphere_skin(n):
    import os
    import sys

    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "benchmarks"))
    try:
        from common import cube_sphere
    finally:
        sys.path.pop(0)
    from fertility_usd.core.skin import triangulate

    P, T = cube_sphere(n)
    return triangulate(P, np.full(len(T), 3), T.ravel(), np.zeros(0, np.int64))


def _edited_roots(roots, kind, rng, *, move, near):
    """``(roots after one edit, guide map old -> new or -1)``: ``kind`` "move" (one root by
    ``move``), "delete" (one root, while more than two), "add" (anywhere) or else a new root
    ``near`` another (several roots in one triangle)."""
    gm = np.arange(len(roots))
    r = roots.copy()
    if kind == "move":
        g = int(rng.integers(len(r)))
        r[g] += rng.normal(scale=move, size=3)
    elif kind == "delete" and len(r) > 2:
        g = int(rng.integers(len(r)))
        r = np.delete(r, g, axis=0)
        gm = np.where(gm < g, gm, gm - 1)
        gm[g] = -1
    else:
        p = rng.normal(size=3) if kind == "add" else r[int(rng.integers(len(r)))] + rng.normal(scale=near, size=3)
        g = int(rng.integers(len(r) + 1))
        r = np.insert(r, g, p / np.linalg.norm(p), axis=0)
        gm = np.where(gm < g, gm, gm + 1)
    return r, gm


@settings(max_examples=40, deadline=None)
@given(guides=st.integers(5, 120), seed=st.integers(0, 2**31 - 1),
       edits=st.lists(st.sampled_from(["move", "add", "delete", "dense"]), min_size=1, max_size=4))
def test_style_mesh_built_from_the_previous_one_is_the_same(guides, seed, edits):
    from fertility_usd.core.style_mesh import build_style_mesh

    from fertility_usd.core.style_mesh import keep_for_edits

    skin, other = _sphere_skin(8), _sphere_skin(8)
    keep_for_edits(skin)  # the local builds snap with a kept tree, the whole ones build theirs
    rng = np.random.default_rng(seed)
    roots = rng.normal(size=(guides, 3))
    roots /= np.linalg.norm(roots, axis=1, keepdims=True)
    style = build_style_mesh(skin, roots)
    for kind in edits:
        r, gm = _edited_roots(roots, kind, rng, move=0.05, near=0.01)
        local = build_style_mesh(skin, r, previous=style, guide_map=gm)
        whole = build_style_mesh(other, r)
        for name in STYLE_FIELDS:
            assert np.array_equal(getattr(local, name), getattr(whole, name), equal_nan=True), (kind, name)
        for a, b in zip(local.colour_state[:2], whole.colour_state[:2]):  # seeds, distances
            assert np.array_equal(a, b)
        assert (graph.as_scipy(local.skin_graph) != graph.as_scipy(whole.skin_graph)).nnz == 0
        style, roots = local, r


@settings(max_examples=40, deadline=None)
@given(guides=st.integers(5, 120), seed=st.integers(0, 2**31 - 1),
       edits=st.lists(st.sampled_from(["move", "add", "delete", "dense"]), min_size=1, max_size=3))
def test_weights_updated_after_root_edits_are_the_whole_ones(guides, seed, edits):
    from fertility_usd.core import sampling
    from fertility_usd.core.style_mesh import build_style_mesh
    from fertility_usd.core.style_mesh import keep_for_edits
    from fertility_usd.core.weights import interpolation_weights, update_weights

    skin = _sphere_skin(8)
    if seed % 2:
        keep_for_edits(skin)  # as a session's skin: the triangles flagged through each point's list
    rng = np.random.default_rng(seed)
    roots = rng.normal(size=(guides, 3))
    roots /= np.linalg.norm(roots, axis=1, keepdims=True)
    hairs = sampling.sample_roots(skin, 600.0, seed)
    style = build_style_mesh(skin, roots)
    gi, gw = interpolation_weights(style, skin, hairs.tri, hairs.bary)
    for kind in edits:
        r, gm = _edited_roots(roots, kind, rng, move=0.05, near=0.01)
        new = build_style_mesh(skin, r, previous=style, guide_map=gm)
        got = update_weights(style, new, skin, gm, hairs.tri, hairs.bary, gi, gw)
        assert got is not None
        wgi, wgw = interpolation_weights(build_style_mesh(skin, r), skin, hairs.tri, hairs.bary)
        assert np.array_equal(got[0], wgi) and np.array_equal(got[1].view(np.uint64), wgw.view(np.uint64)), kind
        style, roots, gi, gw = new, r, got[0], got[1]


@settings(max_examples=40, deadline=None)
@given(n=st.integers(300, 6000), n_seeds=st.integers(2, 60), mesh_seed=st.integers(0, 2**31 - 1),
       edit_seed=st.integers(0, 2**31 - 1), removed=st.integers(0, 2), added=st.integers(0, 2))
def test_local_straightening_equals_the_whole_one(n, n_seeds, mesh_seed, edit_seed, removed, added):
    pts, tri = _mesh(n, mesh_seed)
    rng = np.random.default_rng(edit_seed)
    edges = graph.unique_edges(tri, pts.shape[0])
    g = graph.edge_graph(pts, edges)
    V = pts.shape[0]
    seeds0 = rng.choice(V, size=min(n_seeds, V), replace=False)

    def whole(seeds):
        source, dist, _ = geodesic.colour_tree(g, seeds)
        label = geodesic.labels_of(source, seeds, V)
        border = edges[geodesic.crossing_edges(edges, label)]
        final, moved = geodesic.straighten_borders(g, pts, pts[seeds], label, dist, border=border)
        return source, dist, label, final, moved

    s0, d0, l0, f0, m0 = whole(seeds0)
    keep = np.ones(seeds0.size, bool)
    keep[rng.choice(seeds0.size, size=min(removed, seeds0.size - 1), replace=False)] = False
    free = np.setdiff1d(np.arange(V), seeds0)
    seeds = np.concatenate([seeds0[keep], rng.choice(free, size=min(added, free.size), replace=False)])
    rng.shuffle(seeds)
    s1, d1, l1, f1, m1 = whole(seeds)
    # the earlier run in the new seed numbering; dirty: where the straightening's inputs differ
    idx = np.full(V, -1, np.int64)
    idx[seeds] = np.arange(seeds.size)
    prev = np.where(f0 >= 0, idx[seeds0[np.maximum(f0, 0)]], -1)
    prev_moved = np.zeros(V, bool)
    prev_moved[m0] = True
    dirty = np.flatnonzero((s0 != s1) | (d0.view(np.uint64) != d1.view(np.uint64)))
    got = geodesic.straighten_borders_local(g, pts, pts[seeds], l1, d1, prev, prev_moved, dirty, max_share=1.0)
    assert got is not None
    assert np.array_equal(got[0], f1)
    assert np.array_equal(got[1], m1)


@settings(max_examples=25, deadline=None)
@given(guides=st.integers(60, 400), seed=st.integers(0, 2**31 - 1),
       edits=st.lists(st.sampled_from(["move", "add", "delete", "dense"]), min_size=1, max_size=4))
def test_style_mesh_straightened_and_celled_locally_is_the_same(guides, seed, edits):
    """On a skin large enough for the straightening's reach to be local: the borders, the cells,
    the style triangles and edges made again near the edit (``prepare_for_edits``) are the whole build's."""
    from fertility_usd.core import style_mesh
    from fertility_usd.core.style_mesh import build_style_mesh, keep_for_edits, prepare_for_edits

    share = style_mesh.LOCAL_SHARE
    style_mesh.LOCAL_SHARE = 1.0  # the reach of a 1M-triangle skin's edit is a small share; here not
    try:
        _edit_locally(guides, seed, edits, build_style_mesh, keep_for_edits, prepare_for_edits)
    finally:
        style_mesh.LOCAL_SHARE = share


def _edit_locally(guides, seed, edits, build_style_mesh, keep_for_edits, prepare_for_edits):
    skin, other = _sphere_skin(24), _sphere_skin(24)
    keep_for_edits(skin)
    rng = np.random.default_rng(seed)
    roots = rng.normal(size=(guides, 3))
    roots /= np.linalg.norm(roots, axis=1, keepdims=True)
    style = build_style_mesh(skin, roots)
    prepare_for_edits(style)
    local_runs = 0
    for kind in edits:
        r, gm = _edited_roots(roots, kind, rng, move=0.02, near=0.005)
        local = build_style_mesh(skin, r, previous=style, guide_map=gm)
        whole = build_style_mesh(other, r)
        local_runs += bool(local.stats["local_borders"] and local.stats["local_cells"])
        for name in STYLE_FIELDS:
            assert np.array_equal(getattr(local, name), getattr(whole, name), equal_nan=True), (kind, name)
        assert np.array_equal(local.edit_state["three"], whole.edit_state["three"])
        assert np.array_equal(local.edit_state["moved"], whole.edit_state["moved"])
        if local.edit_state["pairs"] is None:
            prepare_for_edits(local)
        prepare_for_edits(whole)
        for a, b in zip(local.edit_state["pairs"], whole.edit_state["pairs"]):
            assert np.array_equal(a, b)
        style, roots = local, r
    assert local_runs > 0


@settings(max_examples=60, deadline=None)
@given(n0=st.integers(1, 60), extra=st.integers(0, 20), added=st.integers(0, 5), seed=st.integers(0, 2**31 - 1))
def test_carry_forest_with_a_kept_prefix_is_the_same(n0, extra, added, seed):
    rng = np.random.default_rng(seed)
    n_old = n0 + extra
    source = np.where(rng.random(n_old) < 0.2, -9999, rng.integers(0, n_old, n_old))  # scipy's unreached
    pred = np.where(rng.random(n_old) < 0.3, -1, rng.integers(0, n_old, n_old))
    dist = rng.random(n_old)
    vmap = np.arange(n_old)
    tail = np.arange(n0, n_old)
    vmap[tail] = np.where(rng.random(extra) < 0.4, -1, tail + added)
    n_new = n_old + added
    a = geodesic.carry_forest(vmap, n_new, source, dist, pred)
    b = geodesic.carry_forest(vmap, n_new, source, dist, pred, prefix=n0)
    for x, y in zip(a[:3], b[:3]):
        assert np.array_equal(x, y)
    assert np.array_equal(np.sort(a[3]), np.sort(b[3]))


@pytest.mark.parametrize("share", [False, True])
def test_a_skin_graph_started_early_gives_the_same_style_mesh(share):
    """start_skin_graph (a groom begins the skin's edge graph as soon as the skin is read): the
    style mesh that takes it is the one built without it, and the shared half-edge keys are
    dropped once the topology counts are made too."""
    from fertility_usd.core.style_mesh import build_style_mesh, start_skin_graph
    from fertility_usd.core.topology import topology_note

    rng = np.random.default_rng(3)
    roots = rng.normal(size=(40, 3))
    roots /= np.linalg.norm(roots, axis=1, keepdims=True)
    early, plain = _sphere_skin(12), _sphere_skin(12)
    assert start_skin_graph(early, share_with_topology=share)
    assert not start_skin_graph(early)  # once
    a, b = build_style_mesh(early, roots), build_style_mesh(plain, roots)
    for name in STYLE_FIELDS:
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
    assert "_graph_started" not in early.__dict__
    assert topology_note(early) == topology_note(plain)
    assert "half_edges" not in early._cache
