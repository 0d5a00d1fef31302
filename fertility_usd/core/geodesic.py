"""Colour every skin vertex with its nearest seed over the surface (the cells of the style mesh).

One multi-source Dijkstra (``scipy.sparse.csgraph.dijkstra(min_only=True)``) gives, for every
vertex, the seed that reaches it first: the talk's flood fill that stops at vertices already
claimed by a closer guide, in one call.

Edge-length paths zig-zag, so graph distance overestimates distance over the surface by a
direction-dependent factor (up to ~41% along a badly aligned diagonal) and cell borders move.
:func:`straighten_borders` corrects that locally: a vertex next to a border may switch to a
neighbouring cell when that cell's root is closer in a straight line *and* the straight line is
a fair stand-in for the path over the surface (it is no shorter than the graph path divided by
``max_stretch``). Only labels of adjacent cells are considered, so a cell never jumps a gap: a
straight line through the air between two fingers is always far shorter than any path over the
skin, which is exactly what the stretch test rejects. See ``benchmarks/bench_style_mesh.py`` for
the measured accuracy and cost of this and of the extra-edges alternative.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from fertility_usd.core.arrays import sorted_unique


def colour_vertices(graph: csr_matrix, seed_vertices: np.ndarray):
    """Nearest seed over the graph for every vertex.

    Parameters
    ----------
    graph : (V, V) csr_matrix of edge lengths, symmetric (both directions stored, as
        :func:`core.graph.edge_graph` builds it)
    seed_vertices : (S,) int, distinct vertex ids

    Returns
    -------
    label : (V,) int64, index into ``seed_vertices`` of the nearest seed; -1 where unreachable
    dist : (V,) float64, graph distance to that seed (inf where unreachable)
    """
    seeds = np.asarray(seed_vertices, np.int64)
    n = graph.shape[0]
    if seeds.size == 0:
        return np.full(n, -1, np.int64), np.full(n, np.inf)
    # directed=True on a graph that stores both directions: the same paths, and scipy skips
    # scanning the transpose it would otherwise build for an undirected search (~30% faster)
    dist, _, sources = dijkstra(graph, directed=True, indices=seeds, min_only=True,
                                return_predecessors=True)
    lookup = np.full(n, -1, np.int64)
    lookup[seeds] = np.arange(seeds.size)
    label = np.where(sources >= 0, lookup[np.maximum(sources, 0)], -1)
    return label, dist


def crossing_edges(edges: np.ndarray, label: np.ndarray) -> np.ndarray:
    """``(K,)`` ids of the ``(E, 2)`` edges whose two ends have different labels (cell borders)."""
    return np.flatnonzero(label[edges[:, 0]] != label[edges[:, 1]])


def straighten_borders(graph: csr_matrix, points: np.ndarray, seed_points: np.ndarray, label: np.ndarray,
                       dist: np.ndarray, *, border: np.ndarray | None = None, max_stretch: float = 1.5,
                       max_rounds: int = 12):
    """Move border vertices to the neighbouring cell whose seed is truly nearest.

    Parameters
    ----------
    graph : (V, V) csr_matrix of edge lengths
    points : (V, 3) vertex positions
    seed_points : (S, 3) seed positions
    label, dist : the output of :func:`colour_vertices`
    border : (K, 2) int, optional
        The graph edges whose ends have different labels (see :func:`crossing_edges`); found
        from the CSR when not given. Only border vertices are ever looked at.
    max_stretch : float
        A straight-line distance counts as the distance over the surface only when the graph
        path through that cell is at most this many times longer (edge paths overestimate by at
        most ~1.41 on sane triangles). Longer paths mean the straight line leaves the skin.

    Returns
    -------
    label : (V,) int64, refined labels
    moved : (M,) int64, the vertices that changed cell, sorted (a vertex moved twice is listed once)
    """
    label = label.copy()
    dist = dist.copy()
    indptr = graph.indptr.astype(np.int64)
    n = label.shape[0]
    keep_margin = 1.0 - 1e-9

    # coordinates as columns: gathering and combining 1-D columns is ~3x faster in numpy than
    # row gathers of (N, 3) blocks and a row-wise dot product
    px, py, pz = np.ascontiguousarray(np.asarray(points, np.float64).T)
    sx, sy, sz = np.ascontiguousarray(np.asarray(seed_points, np.float64).T)

    def estimate_at(p, cell, path):
        x, y, z = p
        dx = x - sx[cell]
        dy = y - sy[cell]
        dz = z - sz[cell]
        dx *= dx
        dy *= dy
        dz *= dz
        dx += dy
        dx += dz
        straight = np.sqrt(dx, out=dx)
        return np.where(path <= max_stretch * straight, straight, path)

    def at(v):
        return px[v], py[v], pz[v]

    # each vertex's own estimate, filled in the first time the vertex is offered a cell (only
    # border vertices ever are, a small share of the skin)
    own = np.full(n, np.nan)

    def own_estimate(v):
        fresh = v[np.isnan(own[v])]
        if fresh.size:
            mark = np.zeros(n, bool)  # dedupe by marking: cheaper than sorting or hashing
            mark[fresh] = True
            fresh = np.flatnonzero(mark)
            reached = fresh[label[fresh] >= 0]
            own[fresh] = np.inf
            own[reached] = estimate_at(at(reached), label[reached], dist[reached])
        return own[v]

    # round 1: every edge between two cells, both ways (u offers its cell to v)
    if border is None:
        rows = np.repeat(np.arange(n, dtype=np.int64), np.diff(indptr))
        cross = label[rows] != label[graph.indices]
        border = np.stack([rows[cross], graph.indices[cross].astype(np.int64)], axis=1)
        border = border[border[:, 0] < border[:, 1]]
    a, b = border[:, 0], border[:, 1]
    la, lb = label[a], label[b]
    live = (la != lb) & (np.minimum(la, lb) >= 0)
    a, b, la, lb = a[live], b[live], la[live], lb[live]
    pa, pb = at(a), at(b)
    w = np.sqrt((pa[0] - pb[0]) ** 2 + (pa[1] - pb[1]) ** 2 + (pa[2] - pb[2]) ** 2)
    da, db = dist[a], dist[b]
    # one pass over the border's ends: each end's own estimate (a vertex on several border
    # edges gets the same value each time) and the offer from the other end
    own[a] = estimate_at(pa, la, da)
    own[b] = estimate_at(pb, lb, db)
    path_b, path_a = da + w, db + w
    est_b, est_a = estimate_at(pb, la, path_b), estimate_at(pa, lb, path_a)
    to_b = est_b < own[b] * keep_margin
    to_a = est_a < own[a] * keep_margin
    del pa, pb
    v = np.concatenate([b[to_b], a[to_a]])
    cand = np.concatenate([la[to_b], lb[to_a]])
    path = np.concatenate([path_b[to_b], path_a[to_a]])
    est = np.concatenate([est_b[to_b], est_a[to_a]])
    moved = []
    for _ in range(max_rounds):
        if v.size == 0:
            break
        # the best offer per vertex (ties: the first, so the result does not depend on threads)
        order = np.lexsort((est, v))
        first = order[np.concatenate(([True], v[order][1:] != v[order][:-1]))]
        v_new = v[first]
        label[v_new] = cand[first]
        own[v_new] = est[first]
        dist[v_new] = path[first]
        moved.append(v_new)
        # next round: the edges leaving the changed vertices (their neighbours may now prefer them)
        start = indptr[v_new]
        count = indptr[v_new + 1] - start
        e = np.repeat(start - np.cumsum(count) + count, count) + np.arange(int(count.sum()))
        u = np.repeat(v_new, count)
        v = graph.indices[e].astype(np.int64)
        w = graph.data[e]
        cand = label[u]
        keep = (cand != label[v]) & (cand >= 0) & (label[v] >= 0)
        u, v, w, cand = u[keep], v[keep], w[keep], cand[keep]
        path = dist[u] + w
        est = estimate_at(at(v), cand, path)
        better = est < own_estimate(v) * keep_margin
        v, cand, path, est = v[better], cand[better], path[better], est[better]
    moved = sorted_unique(np.concatenate(moved)) if moved else np.zeros(0, np.int64)
    return label, moved
