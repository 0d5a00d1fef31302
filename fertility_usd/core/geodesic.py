"""Colour every skin vertex with its nearest seed over the surface (the cells of the style mesh).

One multi-source Dijkstra (``scipy.sparse.csgraph.dijkstra(min_only=True)``, or its C twin
with the same bits, :func:`shortest_forest`) gives, for every vertex, the seed that reaches it
first: the talk's flood fill that stops at vertices already claimed by a closer guide, in one
call.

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

from fertility_usd.core import native
from fertility_usd.core.arrays import sorted_unique

native.declare("fu_dijkstra", native.c_int64, native.c_int64, native.c_void_p, native.c_void_p, native.c_int64,
               native.c_void_p, native.c_int64, native.c_void_p, native.c_void_p, native.c_void_p, native.c_void_p,
               native.c_int64, native.c_int64)
native.declare("fu_crossing_rows", native.c_int64, native.c_void_p, native.c_int64, native.c_int64, native.c_void_p,
               native.c_void_p)
native.declare("fu_straighten_offers", None, native.c_void_p, native.c_void_p, native.c_void_p, native.c_void_p,
               native.c_void_p, native.c_int64, native.c_int64, native.c_int64, native.c_double, native.c_double,
               native.c_void_p, native.c_void_p, native.c_void_p, native.c_void_p, native.c_void_p)
native.declare("fu_straighten_rounds", native.c_int64, native.c_int64, native.c_void_p, native.c_void_p,
               native.c_int64, native.c_void_p, native.c_void_p, native.c_void_p, native.c_void_p, native.c_void_p,
               native.c_void_p, native.c_void_p, native.c_void_p, native.c_void_p, native.c_int64, native.c_double,
               native.c_int64, native.c_double, native.c_void_p)

#: what scipy's csgraph writes for "no vertex" in predecessors and sources
_SCIPY_NONE = -9999


def shortest_forest(graph, seeds: np.ndarray):
    """``scipy.sparse.csgraph.dijkstra(graph, directed=True, indices=seeds, min_only=True,
    return_predecessors=True)``, in C where the kernels are built (the same bits, ties included:
    see ``native/dijkstra.c``; and without holding the GIL, so other threads run meanwhile).

    Parameters
    ----------
    graph : (V, V) sparse matrix of edge weights (CSR read as stored)
    seeds : (S,) int64 vertex ids

    Returns
    -------
    dist : (V,) float64
    pred : (V,) int64, -9999 at seeds and unreached vertices (scipy's marker)
    source : (V,) int64, -9999 where unreached
    """
    seeds = np.asarray(seeds, np.int64).reshape(-1)
    lib = native.library()
    n = graph.shape[0]
    csr = graph if (lib is not None and getattr(graph, "format", None) == "csr"
                    and graph.shape[0] == graph.shape[1]) else None
    if csr is not None:
        indptr, indices = csr.indptr, csr.indices
        if indptr.dtype == indices.dtype and indptr.dtype in (np.int32, np.int64):
            indptr = np.ascontiguousarray(indptr)
            indices = np.ascontiguousarray(indices)
            data = np.ascontiguousarray(csr.data, np.float64)
            seeds = np.ascontiguousarray(seeds)
            dist = np.empty(n)
            pred = np.empty(n, np.int64)
            source = np.empty(n, np.int64)
            rc = lib.fu_dijkstra(n, native.ptr(indptr, indptr.dtype), native.ptr(indices, indices.dtype),
                                 indptr.dtype.itemsize, native.ptr(data, np.float64), seeds.size,
                                 native.ptr(seeds, np.int64), native.ptr(dist, np.float64),
                                 native.ptr(pred, np.int64), native.ptr(source, np.int64),
                                 _SCIPY_NONE, _SCIPY_NONE)
            if rc == 0:
                return dist, pred, source
            # otherwise (a negative weight, a seed out of range, no memory): scipy's answer,
            # warning or error
    from scipy.sparse.csgraph import dijkstra  # the kernels' stand-in: not imported for a groom with them

    from fertility_usd.core.graph import as_scipy

    dist, pred, source = dijkstra(as_scipy(graph), directed=True, indices=seeds, min_only=True,
                                  return_predecessors=True)
    return dist, pred.astype(np.int64, copy=False), source.astype(np.int64, copy=False)


def colour_vertices(graph, seed_vertices: np.ndarray):
    """Nearest seed over the graph for every vertex.

    Parameters
    ----------
    graph : (V, V) ``core.graph.EdgeGraph`` (or a scipy CSR matrix) of edge lengths, symmetric
        (both directions stored, as :func:`core.graph.edge_graph` builds it)
    seed_vertices : (S,) int, distinct vertex ids

    Returns
    -------
    label : (V,) int64, index into ``seed_vertices`` of the nearest seed; -1 where unreachable
    dist : (V,) float64, graph distance to that seed (inf where unreachable)
    """
    seeds = np.asarray(seed_vertices, np.int64)
    source, dist, _ = colour_tree(graph, seeds)
    return labels_of(source, seeds, graph.shape[0]), dist


def labels_of(source: np.ndarray, seed_vertices: np.ndarray, n: int) -> np.ndarray:
    """``(V,)`` index into ``seed_vertices`` of each vertex's ``source`` vertex (-1: none)."""
    seeds = np.asarray(seed_vertices, np.int64)
    if seeds.size == 0:
        return np.full(n, -1, np.int64)
    lookup = np.full(n, -1, np.int64)
    lookup[seeds] = np.arange(seeds.size)
    return np.where(source >= 0, lookup[np.maximum(source, 0)], -1)


def colour_tree(graph, seed_vertices: np.ndarray):
    """The multi-source shortest-path forest: what :func:`recolour_local` starts from.

    Returns
    -------
    source : (V,) int64, the seed *vertex* nearest each vertex (-1: unreachable)
    dist : (V,) float64
    pred : (V,) int64, the previous vertex on a shortest path (-1 at seeds and unreachable ones)
    """
    seeds = np.asarray(seed_vertices, np.int64)
    n = graph.shape[0]
    if seeds.size == 0:
        return np.full(n, -1, np.int64), np.full(n, np.inf), np.full(n, -1, np.int64)
    # directed=True on a graph that stores both directions: the same paths, and scipy skips
    # scanning the transpose it would otherwise build for an undirected search (~30% faster)
    dist, pred, sources = shortest_forest(graph, seeds)
    return sources, dist, np.where(pred >= 0, pred, -1)


def has_exact_ties(graph, source: np.ndarray, dist: np.ndarray, chunk: int = 1 << 18) -> bool:
    """Does some vertex have two shortest-path neighbours at the same distance leading to
    different seeds? There a whole colouring takes whichever scipy visits first, and that order
    depends on everything else in the graph: a local recolouring can only match a whole one
    on a colouring without such ties (one pass over the edges; check once, then every local
    recolouring keeps the property where it recolours, :func:`recolour_local`)."""
    n = graph.shape[0]
    for a in range(0, n, chunk):
        b = min(n, a + chunk)
        rows = np.arange(a, b)
        u, v, w = _rows_edges(graph, rows)
        on_path = (dist[v] + w == dist[u]) & np.isfinite(dist[u]) & (dist[u] > 0) & (u != v)
        u, v = u[on_path], v[on_path]
        if u.size == 0:
            continue
        first_d = np.full(b - a, np.inf)
        np.minimum.at(first_d, u - a, dist[v])
        met_first = dist[v] == first_d[u - a]
        if np.any(source[v[met_first]] != source[u[met_first]]):
            return True
    return False


def carry_forest(vmap: np.ndarray, n_new: int, source, dist, pred, *, prefix: int = 0):
    """A colouring forest moved into another numbering of (mostly) the same graph's vertices.

    ``vmap (V_old,)``: each old vertex's new id, -1 for a vertex that is gone. Returns
    ``(source, dist, pred, lost)`` over ``n_new`` vertices (new ones: -1, inf, -1) and ``lost``,
    the new ids of vertices whose seed or path predecessor is gone: pass them to
    :func:`recolour_local` as dirty, with the vertices whose edges changed. ``prefix``: the
    first vertices keep their ids (``vmap[:prefix] == arange(prefix)``, a refined skin's
    original points): the same result, in fewer passes.
    """
    vmap = np.asarray(vmap, np.int64)
    k = int(prefix)
    if k and vmap[0] == 0 and vmap[k - 1] == k - 1:
        # the first k vertices keep their ids (a refined skin's original points): gathers
        # through the map instead of scatters, one pass each
        vm = np.append(vmap, -1)                        # index -1 (none) -> -1
        s_new = np.empty(n_new, np.int64)
        p_new = np.empty(n_new, np.int64)
        d_new = np.full(n_new, np.inf)
        s_new[:k] = vm[np.maximum(source[:k], -1)]     # scipy marks the unreached -9999
        p_new[:k] = vm[np.maximum(pred[:k], -1)]
        d_new[:k] = dist[:k]
        s_new[k:] = -1
        p_new[k:] = -1
        lost = np.flatnonzero(((s_new[:k] < 0) & (source[:k] >= 0)) | ((p_new[:k] < 0) & (pred[:k] >= 0)))
        alive = k + np.flatnonzero(vmap[k:] >= 0)
        nv = vmap[alive]
        src, pr = source[alive], pred[alive]
        s_new[nv] = vm[np.maximum(src, -1)]
        d_new[nv] = dist[alive]
        p_new[nv] = vm[np.maximum(pr, -1)]
        lost2 = nv[((src >= 0) & (s_new[nv] < 0)) | ((pr >= 0) & (p_new[nv] < 0))]
        return s_new, d_new, p_new, np.concatenate([lost, lost2])
    s_new = np.full(n_new, -1, np.int64)
    d_new = np.full(n_new, np.inf)
    p_new = np.full(n_new, -1, np.int64)
    alive = np.flatnonzero(vmap >= 0)
    nv = vmap[alive]
    src = source[alive]
    s_new[nv] = np.where(src >= 0, vmap[np.maximum(src, 0)], -1)
    d_new[nv] = dist[alive]
    pr = pred[alive]
    p_new[nv] = np.where(pr >= 0, vmap[np.maximum(pr, 0)], -1)
    lost = nv[((src >= 0) & (s_new[nv] < 0)) | ((pr >= 0) & (p_new[nv] < 0))]
    return s_new, d_new, p_new, lost


def _rows_edges(graph, rows: np.ndarray):
    """``(u, v, w)``: every stored edge leaving the vertices ``rows``."""
    indptr = graph.indptr
    start = indptr[rows].astype(np.int64)
    count = indptr[rows + 1].astype(np.int64) - start
    e = np.repeat(start - np.cumsum(count) + count, count) + np.arange(int(count.sum()))
    return np.repeat(rows, count), graph.indices[e].astype(np.int64), graph.data[e]


def recolour_local(graph, seed_vertices: np.ndarray, source: np.ndarray, dist: np.ndarray,
                   pred: np.ndarray, dirty=(), *, max_share: float = 0.25, overwrite: bool = False,
                   report: dict | None = None):
    """:func:`colour_tree` of ``graph`` and ``seed_vertices`` again, computed only where an edit
    can reach, from the forest of an earlier colouring; None where that is not exact.

    The earlier forest (``source``, ``dist``, ``pred``, in this graph's vertex numbering) may
    belong to other seeds (some removed, some added) and to a graph that differed at the
    ``dirty`` vertices (edges added, removed or changed at them; vertices new to the graph, with
    ``source`` -1, ``dist`` inf). Every cell that lost its seed or holds a dirty vertex is
    coloured again: a Dijkstra (scipy's) over that region and its neighbours, started from one
    extra vertex joined to every vertex whose old path still stands at its old distance (so the
    sums are the same floating-point sums the whole run makes) and to the new seeds at 0. The
    region grows while some vertex beside it would get a shorter path through it.

    Exactness: distances are the same bits as a whole run (a vertex's distance is the least of
    ``dist(u) + w(u, v)`` over its neighbours, whichever order they are met in). A vertex's seed
    is the whole run's too unless two of its shortest-path neighbours at the same distance lead
    to different seeds (an exact tie, which scipy breaks by visiting order): where a tie touches
    the recoloured region, or the region passes ``max_share`` of the vertices, the answer is
    None and the caller colours the whole graph. Outside the region nothing changes, so the
    answer is the whole run's when the earlier colouring had no tie anywhere
    (:func:`has_exact_ties`; then neither has this one). ``tests/test_geodesic_local.py``
    checks it against whole runs.

    ``overwrite``: write the answer into ``source``, ``dist``, ``pred`` (the caller's own
    arrays, e.g. :func:`carry_forest`'s) instead of copies; ``report``: a dict that receives
    ``region`` (the vertices coloured again, sorted) and ``before`` (their ``source``, ``dist``,
    ``pred`` as given). Work and memory are those of the region (and of the inputs' few passes).

    Returns
    -------
    (source, dist, pred) as :func:`colour_tree` gives them (``pred`` names *a* shortest-path
    neighbour: not always the one scipy would pick, the seeds and distances are the same), and
    the number of vertices recoloured; or None.
    """
    n = graph.shape[0]
    seeds = np.asarray(seed_vertices, np.int64)
    source = np.asarray(source, np.int64)
    dist = np.asarray(dist, np.float64)
    pred = np.asarray(pred, np.int64)
    dirty = np.asarray(dirty, np.int64).reshape(-1)
    is_seed = np.zeros(n, bool)
    is_seed[seeds] = True
    zero = np.flatnonzero(dist == 0)
    was = zero[(source[zero] == zero) & (pred[zero] < 0)]           # the earlier seeds
    was_seed = np.zeros(n, bool)
    was_seed[was] = True
    removed = was[~is_seed[was]]
    added = seeds[~was_seed[seeds]]
    # cells to colour again: those of removed seeds and of dirty vertices (a superset of the
    # shortest-path subtrees an edit can invalidate)
    bad_source = np.zeros(n + 1, bool)                               # index -1: none
    bad_source[removed] = True
    sd = source[dirty]
    bad_source[sd[sd >= 0]] = True
    stale_v = np.flatnonzero(bad_source[np.maximum(source, -1)])
    core = np.unique(np.concatenate([stale_v, dirty, added]))
    limit = max_share * n

    def position(sorted_ids, x):
        """Index of each ``x`` in ``sorted_ids``, -1 where absent."""
        if sorted_ids.size == 0:
            return np.full(x.shape, -1, np.int64)
        pos = np.minimum(np.searchsorted(sorted_ids, x), sorted_ids.size - 1)
        return np.where(sorted_ids[pos] == x, pos, -1)

    stale_core = core   # the vertices whose old distance does not stand
    while True:
        if core.size > limit:
            return None
        u, v, _ = _rows_edges(graph, core)
        region = np.unique(np.concatenate([core, v]))
        if region.size > limit:
            return None
        m = region.size
        ru, rv, rw = _rows_edges(graph, region)
        lv = position(region, rv)
        inside = lv >= 0
        lu = np.repeat(np.arange(m), (graph.indptr[region + 1] - graph.indptr[region]).astype(np.int64))
        # the region's graph plus vertex m, joined to every vertex of known distance (and to
        # the new seeds at 0): fl(0 + d) == d, so every sum below is the whole run's sum
        stale_here = position(stale_core, region) >= 0
        start_d = np.where(is_seed[region], 0.0, np.where(stale_here, np.inf, dist[region]))
        joined = np.flatnonzero(np.isfinite(start_d))
        rows = np.concatenate([lu[inside], np.full(joined.size, m, np.int64)])
        cols = np.concatenate([lv[inside], joined])
        vals = np.concatenate([rw[inside], start_d[joined]])
        from scipy.sparse import csr_matrix  # a session's local recolouring: not imported for a groom

        sub = csr_matrix((vals, (rows, cols)), shape=(m + 1, m + 1))
        # one source: min_only's search is the same search
        d_sub, p_sub, _ = shortest_forest(sub, np.array([m]))
        d_new = d_sub[:m]
        # does a vertex beside the region get a shorter path through it? then it joins the core
        out_u, out_v, out_w = lu[~inside], rv[~inside], rw[~inside]
        through = d_new[out_u] + out_w
        shorter = through < dist[out_v]
        if shorter.any():
            core = np.union1d(core, out_v[shorter])
            continue
        break
    # seeds along the new paths: follow each vertex's predecessor to where it joined vertex m
    p = p_sub[:m].astype(np.int64)
    top = np.arange(m)
    hop = np.where((p >= 0) & (p < m), p, top)
    for _ in range(64):
        nxt = hop[hop]
        if np.array_equal(nxt, hop):
            break
        hop = nxt
    else:
        return None
    r = region[hop]
    new_source = np.where(np.isfinite(d_new), np.where(is_seed[r], r, source[r]), -1)
    joined_here = (p < 0) | (p >= m)
    new_pred = np.where(joined_here, np.where(is_seed[region], -1, pred[region]), region[np.clip(p, 0, m - 1)])
    new_pred[~np.isfinite(d_new)] = -1
    before = (source[region], dist[region], pred[region])   # copies (fancy indexing)
    if report is not None:
        report["region"] = region
        report["before"] = before
    if overwrite:
        out_source, out_dist, out_pred = source, dist, pred
    else:
        out_source, out_dist, out_pred = source.copy(), dist.copy(), pred.copy()
    out_source[region] = new_source
    out_dist[region] = d_new
    out_pred[region] = new_pred
    # whose seed a vertex takes in a whole run: that of its shortest-path neighbour met first,
    # the one of least distance (scipy replaces a tentative distance only by a smaller one);
    # two such neighbours at the very same distance with different seeds: visiting order decides
    check = np.union1d(region, out_v)
    cu, cv, cw = _rows_edges(graph, check)
    on_path = (out_dist[cv] + cw == out_dist[cu]) & ~is_seed[cu] & np.isfinite(out_dist[cu]) & (cu != cv)
    cu, cv = cu[on_path], cv[on_path]
    ci = np.searchsorted(check, cu)
    first_d = np.full(check.size, np.inf)
    np.minimum.at(first_d, ci, out_dist[cv])
    met_first = out_dist[cv] == first_d[ci]
    if np.any(out_source[cv[met_first]] != out_source[cu[met_first]]):
        if overwrite:  # the caller's arrays hold the answer: put theirs back
            out_source[region], out_dist[region], out_pred[region] = before
        return None
    return out_source, out_dist, out_pred, int(m)


def crossing_edges(edges: np.ndarray, label: np.ndarray) -> np.ndarray:
    """``(K,)`` ids of the ``(E, 2)`` edges whose two ends have different labels (cell borders)."""
    return np.flatnonzero(label[edges[:, 0]] != label[edges[:, 1]])


def crossing_rows(edges: np.ndarray, label: np.ndarray) -> np.ndarray:
    """``edges[crossing_edges(edges, label)]``: the ``(K, 2)`` crossing edges themselves, of the
    edges' dtype (one compiled pass where the kernels are built)."""
    lib = native.library()
    if (lib is not None and edges.ndim == 2 and edges.shape[1] == 2 and edges.dtype in (np.int32, np.int64)
            and label.dtype == np.int64 and edges.flags.c_contiguous and label.flags.c_contiguous):
        from fertility_usd.core.threads import run_blocks

        m = edges.shape[0]
        out = np.empty(edges.shape, edges.dtype)   # each block writes from its own first row on
        step = max(1, -(-m // 2)) if m >= 1 << 18 else max(m, 1)
        found = {}
        isz = edges.dtype.itemsize

        def work(e0):
            found[e0] = lib.fu_crossing_rows(edges.ctypes.data + e0 * 2 * isz, isz, min(m, e0 + step) - e0,
                                             native.ptr(label, np.int64), out.ctypes.data + e0 * 2 * isz)

        run_blocks(work, range(0, m, step))
        return np.concatenate([out[e0:e0 + found[e0]] for e0 in sorted(found)] or [out[:0]])
    return edges[crossing_edges(edges, label)]


def _straighten_compiled(lib, graph, points, seed_points, label, dist, border, max_stretch, max_rounds, keep_margin):
    """:func:`straighten_borders` in one compiled call (the same labels and moved vertices, bit
    for bit: see ``native/rest.c``), or None where the inputs do not fit the kernel."""
    indptr, indices = graph.indptr, graph.indices
    if (label.dtype != np.int64 or indptr.dtype != indices.dtype or indptr.dtype not in (np.int32, np.int64)
            or getattr(graph, "format", None) != "csr"):
        return None
    n = label.shape[0]
    indptr = np.ascontiguousarray(indptr)
    indices = np.ascontiguousarray(indices)
    data = np.ascontiguousarray(graph.data, np.float64)
    pts = np.ascontiguousarray(points, np.float64)
    seeds = np.ascontiguousarray(seed_points, np.float64)
    border = np.ascontiguousarray(border, np.int64).reshape(-1, 2)
    # the caller's own copies (straighten_borders made them): the kernel updates them in place
    label = np.ascontiguousarray(label)
    dist = np.ascontiguousarray(dist, np.float64)
    from fertility_usd.core.threads import run_blocks

    # round 1's offers in blocks of the border on the worker threads, then numpy's order: every
    # b-side offer (edge order), then every a-side one
    k = border.shape[0]
    ov, oc = np.empty(2 * k, np.int64), np.empty(2 * k, np.int64)
    op, oe = np.empty(2 * k), np.empty(2 * k)
    step = max(1, -(-k // 2)) if k >= 1 << 16 else max(k, 1)
    counts = np.zeros((max(1, -(-k // step)), 2), np.int64)
    ptrs = [native.ptr(x, x.dtype) for x in (ov, oc, op, oe)]

    def work(e0):
        lib.fu_straighten_offers(native.ptr(pts, np.float64), native.ptr(seeds, np.float64), native.ptr(label, np.int64),
                                 native.ptr(dist, np.float64), native.ptr(border, np.int64), k, e0, min(k, e0 + step),
                                 float(max_stretch), float(keep_margin), *ptrs, counts[e0 // step:].ctypes.data)

    run_blocks(work, range(0, k, step))
    keep = [np.arange(e0, e0 + counts[i, 0]) for i, e0 in enumerate(range(0, k, step))]
    keep += [k + np.arange(e0, e0 + counts[i, 1]) for i, e0 in enumerate(range(0, k, step))]
    sel = np.concatenate(keep) if keep else np.zeros(0, np.int64)
    ov, oc, op, oe = ov[sel], oc[sel], op[sel], oe[sel]
    moved = np.zeros(n, np.uint8)
    rc = lib.fu_straighten_rounds(n, native.ptr(indptr, indptr.dtype), native.ptr(indices, indices.dtype),
                                  indptr.dtype.itemsize, native.ptr(data, np.float64), native.ptr(pts, np.float64),
                                  native.ptr(seeds, np.float64), native.ptr(label, np.int64),
                                  native.ptr(dist, np.float64), native.ptr(ov, np.int64), native.ptr(oc, np.int64),
                                  native.ptr(op, np.float64), native.ptr(oe, np.float64), ov.size,
                                  float(max_stretch), int(max_rounds), float(keep_margin), native.ptr(moved, np.uint8))
    if rc != 0:
        return None
    return label, np.flatnonzero(moved)


def straighten_borders(graph, points: np.ndarray, seed_points: np.ndarray, label: np.ndarray,
                       dist: np.ndarray, *, border: np.ndarray | None = None, max_stretch: float = 1.5,
                       max_rounds: int = 12):
    """Move border vertices to the neighbouring cell whose seed is truly nearest.

    Parameters
    ----------
    graph : (V, V) ``core.graph.EdgeGraph`` (or a scipy CSR matrix) of edge lengths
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
    n = label.shape[0]
    keep_margin = 1.0 - 1e-9
    if border is None:
        rows = np.repeat(np.arange(n, dtype=np.int64), np.diff(graph.indptr.astype(np.int64)))
        cross = label[rows] != label[graph.indices]
        border = np.stack([rows[cross], graph.indices[cross].astype(np.int64)], axis=1)
        border = border[border[:, 0] < border[:, 1]]
    lib = native.library()
    if lib is not None:
        got = _straighten_compiled(lib, graph, points, seed_points, label, dist, border, max_stretch, max_rounds,
                                   keep_margin)
        if got is not None:
            return got
    indptr = graph.indptr.astype(np.int64)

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


def hop_ball(graph, start: np.ndarray, hops: int, limit: int | None = None):
    """``(K,)`` sorted vertices within ``hops`` edges of ``start`` (None once more than ``limit``)."""
    n = graph.shape[0]
    mark = np.zeros(n, bool)
    front = np.unique(np.asarray(start, np.int64))
    mark[front] = True
    total = front.size
    for _ in range(hops):
        if front.size == 0:
            break
        _, v, _ = _rows_edges(graph, front)
        v = v[~mark[v]]
        mark[v] = True
        front = np.unique(v)
        total += front.size
        if limit is not None and total > limit:
            return None
    return np.flatnonzero(mark)


def region_border(graph, label: np.ndarray, region: np.ndarray, split: int) -> np.ndarray:
    """The crossing edges with both ends in ``region`` (sorted vertex ids), in the order the
    whole border list of a refined skin has them: edges whose high end is below ``split`` (the
    skin's own, ``unique_edges`` order) first, then the others (the inserted roots' edges, in
    ``add_vertex_edges`` order); both are ``(lo, hi)`` sorted, as the rows of the CSR are."""
    inside = np.zeros(graph.shape[0], bool)
    inside[region] = True
    u, v, _ = _rows_edges(graph, region)    # rows in sorted order, columns sorted in each row
    keep = (v > u) & inside[v] & (label[u] != label[v])
    u, v = u[keep], v[keep]
    low = v < split
    return np.concatenate([np.stack([u[low], v[low]], 1), np.stack([u[~low], v[~low]], 1)])


def straighten_borders_local(graph, points: np.ndarray, seed_points: np.ndarray, label: np.ndarray,
                             dist: np.ndarray, prev_label: np.ndarray, prev_moved: np.ndarray, dirty, *,
                             split: int | None = None, max_stretch: float = 1.5, max_rounds: int = 12,
                             max_share: float = 0.25):
    """:func:`straighten_borders` of ``label``, ``dist`` over the whole border (given as
    :func:`region_border` orders it), computed only near ``dirty``; None when the region passes
    ``max_share`` of the vertices.

    ``prev_label (V,)``, ``prev_moved (V,) bool``: the straightened labels and the moved flags
    of an earlier run, in this graph's numbering and seed indices, whose inputs differed only at
    the ``dirty`` vertices (a different label, distance, seed position of the label, point, or
    edges there; vertices new to the graph are dirty). Why it is exact: a round moves a vertex
    from its neighbours' states of the round before, so after ``max_rounds`` rounds a vertex's
    result depends on the inputs within ``max_rounds + 1`` edges of it. The vertices within
    ``K = max_rounds + 2`` edges of ``dirty`` are straightened again, by a whole run over the
    border inside ``2K + 1`` edges (a vertex missing a border edge out there is wrong, and its
    error travels one edge per round: it cannot reach the inner ball); every other vertex keeps
    its earlier result. ``tests/test_geodesic_local.py`` checks it against whole runs.

    Returns
    -------
    (label (V,), moved (M,) sorted) as :func:`straighten_borders` gives them, or None.
    """
    n = label.shape[0]
    split = n if split is None else split
    dirty = np.asarray(dirty, np.int64).reshape(-1)
    limit = int(max_share * n)
    k = max_rounds + 2
    if dirty.size == 0:
        return prev_label.copy(), np.flatnonzero(prev_moved)
    inner = hop_ball(graph, dirty, k, limit)
    outer = None if inner is None else hop_ball(graph, inner, k + 1, limit)
    if outer is None:
        return None
    border = region_border(graph, label, outer, split)
    got, moved_r = straighten_borders(graph, points, seed_points, label, dist, border=border,
                                      max_stretch=max_stretch, max_rounds=max_rounds)
    out = prev_label.copy()
    out[inner] = got[inner]
    moved = prev_moved.copy()
    moved[inner] = False
    mm = np.zeros(n, bool)
    mm[moved_r] = True
    moved[inner] |= mm[inner]
    return out, np.flatnonzero(moved)
