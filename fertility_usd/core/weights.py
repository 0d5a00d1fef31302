"""Interpolation weights: any point on the skin -> three guides and three weights.

A query point takes the closest point on the style mesh, but only among the style triangles and
edges *around its own cells* (the cells of its skin triangle's corners, and of roots inserted in
that triangle). Those are the guides that are near over the surface, so a hair on one finger
cannot reach a style triangle of the next finger even when it is closer through the air. Using
every corner's cell (not just the nearest one) means the two sides of a cell border search the
same triangles, which keeps the weights continuous across the border.

Style edges that belong to no triangle are searched as degenerate triangles ``(a, b, b)``, and a
guide alone on its island as ``(a, a, a)``: two weights, or one.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from scipy.spatial import cKDTree

from fertility_usd.core.closest import TrianglePrims
from fertility_usd.core.skin import Skin
from fertility_usd.core.style_mesh import StyleMesh


def _query_cells(style: StyleMesh, tri: np.ndarray, points: np.ndarray, legacy_tree):
    """``(Q, W)`` candidate cells per query (-1 padding, duplicates removed)."""
    if style.method == "legacy":
        if legacy_tree is None:
            return np.full((tri.shape[0], 1), -1, np.int64)
        ids, tree = legacy_tree
        k = min(4, ids.size)
        _, near = tree.query(points, k=k)
        return ids[near.reshape(points.shape[0], k)]
    cells = style.tri_cells[tri]
    if style.extra_tri.size:
        lo = np.searchsorted(style.extra_tri, tri, side="left")
        hi = np.searchsorted(style.extra_tri, tri, side="right")
        width = int((hi - lo).max(initial=0))
        if width:
            j = lo[:, None] + np.arange(width)[None, :]
            valid = j < hi[:, None]
            extra = np.where(valid, style.extra_cell[np.minimum(j, style.extra_cell.size - 1)], -1)
            cells = np.concatenate([cells, extra], axis=1)
    cells = np.sort(cells, axis=1)
    dup = np.zeros(cells.shape, bool)
    dup[:, 1:] = cells[:, 1:] == cells[:, :-1]
    cells[dup] = -1
    return cells


def _weights_chunk(style: StyleMesh, points: np.ndarray, cells: np.ndarray, prim_table: TrianglePrims):
    q_count = points.shape[0]
    qi, col = np.nonzero(cells >= 0)
    lab = cells[qi, col]
    start = style.ring_ptr[lab]
    count = style.ring_ptr[lab + 1] - start
    total = int(count.sum())
    gi = np.full((q_count, 3), -1, np.int64)
    gw = np.zeros((q_count, 3))
    if total == 0:
        return gi, gw
    pair_q = np.repeat(qi, count)
    offset = np.arange(total) - np.repeat(np.cumsum(count) - count, count)
    pair_prim = style.ring_prims[np.repeat(start, count) + offset]
    bary, d2 = prim_table.closest(np.take(points, pair_q, axis=0), pair_prim)
    corner = np.take(style.prims, pair_prim, axis=0)
    # pairs are grouped by query (nonzero is row-major): best pair per query, first on ties
    has = np.zeros(q_count, bool)
    has[pair_q] = True
    group_start = np.flatnonzero(np.concatenate(([True], pair_q[1:] != pair_q[:-1])))
    best_d2 = np.minimum.reduceat(d2, group_start)
    is_best = d2 <= np.repeat(best_d2, np.diff(np.append(group_start, total)))
    idx = np.flatnonzero(is_best)
    first = idx[np.concatenate(([True], pair_q[idx][1:] != pair_q[idx][:-1]))]
    rows = pair_q[first]
    gi[rows] = corner[first]
    gw[rows] = bary[first]
    return gi, gw


def _merge_repeated(gi: np.ndarray, gw: np.ndarray):
    """An edge ``(a, b, b)`` or point ``(a, a, a)`` gives its weight to the first slot of a guide."""
    for k in (1, 2):
        for j in range(k):
            same = gi[:, k] == gi[:, j]
            gw[same, j] += gw[same, k]
            gw[same, k] = 0.0
    # order slots by weight, heaviest first: readers that use one guide take the best one
    order = np.argsort(-gw, axis=1, kind="stable")
    return np.take_along_axis(gi, order, 1), np.take_along_axis(gw, order, 1)


def _prim_table(style: StyleMesh, roots: np.ndarray) -> TrianglePrims:
    cached = style.__dict__.get("_prim_table")
    if cached is None:
        p = style.prims
        cached = TrianglePrims(roots[p[:, 0]], roots[p[:, 1]], roots[p[:, 2]])
        style.__dict__["_prim_table"] = cached
    return cached


def interpolation_weights(style: StyleMesh, skin: Skin, tri, bary, *, islands: str = "bald",
                          chunk: int = 8192, threads: int | None = None):
    """Three guides and weights for points on the skin.

    Parameters
    ----------
    style : StyleMesh
    skin : Skin (the one the style mesh was built on)
    tri : (Q,) int, skin triangle of each point
    bary : (Q, 3) float, barycentrics in that triangle
    islands : "bald" (points on islands without guides get index -1, weight 0) or "nearest"
        (they take the nearest used guide in a straight line, weight 1).
    chunk : int, queries per block: small blocks keep temporaries in cache (big ones page-fault)
    threads : int, worker threads (numpy releases the GIL; default: CPU count, at most 4)

    Returns
    -------
    guide_indices : (Q, 3) int64; an unused slot repeats a guide with weight 0; -1 rows: no guide
    guide_weights : (Q, 3) float64, >= 0, rows sum to 1 (0 for -1 rows)
    """
    tri = np.asarray(tri, np.int64)
    bary = np.asarray(bary, np.float64)
    if islands not in ("bald", "nearest"):
        raise ValueError(f"islands must be 'bald' or 'nearest', got {islands!r}")
    q_count = tri.shape[0]
    gi = np.full((q_count, 3), -1, np.int64)
    gw = np.zeros((q_count, 3))
    ids = np.flatnonzero(style.used)
    if q_count == 0 or ids.size == 0:
        return gi, gw
    roots = np.where(np.isfinite(style.roots), style.roots, 0.0)
    prim_table = _prim_table(style, roots)
    legacy_tree = (ids, cKDTree(roots[ids])) if style.method == "legacy" else None

    def work(s):
        t, b = tri[s:s + chunk], bary[s:s + chunk]
        pts = skin.evaluate(t, b)
        cells = _query_cells(style, t, pts, legacy_tree)
        ci, cw = _weights_chunk(style, pts, cells, prim_table)
        gi[s:s + chunk], gw[s:s + chunk] = _merge_repeated(ci, cw)

    n_threads = threads or min(4, os.cpu_count() or 1)
    starts = range(0, q_count, chunk)
    if n_threads > 1 and q_count > chunk:
        with ThreadPoolExecutor(n_threads) as pool:
            list(pool.map(work, starts))
    else:
        for s in starts:
            work(s)
    missing = gi[:, 0] < 0
    if islands == "nearest" and missing.any():
        _, near = cKDTree(roots[ids]).query(skin.evaluate(tri[missing], bary[missing]))
        gi[missing] = ids[near][:, None]
        gw[missing] = [1.0, 0.0, 0.0]
    # exact normalisation (clipping in the closest-point test can leave ~1e-16 drift)
    np.maximum(gw, 0.0, out=gw)
    s = gw.sum(axis=1, keepdims=True)
    np.divide(gw, s, out=gw, where=s > 0)
    return gi, gw
