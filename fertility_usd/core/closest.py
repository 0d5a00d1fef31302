"""Closest points on triangles, vectorised over ``(N,)`` point/triangle pairs.

Degenerate triangles are fine: a triangle ``(a, b, b)`` is the segment ``ab`` and ``(a, a, a)``
the point ``a`` (the region tests below never divide by a zero they reach), which is how the
style mesh's loose edges and lone guides share one code path with its triangles.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from fertility_usd.core import native
from fertility_usd.core.arrays import sorted_unique
from fertility_usd.core.threads import run_blocks

if TYPE_CHECKING:  # imported where a tree is built: not at every start of a groom
    from scipy.spatial import cKDTree

native.declare("fu_bbox", native.c_int64, native.c_int64, native.c_void_p, native.c_void_p)
native.declare("fu_grid_build", None, native.c_int64, native.c_void_p, native.c_void_p, native.c_void_p,
               native.c_void_p, native.c_void_p, native.c_void_p)
native.declare("fu_grid_knn", None, native.c_int64, native.c_int64, native.c_void_p, native.c_int64, native.c_int64,
               native.c_void_p, native.c_void_p, native.c_void_p, native.c_void_p, native.c_void_p, native.c_int64,
               native.c_int64, native.c_void_p, native.c_void_p, native.c_void_p)
native.declare("fu_marked_triangles", native.c_int64, native.c_int64, native.c_void_p, native.c_void_p,
               native.c_void_p)
native.declare("fu_fan_pairs", native.c_int64, native.c_int64, native.c_int64, native.c_void_p, native.c_int64,
               native.c_int64, native.c_void_p, native.c_void_p, native.c_void_p, native.c_void_p, native.c_int64,
               native.c_void_p, native.c_void_p)
native.declare("fu_longest_edge2", None, native.c_int64, native.c_int64, native.c_void_p, native.c_void_p,
               native.c_void_p)
native.declare("fu_grid_ball", native.c_int64, native.c_int64, native.c_void_p, native.c_void_p, native.c_void_p,
               native.c_void_p, native.c_void_p, native.c_void_p, native.c_void_p, native.c_int64, native.c_void_p,
               native.c_void_p, native.c_void_p)
native.declare("fu_centroid_reach", None, native.c_int64, native.c_int64, native.c_void_p, native.c_void_p,
               native.c_void_p, native.c_void_p)
native.declare("fu_fan_best", native.c_int64, native.c_int64, native.c_void_p, native.c_void_p, native.c_void_p)


def _dot(x, y):
    return np.einsum("ij,ij->i", x, y)


def closest_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray):
    """Closest point of each triangle ``(a[i], b[i], c[i])`` to ``p[i]`` (Ericson's region test).

    Parameters
    ----------
    p, a, b, c : (N, 3) float arrays

    Returns
    -------
    bary : (N, 3) float64, barycentric coordinates of the closest point (>= 0, sum 1)
    dist2 : (N,) float64, squared distance
    """
    ab = b - a
    ac = c - a
    ap = p - a
    d1 = _dot(ab, ap)
    d2 = _dot(ac, ap)
    bp = p - b
    d3 = _dot(ab, bp)
    d4 = _dot(ac, bp)
    cp = p - c
    d5 = _dot(ab, cp)
    d6 = _dot(ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    n = p.shape[0]
    v = np.zeros(n)
    w = np.zeros(n)
    done = np.zeros(n, bool)

    with np.errstate(divide="ignore", invalid="ignore"):
        # vertex a
        m = (d1 <= 0) & (d2 <= 0)
        done |= m
        # vertex b
        m = ~done & (d3 >= 0) & (d4 <= d3)
        v[m] = 1.0
        done |= m
        # edge ab
        m = ~done & (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        denom = d1 - d3
        v[m] = np.where(denom[m] > 0, d1[m] / denom[m], 0.0)
        done |= m
        # vertex c
        m = ~done & (d6 >= 0) & (d5 <= d6)
        w[m] = 1.0
        done |= m
        # edge ac
        m = ~done & (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        denom = d2 - d6
        w[m] = np.where(denom[m] > 0, d2[m] / denom[m], 0.0)
        done |= m
        # edge bc
        m = ~done & (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
        denom = (d4 - d3) + (d5 - d6)
        t = np.where(denom[m] > 0, (d4[m] - d3[m]) / denom[m], 0.0)
        v[m] = 1.0 - t
        w[m] = t
        done |= m
        # interior
        m = ~done
        denom = va[m] + vb[m] + vc[m]
        ok = denom > 0
        v[m] = np.where(ok, vb[m] / denom, 0.0)
        w[m] = np.where(ok, vc[m] / denom, 0.0)
    np.clip(v, 0.0, 1.0, out=v)
    np.clip(w, 0.0, 1.0, out=w)
    over = v + w > 1.0
    if over.any():
        s = v[over] + w[over]
        v[over] /= s
        w[over] /= s
    u = 1.0 - v - w
    q = a + ab * v[:, None] + ac * w[:, None]
    diff = p - q
    return np.stack([u, v, w], axis=1), _dot(diff, diff)


def point_tree(points: np.ndarray) -> cKDTree:
    """The k-d tree :func:`closest_points_on_mesh` searches ``points`` with (build it once for
    many calls on one mesh: the answers are the same)."""
    # large leaves: the tree serves a few thousand queries, so building it is what costs
    from scipy.spatial import cKDTree  # only where the grid cannot vouch (ties) or no kernels: not at import

    return cKDTree(np.asarray(points, np.float64), leafsize=64, balanced_tree=False, compact_nodes=False)


def mesh_tables(points: np.ndarray, triangles: np.ndarray) -> dict:
    """What :func:`closest_points_on_mesh` otherwise works out over the whole mesh on every call,
    made once (for many calls with a few queries each, on one mesh: the answers are the same):
    each point's triangles (CSR ``vertex_triangles``: ``(V+1,)`` starts, triangle ids) and the
    exact pass's reach (``big`` triangle ids, ``reach``)."""
    triangles = np.asarray(triangles, np.int64)
    flat = triangles.ravel()
    dt = np.int32 if flat.size < 2**31 else np.int64
    # starts from the counts, the lists from one stable sort (divided in place): no sorted copy
    ptr = np.concatenate([[0], np.cumsum(np.bincount(flat, minlength=points.shape[0]))]).astype(dt)
    order = np.argsort(flat, kind="stable")
    np.floor_divide(order, 3, out=order)
    tri_of = order.astype(dt)
    del order
    big_ids, reach = _reach(points, triangles)
    return {"vertex_triangles": (ptr, tri_of), "big": big_ids, "reach": reach}


def closest_points_on_mesh(points: np.ndarray, triangles: np.ndarray, queries: np.ndarray, *,
                           near_points: int = 8, chunk: int = 2048, on_surface: float = 1e-7, tree=None,
                           tables: dict | None = None):
    """Closest point on a triangle mesh for every query point.

    Three passes, each only for the queries the previous one could not vouch for:

    1. the triangles around the mesh point nearest to the query (its fan). Trusted when the
       answer is on the surface (within ``on_surface`` times the mesh size), or right above
       the inside of a fan triangle: closer than 2% of the distance to the nearest mesh point
       and than 0.1% of that triangle's longest edge (another triangle would have to pass
       through that small ball with all its corners far away; where surfaces touch or
       cross, the nearest point may belong to the other one, which the second test catches).
       Guide roots are drawn on the skin, so this settles nearly all of them;
    2. the triangles around the ``near_points`` nearest mesh points, trusted on the same
       distance test without the "inside" condition;
    3. exact: every triangle that could come closer than the best so far (long, thin triangles,
       pole fans and slivers, can hold the closest point while none of their corners is among
       the nearest points); see :func:`_exact_pass`.

    One search structure over the points is all the set-up for passes 1 and 2 (a k-d tree, or
    with the compiled kernels a uniform grid that finds the tree's nearest points: see
    :class:`_NearestPoints`); pass 3 builds its own and runs only for queries off the surface
    that the distance tests could not settle.

    Parameters
    ----------
    points : (V, 3) float
    triangles : (T, 3) int
    queries : (Q, 3) float
    tree : :func:`point_tree` of ``points``, optional (built here when not given and needed)
    tables : :func:`mesh_tables` of the mesh, optional

    Returns
    -------
    tri : (Q,) int64
    bary : (Q, 3) float64
    dist : (Q,) float64
    """
    points = np.asarray(points, np.float64)
    triangles = np.asarray(triangles, np.int64)
    queries = np.asarray(queries, np.float64)
    nq = queries.shape[0]
    out_tri = np.zeros(nq, np.int64)
    out_bary = np.zeros((nq, 3))
    out_d2 = np.full(nq, np.inf)
    if nq == 0:
        return out_tri, out_bary, np.sqrt(out_d2)
    if triangles.shape[0] == 0:
        raise ValueError("closest point on a mesh without triangles")
    # a search over all points, stray ones (in no triangle) included: finding them would cost
    # a pass over the mesh, and a query whose nearest point is stray just falls to a later pass
    # (a closer stray point only makes the distance test stricter)
    search = _NearestPoints(points, tree)
    size = float(np.linalg.norm(search.maxes - search.mins))  # the search knows the bounding box
    on_surface2 = (on_surface * size) ** 2

    nearest_dist, nearest = search.query(queries, 1)
    rows = np.arange(nq)
    vt = None if tables is None else tables["vertex_triangles"]
    _fan_pass(points, triangles, queries, rows, nearest.reshape(nq, 1), out_tri, out_bary, out_d2, chunk, vt=vt)
    inside = (out_bary > 1e-9).all(axis=1)
    corner = points[triangles[out_tri]]
    longest2 = np.max(((corner - np.roll(corner, 1, axis=1)) ** 2).sum(axis=2), axis=1)
    trusted = (out_d2 <= on_surface2) | (inside & (out_d2 <= (0.02 * nearest_dist) ** 2)
                                         & (out_d2 <= 1e-6 * longest2))
    rows = np.flatnonzero(~trusted)

    k = int(min(near_points, points.shape[0]))
    if rows.size and k > 1:
        # read as a set (the fan pass dedupes it) and its nearest distance
        near_dist, near = search.query(queries[rows], k, ordered=False)
        near = near.reshape(rows.size, k)
        _fan_pass(points, triangles, queries, rows, near, out_tri, out_bary, out_d2, chunk, vt=vt)
        d2 = out_d2[rows]
        rows = rows[(d2 > on_surface2) & (d2 > (0.02 * near_dist.reshape(rows.size, k)[:, 0]) ** 2)]
    if rows.size:
        if rows.size <= FEW_EXACT:
            _exact_pass_few(points, triangles, queries, rows, search, out_tri, out_bary, out_d2, chunk,
                            tables=tables)
        else:
            _exact_pass(points, triangles, queries, rows, out_tri, out_bary, out_d2, chunk)
    return out_tri, out_bary, np.sqrt(out_d2)


class _NearestPoints:
    """The nearest mesh points of queries, as :func:`point_tree`'s ``query`` gives them.

    With the compiled kernels, a uniform grid over the points (a counting sort: a few times
    cheaper to set up than the k-d tree, which serves only a few thousand queries here) answers
    with the tree's distances and points, bit for bit; a query whose k-th nearest point is tied,
    or nearly, with the next one (which of them the tree returns depends on its traversal), or
    whose search the grid does not bound well (far from every point, crowded cells), is asked
    of the tree, built then (``make_tree(points)``, by default :func:`point_tree`). Without the
    kernels, or given ``tree``: the tree alone. :meth:`ball` answers the tree's ball queries
    the same way.
    """

    #: the grid search leaves a query to the tree beyond this many rings of cells around it,
    #: or after meeting this many points (a bounded cost where the grid fits the points badly)
    MAX_RING = 24
    MAX_POINTS = 4096

    def __init__(self, points, tree=None, make_tree=None):
        self.points = points
        self._tree = tree
        self._make_tree = point_tree if make_tree is None else make_tree
        self._grid = None
        lib = native.library() if tree is None else None
        box = np.empty(6)
        if lib is not None and points.flags.c_contiguous and points.shape[0] > 0 \
                and lib.fu_bbox(points.shape[0], native.ptr(points, np.float64), native.ptr(box, np.float64)) == 0:
            self.mins, self.maxes = box[:3], box[3:]
            self._grid = self._build(lib, points, self.mins, self.maxes)
        else:
            t = self.tree()
            self.mins, self.maxes = t.mins, t.maxes

    @staticmethod
    def _build(lib, points, mins, maxes):
        n = points.shape[0]
        ext = maxes - mins
        floor = max(float(ext.max()) * 1e-3, 1e-300)
        # about two points a cell were the points spread through the box; on a surface, more
        # in the cells it crosses
        h = float(np.cbrt(np.prod(np.maximum(ext, floor)) / max(1, n // 2))) if ext.max() > 0 else 1.0
        dims = np.maximum(1, np.ceil(ext / h)).astype(np.int64)
        while int(np.prod(dims)) > 4 * n + 64:  # far from cubic boxes: cap the table
            h *= 1.25
            dims = np.maximum(1, np.ceil(ext / h)).astype(np.int64)
        geom = np.array([mins[0], mins[1], mins[2], h])
        cell_start = np.empty(int(np.prod(dims)) + 1, np.int64)
        order = np.empty(n, np.int64)
        cell_of = np.empty(n, np.int64)
        lib.fu_grid_build(n, native.ptr(points, np.float64), native.ptr(geom, np.float64), native.ptr(dims, np.int64),
                          native.ptr(cell_start, np.int64), native.ptr(order, np.int64), native.ptr(cell_of, np.int64))
        return lib, geom, dims, cell_start, order

    def tree(self):
        """The k-d tree (``make_tree``, by default :func:`point_tree`), built on first use."""
        if self._tree is None:
            self._tree = self._make_tree(self.points)
        return self._tree

    def query(self, queries, k: int, ordered: bool = True):
        """``tree.query(queries, k=k)``: ``(Q,)`` distances and ids for ``k == 1``, else ``(Q, k)``.

        ``ordered=False``: the same distances and the same *set* of ids in each row, not
        always in the tree's order where two of them are at one distance (fewer queries left
        to the tree, for callers that read the set and the nearest distance alone)."""
        queries = np.ascontiguousarray(queries, np.float64)
        if self._grid is None or k > 16:
            return self.tree().query(queries, k=k)
        lib, geom, dims, cell_start, order = self._grid
        nq = queries.shape[0]
        idx = np.empty((nq, k), np.int64)
        d2 = np.empty((nq, k))
        flag = np.empty(nq, np.uint8)
        lib.fu_grid_knn(0, nq, native.ptr(queries, np.float64), k, int(ordered), native.ptr(self.points, np.float64),
                        native.ptr(geom, np.float64), native.ptr(dims, np.int64), native.ptr(cell_start, np.int64),
                        native.ptr(order, np.int64), self.MAX_RING, self.MAX_POINTS, native.ptr(idx, np.int64),
                        native.ptr(d2, np.float64), native.ptr(flag, np.uint8))
        dist = np.sqrt(d2)
        ask = np.flatnonzero(flag)
        if ask.size:
            td, ti = self.tree().query(queries[ask], k=k)
            dist[ask] = np.asarray(td).reshape(ask.size, k)
            idx[ask] = np.asarray(ti).reshape(ask.size, k)
        if k == 1:
            return dist[:, 0], idx[:, 0]
        return dist, idx

    def ball(self, queries, radius):
        """``tree.query_ball_point(queries, radius)`` for a few ``(Q, 3)`` queries, as CSR:
        ``(Q + 1,)`` starts and the ids, each row's ascending (the tree sorts the lists of a
        multi-point query).

        With the grid: the same sets, the tree's test (squared distance ``<= radius**2``) on
        the same sums; a row with a point within a relative 1e-9 of its radius (where the
        tree's rounded rectangle bounds may take or leave it), or not finite, is asked of the
        tree."""
        queries = np.ascontiguousarray(queries, np.float64)
        radius = np.ascontiguousarray(np.broadcast_to(radius, queries.shape[:1]), np.float64)
        nq = queries.shape[0]
        if self._grid is None:
            return self._ball_csr(self.tree().query_ball_point(queries, radius), nq)
        lib, geom, dims, cell_start, order = self._grid
        start = np.empty(nq + 1, np.int64)
        flag = np.empty(nq, np.uint8)
        cap = 64 * nq + 64
        while True:
            idx = np.empty(cap, np.int64)
            m = lib.fu_grid_ball(nq, native.ptr(queries, np.float64), native.ptr(radius, np.float64),
                                 native.ptr(self.points, np.float64), native.ptr(geom, np.float64),
                                 native.ptr(dims, np.int64), native.ptr(cell_start, np.int64),
                                 native.ptr(order, np.int64), cap, native.ptr(start, np.int64),
                                 native.ptr(idx, np.int64), native.ptr(flag, np.uint8))
            if m >= 0:
                break
            cap = -m - 1
        idx = idx[:m]
        ask = np.flatnonzero(flag)
        if ask.size == 0:
            return start, idx
        lists = [idx[start[i]:start[i + 1]] for i in range(nq)]  # a few rows (the exact pass)
        for i, f in zip(ask, self.tree().query_ball_point(queries[ask], radius[ask])):
            lists[i] = f
        return self._ball_csr(lists, nq)

    @staticmethod
    def _ball_csr(found, nq):
        count = np.fromiter((len(f) for f in found), np.int64, nq)
        start = np.concatenate([[0], np.cumsum(count)]).astype(np.int64)
        ids = np.concatenate([np.asarray(f, np.int64) for f in found]) if nq else np.empty(0, np.int64)
        return start, ids


#: at most this many queries left for the exact pass take :func:`_exact_pass_few` (the point
#: tree already built) instead of a tree over every triangle's centroid: on a 1M-triangle skin
#: whose guides float a little above the facets, 13 such roots cost ~0.6-0.9 s the other way
FEW_EXACT = 256


def _longest_edge2(points, triangles):
    """``(T,)`` each triangle's longest squared edge: edges 01, 12, 20, each summed
    ``(x^2 + y^2) + z^2`` (a fixed order, which the compiled kernel keeps: einsum's is not
    defined), folded by ``np.maximum`` from 0."""
    n = triangles.shape[0]
    lib = native.library()
    if lib is not None and triangles.dtype == np.int64 and triangles.flags.c_contiguous \
            and points.dtype == np.float64 and points.flags.c_contiguous:
        out = np.empty(n)
        pp, tp, op = native.ptr(points, np.float64), native.ptr(triangles, np.int64), native.ptr(out, np.float64)
        run_blocks(lambda s: lib.fu_longest_edge2(s, min(s + _EDGE_BLOCK, n), pp, tp, op), range(0, n, _EDGE_BLOCK))
        return out
    cols = [points[triangles[:, k]] for k in range(3)]
    longest2 = np.zeros(n)
    for i, j in ((0, 1), (1, 2), (2, 0)):
        e = cols[i] - cols[j]
        s = e[:, 0] * e[:, 0]
        s += e[:, 1] * e[:, 1]
        s += e[:, 2] * e[:, 2]
        np.maximum(longest2, s, out=longest2)
    return longest2


def _centroid_reach(points, triangles):
    """``(T, 3)`` centroids ``((a + b) + c) / 3`` and ``(T,)`` reaches (largest centroid-to-corner
    distance) of :func:`_exact_pass`, each square summed ``(x^2 + y^2) + z^2`` (the order the
    compiled kernel keeps)."""
    n = triangles.shape[0]
    lib = native.library()
    if lib is not None and triangles.dtype == np.int64 and triangles.flags.c_contiguous \
            and points.dtype == np.float64 and points.flags.c_contiguous:
        centroid, reach = np.empty((n, 3)), np.empty(n)
        pp, tp = native.ptr(points, np.float64), native.ptr(triangles, np.int64)
        cp, rp = native.ptr(centroid, np.float64), native.ptr(reach, np.float64)
        run_blocks(lambda s: lib.fu_centroid_reach(s, min(s + _EDGE_BLOCK, n), pp, tp, cp, rp),
                   range(0, n, _EDGE_BLOCK))
        return centroid, reach
    a, b, c = points[triangles[:, 0]], points[triangles[:, 1]], points[triangles[:, 2]]
    centroid = (a + b + c) / 3.0
    reach2 = None
    for x in (a, b, c):
        e = x - centroid
        s = e[:, 0] * e[:, 0]
        s += e[:, 1] * e[:, 1]
        s += e[:, 2] * e[:, 2]
        reach2 = s if reach2 is None else np.maximum(reach2, s, out=reach2)
    return centroid, np.sqrt(reach2)


#: triangles per block of the compiled longest-edge and reach passes (two workers on a 1M-triangle skin)
_EDGE_BLOCK = 1 << 18


def _reach(points, triangles, big_factor=8.0):
    """``(big triangle ids, reach)`` of :func:`_exact_pass_few`."""
    longest2 = _longest_edge2(points, triangles)
    big = longest2 > big_factor ** 2 * np.median(longest2)
    return np.flatnonzero(big), float(np.sqrt(longest2[~big].max(initial=0.0)))


def _exact_pass_few(points, triangles, queries, rows, search, out_tri, out_bary, out_d2, chunk, big_factor=8.0,
                    tables=None):
    """Exact closest point for a few ``rows``, through the search over the mesh points
    (``search``: :class:`_NearestPoints`, whose ball query is the k-d tree's).

    A triangle with a point closer than ``d`` to the query has a corner closer than ``d`` plus
    its longest edge, so the triangles around the points within ``d + L`` (``L``: the longest
    edge of any triangle but the few far larger than the rest) hold every candidate; those
    large ones (longest edge above ``big_factor`` times the median) are tested against every
    row, as in :func:`_exact_pass`.
    """
    if tables is not None and big_factor == 8.0:
        big_ids, reach = tables["big"], tables["reach"]
    else:
        big_ids, reach = _reach(points, triangles, big_factor)
    start, found = search.ball(queries[rows], np.sqrt(out_d2[rows]) + reach * (1 + 1e-12) + 1e-300)
    count = np.diff(start)
    width = int(count.max(initial=0))
    if width == 0:
        if big_ids.size:
            _keep_closer(np.repeat(rows, big_ids.size), np.tile(big_ids, rows.size), queries, points, triangles,
                         out_tri, out_bary, out_d2)
        return
    # a (R, width) table of near points, short lists padded with their own first point (a
    # repeated point adds no candidate); the fan pass keeps the best of all (the best so far
    # is among them: its triangle has a corner within d + L)
    keep = count > 0
    col = np.arange(width)
    at = start[:-1, None] + np.where(col < count[:, None], col, 0)
    near = np.where(keep[:, None], found[np.minimum(at, max(found.size - 1, 0))], 0)
    # the fan pass replaces a row's answer by the best of its candidates, which hold the best
    # so far unless that was a large triangle: those are tested after it, keeping the closer
    _fan_pass(points, triangles, queries, rows[keep], near[keep], out_tri, out_bary, out_d2, chunk,
              dedupe=True, vt=None if tables is None else tables["vertex_triangles"])
    if big_ids.size:
        _keep_closer(np.repeat(rows, big_ids.size), np.tile(big_ids, rows.size), queries, points, triangles,
                     out_tri, out_bary, out_d2)


def _fan_pass(points, triangles, queries, rows, near, out_tri, out_bary, out_d2, chunk, dedupe=False, vt=None):
    """Closest point of ``queries[rows]`` among the triangles touching their ``near (R, k)`` points.

    Overwrites the outputs of ``rows`` (each query's candidates include whatever an earlier,
    narrower pass looked at). No point -> triangle table for the whole mesh: mark the near
    points, keep the triangles with a marked corner, then pair each with the queries whose near
    points it touches.
    """
    k = near.shape[1]
    if vt is not None:
        # the same triangles (those with a near corner), from each point's list: no pass over the mesh
        ptr, vtri = vt
        pts_ = sorted_unique(near.ravel().astype(np.int64))
        start, cnt = ptr[pts_], ptr[pts_ + 1] - ptr[pts_]
        cand_tri = sorted_unique(vtri[np.repeat(start - np.cumsum(cnt) + cnt, cnt) + np.arange(int(cnt.sum()))]
                                 .astype(np.int64))
    else:
        mark = np.zeros(points.shape[0], bool)
        mark[near.ravel()] = True
        lib = native.library()
        if lib is not None and triangles.dtype == np.int64 and triangles.flags.c_contiguous:
            cand_tri = np.empty(triangles.shape[0], np.int64)  # one pass, no (T,) temporaries
            m = lib.fu_marked_triangles(triangles.shape[0], native.ptr(triangles, np.int64),
                                        native.ptr(mark.view(np.uint8), np.uint8), native.ptr(cand_tri, np.int64))
            cand_tri = cand_tri[:m]
        else:
            hit = mark[triangles[:, 0]]
            hit |= mark[triangles[:, 1]]
            hit |= mark[triangles[:, 2]]
            cand_tri = np.flatnonzero(hit)
    lib = native.library()
    if lib is not None and not (triangles.dtype == np.int64 and triangles.flags.c_contiguous):
        lib = None
    if lib is not None:
        owner_all, tri_all = _fan_pairs_native(lib, near, points.shape[0], cand_tri, triangles)
    else:
        by_point = np.argsort(near.ravel(), kind="stable")
        near_sorted = near.ravel()[by_point]
        query_of = by_point // k
        corner_pts = triangles[cand_tri].ravel()
        lo = np.searchsorted(near_sorted, corner_pts, side="left")
        hi = np.searchsorted(near_sorted, corner_pts, side="right")
        count = hi - lo
        total = int(count.sum())
        owner_all = query_of[np.repeat(lo - np.cumsum(count) + count, count) + np.arange(total)]
        tri_all = np.repeat(np.repeat(cand_tri, 3), count)
        n_tri = triangles.shape[0]
        pair = owner_all * n_tri + tri_all
        if k > 1 or dedupe:  # a triangle touching two near points of one query is tested once
            pair = sorted_unique(pair)
        else:
            pair.sort()
        owner_all, tri_all = pair // n_tri, pair % n_tri
    bounds = np.searchsorted(owner_all, np.arange(0, rows.size + chunk, chunk))
    for ci in range(bounds.size - 1):
        sl = slice(bounds[ci], bounds[ci + 1])
        owner, cand = owner_all[sl], tri_all[sl]
        if owner.size == 0:
            continue
        a, b, c = points[triangles[cand, 0]], points[triangles[cand, 1]], points[triangles[cand, 2]]
        bary, d2 = closest_on_triangles(queries[rows[owner]], a, b, c)
        if lib is not None:  # the least d2 of each owner, ties: the first (least triangle)
            first = np.empty(owner.size, np.int64)
            first = first[:lib.fu_fan_best(owner.size, native.ptr(owner, np.int64),
                                           native.ptr(np.ascontiguousarray(d2), np.float64),
                                           native.ptr(first, np.int64))]
        else:
            best = np.lexsort((cand, d2, owner))
            first = best[np.concatenate(([True], owner[best][1:] != owner[best][:-1]))]
        r = rows[owner[first]]
        out_tri[r] = cand[first]
        out_bary[r] = bary[first]
        out_d2[r] = d2[first]


def _fan_pairs_native(lib, near, n_points, cand_tri, triangles):
    """``(owner (P,), tri (P,))``: the fan pass's (row, triangle) pairs, sorted, each once (a
    repeat, from a triangle touching two near points of one row, gives the same answer twice
    in the numpy pass, so dropping it everywhere changes nothing)."""
    near = np.ascontiguousarray(near, np.int64)
    cand_tri = np.ascontiguousarray(cand_tri, np.int64)
    n_rows, k = near.shape
    start = np.empty(n_points + 1, np.int64)
    scratch = np.empty(3 * cand_tri.size, np.int64)
    cap = 8 * n_rows * k
    while True:
        owner = np.empty(cap, np.int64)
        tri = np.empty(cap, np.int64)
        m = lib.fu_fan_pairs(n_rows, k, native.ptr(near, np.int64), n_points, cand_tri.size,
                             native.ptr(cand_tri, np.int64), native.ptr(triangles, np.int64),
                             native.ptr(start, np.int64), native.ptr(scratch, np.int64), cap,
                             native.ptr(owner, np.int64), native.ptr(tri, np.int64))
        if m >= 0:
            return owner[:m], tri[:m]
        cap = -m - 1


def _keep_closer(rows, cand, queries, points, triangles, out_tri, out_bary, out_d2):
    """Test pairs ``(queries[rows[i]], triangles[cand[i]])``; keep per row what beats its best so far."""
    if rows.size == 0:
        return
    bary, d2 = closest_on_triangles(queries[rows], points[triangles[cand, 0]], points[triangles[cand, 1]],
                                    points[triangles[cand, 2]])
    order = np.lexsort((cand, d2, rows))
    first = order[np.concatenate(([True], rows[order][1:] != rows[order][:-1]))]
    better = first[d2[first] < out_d2[rows[first]]]
    r = rows[better]
    out_tri[r] = cand[better]
    out_bary[r] = bary[better]
    out_d2[r] = d2[better]


def _exact_pass(points, triangles, queries, rows, out_tri, out_bary, out_d2, chunk, big_factor=8.0):
    """Exact closest point for ``rows``: every triangle that could beat the best found so far.

    Each point of a triangle lies within its *reach* (largest centroid-to-corner distance) of
    its centroid, so a triangle closer than ``d`` has its centroid within ``d + reach``: a ball
    query over the centroids with the largest reach finds them all. Triangles far larger than
    the rest (reach above ``big_factor`` times the median) would blow that radius up for every
    query, so they are left out of the tree and tested against every row instead.
    """
    centroid, reach = _centroid_reach(points, triangles)
    big = reach > big_factor * np.median(reach)
    big_ids = np.flatnonzero(big)
    small_ids = np.flatnonzero(~big)
    for s in range(0, rows.size, chunk):
        r = rows[s:s + chunk]
        if big_ids.size:
            _keep_closer(np.repeat(r, big_ids.size), np.tile(big_ids, r.size), queries, points, triangles,
                         out_tri, out_bary, out_d2)
    if small_ids.size == 0:
        return
    # the centroids' search: with the kernels a grid, which answers as a k-d tree over them would
    # (see _NearestPoints), without one's set-up
    search = _NearestPoints(np.ascontiguousarray(centroid[small_ids]), make_tree=_centroid_tree)
    unbounded = rows[~np.isfinite(out_d2[rows])]
    if unbounded.size:  # a first bound: the triangle with the nearest centroid
        _, near = search.query(queries[unbounded], 1)
        _keep_closer(unbounded, small_ids[np.asarray(near).reshape(-1)], queries, points, triangles,
                     out_tri, out_bary, out_d2)
    radius = np.sqrt(out_d2[rows]) + reach[small_ids].max() * (1 + 1e-12)
    for s in range(0, rows.size, chunk):
        r = rows[s:s + chunk]
        start, found = search.ball(queries[r], radius[s:s + chunk])
        if found.size == 0:
            continue
        _keep_closer(np.repeat(r, np.diff(start)), small_ids[found], queries, points, triangles, out_tri, out_bary,
                     out_d2)


def _centroid_tree(centroids):
    """The k-d tree of :func:`_exact_pass` (where the grid leaves a query to a tree, or no kernels)."""
    from scipy.spatial import cKDTree  # the exact pass, for the roots the fans cannot vouch for

    return cKDTree(centroids, balanced_tree=False, compact_nodes=False)


def _unit_clip(x):
    """Clamp to [0, 1] in place, NaN (from a zero-length edge) to 0."""
    np.maximum(x, 0.0, out=x)  # NaN propagates here...
    np.minimum(x, 1.0, out=x)
    np.copyto(x, 0.0, where=np.isnan(x))  # ...and is cleared here
    return x


# closest point on prims for (n, k) candidate blocks: TrianglePrims.closest, pair by pair
native.declare("fu_prims_closest", None, native.c_void_p, native.c_int64, native.c_void_p, native.c_void_p,
               native.c_int64, native.c_int64, native.c_void_p, native.c_void_p)


class TrianglePrims:
    """Per-triangle constants for many point queries against one fixed set of triangles.

    Closest point on a triangle needs only three dot products per (point, triangle) pair
    (``r.e1``, ``r.e2``, ``r.r`` with ``r = p - a``) once the triangle's edge products and Gram
    inverse are stored; everything else is scalar arithmetic on one gathered row per pair. Call
    :meth:`closest` on blocks of ~100k pairs: larger temporaries page-fault and run ~5x slower.
    Degenerate triangles (segments ``(a, b, b)``, points ``(a, a, a)``) skip the interior case.
    """

    # columns of the packed per-triangle table
    _A, _E1, _E2 = slice(0, 3), slice(3, 6), slice(6, 9)
    _E11, _E12, _E22, _E33, _I11, _I12, _I22, _FLAT = range(9, 17)

    def __init__(self, a: np.ndarray, b: np.ndarray, c: np.ndarray):
        a = np.asarray(a, np.float64)
        e1 = np.asarray(b, np.float64) - a
        e2 = np.asarray(c, np.float64) - a
        e11, e12, e22 = _dot(e1, e1), _dot(e1, e2), _dot(e2, e2)
        det = e11 * e22 - e12 ** 2
        flat = det > 1e-12 * np.maximum(e11 * e22, 1e-300)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.where(flat, 1.0 / det, 0.0)
        table = np.empty((a.shape[0], 17))
        table[:, self._A], table[:, self._E1], table[:, self._E2] = a, e1, e2
        table[:, self._E11], table[:, self._E12], table[:, self._E22] = e11, e12, e22
        table[:, self._E33] = e11 + e22 - 2.0 * e12
        table[:, self._I11], table[:, self._I12], table[:, self._I22] = e22 * inv, -e12 * inv, e11 * inv
        table[:, self._FLAT] = flat
        self.columns = np.ascontiguousarray(table.T)
        #: the same table row by row, for the compiled kernels (one prim's constants together)
        self.rows = table

    def closest(self, p: np.ndarray, prim: np.ndarray):
        """Barycentrics ``(N, 3)`` and squared distances ``(N,)`` for pairs ``(p[i], prim[i])``.

        ``prim`` may also be ``(N, K)``: K candidates per point, giving ``(N, K, 3)`` and ``(N, K)``.

        Works on columns (structure of arrays): row-wise dot products over ``(N, 3)`` blocks
        cost ~10x more per element in numpy than three multiply-adds over contiguous columns.
        The compiled kernel (when built) computes the same bits pair by pair.
        """
        lib = native.library()
        if lib is not None:
            return self._closest_native(lib, p, prim)
        t = np.take(self.columns, prim, axis=1)
        ax, ay, az, e1x, e1y, e1z, e2x, e2y, e2z, e11, e12, e22, e33, i11, i12, i22, flat = t
        if prim.ndim == 2:  # (N, K) candidates per point: broadcast the point, no copies
            p = p[:, None, :]
        rx = p[..., 0] - ax
        ry = p[..., 1] - ay
        rz = p[..., 2] - az
        d1 = rx * e1x + ry * e1y + rz * e1z
        d2 = rx * e2x + ry * e2y + rz * e2z
        rr = rx * rx + ry * ry + rz * rz
        with np.errstate(divide="ignore", invalid="ignore"):
            # interior: solve the 2x2 normal equations
            v = i11 * d1 + i12 * d2
            w = i12 * d1 + i22 * d2
            inside = (flat > 0) & (v >= 0) & (w >= 0) & (v + w <= 1)
            best = np.where(inside, rr - v * d1 - w * d2, np.inf)
            # edge a->b (parameter along e1)
            s = _unit_clip(d1 / e11)
            dist = rr - 2.0 * s * d1 + s * s * e11
            m = dist < best
            np.copyto(best, dist, where=m)
            np.copyto(v, s, where=m)
            np.copyto(w, 0.0, where=m)
            # edge a->c (parameter along e2)
            s = _unit_clip(d2 / e22)
            dist = rr - 2.0 * s * d2 + s * s * e22
            m = dist < best
            np.copyto(best, dist, where=m)
            np.copyto(v, 0.0, where=m)
            np.copyto(w, s, where=m)
            # edge b->c, from b = a + e1 along e3 = e2 - e1
            d3 = (d2 - d1) - (e12 - e11)
            s = _unit_clip(d3 / e33)
            dist = (rr - 2.0 * d1 + e11) - 2.0 * s * d3 + s * s * e33
            m = dist < best
            np.copyto(best, dist, where=m)
            np.copyto(v, 1.0 - s, where=m)
            np.copyto(w, s, where=m)
        bary = np.empty(v.shape + (3,))
        bary[..., 1] = v
        bary[..., 2] = w
        bary[..., 0] = 1.0 - v - w
        # np.clip's rule, NaN kept, as numpy 1.x gives it (numpy 2's clip keeps a -0.0 that
        # max-then-min turns into +0.0; the kernel follows this one)
        np.maximum(bary, 0.0, out=bary)
        np.minimum(bary, 1.0, out=bary)
        return bary, np.maximum(best, 0.0)

    def _closest_native(self, lib, p, prim):
        """:meth:`closest` by the kernel ``fu_prims_closest`` (same shapes, same bits)."""
        prim = np.ascontiguousarray(prim, np.int64)
        count = self.columns.shape[1]
        # np.take's rule: negative indices from the end, beyond the table an error (the kernel
        # would read past it)
        if prim.size and (int(prim.min()) < -count or int(prim.max()) >= count):
            raise IndexError(f"prim index out of range for {count} prims")
        p = np.ascontiguousarray(p, np.float64)
        n = prim.shape[0]
        k = prim.shape[1] if prim.ndim == 2 else 1
        if p.shape != (n, 3):
            raise ValueError(f"points must be ({n}, 3), found {p.shape}")
        bary = np.empty(prim.shape + (3,))
        d2 = np.empty(prim.shape)
        lib.fu_prims_closest(native.ptr(self.rows, np.float64), count, native.ptr(p, np.float64),
                             native.ptr(prim, np.int64), n, k, native.ptr(bary, np.float64),
                             native.ptr(d2, np.float64))
        return bary, d2
