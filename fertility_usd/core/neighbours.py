"""Nearest neighbours within one small point set (guide roots): k-th neighbour distances.

The compiled kernel searches a uniform grid; without it, scipy's k-d tree answers. Both give
the same distances bit for bit (the same sum of squares, then the square root), so the kernel
only saves the tree's cost and its module's import (~0.1 s at every start of a groom).
"""

from __future__ import annotations

import numpy as np

from fertility_usd.core import native
from fertility_usd.core.threads import run_blocks, worker_count

native.declare("fu_kth_distance", native.c_int64, native.c_void_p, native.c_int64, native.c_int64, native.c_void_p,
               native.c_void_p, native.c_double, native.c_void_p, native.c_void_p, native.c_int64, native.c_int64,
               native.c_void_p)

#: rows per block of the compiled search (two blocks run at once)
_BLOCK = 4096


def kth_distance(points, k: int, *, threads: int | None = None) -> np.ndarray:
    """``(n,)`` distance from each point to its ``k``-th nearest *other* point.

    Parameters
    ----------
    points : (n, 3) array_like of float, finite
    k : int >= 1
        The point itself counts as its own nearest, at distance 0 (so a duplicate of it is at
        distance 0 too): the value is the ``(k + 1)``-th smallest distance to all ``n`` points,
        what ``cKDTree(points).query(points, k=k + 1)[0][:, k]`` gives. ``inf`` when ``n <= k``.
    """
    p = np.ascontiguousarray(points, np.float64).reshape(-1, 3)
    n = p.shape[0]
    k = int(k)
    if k < 1:
        raise ValueError(f"kth_distance: k must be >= 1, found {k}")
    if n == 0:
        return np.zeros(0)
    if n <= k:
        return np.full(n, np.inf)
    lib = native.library()
    if lib is None:
        return _kth_distance_tree(p, k)
    return _kth_distance_grid(lib, p, k, threads)


def _kth_distance_tree(p: np.ndarray, k: int) -> np.ndarray:
    from scipy.spatial import cKDTree

    d, _ = cKDTree(p).query(p, k=k + 1)
    return np.ascontiguousarray(d.reshape(p.shape[0], k + 1)[:, k])


def _kth_distance_grid(lib, p: np.ndarray, k: int, threads) -> np.ndarray:
    n = p.shape[0]
    lo = p.min(axis=0)
    extent = np.maximum(p.max(axis=0) - lo, 0.0)
    # about two points a cell if they filled the box's volume; roots lie on a surface, so the
    # occupied cells hold more, and the shells stop after one or two rings
    volume = float(np.prod(np.maximum(extent, extent.max() * 1e-3 + 1e-300)))
    size = max((volume * 2.0 / n) ** (1.0 / 3.0), float(extent.max()) / 256.0, 1e-300)
    cells = np.minimum(np.floor(extent / size).astype(np.int64) + 1, 1 << 20)
    ijk = np.minimum(np.floor((p - lo) / size).astype(np.int64), cells - 1)
    np.maximum(ijk, 0, out=ijk)
    cell = (ijk[:, 0] * cells[1] + ijk[:, 1]) * cells[2] + ijk[:, 2]
    n_cells = int(cells.prod())
    if n_cells > 8 * n + 64:  # a box far from cube-shaped: too many empty cells; the tree is fine there
        return _kth_distance_tree(p, k)
    order = np.argsort(cell, kind="stable").astype(np.int64)
    start = np.zeros(n_cells + 1, np.int64)
    np.cumsum(np.bincount(cell, minlength=n_cells), out=start[1:])
    out = np.empty(n)
    cells_c, lo_c = np.ascontiguousarray(cells), np.ascontiguousarray(lo)
    args = (native.ptr(p, np.float64), n, k, native.ptr(cells_c, np.int64), native.ptr(lo_c, np.float64), size,
            native.ptr(start, np.int64), native.ptr(order, np.int64))

    def work(s):
        if lib.fu_kth_distance(*args, s, min(s + _BLOCK, n), native.ptr(out, np.float64)) != 0:
            raise MemoryError("kth_distance: out of memory")

    run_blocks(work, range(0, n, _BLOCK), threads or worker_count())
    return out
