"""The skin's edge graph: a symmetric CSR matrix of edge lengths, and its islands.

Built by sorting packed ``int64`` keys (``row * V + col``) instead of ``np.unique(axis=0)`` or a
COO->CSR conversion: the packed sort is ~50x faster on millions of edges, and it removes
duplicate edges instead of *summing* their lengths the way a COO->CSR conversion would.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components


def unique_edges(triangles: np.ndarray, n_points: int) -> np.ndarray:
    """``(E, 2)`` int64 undirected edges ``(lo, hi)`` of ``(T, 3)`` triangles, sorted, no repeats."""
    tri = np.asarray(triangles, dtype=np.int64)
    a = tri.ravel()
    b = tri[:, [1, 2, 0]].ravel()
    key = np.minimum(a, b) * n_points + np.maximum(a, b)
    key = np.sort(key)
    if key.size:
        key = key[np.concatenate(([True], key[1:] != key[:-1]))]
    lo = key // n_points
    return np.stack([lo, key - lo * n_points], axis=1)


def opposite_vertex_edges(triangles: np.ndarray, n_points: int) -> np.ndarray:
    """``(K, 2)`` the edge between the two opposite corners of every pair of triangles sharing an edge.

    Edge-length paths zig-zag and overestimate distance over the surface by up to ~41% along a
    badly aligned diagonal; these "across the quad" edges let paths cut corners.
    """
    tri = np.asarray(triangles, dtype=np.int64)
    a = tri.ravel()
    b = tri[:, [1, 2, 0]].ravel()
    opposite = tri[:, [2, 0, 1]].ravel()
    key = np.minimum(a, b) * n_points + np.maximum(a, b)
    order = np.argsort(key, kind="stable")
    key = key[order]
    opposite = opposite[order]
    second = np.flatnonzero(key[1:] == key[:-1]) + 1
    # keep manifold pairs only: an edge shared by 3+ triangles has no single "other side"
    if second.size:
        run_start = np.concatenate(([True], key[1:] != key[:-1]))
        run_id = np.cumsum(run_start) - 1
        run_len = np.bincount(run_id)
        second = second[run_len[run_id[second]] == 2]
    pairs = np.stack([opposite[second - 1], opposite[second]], axis=1)
    return pairs[pairs[:, 0] != pairs[:, 1]]


def _dedupe_pairs(edges: np.ndarray, n: int) -> np.ndarray:
    """``(E, 2)`` undirected pairs ``(lo, hi)``, sorted, repeats and self-loops removed."""
    e = np.asarray(edges, dtype=np.int64)
    key = np.minimum(e[:, 0], e[:, 1]) * n + np.maximum(e[:, 0], e[:, 1])
    key = np.sort(key[e[:, 0] != e[:, 1]])
    if key.size:
        key = key[np.concatenate(([True], key[1:] != key[:-1]))]
    lo = key // n
    return np.stack([lo, key - lo * n], axis=1)


def edge_graph(points: np.ndarray, edges: np.ndarray, *, assume_unique: bool = False) -> csr_matrix:
    """Symmetric ``(V, V)`` CSR matrix with the Euclidean length of every edge.

    ``edges`` is ``(E, 2)``; repeated edges are kept once (``assume_unique``: the caller passes
    :func:`unique_edges` output, sorted ``(lo, hi)`` pairs without repeats). Zero-length edges (duplicate points)
    get a tiny positive length, because csgraph reads an explicit 0 as "no edge" in places.
    Lengths are computed once per undirected edge; the two directions are ordered by one sort of
    packed keys ``(row * V + col) << b | edge`` (no argsort, no gather of 3D points per
    direction), which keeps the build near the cost of two integer sorts.
    """
    n = points.shape[0]
    und = np.asarray(edges, np.int64) if assume_unique else _dedupe_pairs(edges, n)
    lo, hi = und[:, 0], und[:, 1]
    diff = np.take(points, lo, axis=0)
    diff -= np.take(points, hi, axis=0)
    length = np.sqrt(np.einsum("ij,ij->i", diff, diff))
    del diff
    tiny = max(float(length.max(initial=0.0)) * 1e-12, 1e-300)
    np.maximum(length, tiny, out=length)
    m = und.shape[0]
    bits = max(1, int(m).bit_length())
    if (int(n) * int(n)).bit_length() + bits > 63:  # too big to pack: fall back to argsort
        rows = np.concatenate([lo, hi])
        cols = np.concatenate([hi, lo])
        order = np.lexsort((cols, rows))
        rows, cols = rows[order], cols[order]
        data = np.concatenate([length, length])[order]
    else:
        eid = np.arange(m, dtype=np.int64)
        key = np.concatenate([((lo * n + hi) << bits) | eid, ((hi * n + lo) << bits) | eid])
        key.sort()
        edge = key & ((1 << bits) - 1)
        pair = key >> bits
        rows = pair // n
        cols = pair - rows * n
        data = length[edge]
    indptr = np.searchsorted(rows, np.arange(n + 1, dtype=np.int64))
    index_dtype = np.int32 if 2 * m < 2**31 and n < 2**31 else np.int64
    return csr_matrix((data, cols.astype(index_dtype), indptr.astype(index_dtype)), shape=(n, n))


def components(graph: csr_matrix) -> tuple[int, np.ndarray]:
    """Connected components (islands): ``(count, label (V,))``."""
    count, label = connected_components(graph, directed=False)
    return int(count), label.astype(np.int64)
