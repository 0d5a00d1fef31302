"""Closest point on a mesh against brute force (every query against every triangle), no pxr."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from fertility_usd.core.closest import closest_points_on_mesh, mesh_tables


def point_triangle_distance(p, a, b, c):
    """Distance from ``p`` to triangle ``abc`` (all ``(N, 3)``), as the constrained minimisation
    it is, solved case by case and independently of ``core.closest``: the minimiser is the
    foot of the perpendicular on the plane when that lies inside, else on one of the three
    edges (each a clamped segment projection)."""
    def dot(x, y):
        return np.einsum("ij,ij->i", x, y)

    def to_segment(s0, s1):
        d = s1 - s0
        L2 = dot(d, d)
        t = np.clip(np.divide(dot(p - s0, d), L2, out=np.zeros_like(L2), where=L2 > 0), 0.0, 1.0)
        return np.linalg.norm(p - (s0 + t[:, None] * d), axis=1)

    best = np.minimum(np.minimum(to_segment(a, b), to_segment(b, c)), to_segment(c, a))
    e0, e1, r = b - a, c - a, p - a
    g00, g01, g11, r0, r1 = dot(e0, e0), dot(e0, e1), dot(e1, e1), dot(e0, r), dot(e1, r)
    det = g00 * g11 - g01 * g01
    ok = det > 1e-14 * g00 * g11
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (g11 * r0 - g01 * r1) / det
        t = (g00 * r1 - g01 * r0) / det
    inside = ok & (s >= 0) & (t >= 0) & (s + t <= 1)
    foot = a + np.where(inside, s, 0)[:, None] * e0 + np.where(inside, t, 0)[:, None] * e1
    return np.where(inside, np.minimum(best, np.linalg.norm(p - foot, axis=1)), best)


def brute_force(points, triangles, queries):
    q = np.repeat(queries, triangles.shape[0], axis=0)
    t = np.tile(triangles, (queries.shape[0], 1))
    d = point_triangle_distance(q, points[t[:, 0]], points[t[:, 1]], points[t[:, 2]])
    return d.reshape(queries.shape[0], triangles.shape[0]).min(axis=1)


def test_reference_against_dense_sampling_of_the_triangle():
    """The reference itself, against the nearest of ~20k points spread over each triangle."""
    rng = np.random.default_rng(11)
    k = 200
    i, j = np.meshgrid(np.arange(k + 1), np.arange(k + 1), indexing="ij")
    keep = i + j <= k
    s, t = i[keep] / k, j[keep] / k
    for _ in range(40):
        a, b, c = rng.normal(size=(3, 3))
        p = rng.normal(size=(1, 3)) * 1.5
        dense = a + s[:, None] * (b - a) + t[:, None] * (c - a)
        want = np.linalg.norm(dense - p, axis=1).min()
        got = point_triangle_distance(p, a[None], b[None], c[None])[0]
        step = max(np.linalg.norm(b - a), np.linalg.norm(c - a), np.linalg.norm(c - b)) / k
        assert got <= want + 1e-12 and want - got <= step


def wavy_grid(n, rng, jitter):
    u, v = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij")
    u = u + rng.uniform(-jitter, jitter, u.shape) / n
    v = v + rng.uniform(-jitter, jitter, v.shape) / n
    pts = np.stack([u, v, 0.2 * np.sin(3 * u) * np.cos(2 * v)], -1).reshape(-1, 3)
    i = np.arange(n - 1)
    a = (i[:, None] * n + i[None, :]).ravel()
    tri = np.concatenate([np.stack([a, a + n, a + 1], 1), np.stack([a + 1, a + n, a + n + 1], 1)])
    return pts, tri


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 12), jitter=st.floats(0, 0.45),
       lift=st.sampled_from([0.0, 1e-6, 1e-3, 0.05, 0.5, 3.0]), slivers=st.integers(0, 4),
       strays=st.integers(0, 6))
def test_distance_matches_brute_force(seed, n, jitter, lift, slivers, strays):
    rng = np.random.default_rng(seed)
    pts, tri = wavy_grid(n, rng, jitter)
    # long thin triangles whose corners are all far from the queries, and stray points (in no
    # triangle) that sit right at the queries: the cases that fool a nearest-point search
    extra = []
    for _ in range(slivers):
        a, b = rng.uniform(-1, 2, 3), rng.uniform(-1, 2, 3)
        extra.append(np.stack([a, b, b + rng.normal(0, 1e-3, 3)]))
    queries = np.concatenate([
        pts[rng.integers(0, len(pts), 8)] + lift * rng.normal(size=(8, 3)),  # at / near vertices
        rng.uniform(-0.5, 1.5, (8, 3)),
    ])
    if extra:
        base = len(pts)
        pts = np.concatenate([pts] + extra)
        tri = np.concatenate([tri, base + np.arange(3 * len(extra)).reshape(-1, 3)])
    if strays:
        pts = np.concatenate([pts, queries[:strays] + 1e-4])
    tid, bary, dist = closest_points_on_mesh(pts, tri, queries)
    expect = brute_force(pts, tri, queries)
    np.testing.assert_allclose(dist, expect, rtol=1e-9, atol=1e-12)
    # the triangle and barycentrics returned do give a point at that distance
    corners = pts[tri[tid]]
    at = np.einsum("qk,qkd->qd", bary, corners)
    np.testing.assert_allclose(np.linalg.norm(at - queries, axis=1), dist, rtol=1e-7, atol=1e-12)
    assert (bary >= -1e-12).all() and np.allclose(bary.sum(1), 1)
    # with the tables made once for the mesh (the session's snapping): the very same answers
    again = closest_points_on_mesh(pts, tri, queries, tables=mesh_tables(pts, tri))
    for a, b in zip(again, (tid, bary, dist)):
        assert np.array_equal(a, b)


def test_query_exactly_on_a_vertex_and_an_edge():
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], float)
    tri = np.array([[0, 1, 2], [1, 3, 2]])
    q = np.array([[1.0, 0, 0], [0.5, 0.5, 0], [0.25, 0.25, 0.0]])
    tid, bary, dist = closest_points_on_mesh(pts, tri, q)
    assert np.allclose(dist, 0)
    assert tid[2] == 0 and np.allclose(bary[2], [0.5, 0.25, 0.25])
