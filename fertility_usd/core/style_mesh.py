"""The style mesh: one vertex per guide root, connected where the guides' cells touch on the skin.

Pipeline (each step a whole-array function; see docs/architecture.md):

1. snap every guide root to the closest point of the skin (``core.closest``), drop unusable ones
   with a reason (not finite, far from the skin, duplicate of another root);
2. insert the roots into the skin so each guide owns a vertex (``core.refine``);
3. colour the refined skin by nearest guide over the surface (``core.geodesic``);
4. cells sharing a border become style edges; where three cells meet, a style triangle.

``method="legacy"`` builds the old point-cloud style mesh instead (the talk's Figure 1, left):
it never looks at the skin, it triangulates the roots in 3D and keeps triangles whose edges are
shorter than a multiple of the guide spacing, and its weights search the mesh by straight-line
proximity. It exists for comparison only.
"""

from __future__ import annotations

import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from fertility_usd.core import closest, geodesic, graph, native, neighbours, refine
from fertility_usd.core.arrays import first_of_each, sorted_unique
from fertility_usd.core.skin import Skin
from fertility_usd.core.threads import leaving_a_core

native.declare("fu_three_cells", native.c_int64, native.c_void_p, native.c_void_p, native.c_int64, native.c_int64,
               native.c_int64, native.c_void_p, native.c_void_p)
native.declare("fu_cell_pairs", native.c_int64, native.c_void_p, native.c_int64, native.c_void_p, native.c_int64,
               native.c_void_p)


@dataclass
class DroppedGuide:
    index: int
    reason: str     # "not finite" | "far from skin" | "duplicate"
    detail: str

    def as_dict(self):
        return {"index": self.index, "reason": self.reason, "detail": self.detail}


@dataclass(eq=False)
class StyleMesh:
    """The style mesh and everything learnt while building it (diagnostics are plain data)."""

    method: str
    roots: np.ndarray              # (G, 3) snapped roots (NaN rows for dropped guides)
    root_tri: np.ndarray           # (G,) skin triangle of each root (-1 if dropped)
    root_bary: np.ndarray          # (G, 3)
    used: np.ndarray               # (G,) bool
    dropped: list                  # [DroppedGuide]
    triangles: np.ndarray          # (S, 3) guide ids, wound like the skin under them
    edges: np.ndarray              # (E, 2) every style edge (guide ids, lo < hi)
    loose_edges: np.ndarray        # (L, 2) edges that belong to no style triangle
    lone_guides: np.ndarray        # (K,) used guides with no style edge at all
    vertex_cell: np.ndarray        # (V,) guide id per ORIGINAL skin point, -1 = island without guide
    n_components: int
    islands_without_guides: list   # [{"component", "points", "first_point"}]
    # search structures for weights
    prims: np.ndarray = field(repr=False, default=None)          # (P, 3) guide ids, edges as (a,b,b)
    ring_ptr: np.ndarray = field(repr=False, default=None)       # (G+1,) CSR guide -> prims
    ring_prims: np.ndarray = field(repr=False, default=None)
    tri_cells: np.ndarray = field(repr=False, default=None)      # (T, 3) cell of each skin triangle corner
    extra_tri: np.ndarray = field(repr=False, default=None)      # (R,) sorted skin triangles holding roots
    extra_cell: np.ndarray = field(repr=False, default=None)     # (R,) guide inserted there
    spacing: np.ndarray = field(repr=False, default=None)        # (G,) local guide spacing (3rd neighbour)
    #: the refined triangles inside the skin triangles that hold roots (``extra_tri``), so the
    #: weights there blend over the inserted root's vertex like anywhere else: ``split_ptr``
    #: (R'+1,) CSR over the sorted unique split triangles ``split_parent``; per child, its
    #: corners as barycentrics of the parent ``split_bary (M, 3, 3)`` and as a skin point
    #: ``split_vertex (M, 3)`` or, for an inserted root, its guide ``split_guide (M, 3)`` (-1 else)
    split_parent: np.ndarray = field(repr=False, default=None)
    split_ptr: np.ndarray = field(repr=False, default=None)
    split_bary: np.ndarray = field(repr=False, default=None)
    split_vertex: np.ndarray = field(repr=False, default=None)
    split_guide: np.ndarray = field(repr=False, default=None)
    #: the refined skin's edge graph (CSR, original points first): other geodesic work on this
    #: skin (clump membership) reuses it instead of building its own
    skin_graph: object = field(repr=False, default=None)
    timings: dict = field(default_factory=dict)
    stats: dict = field(default_factory=dict)
    #: (G,) refined vertex of each guide (-1: not inserted), and the colouring forest before the
    #: borders were straightened (source vertex, distance, predecessor per refined vertex):
    #: what a later build with ``previous=`` recolours locally from
    root_vertex: np.ndarray = field(repr=False, default=None)
    colour_state: tuple = field(repr=False, default=None)
    #: built with ``previous=``: (old refined vertex -> new or -1, new vertices whose edges may
    #: differ), for other colourings of the refined skin (Clump's) to carry over as well
    carried: tuple = field(repr=False, default=None)
    #: (G, 3) the roots as given, and each one's closest skin point before the far and duplicate
    #: tests (tri, bary, distance; tri -1 for a root not finite): what a later build reuses
    input_roots: np.ndarray = field(repr=False, default=None)
    snap_raw: tuple = field(repr=False, default=None)
    #: no exact tie in the colouring (geodesic.has_exact_ties); None: not looked at yet
    tie_free: bool = None
    #: what a later build with ``previous=`` straightens and cells again from, locally: the
    #: refined vertices' cells ``cell (V',)``, the straightening's ``moved (M,)``, the refined
    #: triangles of three cells ``three (S',)`` and, once :func:`prepare_for_edits` made them,
    #: the style edges' counts of skin edges ``pairs`` (sorted keys ``lo * G + hi``, counts)
    edit_state: dict = field(repr=False, default=None)

    @property
    def guide_count(self) -> int:
        return int(self.used.shape[0])

    def summary(self) -> dict:
        return {
            "method": self.method,
            "guides": self.guide_count,
            "used": int(self.used.sum()),
            "dropped": [d.as_dict() for d in self.dropped],
            "triangles": int(self.triangles.shape[0]),
            "edges": int(self.edges.shape[0]),
            "loose_edges": int(self.loose_edges.shape[0]),
            "guides_without_triangles": int(self.stats.get("guides_without_triangles", 0)),
            "lone_guides": [int(g) for g in self.lone_guides],
            "components": self.n_components,
            "islands_without_guides": self.islands_without_guides,
            **{k: v for k, v in self.stats.items() if k != "guides_without_triangles"},
        }


def _canonical_triangles(tri: np.ndarray) -> np.ndarray:
    """Deduplicate ``(S, 3)`` triangles regardless of winding, keeping the first winding seen."""
    if tri.shape[0] == 0:
        return tri.reshape(0, 3)
    s = np.sort(tri, axis=1)
    m = int(tri.max()) + 1
    key = (s[:, 0] * m + s[:, 1]) * m + s[:, 2]
    _, first = first_of_each(key)
    out = tri[np.sort(first)]
    # rotate so the smallest id comes first (cyclic order, hence winding, kept)
    shift = np.argmin(out, axis=1)
    idx = (shift[:, None] + np.arange(3)[None, :]) % 3
    return np.take_along_axis(out, idx, axis=1)


def _unique_pairs(pairs: np.ndarray, m: int) -> np.ndarray:
    if pairs.shape[0] == 0:
        return pairs.reshape(0, 2)
    lo = np.minimum(pairs[:, 0], pairs[:, 1])
    hi = np.maximum(pairs[:, 0], pairs[:, 1])
    key = sorted_unique(lo * m + hi)
    return np.stack([key // m, key % m], axis=1)


def _three_cells(cell: np.ndarray, triangles: np.ndarray, t0: int):
    """The refined triangles whose corners lie in three cells, ascending ``three (S',)``, and the
    corners' cells of the first ``t0`` triangles ``(t0, 3)`` (the skin's own, split ones not yet
    fixed): one pass, compiled in two blocks where the kernels are built."""
    lib = native.library()
    tris = triangles
    if (lib is not None and cell.dtype == np.int64 and tris.dtype == np.int64 and tris.flags.c_contiguous
            and cell.flags.c_contiguous and tris.shape[0] >= t0):
        from fertility_usd.core.threads import run_blocks

        n = tris.shape[0]
        tri_cells = np.empty((t0, 3), np.int64)
        three = np.empty(n, np.int64)   # each block writes from its own start on; touched as written
        step = max(1, -(-n // 2))
        found = {}

        def work(r0):
            found[r0] = lib.fu_three_cells(native.ptr(cell, np.int64), native.ptr(tris, np.int64), r0,
                                           min(n, r0 + step), t0, native.ptr(tri_cells, np.int64),
                                           native.ptr(three, np.int64))

        run_blocks(work, range(0, n, step))
        return np.concatenate([three[r0:r0 + found[r0]] for r0 in sorted(found)] or [three[:0]]), tri_cells
    tc = cell[tris]
    c0, c1, c2 = tc[:, 0], tc[:, 1], tc[:, 2]
    mixed = np.flatnonzero((c0 != c1) & (c1 != c2))  # the few triangles on a border, then the full test
    three = mixed[(c0[mixed] != c2[mixed]) & (tc[mixed] >= 0).all(axis=1)]
    return three, tc[:t0].copy()


def _cell_pairs(pairs: np.ndarray, cell: np.ndarray, m: int) -> np.ndarray:
    """``(E, 2)`` the style edges: :func:`_unique_pairs` of the cells of the ``(K, 2)`` vertex
    pairs whose cells differ (both >= 0); compiled as a counting sort over the ``m`` cells."""
    lib = native.library()
    if lib is not None and cell.dtype == np.int64 and cell.flags.c_contiguous:
        p = np.ascontiguousarray(pairs, np.int64).reshape(-1, 2)
        out = np.empty((p.shape[0], 2), np.int64)
        k = lib.fu_cell_pairs(native.ptr(p, np.int64), p.shape[0], native.ptr(cell, np.int64), int(m),
                              native.ptr(out, np.int64))
        if k >= 0:
            return out[:k].copy()
    ca, cb = cell[pairs[:, 0]], cell[pairs[:, 1]]
    keep = (ca != cb) & (np.minimum(ca, cb) >= 0)
    return _unique_pairs(np.stack([ca[keep], cb[keep]], axis=1), m)


def _search_tables(n_guides, triangles, loose_edges, lone):
    prims = np.concatenate([triangles.reshape(-1, 3),
                            np.stack([loose_edges[:, 0], loose_edges[:, 1], loose_edges[:, 1]], 1),
                            np.stack([lone, lone, lone], 1)]).astype(np.int64)
    owner = prims.ravel()
    pid = np.repeat(np.arange(prims.shape[0]), 3)
    # an edge prim (a, b, b) lists b twice; keep one entry per (guide, prim)
    key = sorted_unique(owner * max(prims.shape[0], 1) + pid)
    owner = key // max(prims.shape[0], 1)
    pid = key % max(prims.shape[0], 1)
    ptr = np.searchsorted(owner, np.arange(n_guides + 1))
    return prims, ptr, pid


def _prepare_roots(skin: Skin, roots: np.ndarray, far_tolerance: float, duplicate_tolerance: float, known=None):
    """Snap, drop far and duplicate roots. ``known``: ``(G,)`` bool of roots whose closest point
    is given in ``known_raw`` (tri, bary, dist per guide), as an earlier build found it."""
    g = roots.shape[0]
    dropped = []
    finite = np.isfinite(roots).all(axis=1)
    for i in np.flatnonzero(~finite):
        dropped.append(DroppedGuide(int(i), "not finite", f"guide {int(i)}: root has NaN or infinite coordinates"))
    live = np.flatnonzero(finite)
    tri = np.full(g, -1, np.int64)
    bary = np.zeros((g, 3))
    snapped = np.full((g, 3), np.nan)
    raw_tri, raw_bary, raw_d = np.full(g, -1, np.int64), np.zeros((g, 3)), np.full(g, np.inf)
    todo = live if known is None else live[~known[0][live]]
    if known is not None:
        have = live[known[0][live]]
        raw_tri[have], raw_bary[have], raw_d[have] = known[1][0][have], known[1][1][have], known[1][2][have]
    if todo.size:
        # one query gives the same answer alone or among others
        raw_tri[todo], raw_bary[todo], raw_d[todo] = closest.closest_points_on_mesh(
            skin.points, skin.triangles, roots[todo], tree=skin.__dict__.get("_point_tree"),
            tables=skin.__dict__.get("_closest_tables"))
    t, b, d = raw_tri[live], raw_bary[live], raw_d[live]
    snap_raw = (raw_tri, raw_bary, raw_d)
    # tolerance relative to the local edge length (the mean edge of the triangle hit)
    pa, pb, pc = (skin.points[skin.triangles[t, k]] for k in range(3))
    local_edge = (np.linalg.norm(pa - pb, axis=1) + np.linalg.norm(pb - pc, axis=1)
                  + np.linalg.norm(pc - pa, axis=1)) / 3.0
    far = d > far_tolerance * np.maximum(local_edge, 1e-300)
    for i, dist, edge in zip(live[far], d[far], local_edge[far]):
        dropped.append(DroppedGuide(int(i), "far from skin",
                                    f"guide {int(i)}: root is {dist:.6g} from the skin, more than "
                                    f"{far_tolerance:g} x the local edge length {edge:.6g}"))
    ok = live[~far]
    tri[ok] = t[~far]
    bary[ok] = b[~far]
    snapped[ok] = skin.evaluate(t[~far], b[~far])
    # duplicates: roots closer than a tiny fraction of the skin's size; the lower index wins
    if ok.size > 1:
        r = duplicate_tolerance * max(skin.bounding_size(), 1e-300)
        pairs = _close_pairs(snapped[ok], r)
        if pairs.size:
            pairs = np.sort(ok[pairs], axis=1)
            pairs = pairs[np.lexsort((pairs[:, 0], pairs[:, 1]))]
            gone = set()
            for keep, dup in pairs:
                if dup in gone or keep in gone:
                    continue
                gone.add(int(dup))
                dropped.append(DroppedGuide(int(dup), "duplicate",
                                            f"guide {int(dup)}: root coincides with guide {int(keep)} "
                                            f"(within {r:.3g}); guide {int(keep)} is kept"))
            gone = np.fromiter(gone, np.int64)
            tri[gone] = -1
            snapped[gone] = np.nan
    dropped.sort(key=lambda d: d.index)
    return snapped, tri, bary, dropped, snap_raw


def _close_pairs(points, r: float) -> np.ndarray:
    """``(P, 2)`` index pairs of ``points`` at most ``r`` apart, as ``cKDTree.query_pairs`` gives
    them. Only points whose nearest other point is that close can be in a pair (nearly always
    none), so the tree is built, and its module imported, for those alone."""
    near = np.flatnonzero(neighbours.kth_distance(points, 1) <= r * (1.0 + 1e-6))
    if near.size < 2:
        return np.zeros((0, 2), np.int64)
    from scipy.spatial import cKDTree

    return near[cKDTree(points[near]).query_pairs(r, output_type="ndarray")].reshape(-1, 2)


def _islands_without_guides(csr, label, ref) -> list:
    """Islands that no guide reached: ``[{"component", "points", "first_point"}]``.

    Only the unreached part of the skin is searched (normally empty), and stray points that
    belong to no triangle are not skin.
    """
    lost = np.flatnonzero(label[: ref.n_original_points] < 0)
    if lost.size == 0:
        return []
    in_face = np.zeros(label.shape[0], bool)
    in_face[ref.triangles.ravel()] = True
    lost = lost[in_face[lost]]
    if lost.size == 0:
        return []
    # the lost points' own edges, in local numbers; components numbered by their least point,
    # as scipy's connected_components numbers them
    local = np.full(csr.shape[0], -1, np.int64)
    local[lost] = np.arange(lost.size)
    u, v, _ = geodesic._rows_edges(csr, lost)
    lu, lv = local[u], local[v]
    inside = lv >= 0
    root = graph.component_roots(lost.size, np.stack([lu[inside], lv[inside]], axis=1))
    firsts, sub, sizes = np.unique(root, return_inverse=True, return_counts=True)
    return [{"component": int(c), "points": int(sizes[c]), "first_point": int(lost[firsts[c]])}
            for c in range(firsts.size)]


def _guide_spacing(roots, used, skin, k=3):
    """``(G,)`` local guide spacing: distance to the k-th nearest other used root (NaN if unused).

    The k-th rather than the first neighbour, because two guides a groomer put side by side
    would otherwise make the spacing there look tiny.
    """
    spacing = np.full(roots.shape[0], np.nan)
    ids = np.flatnonzero(used)
    if ids.size >= 2:
        kk = min(k, ids.size - 1)
        spacing[ids] = neighbours.kth_distance(roots[ids], kk)
    elif ids.size == 1:
        spacing[ids] = skin.bounding_size()
    return spacing


def _spacing_after_edit(previous, guide_map, roots, used, k=3):
    """:func:`_guide_spacing` after a root edit, from ``previous``'s: a guide keeps its spacing
    (its k-th neighbour's distance) unless it changed or a root came or went within that
    distance of it; the others are queried again in the tree over every used root (the same
    query as the whole run's, one guide at a time). None when the whole run is needed."""
    if previous.spacing is None or previous.roots is None:
        return None
    gm = np.asarray(guide_map, np.int64)
    g = roots.shape[0]
    ids = np.flatnonzero(used)
    old_ids = np.flatnonzero(previous.used)
    if min(ids.size, old_ids.size) <= k + 1 or gm.shape[0] != previous.used.shape[0]:
        return None
    o = np.full(g, -1, np.int64)
    live = np.flatnonzero((gm >= 0) & (gm < g))
    o[gm[live]] = live
    has = o >= 0
    same = np.zeros(g, bool)
    same[has] = used[has] & previous.used[o[has]] & np.all(previous.roots[o[has]] == roots[has], axis=1)
    kept_old = np.zeros(previous.used.shape[0], bool)
    kept_old[o[same]] = True
    moved = np.concatenate([roots[used & ~same], previous.roots[previous.used & ~kept_old]])
    spacing = np.full(g, np.nan)
    spacing[same] = previous.spacing[o[same]]
    redo = used & ~same
    if moved.shape[0]:
        near = np.zeros(g, bool)
        s_ids = np.flatnonzero(same)
        reach = spacing[s_ids] * (1 + 1e-9) + 1e-300   # a margin over the tree's own rounding
        for p in moved:   # a few moved roots, each against every guide (no per-guide loop)
            d = np.sqrt(((roots[s_ids] - p) ** 2).sum(axis=1))
            near[s_ids[d <= reach]] = True
        redo |= near
    rows = np.flatnonzero(redo)
    if rows.size:
        from scipy.spatial import cKDTree  # the same distances as neighbours.kth_distance, bit for bit

        d, _ = cKDTree(roots[ids]).query(roots[rows], k=k + 1)
        spacing[rows] = d.reshape(rows.size, k + 1)[:, k]
    return spacing


def start_skin_graph(skin: Skin, *, share_with_topology: bool = False) -> bool:
    """Start the skin's own edge graph (its unique edges and CSR layout) on a thread of its
    own now; the next :func:`build_style_mesh` (geodesic) of ``skin`` takes it instead of
    starting it itself. It depends on the triangles only: a caller that read the skin starts
    it at once, so it runs on the other core while the rest is read and planned (a groom does:
    the style mesh then need not wait for it). ``share_with_topology``: the topology counts
    will sort the same half-edges (:func:`core.graph.share_half_edges`). Returns whether it
    was started (not when the skin's graph exists or was started already)."""
    if "_edge_graph" in skin.__dict__ or "_graph_started" in skin.__dict__:
        return False
    if share_with_topology and "topology" not in skin._cache:
        graph.share_half_edges(skin)
    edges = Future()
    pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="fertility-skin-graph")
    layout = pool.submit(_skin_graph_layout, skin, edges)
    pool.shutdown(wait=False)
    skin.__dict__["_graph_started"] = (edges, layout)
    return True


def started_skin_graph(skin: Skin) -> Future | None:
    """The Future of the edge graph :func:`start_skin_graph` started on ``skin`` (done when the
    graph's thread is), or None when none is under way. Work that should not take the graph's
    core waits for it, then has that core while the caller snaps the roots."""
    started = skin.__dict__.get("_graph_started")
    return started[1] if started is not None else None


def _skin_graph_layout(skin: Skin, edges_out: Future):
    """The skin's unique edges (handed over through ``edges_out`` as soon as they exist), then
    the CSR layout of its edge graph (:func:`core.graph.csr_layout`)."""
    try:
        edges = graph.skin_unique_edges(skin)  # one sort with the topology counts, when shared
    except BaseException as exc:  # the waiting thread must hear of it, not wait forever
        edges_out.set_exception(exc)
        raise
    edges_out.set_result(edges)
    return graph.csr_layout(edges, skin.n_points)


def build_style_mesh(skin: Skin, roots, *, method: str = "geodesic", far_tolerance: float = 2.0,
                     duplicate_tolerance: float = 1e-7, straighten: bool = True,
                     opposite_edges: bool = False, legacy_edge_factor: float = 2.0,
                     previous: StyleMesh | None = None, guide_map=None, before_colour=None) -> StyleMesh:
    """Build the style mesh of ``roots (G, 3)`` on ``skin``.

    Parameters
    ----------
    skin : Skin
    roots : (G, 3) array_like, guide root positions (the first point of every guide)
    method : "geodesic" (the robust method) or "legacy" (point-cloud baseline, for comparison)
    far_tolerance : float
        A root farther from the skin than this many local edge lengths is dropped.
    duplicate_tolerance : float
        Roots closer than this fraction of the skin's bounding diagonal are one root.
    straighten : bool
        Correct cell borders for the zig-zag of edge paths (:func:`geodesic.straighten_borders`).
    opposite_edges : bool
        Also give the graph an edge across every pair of neighbouring triangles (the other
        accuracy fix; slower, see the benchmark).
    previous, guide_map : StyleMesh, (G_old,) int, optional
        The style mesh of the same skin before an edit of the roots, and each old guide's
        index now (-1: deleted). The colouring is then made again only where the edit can
        reach (:func:`geodesic.recolour_local`), or whole where that would not be exact; the
        result is the same StyleMesh either way (``stats["local_colouring"]`` says which).
    before_colour : callable, optional
        Called once, with no arguments, just before the colouring (for the legacy method:
        before its build). The compiled search runs without the GIL on one core: a caller's
        own work started here has the other cores to itself, where started earlier it would
        slow the edge graph the search waits for.
    """
    if method not in ("geodesic", "legacy"):
        raise ValueError(f"unknown style mesh method {method!r}; valid: 'geodesic', 'legacy'")
    timings = {}
    t0 = time.perf_counter()
    roots = np.asarray(roots, np.float64).reshape(-1, 3)
    g = roots.shape[0]
    with ThreadPoolExecutor(max_workers=1) as pool:
        # the skin's own edge graph does not depend on the roots: build it on the second core
        # while this one snaps them, then add the inserted roots' edges (no original edge is
        # ever removed by an insertion)
        layout = skin_edges = None
        kept = skin.__dict__.get("_edge_graph")
        started = skin.__dict__.pop("_graph_started", None)  # start_skin_graph's, when called
        if method == "geodesic" and not opposite_edges and kept is None:
            if started is not None:
                skin_edges, layout = started
            else:
                skin_edges = Future()
                layout = pool.submit(_skin_graph_layout, skin, skin_edges)
        known = _known_snaps(previous, guide_map, roots) if previous is not None else None
        snapped, root_tri, root_bary, dropped, snap_raw = _prepare_roots(skin, roots, far_tolerance,
                                                                         duplicate_tolerance, known)
        used = root_tri >= 0
        timings["snap"] = time.perf_counter() - t0
        if method == "legacy":
            if before_colour is not None:
                before_colour()
            return _build_legacy(skin, snapped, root_tri, root_bary, used, dropped, timings, legacy_edge_factor)

        t = time.perf_counter()
        ref = refine.insert_roots(skin.points, skin.triangles, root_tri, root_bary)
        timings["insert_roots"] = time.perf_counter() - t

        t = time.perf_counter()
        n_ref = ref.points.shape[0]
        if layout is not None or (kept is not None and not opposite_edges):
            if kept is not None:
                edges0, csr0 = kept
                new_edges, csr = graph.add_vertex_edges(edges0, csr0, ref.points, ref.new_edges, merged=False,
                                                        data_max=skin.__dict__.get("_edge_graph_max"))
            else:
                # the edge lengths here while the other thread sorts the CSR layout; the skin's own
                # matrix is never needed, only the refined one grown from it
                edges0 = skin_edges.result()
                lengths0 = graph.edge_lengths(skin.points, edges0)
                new_edges, csr = graph.add_vertex_edges_to_layout(edges0, layout.result(), lengths0, ref.points,
                                                                  ref.new_edges)
            edge_lists = (edges0, new_edges)  # the refined skin's edges, in two lists (no merge copy)
        else:
            edges = graph.unique_edges(ref.triangles, n_ref)
            search_edges = np.concatenate([edges, graph.opposite_vertex_edges(ref.triangles, n_ref)])
            csr = graph.edge_graph(ref.points, search_edges)
            edge_lists = (edges,)
        timings["graph"] = time.perf_counter() - t  # with the thread: the wait for it, plus the insertions

    if before_colour is not None:
        before_colour()
    t = time.perf_counter()
    split = sorted_unique(root_tri[used & (ref.root_vertex >= ref.n_original_points)])
    # tables that do not depend on the colouring: made on the second core while this one colours
    # (the compiled Dijkstra runs without the GIL)
    side = ThreadPoolExecutor(max_workers=1)
    split_future = side.submit(leaving_a_core, _split_tables, skin, ref, split, root_bary)
    spacing_future = side.submit(leaving_a_core, _guide_spacing, snapped, used, skin) if previous is None else None
    side.shutdown(wait=False)
    seeds = ref.root_vertex[used]
    guide_of_seed = np.flatnonzero(used)
    carried = _carry_colouring(previous, guide_map, ref, root_tri, root_bary, used) if previous is not None else None
    found = None
    if carried is not None:
        recoloured = {}
        found = geodesic.recolour_local(csr, seeds, *carried[2:5], carried[1], overwrite=True, report=recoloured)
    local_colouring = found is not None
    if found is None:
        source, dist, pred = geodesic.colour_tree(csr, seeds)
    else:
        source, dist, pred, _ = found
    label = geodesic.labels_of(source, seeds, n_ref)
    timings["colour"] = time.perf_counter() - t
    t = time.perf_counter()
    edit = None
    if (found is not None and straighten and seeds.size and len(edge_lists) == 2
            and previous.edit_state is not None and previous.edit_state.get("pairs") is not None):
        edit = _straighten_after_edit(previous, guide_map, carried, csr, ref, seeds, guide_of_seed, label, dist,
                                      recoloured)
    if edit is not None:
        label, moved, struct_dirty = edit
    else:
        border_edges = np.concatenate([geodesic.crossing_rows(e, label) for e in edge_lists])
        moved = np.zeros(0, np.int64)
        if straighten and seeds.size:
            label, moved = geodesic.straighten_borders(csr, ref.points, ref.points[seeds], label, dist,
                                                       border=border_edges)
    timings["straighten"] = time.perf_counter() - t

    t = time.perf_counter()
    # one gather through a table whose last entry answers label -1 (no usable root at all: -1
    # everywhere, which the caller reports)
    cell = np.append(guide_of_seed, -1)[label]
    islands = _islands_without_guides(csr, label, ref)
    cells_local = None
    if edit is not None:
        cells_local = _cells_after_edit(previous, guide_map, carried[0], struct_dirty, skin, ref, csr, cell, split, g)
    if cells_local is not None:
        three, style_tris, style_edges, tri_cells, pairs = cells_local
    else:
        three, tri_cells = _three_cells(cell, ref.triangles, skin.n_triangles)
        style_tris = _canonical_triangles(cell[ref.triangles[three]])
        # edges between cells after straightening: the borders before it (some closed since) and
        # every edge at a vertex that moved; no other edge can have changed
        border_pairs = border_edges if edit is None else np.concatenate(
            [geodesic.crossing_rows(e, label) for e in edge_lists])
        if moved.size:
            indptr = csr.indptr.astype(np.int64)
            start = indptr[moved]
            count = indptr[moved + 1] - start
            nbr = csr.indices[np.repeat(start - np.cumsum(count) + count, count) + np.arange(int(count.sum()))]
            border_pairs = np.concatenate([border_pairs, np.stack([np.repeat(moved, count), nbr.astype(np.int64)], 1)])
        style_edges = _cell_pairs(border_pairs, cell, max(g, 1))
        # cells seen by each ORIGINAL skin triangle: its corners, plus roots inserted inside it
        # the refined array starts with the original triangles; only split parents changed corner 2
        tri_cells[split] = cell[skin.triangles[split]]
        pairs = None
    tri_edges = _unique_pairs(np.concatenate([style_tris[:, [0, 1]], style_tris[:, [1, 2]],
                                              style_tris[:, [2, 0]]]), max(g, 1))
    m = max(g, 1)
    loose = style_edges[~np.isin(style_edges[:, 0] * m + style_edges[:, 1], tri_edges[:, 0] * m + tri_edges[:, 1])]
    touched = np.zeros(g, bool)
    touched[style_edges.ravel()] = True
    in_tri = np.zeros(g, bool)
    in_tri[style_tris.ravel()] = True
    lone = np.flatnonzero(used & ~touched)
    prims, ptr, ring = _search_tables(g, style_tris, loose, lone)
    # cells of one island always share borders, so islands with guides are the components of
    # the style edge graph: no pass over the whole skin graph needed
    guide_island = graph.component_roots(g, style_edges)
    n_comp = int(np.unique(guide_island[used]).size) + len(islands)

    extra_rows = np.flatnonzero(used & (ref.root_vertex >= ref.n_original_points))
    order = np.argsort(root_tri[extra_rows], kind="stable")
    extra_tri = root_tri[extra_rows][order]
    extra_cell = extra_rows[order]

    split_tables = split_future.result()
    spacing = None if spacing_future is None else spacing_future.result()
    if spacing is None and previous is not None and guide_map is not None:
        spacing = _spacing_after_edit(previous, guide_map, snapped, used)
    if spacing is None:
        spacing = _guide_spacing(snapped, used, skin)
    timings["cells"] = time.perf_counter() - t
    timings["total"] = time.perf_counter() - t0

    stats = {
        "refined_points": int(n_ref),
        "local_colouring": bool(local_colouring),
        "local_borders": edit is not None,
        "local_cells": cells_local is not None,
        "inserted_roots": int(extra_rows.size),
        "border_vertices_moved": int(moved.size),
        "guides_without_triangles": int((used & ~in_tri).sum()),
        "guides_alone_on_island": [int(x) for x in lone],
        "skipped_faces": int(skin.skipped_faces.size),
    }
    return StyleMesh(method="geodesic", roots=snapped, root_tri=root_tri, root_bary=root_bary, used=used,
                     dropped=dropped, triangles=style_tris, edges=style_edges, loose_edges=loose, lone_guides=lone,
                     vertex_cell=cell[: ref.n_original_points], n_components=n_comp, islands_without_guides=islands,
                     prims=prims, ring_ptr=ptr, ring_prims=ring, tri_cells=tri_cells, extra_tri=extra_tri,
                     extra_cell=extra_cell, spacing=spacing, skin_graph=csr, timings=timings, stats=stats,
                     root_vertex=ref.root_vertex, colour_state=(source, dist, pred), input_roots=roots.copy(),
                     snap_raw=snap_raw, tie_free=True if local_colouring else None,
                     carried=None if carried is None else carried[:2],
                     edit_state={"cell": cell, "moved": moved, "three": three, "pairs": pairs}, **split_tables)


def keep_for_edits(skin: Skin) -> None:
    """Keep on ``skin`` what every style mesh build on it makes again: the k-d tree of its
    points (snapping) and its own edge graph (the next build keeps the one it makes). Later
    builds give the same answers, without ~0.3 s + ~0.5 s on 1M triangles; it holds ~150 MB
    there. For interactive sessions. (``add_vertex_edges`` never changes the graph it is given.)"""
    if "_point_tree" not in skin.__dict__:
        skin.__dict__["_point_tree"] = closest.point_tree(skin.points)
    if "_edge_graph" not in skin.__dict__:  # as build_style_mesh makes it (the same arrays)
        edges0 = graph.unique_edges(skin.triangles, skin.n_points)
        csr0 = graph.graph_from_layout(graph.csr_layout(edges0, skin.n_points),
                                       graph.edge_lengths(skin.points, edges0))
        # edges as int32 when they fit: the same values for every use, half the bytes kept
        small = edges0.astype(np.int32) if skin.n_points < 2**31 else edges0
        skin.__dict__["_edge_graph"] = (small, csr0)
        skin.__dict__["_edge_graph_max"] = csr0.data.max(initial=0.0)
    if "_closest_tables" not in skin.__dict__:  # snapping a few roots without passes over the skin
        tables = closest.mesh_tables(skin.points, skin.triangles)
        skin.__dict__["_closest_tables"] = tables
        skin.__dict__["_vertex_triangles"] = tables["vertex_triangles"]  # local cell updates too


def _known_snaps(previous: StyleMesh, guide_map, roots):
    """Closest points the previous build found for roots given again unchanged (same bits)."""
    if previous.input_roots is None or previous.snap_raw is None or guide_map is None:
        return None
    gm = np.asarray(guide_map, np.int64)
    if gm.shape[0] != previous.input_roots.shape[0]:
        return None
    g = roots.shape[0]
    known = np.zeros(g, bool)
    raw = (np.full(g, -1, np.int64), np.zeros((g, 3)), np.full(g, np.inf))
    old = np.flatnonzero((gm >= 0) & (gm < g))
    new = gm[old]
    same = np.all(previous.input_roots[old] == roots[new], axis=1) & (previous.snap_raw[0][old] >= 0)
    old, new = old[same], new[same]
    known[new] = True
    for k in range(3):
        raw[k][new] = previous.snap_raw[k][old]
    return known, raw


def _carry_colouring(previous: StyleMesh, guide_map, ref, root_tri, root_bary, used):
    """The previous style mesh's colouring forest in this refined skin's vertex numbering.

    Returns ``(vmap (V_old,) old vertex -> new or -1, dirty (K,) new vertices whose edges may
    differ, source, dist, pred, changed (C,) new guides whose root is not the same)`` for :func:`geodesic.recolour_local`, or None when nothing
    can be carried over. Every edge an insertion adds joins vertices of one original triangle,
    so the graphs differ only inside the triangles that held a changed root, before or after.
    """
    if previous.colour_state is None or previous.root_vertex is None or guide_map is None:
        return None
    if previous.tie_free is None:  # once per whole colouring: local ones keep it (recolour_local)
        previous.tie_free = not geodesic.has_exact_ties(previous.skin_graph, *previous.colour_state[:2])
    if not previous.tie_free:
        return None
    n0 = ref.n_original_points
    old_source, old_dist, old_pred = previous.colour_state
    if previous.vertex_cell.shape[0] != n0:
        return None
    guide_map = np.asarray(guide_map, np.int64)
    g_old = guide_map.shape[0]
    if previous.root_vertex.shape[0] != g_old:
        return None
    g_new = root_tri.shape[0]
    old_of_new = np.full(g_new, -1, np.int64)
    mapped = np.flatnonzero(guide_map >= 0)
    old_of_new[guide_map[mapped]] = mapped
    # a guide is unchanged when its root is on the same triangle at the same barycentrics
    o = old_of_new
    has = o >= 0
    same = np.zeros(g_new, bool)
    same[has] = ((previous.root_tri[o[has]] == root_tri[has])
                 & np.all(previous.root_bary[o[has]] == root_bary[has], axis=1)
                 & (previous.used[o[has]] == used[has]))
    changed_new = np.flatnonzero(~same)
    changed_old = np.setdiff1d(np.arange(g_old), o[same])
    hosts = np.concatenate([root_tri[changed_new], previous.root_tri[changed_old]])
    hosts = np.unique(hosts[hosts >= 0])
    T0 = int(previous.tri_cells.shape[0]) if previous.tri_cells is not None else int(ref.tri_origin.max(initial=0)) + 1
    hit = np.zeros(max(T0, int(hosts.max(initial=-1)) + 1), bool)   # refined triangles lie in skin triangles < T0
    hit[hosts] = True
    # inserted vertices of untouched triangles are the same points with the same edges
    vmap = np.full(old_source.shape[0], -1, np.int64)
    vmap[:n0] = np.arange(n0)
    keep = same & (ref.root_vertex >= n0)
    keep[keep] &= ~hit[np.maximum(root_tri[keep], 0)]
    ov = previous.root_vertex[o[keep]]
    ok = ov >= n0
    vmap[ov[ok]] = ref.root_vertex[keep][ok]
    n_new = ref.points.shape[0]
    dirty_mask = np.zeros(n_new, bool)
    dirty_mask[n0:] = True
    dirty_mask[vmap[ov[ok]]] = False
    # inside the touched triangles: the hosts themselves (their ids stay) and the children made
    # in them (appended after the skin's own triangles): no pass over every triangle
    inside = np.concatenate([hosts, T0 + np.flatnonzero(hit[ref.tri_origin[T0:]])]) if ref.triangles.shape[0] >= T0 \
        else np.flatnonzero(hit[ref.tri_origin])
    dirty_mask[ref.triangles[inside].ravel()] = True
    source, dist, pred, lost = geodesic.carry_forest(vmap, n_new, old_source, old_dist, old_pred, prefix=n0)
    dirty_mask[lost] = True
    return vmap, np.flatnonzero(dirty_mask), source, dist, pred, changed_new


#: a local straightening looks at no more than this share of the refined skin (else: whole)
LOCAL_SHARE = 0.25


def _guide_lookup(guide_map, g_new):
    """``(G_old + 1,)`` old guide -> new (-1: gone), with index -1 (no guide) -> -1."""
    gm = np.asarray(guide_map, np.int64)
    return np.append(np.where(gm < g_new, gm, -1), -1)


def _carried(vmap, n0, n_new, values, fill):
    """Per-vertex ``values`` of the previous refined skin in this one's numbering (``fill`` for
    vertices new to it): the ``n0`` original points keep their ids, so a slice and a few."""
    out = np.empty(n_new, values.dtype)
    out[:n0] = values[:n0]
    out[n0:] = fill
    tail = n0 + np.flatnonzero(vmap[n0:] >= 0)
    out[vmap[tail]] = values[tail]
    return out


def _straighten_after_edit(previous, guide_map, carried, csr, ref, seeds, guide_of_seed, label, dist, recoloured):
    """Border straightening after a root edit, from ``previous``'s (same result as the whole
    run, :func:`geodesic.straighten_borders_local`): ``(label, moved, struct_dirty)`` or None.

    The straightening's inputs differ from the previous build's only at vertices whose edges or
    point changed (``carried``'s dirty ones), whose colouring (seed, distance) changed, and in the
    cells of seeds that changed or moved; ``struct_dirty`` (V',) bool marks the first kind.
    """
    st = previous.edit_state
    vmap, dirty, source, _, _, changed = carried   # the forest recoloured in place (recolour_local)
    n = ref.points.shape[0]
    g_new = ref.root_vertex.shape[0]
    seed_of_guide = np.full(g_new + 1, -1, np.int64)     # index -1: no guide
    seed_of_guide[guide_of_seed] = np.arange(guide_of_seed.size)
    lookup = _guide_lookup(guide_map, g_new)
    struct = np.zeros(n, bool)
    struct[dirty] = True
    mark = struct.copy()
    # colouring changed only in the recoloured region (the seed vertex stands for the label)
    region = recoloured["region"]
    s0, d0 = recoloured["before"][:2]
    s1 = source[region]
    mark[region] |= ((s0 != s1) & ((s0 >= 0) | (s1 >= 0))) | (d0.view(np.uint64) != dist[region].view(np.uint64))
    bad_seed = np.zeros(seeds.size + 1, bool)           # index -1: unlabelled, never bad
    bad_seed[seed_of_guide[changed]] = True
    bad_seed[-1] = False
    bad_seed[:-1] |= struct[seeds]                       # a seed point in a touched triangle may move
    mark |= bad_seed[label]
    n0 = ref.n_original_points
    prev_label = _carried(vmap, n0, n, seed_of_guide[lookup[st["cell"]]], -1)
    was = np.zeros(vmap.shape[0], bool)
    was[st["moved"]] = True
    prev_moved = _carried(vmap, n0, n, was, False)
    got = geodesic.straighten_borders_local(csr, ref.points, ref.points[seeds], label, dist, prev_label, prev_moved,
                                            np.flatnonzero(mark), split=ref.n_original_points,
                                            max_share=LOCAL_SHARE)
    if got is None or np.any((got[0] < 0) != (label < 0)):  # a carried label lost its guide: not sure
        return None
    return got[0], got[1], struct


def _undirected_pairs(csr, cell, rows, in_rows):
    """Cell pairs ``lo * m + hi`` keys' parts ``(lo, hi)`` of the edges at ``rows`` (each edge once)
    whose ends are in different cells (both >= 0)."""
    u, v, _ = geodesic._rows_edges(csr, rows)
    once = ~in_rows[v] | (u < v)
    cu, cv = cell[u[once]], cell[v[once]]
    keep = (cu != cv) & (np.minimum(cu, cv) >= 0)
    cu, cv = cu[keep], cv[keep]
    return np.minimum(cu, cv), np.maximum(cu, cv)


def _count_keys(keys, weights):
    """Sorted unique ``keys`` and their summed ``weights``."""
    order = np.argsort(keys, kind="stable")
    k = keys[order]
    first = np.flatnonzero(np.concatenate(([True], k[1:] != k[:-1]))) if k.size else np.zeros(0, np.int64)
    return k[first], np.add.reduceat(weights[order], first) if k.size else np.zeros(0, np.int64)


def prepare_for_edits(style: StyleMesh) -> None:
    """Count, once, the skin edges behind every style edge (``edit_state["pairs"]``): what lets
    later builds with ``previous=style`` update the style edges instead of going over every
    edge of the skin. For interactive sessions (a fresh groom never needs it)."""
    st = style.edit_state
    if st is None or st.get("pairs") is not None or style.skin_graph is None:
        return
    csr, cell = style.skin_graph, st["cell"]
    m = max(style.used.shape[0], 1)
    n = csr.shape[0]
    lo, hi = [], []
    for a in range(0, n, 1 << 18):  # bounded temporaries
        rows = np.arange(a, min(n, a + (1 << 18)))
        u, v, _ = geodesic._rows_edges(csr, rows)
        once = u < v
        cu, cv = cell[u[once]], cell[v[once]]
        keep = (cu != cv) & (np.minimum(cu, cv) >= 0)
        lo.append(np.minimum(cu[keep], cv[keep]))
        hi.append(np.maximum(cu[keep], cv[keep]))
    lo, hi = np.concatenate(lo), np.concatenate(hi)
    st["pairs"] = _count_keys(lo * m + hi, np.ones(lo.size, np.int64))


def _cells_after_edit(previous, guide_map, vmap, struct_dirty, skin, ref, csr, cell, split, g):
    """The style triangles and edges and the triangles' cells after a root edit, from
    ``previous``'s, looking only at the skin near the vertices whose cell changed. Returns
    ``(three, style_tris, style_edges, tri_cells, pairs)`` as the whole step makes them, or None.

    A refined triangle's three cells change only where a corner's cell changed (or inside the
    split triangles, looked at whole); a style edge is a cell pair some skin edge crosses, kept
    with the count of such edges, which changes only at edges touching a changed vertex.
    """
    st = previous.edit_state
    vt = skin.__dict__.get("_vertex_triangles")
    if vt is None or st.get("pairs") is None or previous.split_parent is None:
        return None
    n = ref.points.shape[0]
    n0 = ref.n_original_points
    T0 = skin.n_triangles
    g_old = previous.used.shape[0]
    lookup = _guide_lookup(guide_map, g)
    identity = np.array_equal(lookup[:-1], np.arange(g_old))   # old guides keep their numbers (adds at the end too)
    # vertices whose cell changed, or whose edges did (new numbering), and the old ones behind them
    prev_cell = _carried(vmap, n0, n, st["cell"] if identity else lookup[st["cell"]], -1)
    changed = (prev_cell != cell) | struct_dirty
    rows_new = np.flatnonzero(changed)
    in_new = changed
    # the old vertices behind them: the same ids below n0, and every later one gone or changed
    tail = n0 + np.arange(vmap.shape[0] - n0)
    vt_ = vmap[n0:]
    old_tail = tail[(vt_ < 0) | changed[np.maximum(vt_, 0)]]
    rows_old = np.concatenate([rows_new[rows_new < n0], old_tail])
    in_old = np.zeros(vmap.shape[0], bool)
    in_old[rows_old] = True
    # style edges: counts of crossing skin edges, less the old ones at changed vertices, plus the new
    m_old, m = max(g_old, 1), max(g, 1)
    keys, counts = st["pairs"]
    lo, hi = _undirected_pairs(previous.skin_graph, st["cell"], rows_old, in_old)
    keys, counts = _count_keys(np.concatenate([keys, lo * m_old + hi]),
                               np.concatenate([counts, np.full(lo.size, -1, np.int64)]))
    if np.any(counts < 0):
        return None
    keys = keys[counts > 0]
    counts = counts[counts > 0]
    if not identity or m != m_old:
        a, b = lookup[keys // m_old], lookup[keys % m_old]
        if np.any(a < 0) or np.any(b < 0):
            return None  # an edge of a gone guide outside the changed vertices: not sure
        keys = np.minimum(a, b) * m + np.maximum(a, b)
    lo, hi = _undirected_pairs(csr, cell, rows_new, in_new)
    keys, counts = _count_keys(np.concatenate([keys, lo * m + hi]),
                               np.concatenate([counts, np.ones(lo.size, np.int64)]))
    style_edges = np.stack([keys // m, keys % m], axis=1)
    # refined triangles of three cells
    vt_ptr, vt_tri = vt
    ch0 = rows_new[rows_new < n0]
    start = vt_ptr[ch0]
    cnt = vt_ptr[ch0 + 1] - start
    near = vt_tri[np.repeat(start - np.cumsum(cnt) + cnt, cnt) + np.arange(int(cnt.sum()))]
    near = sorted_unique(near.astype(np.int64))
    old_split = previous.split_parent
    off = np.zeros(T0, bool)
    off[near] = True
    off[old_split] = True
    off[split] = True
    t3 = st["three"]
    t3 = t3[t3 < T0]
    kept = t3[~off[t3]]
    again = np.flatnonzero(off)
    is_split = np.zeros(T0, bool)
    is_split[split] = True
    again = np.concatenate([again[~is_split[again]], split, np.arange(T0, ref.triangles.shape[0])])
    tc = cell[ref.triangles[again]]
    c0, c1, c2 = tc[:, 0], tc[:, 1], tc[:, 2]
    is3 = (c0 != c1) & (c1 != c2) & (c0 != c2) & (tc >= 0).all(axis=1)
    three = np.sort(np.concatenate([kept, again[is3]]))
    style_tris = _canonical_triangles(cell[ref.triangles[three]])
    # each original triangle's corner cells (split ones: their original corners)
    tri_cells = previous.tri_cells.copy() if identity else lookup[previous.tri_cells]
    fix = np.concatenate([near, old_split, split])
    tri_cells[fix] = cell[skin.triangles[fix]]
    return three, style_tris, style_edges, tri_cells, (keys, counts)


def _split_tables(skin: Skin, ref, split: np.ndarray, root_bary: np.ndarray) -> dict:
    """The refined children of the split skin triangles ``split`` (sorted), see :class:`StyleMesh`."""
    n0 = ref.n_original_points
    # the split triangles keep their own ids and every added triangle is a child of one: the
    # rows lying in them are these (ascending), with no pass over every triangle
    rows = np.concatenate([np.asarray(split, np.int64), np.arange(skin.n_triangles, ref.triangles.shape[0])])
    rows = rows[np.argsort(ref.tri_origin[rows], kind="stable")]
    parent = ref.tri_origin[rows]
    child = ref.triangles[rows]                                             # (M, 3) refined vertices
    guide_of_vertex = np.full(ref.points.shape[0] - n0, -1, np.int64)   # inserted vertices only
    owned = ref.root_vertex >= n0
    guide_of_vertex[ref.root_vertex[owned] - n0] = np.flatnonzero(owned)
    is_root = child >= n0
    guide = np.where(is_root, guide_of_vertex[np.maximum(child - n0, 0)] if guide_of_vertex.size else -1, -1)
    # an original corner is one-hot in its parent; an inserted root sits at its own barycentrics
    onehot = (child[:, :, None] == skin.triangles[parent][:, None, :]).astype(np.float64)
    bary = np.where(is_root[:, :, None], root_bary[np.maximum(guide, 0)], onehot)
    return {"split_parent": split, "split_ptr": np.searchsorted(parent, np.append(split, np.iinfo(np.int64).max)),
            "split_bary": bary, "split_vertex": np.where(is_root, -1, child), "split_guide": guide}


def _build_legacy(skin, snapped, root_tri, root_bary, used, dropped, timings, edge_factor):
    from scipy.spatial import Delaunay, cKDTree  # the baseline's alone: not imported for a groom

    t = time.perf_counter()
    g = snapped.shape[0]
    ids = np.flatnonzero(used)
    pts = snapped[ids]
    spacing = _guide_spacing(snapped, used, skin)
    tris = np.zeros((0, 3), np.int64)
    if ids.size >= 4:
        try:
            tet = Delaunay(pts).simplices
            faces = np.concatenate([tet[:, [0, 1, 2]], tet[:, [0, 1, 3]], tet[:, [0, 2, 3]], tet[:, [1, 2, 3]]])
            faces = np.unique(np.sort(faces, axis=1), axis=0)
            limit = edge_factor * np.median(spacing[ids])  # ~ the spacing a groom's triangles have
            e = np.stack([np.linalg.norm(pts[faces[:, i]] - pts[faces[:, j]], axis=1)
                          for i, j in ((0, 1), (1, 2), (2, 0))], axis=1)
            tris = ids[faces[(e <= limit).all(axis=1)]]
        except Exception:  # coplanar or too few roots: no triangles, edges below still interpolate
            tris = np.zeros((0, 3), np.int64)
    m = max(g, 1)
    edges = _unique_pairs(np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]]), m)
    touched = np.zeros(g, bool)
    touched[edges.ravel()] = True
    lone = np.flatnonzero(used & ~touched)
    prims, ptr, ring = _search_tables(g, tris, np.zeros((0, 2), np.int64), lone)
    cell = np.full(skin.n_points, -1, np.int64)
    if ids.size:
        _, near = cKDTree(pts).query(skin.points)
        cell = ids[near]
    timings["cells"] = time.perf_counter() - t
    timings["total"] = sum(timings.values())
    n_comp, _ = graph.components(graph.edge_graph(skin.points, graph.unique_edges(skin.triangles, skin.n_points)))
    in_tri = np.zeros(g, bool)
    in_tri[tris.ravel()] = True
    return StyleMesh(method="legacy", roots=snapped, root_tri=root_tri, root_bary=root_bary, used=used,
                     dropped=dropped, triangles=tris, edges=edges, loose_edges=np.zeros((0, 2), np.int64),
                     lone_guides=lone, vertex_cell=cell, n_components=n_comp, islands_without_guides=[],
                     prims=prims, ring_ptr=ptr, ring_prims=ring, spacing=spacing, timings=timings,
                     stats={"guides_without_triangles": int((used & ~in_tri).sum())})
