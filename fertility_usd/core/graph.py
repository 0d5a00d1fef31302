"""The skin's edge graph: a symmetric CSR matrix of edge lengths, and its islands.

The matrix is an :class:`EdgeGraph`: the three arrays of a ``scipy.sparse.csr_matrix`` and
nothing else, since the kernels only read them; :func:`as_scipy` gives scipy's matrix (no copy)
to the code that calls scipy. A groom so never imports ``scipy.sparse``, whose import costs
~0.07 s of a run's start and starts a subprocess (numpy.testing runs ``lscpu`` on import).

Built by sorting packed ``int64`` keys (``row << b | col``) instead of ``np.unique(axis=0)`` or a
COO->CSR conversion: the packed sort is ~50x faster on millions of edges, and it removes
duplicate edges instead of *summing* their lengths the way a COO->CSR conversion would. Keys
are packed and unpacked with shifts and masks: integer division costs several times more.
"""

from __future__ import annotations

import threading

import numpy as np

from fertility_usd.core import native

native.declare("fu_csr_layout", native.c_int64, native.c_void_p, native.c_int64, native.c_int64, native.c_void_p,
               native.c_void_p, native.c_int64, native.c_void_p)
native.declare("fu_edges_from_half_edges", native.c_int64, native.c_void_p, native.c_int64, native.c_int64,
               native.c_void_p)
native.declare("fu_edge_lengths", native.c_double, native.c_void_p, native.c_void_p, native.c_int64, native.c_int64,
               native.c_void_p)

#: edges per block of the compiled edge lengths (two blocks run at once)
_LENGTH_BLOCK = 1 << 18
native.declare("fu_csr_insert_indptr", None, native.c_int64, native.c_int64, native.c_void_p, native.c_int64,
               native.c_int64, native.c_void_p, native.c_void_p, native.c_int64)
native.declare("fu_csr_insert_rows", None, native.c_int64, native.c_void_p, native.c_void_p, native.c_int64,
               native.c_void_p, native.c_void_p, native.c_int64, native.c_void_p, native.c_void_p, native.c_void_p, native.c_void_p,
               native.c_void_p, native.c_int64, native.c_void_p, native.c_int64, native.c_int64)
native.declare("fu_take_f64", None, native.c_void_p, native.c_void_p, native.c_int64, native.c_int64, native.c_void_p)
native.declare("fu_sorted_half_edges", native.c_int64, native.c_void_p, native.c_int64, native.c_int64,
               native.c_int64, native.c_void_p)


_INT32_MAX = np.iinfo(np.int32).max


def _index_dtype(n: int, *arrays) -> np.dtype:
    """scipy's choice of index type for a CSR matrix of ``n`` rows and columns built from
    ``arrays`` (``get_index_dtype(..., check_contents=True)``): int32 when every value fits."""
    if n > _INT32_MAX:
        return np.dtype(np.int64)
    for a in arrays:
        if np.can_cast(a.dtype, np.int32) or a.size == 0:
            continue
        if np.issubdtype(a.dtype, np.integer) and a.min() >= -_INT32_MAX - 1 and a.max() <= _INT32_MAX:
            continue
        return np.dtype(np.int64)
    return np.dtype(np.int32)


class EdgeGraph:
    """A square sparse matrix in compressed rows, as ``scipy.sparse.csr_matrix((data, indices,
    indptr), shape)`` holds it (the same index type, arrays not copied when already of it).

    Attributes
    ----------
    indptr : (V + 1,) int32 or int64, row ``i``'s entries are ``indptr[i]:indptr[i + 1]``
    indices : (nnz,) same type, the column of each entry
    data : (nnz,) float64, the edge lengths
    shape : (V, V)
    """

    format = "csr"
    __slots__ = ("indptr", "indices", "data", "shape")

    def __init__(self, data, indices, indptr, shape):
        n = int(shape[0])
        if int(shape[1]) != n:
            raise ValueError(f"EdgeGraph: the matrix must be square, found shape {tuple(shape)}")
        indices, indptr = np.asarray(indices), np.asarray(indptr)
        dt = _index_dtype(n, indices, indptr)
        self.indices = indices.astype(dt, copy=False)
        self.indptr = indptr.astype(dt, copy=False)
        self.data = np.asarray(data)
        self.shape = (n, n)
        if self.indptr.shape != (n + 1,) or self.indices.shape != self.data.shape or self.indices.ndim != 1:
            raise ValueError(f"EdgeGraph: indptr {self.indptr.shape}, indices {self.indices.shape} and data "
                             f"{self.data.shape} do not make a CSR matrix of {n} rows")

    @property
    def nnz(self) -> int:
        return int(self.indptr[-1])

    def __repr__(self) -> str:
        return f"EdgeGraph(shape={self.shape}, nnz={self.nnz})"


def as_scipy(graph):
    """``graph`` as a ``scipy.sparse.csr_matrix`` sharing its arrays (a scipy matrix as it is)."""
    if not isinstance(graph, EdgeGraph):
        return graph
    from scipy.sparse import csr_matrix

    return csr_matrix((graph.data, graph.indices, graph.indptr), shape=graph.shape, copy=False)


def _bits(n: int) -> int:
    """Bits that hold every id below ``n``."""
    return max(1, int(n - 1).bit_length())


def _edge_lengths(points: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """``(E,)`` Euclidean length of every edge ``(lo[i], hi[i])``.

    From coordinate columns: 1-D gathers and sums beat ``(E, 3)`` row gathers and einsum.
    """
    length = np.zeros(lo.shape[0])
    for column in np.asarray(points, np.float64).T:
        d = column[lo] - column[hi]
        d *= d
        length += d
    return np.sqrt(length, out=length)


def unique_edges(triangles: np.ndarray, n_points: int) -> np.ndarray:
    """``(E, 2)`` int64 undirected edges ``(lo, hi)`` of ``(T, 3)`` triangles, sorted, no repeats."""
    tri = np.asarray(triangles, dtype=np.int64)
    nxt = np.empty_like(tri)  # each corner's successor: the other end of its edge
    nxt[:, :2] = tri[:, 1:]
    nxt[:, 2] = tri[:, 0]
    a, b = tri.ravel(), nxt.ravel()
    lo = np.minimum(a, b)
    hi = np.maximum(a, b, out=b)
    sh = _bits(n_points)
    if 2 * sh <= 63:  # (lo << sh) | hi: shifts and masks unpack it, no integer division
        key = np.left_shift(lo, sh, out=lo)
        key |= hi
    else:
        key = lo * n_points + hi
    key.sort()
    if key.size:
        key = key[np.concatenate(([True], key[1:] != key[:-1]))]
    if 2 * sh <= 63:
        return np.stack([key >> sh, key & ((1 << sh) - 1)], axis=1)
    lo = key // n_points
    return np.stack([lo, key - lo * n_points], axis=1)


def sorted_half_edges(triangles: np.ndarray, n_points: int):
    """Every half-edge ``a -> b`` (corner k to corner k+1, ``a != b``) of ``(T, 3)`` triangles as
    one sorted ``int64`` key ``((min << sh) | max) << 1 | (a < b)``: ``(keys (K,), sh)``, or
    None when ``2 sh + 1`` bits do not fit in 63.

    The keys of one undirected edge are adjacent and differ in the lowest bit at most: the
    edge list (:func:`edges_from_half_edges`) and the topology counts (``core.topology``)
    both come out of this one sort.
    """
    tri = np.asarray(triangles, dtype=np.int64)
    sh = _bits(n_points)
    if 2 * sh + 1 > 63:
        return None
    T = tri.shape[0]
    key = np.empty(3 * T, np.int64)
    lib = native.library()
    if lib is not None:  # the same keys, sorted by the kernel (a sorted array of integers is one array)
        tri = np.ascontiguousarray(tri)
        n = lib.fu_sorted_half_edges(native.ptr(tri, np.int64), T, int(n_points), sh, key.ctypes.data)
        if n == -1:
            raise MemoryError(f"no memory to sort the {3 * T} half-edges of {T} triangles")
        if n >= 0:  # else corners out of range: numpy's keys below
            return (key if n == key.size else key[:n].copy()), sh
    real = np.ones(3 * T, bool)
    for k in range(3):  # in place, column by column: few big temporaries
        a, b = tri[:, k], tri[:, (k + 1) % 3]
        seg = key[k * T:(k + 1) * T]
        np.minimum(a, b, out=seg)
        seg <<= sh
        seg |= np.maximum(a, b)
        seg <<= 1
        seg |= a < b
        np.not_equal(a, b, out=real[k * T:(k + 1) * T])
    if not real.all():
        key = key[real]
    key.sort()
    return key, sh


def edges_from_half_edges(keys: np.ndarray, sh: int, triangles: np.ndarray) -> np.ndarray:
    """:func:`unique_edges` of ``triangles`` from their :func:`sorted_half_edges` ``keys``
    (the same array: a corner repeated in a triangle gives its self-loop edge ``(a, a)`` too)."""
    tri = np.asarray(triangles, dtype=np.int64)
    lib = native.library()
    if lib is not None and not _has_loops(tri):
        k = np.ascontiguousarray(keys, np.int64)
        # counted first, then written: the (E, 2) array made at its size (no copy of ~24 MB)
        out = np.empty((lib.fu_edges_from_half_edges(native.ptr(k, np.int64), k.size, sh, None), 2), np.int64)
        lib.fu_edges_from_half_edges(native.ptr(k, np.int64), k.size, sh, native.ptr(out, np.int64))
        return out
    e = keys >> 1
    if e.size:
        e = e[np.concatenate(([True], e[1:] != e[:-1]))]
    loops = []
    for k in range(3):
        a, b = tri[:, k], tri[:, (k + 1) % 3]
        same = a == b
        if same.any():
            loops.append(a[same])
    if loops:
        loop = np.unique(np.concatenate(loops))
        loop = (loop << sh) | loop
        e = np.insert(e, np.searchsorted(e, loop), loop)
    return np.stack([e >> sh, e & ((1 << sh) - 1)], axis=1)


def _has_loops(tri: np.ndarray) -> bool:
    """Whether a triangle repeats a corner (its self-loop edges need the numpy path)."""
    return bool(((tri[:, 0] == tri[:, 1]) | (tri[:, 1] == tri[:, 2]) | (tri[:, 2] == tri[:, 0])).any())


def share_half_edges(skin, users=("edges", "topology")) -> None:
    """Announce that ``users`` of ``skin``'s :func:`sorted_half_edges` (the style mesh's edge
    graph, ``"edges"``, and ``core.topology``, ``"topology"``) will ask for them, typically at
    the same time on different threads: the first to ask sorts, the others wait for it (a lock
    in the skin's cache) instead of sorting the same keys again, and the keys are dropped once
    every user announced has released them. Without an announcement each user sorts its own.
    """
    cache = skin._cache
    with cache.setdefault("half_edges_lock", threading.Lock()):
        cache["half_edges_users"] = set(users)


def skin_half_edges(skin):
    """:func:`sorted_half_edges` of ``skin``'s triangles: shared when announced
    (:func:`share_half_edges`), else made for this call alone."""
    cache = skin._cache
    lock = cache.get("half_edges_lock")
    if lock is None:
        return sorted_half_edges(skin.triangles, skin.n_points)
    with lock:
        if not cache.get("half_edges_users"):
            return sorted_half_edges(skin.triangles, skin.n_points)
        if "half_edges" not in cache:
            cache["half_edges"] = sorted_half_edges(skin.triangles, skin.n_points)
        return cache["half_edges"]


def release_half_edges(skin, user: str) -> None:
    """``user`` is done with :func:`skin_half_edges`; the shared keys go with the last user."""
    cache = skin._cache
    lock = cache.get("half_edges_lock")
    if lock is None:
        return
    with lock:
        users = cache.get("half_edges_users")
        if users:
            users.discard(user)
            if not users:
                cache.pop("half_edges", None)


def skin_unique_edges(skin) -> np.ndarray:
    """:func:`unique_edges` of ``skin``'s triangles, through the shared :func:`skin_half_edges`."""
    he = skin_half_edges(skin)
    try:
        if he is None:
            return unique_edges(skin.triangles, skin.n_points)
        return edges_from_half_edges(he[0], he[1], skin.triangles)
    finally:
        release_half_edges(skin, "edges")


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


def edge_graph(points: np.ndarray, edges: np.ndarray, *, assume_unique: bool = False) -> EdgeGraph:
    """Symmetric ``(V, V)`` CSR matrix with the Euclidean length of every edge.

    ``edges`` is ``(E, 2)``; repeated edges are kept once (``assume_unique``: the caller passes
    :func:`unique_edges` output, sorted ``(lo, hi)`` pairs without repeats). Zero-length edges (duplicate points)
    get a tiny positive length, because csgraph reads an explicit 0 as "no edge" in places.
    Lengths are computed once per undirected edge; the two directions are ordered by one sort of
    packed keys ``row << (b + c) | col << b | edge`` (no argsort, no gather of 3D points per
    direction), which keeps the build near the cost of two integer sorts. The two halves,
    :func:`csr_layout` (integers only) and :func:`edge_lengths`, can run on different threads.
    """
    n = points.shape[0]
    und = np.asarray(edges, np.int64) if assume_unique else _dedupe_pairs(edges, n)
    return graph_from_layout(csr_layout(und, n), edge_lengths(points, und))


def edge_lengths(points: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """``(E,)`` length of every ``(E, 2)`` edge, zero floored to a tiny positive value (see :func:`edge_graph`)."""
    lib = native.library()
    if lib is not None and edges.shape[0]:
        length, top = _edge_lengths_compiled(lib, points, edges)
    else:
        length = _edge_lengths(points, edges[:, 0], edges[:, 1])
        top = float(length.max(initial=0.0))
    tiny = max(top * 1e-12, 1e-300)
    return np.maximum(length, tiny, out=length)


def _edge_lengths_compiled(lib, points, edges):
    """:func:`_edge_lengths` (bit for bit) and its largest value, in blocks on the worker threads."""
    from fertility_usd.core.threads import run_blocks

    p = np.ascontiguousarray(points, np.float64)
    e = np.ascontiguousarray(edges, np.int64)
    m = e.shape[0]
    out = np.empty(m)
    tops = {}

    def work(s):
        tops[s] = lib.fu_edge_lengths(native.ptr(p, np.float64), native.ptr(e, np.int64), s, min(s + _LENGTH_BLOCK, m),
                                      native.ptr(out, np.float64))

    run_blocks(work, range(0, m, _LENGTH_BLOCK))
    return out, max(tops.values())


def csr_layout(edges: np.ndarray, n: int):
    """Where every edge goes in the symmetric CSR matrix, from the ``(E, 2)`` unique edges alone.

    Returns ``(indptr (n+1,), cols (2E,), entry_edge (2E,))``: entry ``i`` of the matrix is
    edge ``entry_edge[i]``, in column ``cols[i]``.

    Edges sorted by ``(lo, hi)`` with ``lo <= hi`` (what :func:`unique_edges` gives) take the
    half-sort path: row ``r`` holds first the edges ``(lo, r)`` (columns below ``r``), then the
    edges ``(r, hi)`` (columns above it, already in order in the list), so only the first kind
    needs sorting, by ``(hi, lo)``: one sort of ``E`` keys instead of ``2E`` (~0.1 s less on a
    1M-triangle skin), the same matrix.
    """
    lo, hi = edges[:, 0], edges[:, 1]
    m = edges.shape[0]
    eb = max(1, int(m).bit_length())
    cb = _bits(n)
    index_dtype = np.int32 if 2 * m < 2**31 and n < 2**31 else np.int64
    lib = native.library()
    if lib is not None and m:
        # one counting pass instead of the sort of the (hi, lo) keys: the same three arrays
        e = np.ascontiguousarray(edges, np.int64)
        indptr = np.empty(n + 1, np.int64)
        cols = np.empty(2 * m, index_dtype)
        entry_edge = np.empty(2 * m, np.int64)
        status = lib.fu_csr_layout(native.ptr(e, np.int64), m, n, native.ptr(indptr, np.int64), cols.ctypes.data,
                                   int(index_dtype == np.int32), native.ptr(entry_edge, np.int64))
        if status < 0:
            raise MemoryError(f"no memory for the edge graph of {m} edges")
        if status == 0:
            return indptr.astype(index_dtype), cols, entry_edge
    if 2 * cb + eb <= 63 and m and _sorted_pairs(lo, hi, cb):
        up = np.bincount(lo, minlength=n)             # entries (lo, hi): columns above the row
        down = np.bincount(hi, minlength=n)           # entries (hi, lo): columns below the row
        indptr = np.zeros(n + 1, np.int64)
        np.cumsum(up + down, out=indptr[1:])
        cols = np.empty(2 * m, index_dtype)
        entry_edge = np.empty(2 * m, np.int64)
        eid = np.arange(m, dtype=np.int64)
        # (lo, hi) entries keep the list's order: each row's run starts after its lower columns
        start_up = np.cumsum(up) - up
        at = indptr[:-1] + down - start_up
        pos = at[lo] + eid
        cols[pos] = hi
        entry_edge[pos] = eid
        # (hi, lo) entries: sorted by (hi, lo) through packed keys (hi, lo, edge id)
        key = (hi << (cb + eb)) | (lo << eb)
        key |= eid
        key.sort()
        row = key >> (cb + eb)
        start_down = np.cumsum(down) - down
        pos = indptr[row] - start_down[row] + eid
        cols[pos] = (key >> eb) & ((1 << cb) - 1)
        entry_edge[pos] = key & ((1 << eb) - 1)
        return indptr.astype(index_dtype), cols, entry_edge
    if 2 * cb + eb > 63:  # too big to pack: fall back to argsort
        rows = np.concatenate([lo, hi])
        cols = np.concatenate([hi, lo])
        order = np.lexsort((cols, rows))
        rows, cols = rows[order], cols[order]
        entry_edge = np.concatenate([np.arange(m), np.arange(m)])[order]
    else:
        # (row, col, edge id) packed by shifts, one sort orders both directions of every edge
        eid = np.arange(m, dtype=np.int64)
        key = np.empty(2 * m, np.int64)
        np.bitwise_or((lo << (cb + eb)) | (hi << eb), eid, out=key[:m])
        np.bitwise_or((hi << (cb + eb)) | (lo << eb), eid, out=key[m:])
        key.sort()
        entry_edge = key & ((1 << eb) - 1)
        cols = (key >> eb) & ((1 << cb) - 1)
        rows = key >> (cb + eb)
    indptr = np.zeros(n + 1, np.int64)
    np.cumsum(np.bincount(rows, minlength=n), out=indptr[1:])
    return indptr.astype(index_dtype), cols.astype(index_dtype), entry_edge


def _sorted_pairs(lo: np.ndarray, hi: np.ndarray, cb: int) -> bool:
    """``lo <= hi`` everywhere and the pairs strictly increasing in ``(lo, hi)`` order."""
    if not (lo <= hi).all():
        return False
    key = (lo << cb) | hi
    return bool((key[1:] > key[:-1]).all())


def graph_from_layout(layout, length: np.ndarray) -> EdgeGraph:
    """The CSR matrix of :func:`csr_layout` with the edges' ``(E,)`` lengths filled in."""
    indptr, cols, entry_edge = layout
    n = indptr.shape[0] - 1
    lib = native.library()
    if (lib is not None and entry_edge.size >= 2 * _LENGTH_BLOCK and length.dtype == np.float64
            and entry_edge.dtype == np.int64 and length.flags.c_contiguous and entry_edge.flags.c_contiguous):
        # the gather of 2E lengths, in blocks on the worker threads (the constructor itself is cheap)
        from fertility_usd.core.threads import run_blocks

        data = np.empty(entry_edge.size)
        m = entry_edge.size

        def work(s):
            lib.fu_take_f64(native.ptr(length, np.float64), native.ptr(entry_edge, np.int64), s,
                            min(s + 2 * _LENGTH_BLOCK, m), native.ptr(data, np.float64))

        run_blocks(work, range(0, m, 2 * _LENGTH_BLOCK))
        return EdgeGraph(data, cols, indptr, (n, n))
    return EdgeGraph(length[entry_edge], cols, indptr, (n, n))


def add_vertex_edges(edges: np.ndarray, graph, points: np.ndarray, new_edges: np.ndarray, *,
                     merged: bool = True, data_max: float | None = None):
    """The edge list and graph of a mesh after new vertices were added, without rebuilding.

    Parameters
    ----------
    edges : (E, 2) int64, :func:`unique_edges` of the mesh before (sorted ``(lo, hi)``)
    graph : (V, V) EdgeGraph (or scipy CSR matrix), :func:`edge_graph` of those edges
    points : (V + R, 3) float, the points after: the old ones first, then the new
    new_edges : (K, 2) int, edges that touch at least one new vertex (id >= V); repeats allowed

    merged : bool
        False: return only the new edges (deduplicated, sorted) instead of the merged list, for
        callers that can work on the two lists apart (it saves copying every old edge).
    data_max : float, optional
        ``graph.data.max()``, when the caller keeps it (a graph given again and again).

    Returns
    -------
    edges : (E + K', 2) int64, sorted like :func:`unique_edges` of the new mesh (``merged``), or
        the ``(K', 2)`` new edges alone
    graph : (V + R, V + R) EdgeGraph, equal to :func:`edge_graph` of all the edges

    A new edge's high end is a new vertex, greater than every old id, so it sorts after the old
    edges of its low end, and in the CSR it goes at the end of its rows: both are insertions,
    not sorts, which is what makes this cheaper than building the refined graph anew.
    """
    n_old = graph.shape[0]
    old_max = graph.data.max(initial=0.0) if data_max is None else data_max
    edges, rows, cols, w = _new_entries(edges, n_old, points, new_edges, merged, old_max)
    n = points.shape[0]
    nnz = graph.indptr[-1]
    index_dtype = np.int32 if nnz + rows.size < 2**31 and n < 2**31 else np.int64
    lib = native.library()
    if (lib is not None and graph.indptr.dtype == graph.indices.dtype and graph.indptr.dtype in (np.int32, np.int64)
            and graph.format == "csr"):
        return edges, _grow_compiled(lib, n_old, n, graph.indptr, graph.indices, graph.data, None, rows, cols, w,
                                     index_dtype)
    indptr_old = np.concatenate([graph.indptr.astype(np.int64), np.full(n - n_old, nnz, np.int64)])
    # an old row's new neighbours are new vertices (larger ids): appended at its end keeps it sorted
    at = indptr_old[rows + 1]
    indices = np.insert(graph.indices.astype(index_dtype, copy=False), at, cols.astype(index_dtype))
    data = np.insert(graph.data, at, w)
    indptr = indptr_old + np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=n))])
    return edges, EdgeGraph(data, indices, indptr.astype(index_dtype), (n, n))


def add_vertex_edges_to_layout(edges: np.ndarray, layout, lengths: np.ndarray, points: np.ndarray,
                               new_edges: np.ndarray):
    """``add_vertex_edges(edges, graph_from_layout(layout, lengths), points, new_edges, merged=False)``:
    the same new edges and matrix; compiled, without the matrix in between (the old entries'
    lengths go straight from ``lengths (E,)`` into the grown matrix, one pass instead of two)."""
    lib = native.library()
    indptr0, cols0, entry = layout
    if (lib is None or indptr0.dtype != cols0.dtype or indptr0.dtype not in (np.int32, np.int64)
            or entry.dtype != np.int64 or lengths.dtype != np.float64):
        return add_vertex_edges(edges, graph_from_layout(layout, lengths), points, new_edges, merged=False)
    n_old = indptr0.shape[0] - 1
    # graph_from_layout's data are these lengths, each edge twice: the same largest value
    new, rows, cols, w = _new_entries(edges, n_old, points, new_edges, False, lengths.max(initial=0.0))
    n = points.shape[0]
    nnz = int(indptr0[-1])
    index_dtype = np.int32 if nnz + rows.size < 2**31 and n < 2**31 else np.int64
    return new, _grow_compiled(lib, n_old, n, indptr0, cols0, lengths, entry, rows, cols, w, index_dtype)


def _new_entries(edges, n_old, points, new_edges, merged, old_max):
    """:func:`add_vertex_edges`' edge list and its new CSR entries ``(rows, cols, w)``, sorted by
    ``(row, col)``."""
    n = points.shape[0]
    ne = np.asarray(new_edges, np.int64).reshape(-1, 2)
    ne = _dedupe_pairs(ne, n) if ne.size else ne
    if ne.size and int(ne[:, 1].min()) < n_old:
        raise ValueError("add_vertex_edges: every new edge must touch a new vertex")
    if merged:
        pos = np.searchsorted(edges[:, 0], ne[:, 0], side="right")
        edges = np.insert(edges, pos, ne, axis=0)
    else:
        edges = ne
    lo, hi = ne[:, 0], ne[:, 1]
    length = _edge_lengths(points, lo, hi)
    # the floor edge_graph gives zero-length edges (the longest edge is an old one: a new edge
    # lies inside an old triangle)
    tiny = max(float(max(old_max, length.max(initial=0.0))) * 1e-12, 1e-300)
    np.maximum(length, tiny, out=length)
    rows = np.concatenate([lo, hi])
    cols = np.concatenate([hi, lo])
    order = np.argsort(rows * n + cols, kind="stable")
    return edges, rows[order], cols[order], np.concatenate([length, length])[order]


def _grow_compiled(lib, n_old, n, old_ptr, old_ind, old_data, entry, rows, cols, w, index_dtype) -> EdgeGraph:
    """The old CSR with the sorted entries ``(rows, cols, w)`` at the ends of their rows, as
    :func:`add_vertex_edges`' ``np.insert`` places them; old entry ``j``'s value is
    ``old_data[entry[j]]`` when ``entry`` is given, else ``old_data[j]``."""
    from fertility_usd.core.threads import run_blocks

    old_ptr, old_ind = np.ascontiguousarray(old_ptr), np.ascontiguousarray(old_ind)
    old_data = np.ascontiguousarray(old_data, np.float64)
    entry = None if entry is None else np.ascontiguousarray(entry, np.int64)
    rows, cols, w = (np.ascontiguousarray(x, t) for x, t in ((rows, np.int64), (cols, np.int64), (w, np.float64)))
    nnz = int(old_ptr[-1])
    indptr = np.empty(n + 1, index_dtype)
    indices = np.empty(nnz + rows.size, index_dtype)
    data = np.empty(nnz + rows.size, np.float64)
    isz, osz = old_ptr.dtype.itemsize, indptr.dtype.itemsize
    lib.fu_csr_insert_indptr(n_old, n, native.ptr(old_ptr, old_ptr.dtype), isz, rows.size,
                             native.ptr(rows, np.int64), indptr.ctypes.data, osz)
    entry_ptr = None if entry is None else native.ptr(entry, np.int64)
    # two blocks of rows on the worker threads, each writing its own entries (one when small)
    step = max(1, -(-n // 2)) if nnz + rows.size >= 1 << 16 else max(n, 1)

    def work(r0):
        lib.fu_csr_insert_rows(n_old, native.ptr(old_ptr, old_ptr.dtype), native.ptr(old_ind, old_ind.dtype), isz,
                               native.ptr(old_data, np.float64), entry_ptr, rows.size, native.ptr(rows, np.int64),
                               native.ptr(cols, np.int64), native.ptr(w, np.float64), indptr.ctypes.data,
                               indices.ctypes.data, osz, native.ptr(data, np.float64), r0, min(n, r0 + step))

    run_blocks(work, range(0, n, step))
    return EdgeGraph(data, indices, indptr, (n, n))


def component_roots(n: int, edges: np.ndarray) -> np.ndarray:
    """``(n,)`` for every node of the undirected graph ``edges (E, 2)``, the least node of its
    connected component (so two nodes share a component exactly when their values agree).

    Hooking on least roots, then pointer jumping, until every edge joins equal roots: a few
    whole-array passes, for the small graphs (guides) where scipy's csgraph module would cost
    more to import than the search.
    """
    root = np.arange(int(n), dtype=np.int64)
    e = np.asarray(edges, np.int64).reshape(-1, 2)
    if e.size == 0 or n == 0:
        return root
    a, b = e[:, 0], e[:, 1]
    while True:
        ra, rb = root[a], root[b]
        differ = ra != rb
        if not differ.any():
            return root
        lo = np.minimum(ra[differ], rb[differ])
        np.minimum.at(root, ra[differ], lo)
        np.minimum.at(root, rb[differ], lo)
        while True:  # every node to its root's root, until each points at a root
            jumped = root[root]
            if np.array_equal(jumped, root):
                break
            root = jumped


def components(graph) -> tuple[int, np.ndarray]:
    """Connected components (islands) of an EdgeGraph or scipy matrix: ``(count, label (V,))``."""
    from scipy.sparse.csgraph import connected_components  # (its module costs ~0.06 s to import)

    count, label = connected_components(as_scipy(graph), directed=False)
    return int(count), label.astype(np.int64)
