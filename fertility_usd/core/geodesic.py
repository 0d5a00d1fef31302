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


def colour_vertices(graph: csr_matrix, seed_vertices: np.ndarray):
    """Nearest seed over the graph for every vertex.

    Parameters
    ----------
    graph : (V, V) csr_matrix of edge lengths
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
    dist, _, sources = dijkstra(graph, directed=False, indices=seeds, min_only=True,
                                return_predecessors=True)
    lookup = np.full(n, -1, np.int64)
    lookup[seeds] = np.arange(seeds.size)
    label = np.where(sources >= 0, lookup[np.maximum(sources, 0)], -1)
    return label, dist


def straighten_borders(graph: csr_matrix, points: np.ndarray, seed_points: np.ndarray, label: np.ndarray,
                       dist: np.ndarray, *, edges: np.ndarray | None = None, max_stretch: float = 1.5,
                       max_rounds: int = 12):
    """Move border vertices to the neighbouring cell whose seed is truly nearest.

    Parameters
    ----------
    graph : (V, V) csr_matrix of edge lengths
    points : (V, 3) vertex positions
    seed_points : (S, 3) seed positions
    label, dist : the output of :func:`colour_vertices`
    edges : (E, 2) the graph's undirected edges, optional: the first round then reads each edge
        once instead of both directions of the CSR
    max_stretch : float
        A straight-line distance counts as the distance over the surface only when the graph
        path through that cell is at most this many times longer (edge paths overestimate by at
        most ~1.41 on sane triangles). Longer paths mean the straight line leaves the skin.

    Returns
    -------
    label : (V,) int64, refined labels
    changed : int, how many vertices changed cell
    """
    label = label.copy()
    dist = dist.copy()
    indptr = graph.indptr.astype(np.int64)
    n = label.shape[0]

    def estimate(vertex, cell, path):
        d = points[vertex] - seed_points[cell]
        straight = np.sqrt(np.einsum("ij,ij->i", d, d))
        return np.where(path <= max_stretch * straight, straight, path)

    reached = label >= 0
    own = np.full(n, np.inf)
    own[reached] = estimate(np.flatnonzero(reached), label[reached], dist[reached])

    # round 1: every edge between two cells, both ways (u offers its cell to v)
    if edges is None:
        rows = np.repeat(np.arange(n, dtype=np.int64), np.diff(indptr))
        cross = label[rows] != label[graph.indices]
        u, v, w = rows[cross], graph.indices[cross].astype(np.int64), graph.data[cross]
    else:
        a, b = edges[:, 0], edges[:, 1]
        la, lb = label[a], label[b]
        cross = la != lb
        a, b = a[cross], b[cross]
        d = points[a] - points[b]
        length = np.sqrt(np.einsum("ij,ij->i", d, d))
        u, v, w = np.concatenate([a, b]), np.concatenate([b, a]), np.concatenate([length, length])
    changed_total = 0
    for _ in range(max_rounds):
        cand = label[u]
        keep = (cand != label[v]) & (cand >= 0) & (label[v] >= 0)
        u, v, w, cand = u[keep], v[keep], w[keep], cand[keep]
        if u.size == 0:
            break
        path = dist[u] + w
        est = estimate(v, cand, path)
        better = est < own[v] * (1.0 - 1e-9)
        if not better.any():
            break
        v, cand, path, est = v[better], cand[better], path[better], est[better]
        # the best offer per vertex (ties: the first, so the result does not depend on threads)
        order = np.lexsort((est, v))
        first = order[np.concatenate(([True], v[order][1:] != v[order][:-1]))]
        v_new = v[first]
        label[v_new] = cand[first]
        own[v_new] = est[first]
        dist[v_new] = path[first]
        changed_total += int(v_new.size)
        # next round: the edges leaving the changed vertices (their neighbours may now prefer them)
        start = indptr[v_new]
        count = indptr[v_new + 1] - start
        e = np.repeat(start - np.cumsum(count) + count, count) + np.arange(int(count.sum()))
        u = np.repeat(v_new, count)
        v = graph.indices[e].astype(np.int64)
        w = graph.data[e]
    return label, changed_total
