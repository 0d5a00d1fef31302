"""Interpolation weights: any point on the skin -> three guides and three weights.

Every skin point takes the closest point on the style mesh among the style triangles and edges
*around its own cell* (once per style mesh). Those are the guides that are near over the
surface, so a hair on one finger cannot reach a style triangle of the next finger even when it
is closer through the air. A hair then evaluates its triangle corners' prims at its own
position and blends their weights by its barycentrics in the skin triangle, keeping the three
heaviest guides: on a skin edge only that edge's two corners count, so the weights are the same
on both sides of every edge (continuous wherever the skin is). Triangles holding an inserted
guide root whose cell owns none of their corners blend over the split triangle's children
instead (the root a corner of its own); triangles touching an island without guides search the
union of their cells' rings.

Style edges that belong to no triangle are searched as degenerate triangles ``(a, b, b)``, and a
guide alone on its island as ``(a, a, a)``: two weights, or one.

The per-point search and the common per-hair rows run in compiled kernels when they are built
(``core/native/weights.c``, the same bits); the numpy code here is their counterpart and still
computes the rare rows (an island's edge, split triangles, the legacy method).
"""

from __future__ import annotations

import numpy as np

from fertility_usd.core import native
from fertility_usd.core.closest import TrianglePrims
from fertility_usd.core.skin import Skin
from fertility_usd.core.style_mesh import StyleMesh
from fertility_usd.core.threads import run_blocks, worker_count

# the compiled counterparts (weights.c): the per-point closest prims of _vertex_prims_into, and
# _weights_chunk's common rows merged as _merge_repeated does
native.declare("fu_ring_lanes", None, native.c_void_p, native.c_void_p, native.c_void_p, native.c_int64,
               native.c_void_p, native.c_void_p)
native.declare("fu_vertex_prims", None, native.c_void_p, native.c_void_p, native.c_void_p, native.c_void_p,
               native.c_void_p, native.c_void_p, native.c_void_p, native.c_int64, native.c_void_p, native.c_int64,
               native.c_int64, native.c_void_p)
native.declare("fu_weights_rows", None, native.c_void_p, native.c_void_p, native.c_void_p, native.c_void_p,
               native.c_void_p, native.c_void_p, native.c_void_p, native.c_void_p, native.c_int64, native.c_void_p,
               native.c_void_p, native.c_void_p, native.c_void_p)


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


def _best_prims(style: StyleMesh, points: np.ndarray, cells: np.ndarray, prim_table: TrianglePrims):
    """Closest prim among the rings of ``cells (Q, W)``: ``(prim (Q,) or -1, bary (Q, 3))``."""
    q_count = points.shape[0]
    qi, col = np.nonzero(cells >= 0)
    lab = cells[qi, col]
    start = style.ring_ptr[lab]
    count = style.ring_ptr[lab + 1] - start
    total = int(count.sum())
    best_prim = np.full(q_count, -1, np.int64)
    best_bary = np.zeros((q_count, 3))
    if total == 0:
        return best_prim, best_bary
    pair_q = np.repeat(qi, count)
    offset = np.arange(total) - np.repeat(np.cumsum(count) - count, count)
    pair_prim = style.ring_prims[np.repeat(start, count) + offset]
    bary, d2 = prim_table.closest(np.take(points, pair_q, axis=0), pair_prim)
    # pairs are grouped by query (nonzero is row-major): best pair per query, first on ties
    group_start = np.flatnonzero(np.concatenate(([True], pair_q[1:] != pair_q[:-1])))
    best_d2 = np.minimum.reduceat(d2, group_start)
    is_best = d2 <= np.repeat(best_d2, np.diff(np.append(group_start, total)))
    idx = np.flatnonzero(is_best)
    first = idx[np.concatenate(([True], pair_q[idx][1:] != pair_q[idx][:-1]))]
    rows = pair_q[first]
    best_prim[rows] = pair_prim[first]
    best_bary[rows] = bary[first]
    return best_prim, best_bary


#: skin points per block of the per-point search: ~16k points x ~6 ring prims keeps a block near
#: the ~100k pairs ``TrianglePrims.closest`` runs best at (64k-point blocks measured 1.3-1.8x slower)
VERTEX_CHUNK = 1 << 14


def _vertex_prims(style: StyleMesh, skin: Skin, prim_table: TrianglePrims, threads: int,
                  chunk: int = VERTEX_CHUNK) -> np.ndarray:
    """``(V,)`` the closest prim of every skin point among its own cell's ring (-1: no cell).

    Computed once per style mesh (cached on it): a hair then only tests the closest prims of
    its triangle's three corners, ~3 tests instead of ~10. Two hairs on either side of a skin
    edge share the two corners of that edge, which keeps the weights continuous there.
    """
    cached = style.__dict__.get("_vertex_prim")
    if cached is None:
        cached = np.full(skin.n_points, -1, np.int64)
        _vertex_prims_into(cached, None, style, skin, prim_table, threads, chunk)
        style.__dict__["_vertex_prim"] = cached
    return cached


def _vertex_prims_into(out, vertices, style, skin, prim_table, threads, chunk=VERTEX_CHUNK):
    """:func:`_vertex_prims` for the skin points ``vertices`` (None: all), written into ``out``.

    A point's answer depends on that point alone (its cell's ring, in ring order, first on
    ties), so any subset gives the same values as the whole.
    """
    cells = style.vertex_cell[:, None]
    ring_size = np.diff(style.ring_ptr)
    # most rings fit in the 90th percentile width; the few larger ones take the ragged path
    # (whose tie rule on a NaN distance differs: the kernel follows both)
    width = int(max(1, np.percentile(ring_size[ring_size > 0], 90))) if (ring_size > 0).any() else 1
    lib = native.library()
    if lib is not None:
        _vertex_prims_native(lib, out, vertices, style, skin, prim_table, width, threads, chunk)
        return
    # rings as a fixed-width (G, W) table (padded by repeating a ring's first prim, which
    # cannot change a minimum): one (n, W) block per chunk instead of ragged pair lists
    j = np.minimum(np.arange(width)[None, :], np.maximum(ring_size[:, None] - 1, 0))
    fixed = style.ring_prims[np.minimum(style.ring_ptr[:-1, None] + j, max(style.ring_prims.size - 1, 0))] \
        if style.ring_prims.size else np.zeros((ring_size.size, width), np.int64)
    n = skin.n_points if vertices is None else vertices.size

    def work(s):
        at = slice(s, s + chunk) if vertices is None else vertices[s:s + chunk]
        cell = style.vertex_cell[at]
        pts = skin.points[at]
        dest = np.arange(s, min(s + chunk, n)) if vertices is None else vertices[s:s + chunk]
        safe = np.maximum(cell, 0)
        easy = (cell >= 0) & (ring_size[safe] > 0) & (ring_size[safe] <= width)
        rows = np.flatnonzero(easy)
        if rows.size:
            cand = fixed[cell[rows]]
            _, d2 = prim_table.closest(pts[rows], cand)
            out[dest[rows]] = cand[np.arange(rows.size), np.argmin(d2, axis=1)]
        hard = np.flatnonzero(~easy & (cell >= 0))
        if hard.size:
            out[dest[hard]], _ = _best_prims(style, pts[hard], cells[at][hard], prim_table)
        out[dest[cell < 0]] = -1

    run_blocks(work, range(0, n, chunk), threads)


def _vertex_prims_native(lib, out, vertices, style, skin, prim_table, width, threads, chunk):
    """:func:`_vertex_prims_into` by the kernel ``fu_vertex_prims`` (same values), in blocks."""
    table = prim_table.rows
    pts = np.ascontiguousarray(skin.points, np.float64)
    cell = np.ascontiguousarray(style.vertex_cell, np.int64)
    ring_ptr = np.ascontiguousarray(style.ring_ptr, np.int64)
    ring_prims = np.ascontiguousarray(style.ring_prims, np.int64)
    verts = None if vertices is None else np.ascontiguousarray(vertices, np.int64)
    n = skin.n_points if verts is None else verts.size
    if out.dtype != np.int64 or not out.flags.c_contiguous or out.shape != (skin.n_points,):
        raise TypeError("vertex prims must be written into a C-contiguous (V,) int64 array")
    if verts is not None and verts.size and (int(verts.min()) < 0 or int(verts.max()) >= skin.n_points):
        raise IndexError("skin point index out of range")
    if ring_prims.size and (int(ring_prims.min()) < 0 or int(ring_prims.max()) >= table.shape[0]):
        raise IndexError("ring prim index out of range")
    # every ring's prims four by four, field by field: the kernel measures four at once
    groups = np.zeros(ring_ptr.size, np.int64)
    np.cumsum((np.diff(ring_ptr) + 3) // 4, out=groups[1:])
    lanes = np.empty((int(groups[-1]), 17, 4))
    lib.fu_ring_lanes(native.ptr(table, np.float64), native.ptr(ring_ptr, np.int64), native.ptr(ring_prims, np.int64),
                      ring_ptr.size - 1, native.ptr(groups, np.int64), native.ptr(lanes, np.float64))

    def work(s):
        m = min(chunk, n - s)
        vp = None if verts is None else native.ptr(verts, np.int64) + 8 * s      # verts[s:]
        lib.fu_vertex_prims(native.ptr(table, np.float64), native.ptr(lanes, np.float64), native.ptr(groups, np.int64),
                            native.ptr(pts, np.float64), native.ptr(cell, np.int64), native.ptr(ring_ptr, np.int64),
                            native.ptr(ring_prims, np.int64), width, vp, s, m, native.ptr(out, np.int64))

    run_blocks(work, range(0, n, chunk), threads)


def _top_three(ids: np.ndarray, w: np.ndarray):
    """The three heaviest distinct guides of ``ids, w (n, K)`` (a guide in several slots: summed).

    Returns ``(n, 3)`` ids and weights (not renormalised:
    :func:`_merge_repeated` does that); a row with fewer than three guides repeats one with
    weight 0. Works in place on contiguous columns (row-wise sorts of short rows, or fresh
    arrays per step, measured several times slower).
    """
    n, k = ids.shape
    ic = [np.ascontiguousarray(ids[:, j]) for j in range(k)]
    wc = [np.ascontiguousarray(w[:, j], dtype=np.float64) for j in range(k)]
    tot = [c.copy() for c in wc]
    first = [np.ones(n, bool) for _ in range(k)]
    same = np.empty(n, bool)
    for j in range(1, k):
        for i in range(j):
            np.equal(ic[i], ic[j], out=same)
            np.add(tot[i], wc[j], out=tot[i], where=same)
            np.add(tot[j], wc[i], out=tot[j], where=same)
            first[j] &= ~same
    for j in range(k):                          # a guide's later slots never win
        np.copyto(tot[j], -1.0, where=~first[j])
    out_i = np.empty((n, 3), ids.dtype)
    out_w = np.empty((n, 3))
    best_v, best_i, best_j = np.empty(n), np.empty(n, ids.dtype), np.empty(n, np.int8)
    for r in range(3):
        best_v[:], best_i[:], best_j[:] = tot[0], ic[0], 0
        for j in range(1, k):
            np.greater(tot[j], best_v, out=same)
            np.copyto(best_v, tot[j], where=same)
            np.copyto(best_i, ic[j], where=same)
            np.copyto(best_j, j, where=same)
        out_i[:, r] = best_i
        np.maximum(best_v, 0.0, out=out_w[:, r])
        if r < 2:
            for j in range(k):                  # taken: below any untaken slot
                np.copyto(tot[j], -2.0, where=best_j == j)
    return out_i, out_w


def _split_weights(style: StyleMesh, tri, tri_bary, points, prim_table: TrianglePrims, vertex_prim):
    """The corner blend of :func:`_weights_chunk` in skin triangles that hold inserted roots.

    Such a triangle was split at its roots; a query finds the child it lies in (barycentrics
    in the parent's plane, where the children tile it exactly) and blends over that child's
    corners, an inserted root counting as a corner whose prim holds its guide. So the weights
    reach 1 at a guide's root and stay continuous across the children and the parent's edges.
    """
    k = np.searchsorted(style.split_parent, tri)
    start = style.split_ptr[k]
    count = style.split_ptr[k + 1] - start
    q = np.repeat(np.arange(tri.size), count)
    child = np.repeat(start - np.cumsum(count) + count, count) + np.arange(int(count.sum()))
    from fertility_usd.core.refine import _bary_in_child

    cb = _bary_in_child(tri_bary[q], style.split_bary[child])
    score = cb.min(axis=1)                                   # the containing child: least negative
    group = np.cumsum(count) - count
    best = np.maximum.reduceat(score, group)
    hit = np.flatnonzero(score >= np.repeat(best, count))
    first = hit[np.concatenate(([True], q[hit][1:] != q[hit][:-1]))]
    pick, b = child[first], np.clip(cb[first], 0.0, None)
    b /= b.sum(axis=1, keepdims=True)
    vert, guide = style.split_vertex[pick], style.split_guide[pick]
    root_prim = style.ring_prims[style.ring_ptr[np.maximum(guide, 0)]]   # any prim holding the guide
    c3 = np.where(guide >= 0, root_prim, vertex_prim[np.maximum(vert, 0)])
    b3, _ = prim_table.closest(points, c3)
    b3 *= b[:, :, None]
    ids = np.take(style.prims, c3, axis=0).reshape(tri.size, 9)
    return _top_three(ids, b3.reshape(tri.size, 9))


def _weights_chunk(style: StyleMesh, skin: Skin, tri: np.ndarray, tri_bary: np.ndarray, points: np.ndarray,
                   prim_table: TrianglePrims, vertex_prim, has_extra, legacy_tree):
    """``(Q, 3)`` guides and weights (unmerged) of the queries of one block.

    A query in a triangle whose three corners have one closest prim takes the closest point on
    that prim. Where the corners' prims differ, the query takes each corner's prim's weights at
    its own position, blended by its barycentrics in the skin triangle, and keeps the three
    heaviest guides: on a skin edge only the edge's two corners count, so the weights are
    continuous across every edge of the skin. (Taking the closest of the corners' prims instead
    jumps where two prims are equally close: beside a fold or saddle of the style mesh, hairs
    side by side took different guides.)
    """
    q_count = points.shape[0]
    gi = np.full((q_count, 3), -1, np.int64)
    gw = np.zeros((q_count, 3))
    if vertex_prim is None:
        slow = np.arange(q_count)
    else:
        corners = skin.triangles[tri]
        c0, c1, c2 = (vertex_prim[corners[:, k]] for k in range(3))   # each corner's closest prim
        some_none = (c0 < 0) | (c1 < 0) | (c2 < 0)
        all_none = (c0 < 0) & (c1 < 0) & (c2 < 0)   # an island without guides: no prim, bald
        in_split = has_extra[tri] & ~some_none
        slow_mask = some_none & ~all_none
        fast_mask = ~slow_mask & ~some_none & ~in_split
        # most hairs see one prim at all three corners: one test instead of three
        one_mask = fast_mask & (c0 == c1) & (c1 == c2)
        one = np.flatnonzero(one_mask)
        three = np.flatnonzero(fast_mask & ~one_mask)
        slow = np.flatnonzero(slow_mask)
        if one.size:
            b1, _ = prim_table.closest(points[one], c0[one])
            gi[one] = np.take(style.prims, c0[one], axis=0)
            gw[one] = b1
        if three.size:
            # two corners sharing a prim (most rows here) count as one corner with both weights:
            # two prims, six slots, instead of three and nine
            a, b, c = c0[three], c1[three], c2[three]
            tb = tri_bary[three]
            pair = (a == b) | (b == c) | (a == c)
            two, full = np.flatnonzero(pair), np.flatnonzero(~pair)
            if two.size:
                a2, b2, c2_ = a[two], b[two], c[two]
                odd_first = b2 == c2_                         # the odd corner is a
                p = np.where(odd_first, b2, a2)               # the prim of two corners
                q = np.where(odd_first, a2, np.where(a2 == b2, c2_, b2))
                t2 = tb[two]
                wq = np.where(odd_first, t2[:, 0], np.where(a2 == b2, t2[:, 2], t2[:, 1]))
                cp = np.stack([p, q], axis=1)
                b2w, _ = prim_table.closest(points[three[two]], cp)              # (n, 2, 3)
                b2w[:, 0] *= (1.0 - wq)[:, None]
                b2w[:, 1] *= wq[:, None]
                ids = np.take(style.prims, cp, axis=0).reshape(two.size, 6)
                gi[three[two]], gw[three[two]] = _top_three(ids, b2w.reshape(two.size, 6))
            if full.size:
                c3 = np.stack([a[full], b[full], c[full]], axis=1)
                b3, _ = prim_table.closest(points[three[full]], c3)              # (n, 3, 3)
                b3 *= tb[full][:, :, None]
                ids = np.take(style.prims, c3, axis=0).reshape(full.size, 9)
                gi[three[full]], gw[three[full]] = _top_three(ids, b3.reshape(full.size, 9))
        split = np.flatnonzero(in_split)
        if split.size:
            gi[split], gw[split] = _split_weights(style, tri[split], tri_bary[split], points[split], prim_table,
                                                  vertex_prim)
    if slow.size:
        cells = _query_cells(style, tri[slow], points[slow], legacy_tree)
        prim, bary = _best_prims(style, points[slow], cells, prim_table)
        # rows without a prim have zero barycentrics already; their guides become -1
        gi[slow] = np.where((prim >= 0)[:, None], np.take(style.prims, np.maximum(prim, 0), axis=0), -1)
        gw[slow] = bary
    return gi, gw


def _merge_repeated(gi: np.ndarray, gw: np.ndarray):
    """An edge ``(a, b, b)`` or point ``(a, a, a)`` gives its weight to the first slot of a guide.

    Then the heaviest guide goes first (readers that use one guide take the best one), by a
    3-element sorting network on columns: ``np.where`` over whole columns, no boolean-mask
    fancy indexing (which costs ~5x more here).
    """
    i = [gi[:, k].copy() for k in range(3)]
    w = [gw[:, k].copy() for k in range(3)]
    for k in (1, 2):
        for j in range(k):
            same = i[k] == i[j]
            w[j] = np.where(same, w[j] + w[k], w[j])
            w[k] = np.where(same, 0.0, w[k])
    for a, b in ((0, 1), (1, 2), (0, 1)):
        swap = w[b] > w[a]
        w[a], w[b] = np.where(swap, w[b], w[a]), np.where(swap, w[a], w[b])
        i[a], i[b] = np.where(swap, i[b], i[a]), np.where(swap, i[a], i[b])
    # exact normalisation (clipping in the closest-point test can leave ~1e-16 drift), on
    # columns: a row sum over (n, 3) runs numpy's slow 3-wide reduction
    for k in range(3):
        np.maximum(w[k], 0.0, out=w[k])
    total = w[0] + w[1]
    total += w[2]
    ok = total > 0
    for k in range(3):
        np.divide(w[k], total, out=w[k], where=ok)
    return np.stack(i, axis=1), np.stack(w, axis=1)


def _prim_table(style: StyleMesh, roots: np.ndarray) -> TrianglePrims:
    cached = style.__dict__.get("_prim_table")
    if cached is None:
        p = style.prims
        cached = TrianglePrims(roots[p[:, 0]], roots[p[:, 1]], roots[p[:, 2]])
        style.__dict__["_prim_table"] = cached
    return cached


def interpolation_weights(style: StyleMesh, skin: Skin, tri, bary, *, islands: str = "bald",
                          chunk: int = 65536, threads: int | None = None, points_out: np.ndarray | None = None):
    """Three guides and weights for points on the skin.

    Parameters
    ----------
    style : StyleMesh
    skin : Skin (the one the style mesh was built on)
    tri : (Q,) int, skin triangle of each point
    bary : (Q, 3) float, barycentrics in that triangle
    islands : "bald" (points on islands without guides get index -1, weight 0) or "nearest"
        (they take the nearest used guide in a straight line, weight 1).
    chunk : int, queries per block (temporaries ~1 KB per query; measured best at 64k on 2 cores)
    threads : int, worker threads (numpy releases the GIL; default: :func:`core.threads.worker_count`)
    points_out : (Q, 3) float64 array, optional
        Receives the query points on the skin, which the search evaluates anyway (a caller
        that needs the roots' positions gets them for free).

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
        if points_out is not None and q_count:
            points_out[...] = skin.evaluate(tri, bary)
        return gi, gw
    roots = np.where(np.isfinite(style.roots), style.roots, 0.0)
    prim_table = _prim_table(style, roots)
    legacy_tree = None
    if style.method == "legacy":
        from scipy.spatial import cKDTree  # the baseline's alone: not imported for a groom

        legacy_tree = (ids, cKDTree(roots[ids]))
    n_threads = threads or worker_count()
    vertex_prim = has_extra = None
    if style.method != "legacy":
        vertex_prim = _vertex_prims(style, skin, prim_table, n_threads)
        # triangles holding a root whose cell reaches none of their corners (two roots shared
        # a triangle): only there do the corners' prims miss a guide, and the blend runs over
        # the split triangle's children. A root whose cell owns a corner is in that corner's
        # prims already (each gives it weight 1 at the root), so the corners blend as anywhere:
        # the split's children next to a corner are slivers where the weights would swing
        has_extra = np.zeros(skin.n_triangles, bool)
        et = style.extra_tri
        has_extra[et[(style.tri_cells[et] != style.extra_cell[:, None]).all(axis=1)]] = True

    lib = native.library() if vertex_prim is not None else None
    if lib is not None:
        # the kernel reads these raw: C-contiguous, of its dtypes (copies only where they are not)
        k_prims = np.ascontiguousarray(style.prims, np.int64)
        k_tris = np.ascontiguousarray(skin.triangles, np.int64)
        k_points = np.ascontiguousarray(skin.points, np.float64)
        k_vp = np.ascontiguousarray(vertex_prim, np.int64)
        k_extra = has_extra.view(np.uint8)
        tri = np.ascontiguousarray(tri)
        bary = np.ascontiguousarray(bary)
        if tri.size and (int(tri.min()) < 0 or int(tri.max()) >= skin.n_triangles):
            raise IndexError("skin triangle index out of range")
        if points_out is not None and (points_out.dtype != np.float64 or not points_out.flags.c_contiguous
                                       or points_out.shape != (q_count, 3)):
            points_out_k = None                          # written from the kernel's copy below
        else:
            points_out_k = points_out

    def work_native(s):
        # Skin.evaluate and the common rows in C; the rest (an island's edge, split triangles)
        # in numpy, on those rows alone (every row's weights depend on that row only)
        t, b = tri[s:s + chunk], bary[s:s + chunk]
        gi_b, gw_b = gi[s:s + chunk], gw[s:s + chunk]
        pts = points_out_k[s:s + chunk] if points_out_k is not None else np.empty((t.size, 3))
        rest = np.empty(t.size, np.uint8)
        lib.fu_weights_rows(native.ptr(prim_table.rows, np.float64), native.ptr(k_prims, np.int64),
                            native.ptr(k_tris, np.int64), native.ptr(k_points, np.float64),
                            native.ptr(k_vp, np.int64), native.ptr(k_extra, np.uint8),
                            native.ptr(t, np.int64), native.ptr(b, np.float64), t.size,
                            native.ptr(pts, np.float64), native.ptr(gi_b, np.int64), native.ptr(gw_b, np.float64),
                            native.ptr(rest, np.uint8))
        if points_out is not None and points_out_k is None:
            points_out[s:s + chunk] = pts
        r = np.flatnonzero(rest)
        if r.size:
            ci, cw = _weights_chunk(style, skin, t[r], b[r], pts[r], prim_table, vertex_prim, has_extra,
                                    legacy_tree)
            gi_b[r], gw_b[r] = _merge_repeated(ci, cw)

    def work(s):
        t, b = tri[s:s + chunk], bary[s:s + chunk]
        pts = skin.evaluate(t, b)
        if points_out is not None:
            points_out[s:s + chunk] = pts
        ci, cw = _weights_chunk(style, skin, t, b, pts, prim_table, vertex_prim, has_extra, legacy_tree)
        gi[s:s + chunk], gw[s:s + chunk] = _merge_repeated(ci, cw)

    run_blocks(work if lib is None else work_native, range(0, q_count, chunk), n_threads)
    if islands == "nearest":
        missing = gi[:, 0] < 0
        if missing.any():
            from scipy.spatial import cKDTree  # islands="nearest" on a bald island alone

            _, near = cKDTree(roots[ids]).query(skin.evaluate(tri[missing], bary[missing]))
            gi[missing] = ids[near][:, None]
            gw[missing] = [1.0, 0.0, 0.0]
    return gi, gw


def update_weight_rows(old: StyleMesh, new: StyleMesh, skin: Skin, guide_map, tri, bary, *,
                       islands: str = "bald", threads: int | None = None):
    """The points of :func:`interpolation_weights` on ``new`` that differ from their weights on
    ``old`` (before a root edit) other than by the guides' new numbers; None when this cannot
    be sure.

    A point's weights follow from its triangle's corners' closest prims (each found in its
    cell's ring), its triangle's cells and inserted roots, those cells' rings and the roots of
    their prims. Every one of these is compared between the two style meshes (guides matched
    through ``guide_map (G_old,)``: each old guide's new index, -1 deleted; prims by their
    guides) and a point is recomputed when any of its inputs differs. The other points keep
    their weights, their guide numbers renumbered.

    Parameters
    ----------
    old, new : StyleMesh of the same skin (``old`` used by :func:`interpolation_weights` already,
        so it holds its per-point prims)
    tri, bary : (Q,) int, (Q, 3) float, the points

    Returns
    -------
    (rows (R,) recomputed, their guide_indices (R, 3) and guide_weights (R, 3), lookup): the other
    points keep their weights, their guides renumbered through ``lookup`` (``(G_old + 1,)`` old
    guide -> new, -1 gone, for :func:`renumber_guides`; None: the same numbers). Or None
    (``islands="nearest"``, the legacy method, or no per-point prims on ``old``): then call
    :func:`interpolation_weights`.
    """
    vp_old = old.__dict__.get("_vertex_prim")
    if (vp_old is None or islands != "bald" or old.method != "geodesic" or new.method != "geodesic"
            or old.vertex_cell.shape != new.vertex_cell.shape):
        return None
    gmap = np.asarray(guide_map, np.int64)
    G = new.used.shape[0]
    # prims matched by their guides (old numbers turned into new ones)
    def key(p):
        return (p[:, 0] * G + p[:, 1]) * G + p[:, 2]
    old_p = np.where(old.prims >= 0, gmap[np.maximum(old.prims, 0)], -1)
    old_key = np.where((old_p >= 0).all(axis=1), key(np.maximum(old_p, 0)), -1)
    new_key = key(new.prims)
    prim_map = np.full(old_key.size, -1, np.int64)
    if new_key.size:
        order = np.argsort(new_key, kind="stable")
        pos = np.minimum(np.searchsorted(new_key[order], old_key), new_key.size - 1)
        found = (old_key >= 0) & (new_key[order][pos] == old_key)
        prim_map[found] = order[pos[found]]
    # guides whose root or ring changed (rings compared entry by entry, in order)
    old_of_new = np.full(G, -1, np.int64)
    hit = np.flatnonzero(gmap >= 0)
    old_of_new[gmap[hit]] = hit
    o = old_of_new
    has = o >= 0
    changed = ~has
    r_new = np.where(np.isfinite(new.roots), new.roots, 0.0)
    r_old = np.where(np.isfinite(old.roots), old.roots, 0.0)
    changed[has] |= np.any(r_old[o[has]] != r_new[has], axis=1) | (old.used[o[has]] != new.used[has])
    ln_new = np.diff(new.ring_ptr)
    ln_old = np.where(has, np.diff(old.ring_ptr)[np.maximum(o, 0)], -1)
    ring_changed = ln_new != ln_old
    same_len = np.flatnonzero(~ring_changed & (ln_new > 0))
    if same_len.size:
        cnt = ln_new[same_len]
        k = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        a = new.ring_prims[np.repeat(new.ring_ptr[same_len], cnt) + k]
        b = prim_map[old.ring_prims[np.repeat(old.ring_ptr[o[same_len]], cnt) + k]]
        bad = np.bincount(np.repeat(np.arange(same_len.size), cnt), weights=(a != b), minlength=same_len.size)
        ring_changed[same_len[bad > 0]] = True
    # a ring holding a prim with a moved guide gives other distances
    moved_prim = np.any(changed[new.prims], axis=1) if new.prims.size else np.zeros(0, bool)
    if moved_prim.any():
        owner = np.repeat(np.arange(G), ln_new)
        ring_changed[np.unique(owner[moved_prim[new.ring_prims]])] = True
    touched = changed | ring_changed
    # per skin point: its closest prim again where its cell changed or its ring did
    same_numbers = gmap.shape[0] == G and np.array_equal(gmap, np.arange(G))
    cell_old = old.vertex_cell if same_numbers else np.where(old.vertex_cell >= 0, gmap[np.maximum(old.vertex_cell, 0)], -1)
    cell_new = new.vertex_cell
    # lookups with a last entry for index -1 (no prim, no cell): one gather instead of three passes
    carried = np.append(prim_map, -1)[vp_old]
    touched_or_none = np.append(touched, False)
    redo = (cell_new != cell_old) | touched_or_none[cell_new] | ((carried < 0) & (cell_new >= 0))
    roots = r_new
    prim_table = _prim_table(new, roots)
    n_threads = threads or worker_count()
    vp_new = carried.copy()
    vertices = np.flatnonzero(redo)
    if vertices.size:
        _vertex_prims_into(vp_new, vertices, new, skin, prim_table, n_threads)
    new.__dict__["_vertex_prim"] = vp_new
    # per triangle: corners' prims, its cells (and their rings), the roots inserted in it
    vp_changed = vp_new != carried
    identity = gmap.shape[0] == G and np.array_equal(gmap, np.arange(G))
    vt = skin.__dict__.get("_vertex_triangles")
    if vt is not None and new.tri_cells.shape[0] == skin.n_triangles:
        # a triangle's cells are its corners' (tri_cells = vertex_cell at the corners), so every
        # test below is a test of a corner: flag the triangles of the corners that fail one
        corner = vp_changed | (cell_new != cell_old) | touched_or_none[cell_new]
        pts = np.flatnonzero(corner)
        ptr, vtri = vt
        start, cnt = ptr[pts], ptr[pts + 1] - ptr[pts]
        flag = np.zeros(skin.n_triangles, bool)
        flag[vtri[np.repeat(start - np.cumsum(cnt) + cnt, cnt) + np.arange(int(cnt.sum()))]] = True
    else:
        # column by column: numpy's reductions over a 3-wide last axis are slow
        flag = np.zeros(skin.n_triangles, bool)
        for k in range(3):
            tc_new = new.tri_cells[:, k]
            tc_old = old.tri_cells[:, k] if identity else np.where(old.tri_cells[:, k] >= 0,
                                                                     gmap[np.maximum(old.tri_cells[:, k], 0)], -1)
            flag |= vp_changed[skin.triangles[:, k]]
            flag |= tc_old != tc_new
            flag |= touched_or_none[tc_new]
    ex_old = np.where(old.extra_cell >= 0, gmap[np.maximum(old.extra_cell, 0)], -1)
    flag[old.extra_tri[(ex_old < 0) | touched[np.maximum(ex_old, 0)]]] = True
    flag[new.extra_tri[touched[new.extra_cell]]] = True
    rows = np.flatnonzero(flag[np.asarray(tri, np.int64)])
    gi_rows, gw_rows = interpolation_weights(new, skin, np.asarray(tri)[rows], np.asarray(bary)[rows],
                                             islands=islands, threads=threads)
    return rows, gi_rows, gw_rows, None if identity else np.append(np.where(gmap < G, gmap, -1), -1)


def renumber_guides(guide_indices: np.ndarray, lookup, chunk: int = 1 << 16) -> None:
    """``guide_indices (Q, 3)`` renumbered in place through ``lookup`` (old guide -> new, its
    last entry for index -1), block by block (no second array of their size)."""
    if lookup is None:
        return
    for s in range(0, guide_indices.shape[0], chunk):
        block = guide_indices[s:s + chunk]
        block[...] = lookup[block]


def update_weights(old: StyleMesh, new: StyleMesh, skin: Skin, guide_map, tri, bary, guide_indices,
                   guide_weights, *, islands: str = "bald", threads: int | None = None):
    """:func:`interpolation_weights` on ``new`` for points weighted on ``old`` before a root edit,
    recomputing only the points whose search can have changed; None when this cannot be sure.

    Returns ``(guide_indices (Q, 3), guide_weights (Q, 3), rows recomputed (R,))`` (new arrays)
    or None; :func:`update_weight_rows` says how, and gives the rows alone (to write in place).
    """
    got = update_weight_rows(old, new, skin, guide_map, tri, bary, islands=islands, threads=threads)
    if got is None:
        return None
    rows, gi_rows, gw_rows, lookup = got
    gi = guide_indices.copy()
    renumber_guides(gi, lookup)
    gw = guide_weights.copy()
    gi[rows], gw[rows] = gi_rows, gw_rows
    return gi, gw, rows
