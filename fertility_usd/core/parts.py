"""Parts: a groom's hairs cut into spatially coherent runs of at most ``hairs_per_part`` hairs.

The hairs of a groom are put in one order that depends on the skin and the per-triangle hair
counts only: triangles in the order of the Morton (Z-order) key of a point of each (its first
corner, quantised to 10 bits per axis over the bounds of those points; ties by triangle number), and inside a triangle by
sample index ``j`` (a groom of one part keeps the triangles in their own order: no sort, and
the skin's order is the one its gathers run fastest in). A part is a run of consecutive hairs
in that order: with ``H`` hairs and at
most ``N`` per part there are ``P = ceil(H / N)`` parts and part ``p`` holds hairs
``[p * H // P, (p + 1) * H // P)`` (equal sizes within one hair). So neighbouring hairs share a part and a
part's extent is tight (a Z-order run covers a few compact boxes), a hair's id and root (``j``
and its triangle) never depend on ``N``, and changing ``N`` only regroups the same hairs.

Memory: the plan holds a few ``(T,)`` arrays; one part's ``(triangle, j)`` pairs are made on
demand (:func:`part_hairs`), so no array as long as the whole groom is ever built.

Proxy hairs are chosen by a hash of the hair id (:func:`proxy_mask`), never by position, so the
proxy holds the same hairs whatever the split.
"""

from __future__ import annotations

from dataclasses import dataclass

import ctypes

import numpy as np

from fertility_usd.core import native
from fertility_usd.core.sampling import _native_values, hash_uniform, key_of, stream_key

native.declare("fu_hash_below", None, ctypes.c_uint64, native.c_void_p, native.c_int64, native.c_double,
               native.c_void_p)
native.declare("fu_part_hairs", None, native.c_void_p, native.c_void_p, native.c_int64, native.c_int64,
               native.c_int64, native.c_int64, native.c_void_p, native.c_void_p)
native.declare("fu_morton_keys", None, native.c_void_p, native.c_int64, native.c_void_p, native.c_void_p,
               native.c_void_p)
native.declare("fu_sort_keys", native.c_int64, native.c_void_p, native.c_int64, native.c_int64, native.c_int64)

#: default hairs per part, 2**20 (1,048,576): at 16 points 16.8M points (201 MB of float3), a
#: fifth of Storm's 1 GiB buffer cap (~89M float3 points per prim), and few enough parts for a
#: 10M-hair groom (10) that renderers can sync them in parallel; capped by DEFAULT_POINTS_PER_PART
DEFAULT_HAIRS_PER_PART = 1 << 20
#: default ceiling on the points of one part (2**24), for long hairs (64 points: 262,144 hairs)
DEFAULT_POINTS_PER_PART = 1 << 24
#: the fewest hairs a part is cut to by the points ceiling: with fewer, a groom of a million
#: hairs would be hundreds of payload files, each a prim a renderer syncs on its own
MIN_HAIRS_PER_PART = 1 << 12
#: the most points a hair may have, DEFAULT_POINTS_PER_PART / MIN_HAIRS_PER_PART (4096): far
#: over any groom's (6-64 points, a few hundred for long curly hair); a --cvs typo is refused
#: before any work instead of writing gigabytes of hairs
MAX_POINTS_PER_HAIR = DEFAULT_POINTS_PER_PART // MIN_HAIRS_PER_PART
#: the proxy holds this share of the hairs, and at most PROXY_MAX_HAIRS of them
PROXY_SHARE = 0.1
PROXY_MAX_HAIRS = 100_000

def default_hairs_per_part(points_per_curve: int) -> int:
    """:data:`DEFAULT_HAIRS_PER_PART`, fewer for long hairs (at most :data:`DEFAULT_POINTS_PER_PART` points)."""
    return max(1, min(DEFAULT_HAIRS_PER_PART, DEFAULT_POINTS_PER_PART // max(int(points_per_curve), 1)))


_BITS = 10

#: the 10 bits of i spread to every third bit: a 30-bit Morton key is three lookups
_SPREAD = np.zeros(1 << _BITS, np.uint64)
for _b in range(_BITS):
    _SPREAD |= ((np.arange(1 << _BITS, dtype=np.uint64) >> np.uint64(_b)) & np.uint64(1)) << np.uint64(3 * _b)
del _b


def morton_keys(points: np.ndarray) -> np.ndarray:
    """``(Q,)`` uint64 30-bit Z-order keys of ``points (Q, 3)`` over their own bounding box
    (1024 cells per axis: plenty to cut a groom into parts; x is the most significant bit)."""
    p = np.asarray(points, np.float64).reshape(-1, 3)
    if p.shape[0] == 0:
        return np.zeros(0, np.uint64)
    # per column: numpy's axis-0 reduction over three columns is ~20x slower than three 1-D ones
    lo = np.array([p[:, k].min() for k in range(3)])
    hi = np.array([p[:, k].max() for k in range(3)])
    finite = None
    if not (np.isfinite(lo).all() and np.isfinite(hi).all()):  # rare: leave non-finite points at 0
        finite = np.isfinite(p).all(axis=1)
        lo = p[finite].min(axis=0) if finite.any() else np.zeros(3)
        hi = p[finite].max(axis=0) if finite.any() else np.ones(3)
    scale = float((1 << _BITS) - 1) / np.where(hi > lo, hi - lo, 1.0)
    lib = native.library()
    if lib is not None and finite is None:
        p = np.ascontiguousarray(p)
        lo, scale = np.ascontiguousarray(lo, np.float64), np.ascontiguousarray(scale, np.float64)
        key = np.empty(p.shape[0], np.uint64)
        lib.fu_morton_keys(native.ptr(p, np.float64), p.shape[0], native.ptr(lo, np.float64),
                           native.ptr(scale, np.float64), key.ctypes.data)
        return key
    q = p - lo
    q *= scale
    if finite is not None:
        q[~finite] = 0
    np.clip(q, 0, (1 << _BITS) - 1, out=q)
    qi = q.astype(np.intp)
    del q
    key = _SPREAD.take(qi[:, 0]) << np.uint64(2)
    key |= _SPREAD.take(qi[:, 1]) << np.uint64(1)
    key |= _SPREAD.take(qi[:, 2])
    return key


@dataclass(eq=False)
class PartPlan:
    """Where every part's hairs are, as runs of a triangle order.

    ``order (U,)`` int64: the triangles with hairs, in Z-order; ``counts (U,)`` their hairs;
    ``starts (U + 1,)`` int64 the first hair of each (cumulative); ``bounds (P + 1,)`` int64 the
    first hair of each part (``bounds[-1]`` = the total). An empty groom has one empty part.
    """

    order: np.ndarray
    counts: np.ndarray
    starts: np.ndarray
    bounds: np.ndarray
    hairs_per_part: int

    @property
    def n_parts(self) -> int:
        return int(self.bounds.size - 1)

    @property
    def total(self) -> int:
        return int(self.bounds[-1])

    def part_size(self, p: int) -> int:
        return int(self.bounds[p + 1] - self.bounds[p])


def plan_parts(centroids, counts: np.ndarray, hairs_per_part: int) -> PartPlan:
    """Cut the hairs of triangles with ``counts (T,)`` hairs at ``centroids (T, 3)`` into parts.

    Parameters
    ----------
    centroids : (T, 3) float, one point per triangle (the pipeline gives its first corner), or a
        function of no arguments that returns them: called only when there are several parts
        (a groom of one part keeps the triangle order and needs no points)
    counts : (T,) int, hairs of each triangle
    hairs_per_part : int >= 1

    Returns
    -------
    PartPlan
    """
    n = int(hairs_per_part)
    if n < 1:
        raise ValueError(f"hairs_per_part must be >= 1, got {hairs_per_part}")
    counts = np.asarray(counts, np.int64)
    has = np.flatnonzero(counts > 0)
    if int(counts[has].sum()) <= n:
        order = has  # one part: triangle order (no sort; the skin's own, gather-friendly, order)
    else:
        # (key, triangle) packed in one uint64 (30 + 32 bits): unique, so one plain sort gives
        # the order with ties by triangle number, the same on every platform
        points = centroids() if callable(centroids) else centroids
        packed = morton_keys(np.asarray(points)[has]) << np.uint64(32)
        del points
        packed |= has.astype(np.uint64)
        lib = native.library()
        if lib is None:
            packed.sort()
        # the triangle numbers (low 32 bits) ascend already: a stable sort on the keys alone
        elif lib.fu_sort_keys(native.ptr(packed.view(np.int64), np.int64), packed.size, 32, 30) < 0:
            raise MemoryError(f"no memory to sort the keys of {packed.size} triangles")
        order = (packed & np.uint64(0xFFFFFFFF)).astype(np.int64)
        del packed
    c = counts[order]
    starts = np.zeros(c.size + 1, np.int64)
    np.cumsum(c, out=starts[1:])
    total = int(starts[-1])
    n_parts = max(1, -(-total // n))
    # parts of equal size (within one hair), each at most n: no small last part
    bounds = np.arange(n_parts + 1, dtype=np.int64) * total // n_parts
    return PartPlan(order=order, counts=c, starts=starts, bounds=bounds, hairs_per_part=n)


def part_hairs(plan: PartPlan, p: int) -> tuple[np.ndarray, np.ndarray]:
    """``(tri (n,), j (n,))`` int64: triangle and sample index of every hair of part ``p``, in order."""
    a, b = int(plan.bounds[p]), int(plan.bounds[p + 1])
    if b <= a:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    first = int(np.searchsorted(plan.starts, a, side="right")) - 1
    last = int(np.searchsorted(plan.starts, b, side="left"))  # triangles first..last-1 overlap [a, b)
    lib = native.library()
    if lib is not None:
        tri, j = np.empty(b - a, np.int64), np.empty(b - a, np.int64)
        order = np.ascontiguousarray(plan.order, np.int64)
        starts = np.ascontiguousarray(plan.starts, np.int64)
        lib.fu_part_hairs(native.ptr(order, np.int64), native.ptr(starts, np.int64), first, last, a, b,
                          tri.ctypes.data, j.ctypes.data)
        return tri, j
    starts = plan.starts[first:last + 1]
    lo = np.maximum(starts[:-1], a)
    hi = np.minimum(starts[1:], b)
    n_each = hi - lo
    tri = np.repeat(plan.order[first:last], n_each)
    j = np.arange(a, b, dtype=np.int64) - np.repeat(starts[:-1], n_each)
    return tri, j


def proxy_mask(ids: np.ndarray, share: float) -> np.ndarray:
    """``(H,)`` bool: the hairs the proxy holds, by a hash of the id (``share`` of them on average)."""
    lib = native.library()
    v = _native_values(np.asarray(ids, np.int64)) if lib is not None else None
    if v is not None:
        out = np.empty(v.shape, bool)
        lib.fu_hash_below(stream_key(key_of("fertility.proxy")), native.ptr(v, np.int64), v.size, float(share),
                          out.ctypes.data)
        return out
    return hash_uniform(key_of("fertility.proxy"), np.asarray(ids, np.int64)) < float(share)


def proxy_share(total_hairs: int) -> float:
    """The proxy's share for a groom of ``total_hairs``: :data:`PROXY_SHARE`, at most
    :data:`PROXY_MAX_HAIRS` hairs on average (a small prim however large the groom)."""
    if total_hairs <= 0:
        return PROXY_SHARE
    return float(min(PROXY_SHARE, PROXY_MAX_HAIRS / float(total_hairs)))
