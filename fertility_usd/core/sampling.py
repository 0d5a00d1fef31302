"""Fur roots: area-weighted, seeded per triangle, with stable ids.

:func:`sample_roots` scatters roots over a triangulated skin (``core.skin.Skin``). Every random
value is a hash of ``(seed, triangle)`` (splitmix64 over uint64 arithmetic), never a draw from
a global stream, so what happens on one triangle does not depend on any other triangle's shape,
density or map.

Counts
    Triangle ``t`` expects ``e_t = density * area_t * map_t`` roots and gets
    ``n_t = floor(e_t + u_t)``, so ``E[n_t] = e_t`` and ``n_t`` never decreases when the density
    grows. The offsets ``u_t`` in ``[0, 1)`` are the golden-ratio sequence
    ``frac(s + k / phi)``, ``k = 0 .. T-1``, dealt to the triangles in the order of a hash of
    ``(seed, t)`` (``s`` hashed from the seed too). Each triangle's offset is as random as a
    hash, with no pattern over the mesh, but together the offsets are evenly spread, so the
    roundings cancel: the total lands within a few hairs of ``density * area`` on meshes of
    even triangles, where independent offsets would spread it by ``sqrt(sum p_t (1 - p_t))``
    (``p_t`` the fractional parts: up to ``sqrt(T) / 2`` hairs); on uneven ones the spread is
    about half that (0.3 hairs per triangle over 100 seeds: 2707 hairs on a 9024-triangle UV
    sphere spread by 0.8% instead of 1.4%, 5760 on a 19200-triangle cube sphere by 0.56%
    instead of 1.04%; ``benchmarks/count_spread.py``, tested in ``tests/test_sampling.py``). At
    3 hairs per triangle the total was within 0.25% for every one of those seeds.

Positions
    Sample ``j`` of triangle ``t`` is point ``j`` of the R2 (plastic-number Kronecker) sequence,
    shifted by a per-triangle Cranley-Patterson rotation hashed from ``(seed, t)``, mapped from
    the unit square onto the triangle area-uniformly (``b0 = 1 - sqrt(r1)``,
    ``b1 = sqrt(r1) (1 - r2)``, ``b2 = sqrt(r1) r2``). It does not depend on the density, so
    doubling the density keeps every existing hair (same id, same root) and only adds new ones,
    and the low-discrepancy sequence keeps the roots of one triangle evenly spread.

Ids
    ``id = j * T + t`` where ``T`` is the number of triangles. An id depends only on the skin's
    topology (its triangulation) and the sample index, never on positions, densities or maps:
    moving points (animation, sculpting), painting the density map or changing the density
    keeps the ids of the hairs that still exist. What changes ids: anything that changes the
    triangle count or triangle order -- adding/removing faces, changing a face's vertex count,
    re-ordering faces, changing ``holeIndices`` to a different face count (holes remove
    triangles) -- because ``T`` and ``t`` are baked into every id; such an edit is a new skin
    as far as hair identity is concerned. Ids are written as USD ``int[]``, so they must fit in
    int32: :func:`sample_roots` raises :class:`~fertility_usd.errors.InputError` otherwise.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
import zlib

import numpy as np

from fertility_usd.core import native
from fertility_usd.core.threads import run_blocks
from fertility_usd.errors import InputError, UsageError

_u64 = ctypes.c_uint64
native.declare("fu_hash_u64", None, _u64, native.c_void_p, native.c_int64, native.c_void_p)
native.declare("fu_hash_uniform", None, _u64, native.c_void_p, native.c_int64, native.c_void_p)
native.declare("fu_triangle_offsets", native.c_int64, _u64, native.c_int64, native.c_double, native.c_double,
               native.c_void_p)
native.declare("fu_triangle_counts", native.c_int64, native.c_void_p, native.c_void_p, native.c_int64,
               native.c_double, native.c_void_p)
native.declare("fu_sample_points", None, _u64, _u64, native.c_void_p, native.c_void_p, native.c_int64,
               native.c_int64, native.c_double, native.c_double, native.c_int64, native.c_void_p, native.c_void_p)

_M64 = np.uint64(0xFFFFFFFFFFFFFFFF)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_C1 = np.uint64(0xBF58476D1CE4E5B9)
_C2 = np.uint64(0x94D049BB133111EB)
_INV_2_53 = 1.0 / float(1 << 53)

#: the plastic number; R2 sequence steps (1/g, 1/g^2) are its best-known 2-D Kronecker pair
_PLASTIC = 1.32471795724474602596
_R2_A1 = 1.0 / _PLASTIC
_R2_A2 = 1.0 / (_PLASTIC * _PLASTIC)

INT32_MAX = 2**31 - 1


@dataclass(eq=False)
class Roots:
    """Fur roots (sorted by id from :func:`sample_roots`; in part order from :func:`roots_at`): ``ids (H,) int64``, ``tri (H,) int64``, ``bary (H, 3) float64``."""

    ids: np.ndarray
    tri: np.ndarray
    bary: np.ndarray

    @property
    def count(self) -> int:
        return int(self.ids.shape[0])


# --------------------------------------------------------------------------- hashing

def splitmix64(x) -> np.ndarray:
    """The splitmix64 finaliser over a uint64 array (wrapping arithmetic), same shape out."""
    z = np.asarray(x, dtype=np.uint64) + _GOLDEN
    with np.errstate(over="ignore"):
        z = (z ^ (z >> np.uint64(30))) * _C1
        z = (z ^ (z >> np.uint64(27))) * _C2
    return z ^ (z >> np.uint64(31))


def key_of(*parts) -> int:
    """A 64-bit key from ints and strings (strings via CRC32 pairs: stable across runs/Pythons)."""
    h = np.uint64(0x243F6A8885A308D3)
    for p in parts:
        if isinstance(p, str):
            b = p.encode("utf-8")
            v = (zlib.crc32(b) << 32) | zlib.crc32(b[::-1] + b"#")
        else:
            v = int(p) & 0xFFFFFFFFFFFFFFFF
        h = splitmix64(h ^ np.uint64(v))
    return int(h)


def stream_key(key: int, stream: int = 0) -> int:
    """The per-stream key of :func:`hash_u64`: ``splitmix64(key ^ splitmix64(stream))``."""
    return int(splitmix64(np.uint64(int(key) & 0xFFFFFFFFFFFFFFFF) ^ splitmix64(np.uint64(int(stream)))))


def _native_values(values):
    """``values`` as a C-contiguous int64 array for the kernels (uint64 viewed: the same bits
    the uint64 cast gives), or None when they are not integers."""
    v = np.asarray(values)
    if v.dtype.kind == "u" and v.dtype.itemsize == 8:
        return np.asarray(v, order="C").view(np.int64)
    if v.dtype.kind in "iu":  # a cast to uint64 sign-extends like the cast to int64
        return np.asarray(v, dtype=np.int64, order="C")   # (ascontiguousarray would make a scalar 1-D)
    return None


def hash_u64(key: int, values, stream=0) -> np.ndarray:
    """uint64 hashes of integer ``values`` (any shape) under ``key`` and ``stream``.

    ``stream`` may be a sequence of S streams: the result is then ``(S,) + values.shape``, row
    ``i`` equal to ``hash_u64(key, values, stream[i])`` (one pass over larger arrays).
    """
    lib = native.library()
    v = _native_values(values) if lib is not None else None
    if v is not None:
        streams = np.asarray(stream).reshape(-1)
        out = np.empty((streams.size,) + v.shape, np.uint64)
        for i, st in enumerate(streams.tolist()):
            lib.fu_hash_u64(stream_key(key, st), native.ptr(v, np.int64), v.size, out.ctypes.data + 8 * i * v.size)
        return out if np.ndim(stream) else out[0]
    streams = np.asarray(stream, dtype=np.uint64)
    v = np.asarray(values).astype(np.uint64, copy=False)
    k = splitmix64(np.uint64(int(key) & 0xFFFFFFFFFFFFFFFF) ^ splitmix64(streams))
    if streams.ndim:
        k = k.reshape(k.shape + (1,) * v.ndim)
    return splitmix64(splitmix64(v ^ k) + k)


def hash_uniform(key: int, values, stream: int = 0) -> np.ndarray:
    """Uniform floats in ``[0, 1)`` from :func:`hash_u64` (53 bits), same shape as ``values``."""
    lib = native.library()
    v = _native_values(values) if lib is not None and np.ndim(stream) == 0 else None
    if v is not None:
        out = np.empty(v.shape, np.float64)
        lib.fu_hash_uniform(stream_key(key, stream), native.ptr(v, np.int64), v.size, out.ctypes.data)
        return out if v.ndim else out[()]   # a scalar for a scalar, as numpy's arithmetic gives
    return (hash_u64(key, values, stream) >> np.uint64(11)).astype(np.float64) * _INV_2_53


# --------------------------------------------------------------------------- sampling

def _triangle_map(skin, density_map) -> np.ndarray:
    T, V = skin.n_triangles, skin.n_points
    m = np.asarray(density_map, dtype=np.float64)
    bad_in = ~np.isfinite(m) | (m < 0)
    if bad_in.any() and m.shape in ((V,), (T, 3), (T,)):
        at = np.unravel_index(int(np.flatnonzero(bad_in.ravel())[0]), m.shape)
        raise InputError(f"{skin.name}: density map must be finite and >= 0; found "
                         f"{m[at]!r} at index {tuple(int(i) for i in at)}")
    if m.shape == (V,):
        tm = m[skin.triangles].mean(axis=1)
    elif m.shape == (T, 3):
        tm = m.mean(axis=1)
    elif m.shape == (T,):
        tm = m
    else:
        raise InputError(f"{skin.name}: density map has shape {m.shape}; expected per point ({V},), "
                         f"per triangle corner ({T}, 3) or per triangle ({T},)")
    bad = ~np.isfinite(tm) | (tm < 0)
    if bad.any():
        t = int(np.flatnonzero(bad)[0])
        raise InputError(f"{skin.name}: density map must be finite and >= 0; triangle {t} (face "
                         f"{int(skin.tri_face[t])}) gets {tm[t]!r} from it")
    return tm


#: 1 / golden ratio: the Kronecker sequence with the most even spread of its first terms
_INV_PHI = 0.6180339887498949


def _triangle_offsets(key: int, T: int) -> np.ndarray:
    """``(T,)`` rounding offsets: the golden-ratio sequence dealt to the triangles in hashed order."""
    lib = native.library()
    if lib is not None:
        shift = float(hash_uniform(key, np.zeros(1, np.uint64), stream=3)[0])
        u = np.empty(T, np.float64)
        done = lib.fu_triangle_offsets(stream_key(key, 0), T, _INV_PHI, shift, u.ctypes.data)
        if done == -1:
            raise MemoryError(f"no memory for the rounding offsets of {T} triangles")
        if done == 0:  # else too many triangles to pack with their hash: numpy's two passes
            return u
    index = np.arange(T, dtype=np.uint64)
    # the order of the high 32 bits of the hashes, ties by triangle (the same on every
    # platform): two stable passes over 16-bit digits (numpy's radix sort), low digit first
    high = (hash_u64(key, index, stream=0) >> np.uint64(32)).astype(np.uint32)
    del index
    order = np.argsort((high & np.uint32(0xFFFF)).astype(np.uint16), kind="stable")
    order = order[np.argsort((high[order] >> np.uint32(16)).astype(np.uint16), kind="stable")]
    rank = np.empty(T, np.float64)
    rank[order] = np.arange(T, dtype=np.float64)
    shift = float(hash_uniform(key, np.zeros(1, np.uint64), stream=3)[0])
    u = rank * _INV_PHI
    u += shift
    return np.subtract(u, np.floor(u), out=u)


def triangle_counts(skin, density: float, seed: int, density_map=None) -> np.ndarray:
    """``(T,)`` int64 hair counts ``floor(density * area_t * map_t + u_t)`` (see module doc)."""
    density = float(density)
    if not np.isfinite(density) or density <= 0:
        raise UsageError(f"density must be a finite number > 0 (hairs per unit area), got {density!r}")
    T = skin.n_triangles
    key = key_of("fertility.sample_roots", int(seed))
    lib = native.library()
    if lib is not None and density_map is None:
        u = _triangle_offsets(key, T)
        areas = np.ascontiguousarray(skin.triangle_areas(), np.float64)
        counts = np.empty(T, np.int64)
        bad = lib.fu_triangle_counts(native.ptr(areas, np.float64), native.ptr(u, np.float64), T, density,
                                     counts.ctypes.data)
        if bad == 0:
            return counts
    expected = density * skin.triangle_areas()
    if density_map is not None:
        expected = expected * _triangle_map(skin, density_map)
    u = _triangle_offsets(key, T)
    too_many = ~(expected < INT32_MAX)  # NaN / inf / astronomically large areas too: no int64 wrap-around
    if too_many.any():
        t = int(np.flatnonzero(too_many)[0])
        area = float(skin.triangle_areas()[t])
        raise InputError(f"{skin.name}: face {int(skin.tri_face[t])} would get {float(expected[t]):.3g} hairs "
                         f"(area {area:.3g} at density {density:g} hairs per unit area; hair ids are int32: "
                         f"at most {INT32_MAX} per triangle); check the skin's points and scale, or lower the density")
    return np.floor(expected + u).astype(np.int64)


def sample_points(skin, seed: int, tri: np.ndarray, j: np.ndarray, counts=None) -> np.ndarray:
    """``(Q, 3)`` barycentrics of sample ``j`` of triangle ``tri`` (independent of the density).

    ``counts (T,)``, optional: ``tri`` is ``repeat(arange(T), counts)``; the per-triangle hashes
    are then computed once per triangle instead of once per sample (same values).
    """
    key = key_of("fertility.sample_roots", int(seed))
    tri = np.asarray(tri, dtype=np.int64)
    lib = native.library()
    if lib is not None and np.asarray(j).dtype.kind in "iu":
        bary, _ = _native_points(lib, key, tri, j, 0)
        return bary
    jf = np.asarray(j, dtype=np.float64)
    if counts is not None:
        tt = np.arange(np.asarray(counts).shape[0], dtype=np.uint64)
        r1 = np.repeat(hash_uniform(key, tt, stream=1), counts)
        r2 = np.repeat(hash_uniform(key, tt, stream=2), counts)
    else:
        tu = tri.astype(np.uint64)
        r1 = hash_uniform(key, tu, stream=1)
        r2 = hash_uniform(key, tu, stream=2)
    r1 += jf * _R2_A1
    r2 += jf * _R2_A2
    np.subtract(r1, np.floor(r1), out=r1)
    np.subtract(r2, np.floor(r2), out=r2)
    s = np.sqrt(r1)
    bary = np.empty((tri.shape[0], 3), np.float64)
    bary[:, 0] = 1.0 - s
    bary[:, 1] = s * (1.0 - r2)
    bary[:, 2] = s * r2
    return bary


#: rows per kernel call in the per-hair loops (blocks spread over the worker threads)
_ROWS = 1 << 18


def _native_points(lib, key: int, tri: np.ndarray, j, T: int, ids: bool = False):
    """:func:`sample_points` (and the ids ``j * T + tri`` when ``ids``) by the kernel, in blocks."""
    tri = np.ascontiguousarray(tri, dtype=np.int64)
    j = np.ascontiguousarray(j, dtype=np.int64)
    n = tri.shape[0]
    bary = np.empty((n, 3), np.float64)
    out_ids = np.empty(n, np.int64) if ids else None
    k1, k2 = stream_key(key, 1), stream_key(key, 2)
    pt, pj, pb = native.ptr(tri, np.int64), native.ptr(j, np.int64), bary.ctypes.data
    pi = out_ids.ctypes.data if ids else None

    def block(s):
        lib.fu_sample_points(k1, k2, pt, pj, s, min(s + _ROWS, n), _R2_A1, _R2_A2, T, pb, pi)

    run_blocks(block, range(0, n, _ROWS))
    return bary, out_ids


#: bits of the packed candidate order given to the key (the rest: triangle and candidate index)
_MIN_KEY_BITS = 16


def _candidates(skin, density: float, seed: int, bound: float):
    """Per triangle ``K_t = floor(density * bound * area_t + u_t)`` candidate points (the
    plain sampler's count at the map's bound, same offsets ``u_t``): the first ``K_t`` samples
    of the triangle's sequence (:func:`sample_points`). ``(K (T,), tri (N,), j (N,))``."""
    T = skin.n_triangles
    top = float(density) * float(bound) * skin.triangle_areas()
    too_many = ~(top < INT32_MAX)
    if too_many.any():
        t = int(np.flatnonzero(too_many)[0])
        raise InputError(f"{skin.name}: face {int(skin.tri_face[t])} would get up to {float(top[t]):.3g} hairs "
                         f"(map bound {float(bound):.3g}); hair ids are int32: lower the density or the map's scale")
    key = key_of("fertility.sample_roots", int(seed))
    K = np.floor(top + _triangle_offsets(key, T)).astype(np.int64)
    total = int(K.sum())
    tri = np.repeat(np.arange(T, dtype=np.int64), K)
    j = np.arange(total, dtype=np.int64) - np.repeat(np.cumsum(K) - K, K)
    return K, tri, j


def sample_roots_field(skin, density: float, seed: int, field, bound: float, *, order: str = "id") -> Roots:
    """Scatter roots with a density that varies *inside* triangles (a painted texture).

    ``field(tri (Q,), bary (Q, 3)) -> (Q,)`` multiplies ``density`` at any point of the skin
    (finite, >= 0, at most ``bound``). The result follows the field exactly as the plain
    sampler follows a constant density, with the same ids and positions:

    - Candidates: triangle ``t`` offers the first ``K_t`` samples of its own sequence (the
      points :func:`sample_points` gives, ids ``j * T + t``), ``K_t`` the plain sampler's count
      at density ``density * bound`` (:func:`triangle_counts`, the same offsets).
    - Count: ``n_t = floor(E_t + v_t)`` with ``E_t = sum(field / bound)`` over the candidates
      (each candidate stands for ``1 / (density * bound)`` of the area) and ``v_t`` golden-ratio
      offsets of their own: an unbiased, low-discrepancy estimate of the field's integral over
      the triangle, so totals follow the map's integral (not a cull of a denser scatter after
      the fact) and ``n_t`` never exceeds the candidates where the field is positive.
    - Choice: the ``n_t`` candidates of smallest ``(j + 1/2) / field``. Where the field is
      constant that is ``j < n_t``, as without a map; where it varies, a candidate survives
      while its index is below a threshold proportional to the field at its position, so hairs
      keep the sequence's even spread inside every painted region. A candidate where the field
      is 0 is never taken (``n_t`` never exceeds the candidates with a positive value).

    Every candidate's position and id depend on ``(seed, t, j)`` only: repainting a map adds or
    removes hairs, and a hair that exists before and after sits at the same root with the same id.

    ``order``: ``"id"`` (the default, as :func:`sample_roots`) or ``"triangle"``: by triangle,
    then by id inside a triangle (the same roots, without the sort by id).
    """
    if order not in ("id", "triangle"):
        raise ValueError(f"order must be 'id' or 'triangle', got {order!r}")
    T = skin.n_triangles
    if not (np.isfinite(bound) and bound >= 0):
        raise InputError(f"{skin.name}: the density map's bound is {bound!r}; it must be finite and >= 0")
    if bound == 0 or T == 0:
        return Roots(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3), np.float64))
    K, tri, j = _candidates(skin, density, seed, bound)
    max_k = int(K.max()) if T else 0
    if max_k and (max_k - 1) * T + (T - 1) > INT32_MAX:
        raise InputError(f"{skin.name}: hair ids would overflow int32 (up to {max_k} candidate hairs on one of "
                         f"{T} triangles); lower the density or the map's scale")
    bary = sample_points(skin, seed, tri, j, counts=K)
    m = np.asarray(field(tri, bary), np.float64)
    if m.shape != tri.shape:
        raise ValueError(f"density field returned shape {m.shape} for {tri.shape[0]} points")
    bad = ~np.isfinite(m) | (m < 0)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(f"{skin.name}: the density map must be finite and >= 0; it gives {m[i]!r} on face "
                         f"{int(skin.tri_face[tri[i]])} ({int(bad.sum())} of {m.size} points)")
    E = np.bincount(tri, weights=np.minimum(m / float(bound), 1.0), minlength=T)
    n = np.floor(E + _triangle_offsets(key_of("fertility.sample_roots.map", int(seed)), T)).astype(np.int64)
    np.minimum(n, K, out=n)
    positive = m > 0
    take = _choose_candidates(tri, j, m, positive, K, n, float(bound), max_k)
    sel = np.flatnonzero(take)
    rtri, rj = tri[sel], j[sel]
    ids = rj * T + rtri
    if order == "triangle":   # candidates come by (triangle, j): already (triangle, id) order
        return Roots(ids=ids, tri=rtri, bary=bary[sel])
    ids.sort()
    np.remainder(ids, T, out=rtri)
    np.floor_divide(ids, T, out=rj)
    return Roots(ids=ids, tri=rtri, bary=bary[(np.cumsum(K) - K)[rtri] + rj])   # candidate j of t: row start_t + j


def _choose_candidates(tri, j, m, positive, K, n, bound: float, max_k: int) -> np.ndarray:
    """``(N,)`` bool: the ``n_t`` candidates of smallest ``(j + 1/2) / m`` of every triangle
    (candidates ``tri (N,)``, ``j (N,)`` in ``(triangle, j)`` order, ``K (T,)`` of them per
    triangle; ``n_t`` never above the positive ones).

    Only triangles that keep some but not all of their positive candidates need an order: the
    others take all or none, so the sort sees those candidates alone (the same keys, quantised
    as for every candidate: the choice does not depend on which triangles are sorted).
    """
    T = K.shape[0]
    n_positive = np.bincount(tri, weights=positive, minlength=T).astype(np.int64)
    take = positive & (n == n_positive)[tri]            # all positive candidates (none if n_t = 0)
    partial = (n > 0) & (n < n_positive)
    if not partial.any():
        return take
    rows = np.flatnonzero(partial[tri])
    ct, cj, cm, cpos = tri[rows], j[rows], m[rows], positive[rows]
    t_bits = max(int(T - 1).bit_length(), 1)
    j_bits = max(int(max_k - 1).bit_length(), 1)
    k_bits = 63 - t_bits - j_bits
    if k_bits >= _MIN_KEY_BITS:
        # one sort of packed (triangle, key, j)
        qmax = (1 << k_bits) - 1
        # log2 of the key (float32: 2**-18 of its range, finer than the 16+ bits kept) spans
        # [-1, 63): qmax - 1 levels over 64 units, zero-valued candidates last
        lk = np.log2(cj.astype(np.float32) + np.float32(0.5))
        lk -= np.log2(np.where(cpos, cm / bound, 1.0).astype(np.float32))
        lk += np.float32(1.0)
        lk *= np.float32((qmax - 1) / 64.0)
        q = np.clip(lk, 0, qmax - 1).astype(np.uint64)
        q[~cpos] = qmax
        packed = (ct.astype(np.uint64) << np.uint64(k_bits + j_bits)) | (q << np.uint64(j_bits)) | cj.astype(np.uint64)
        packed.sort()
        st = (packed >> np.uint64(k_bits + j_bits)).astype(np.int64)
        sj = (packed & np.uint64((1 << j_bits) - 1)).astype(np.int64)
        sq_ok = ((packed >> np.uint64(j_bits)) & np.uint64(qmax)) != np.uint64(qmax)
    else:  # astronomically many triangles x candidates: a lexsort does the same
        with np.errstate(divide="ignore"):
            kk = np.where(cpos, (cj + 0.5) / np.where(cpos, cm, 1.0), np.inf)
        o = np.lexsort((cj, kk, ct))
        st, sj, sq_ok = ct[o], cj[o], cpos[o]
    sub_k = np.where(partial, K, 0)
    sub_start = np.cumsum(sub_k) - sub_k
    rank = np.arange(st.size, dtype=np.int64) - sub_start[st]
    chosen = (rank < n[st]) & sq_ok
    start = np.cumsum(K) - K
    take[start[st[chosen]] + sj[chosen]] = True          # candidate j of t: row start_t + j
    return take


def sample_roots(skin, density: float, seed: int = 0, density_map=None) -> Roots:
    """Scatter fur roots over ``skin``.

    Parameters
    ----------
    skin : core.skin.Skin
    density : float
        Hairs per unit area, > 0.
    seed : int
        Groom seed; every random value is a hash of ``(seed, triangle)``.
    density_map : array_like, optional
        Multiplier per point ``(V,)`` (averaged over a triangle's corners), per triangle corner
        ``(T, 3)`` (face-varying, averaged) or per triangle ``(T,)``; finite and >= 0. Zero
        leaves a triangle bald.

    Returns
    -------
    Roots
        ``ids (H,) int64`` (``j * T + t``), ``tri (H,) int64``, ``bary (H, 3) float64``, sorted
        by id. Deterministic for a given ``(skin topology, density, seed, map)``.

    Raises
    ------
    UsageError
        ``density`` is not a finite number > 0.
    InputError
        A bad density map, or ids that would not fit in int32 (too many hairs per triangle for
        this many triangles: ``max hairs per triangle * T`` must stay below 2**31).
    """
    counts = triangle_counts(skin, density, seed, density_map)
    T = skin.n_triangles
    total = int(counts.sum())
    if total == 0:
        return Roots(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3), np.float64))
    check_id_range(skin, counts, density)
    tri = np.repeat(np.arange(T, dtype=np.int64), counts)
    j = np.arange(total, dtype=np.int64) - np.repeat(np.cumsum(counts) - counts, counts)
    ids = np.sort(j * T + tri)          # one int64 sort: (j, t) order is id order
    np.remainder(ids, T, out=tri)
    np.floor_divide(ids, T, out=j)
    bary = sample_points(skin, seed, tri, j)
    return Roots(ids=ids, tri=tri, bary=bary)


def check_id_range(skin, counts: np.ndarray, density=None) -> None:
    """InputError when ids ``j * T + t`` of triangles with ``counts (T,)`` hairs overflow int32."""
    T = skin.n_triangles
    max_n = int(counts.max()) if counts.size else 0
    if max_n and (max_n - 1) * T + (T - 1) > INT32_MAX:
        raise InputError(f"{skin.name}: hair ids would overflow int32 (up to {max_n} hairs on one of "
                         f"{T} triangles; ids are j * T + t and must stay below 2**31); lower the "
                         f"density (currently {float(density)!r}) or use a coarser skin")


def roots_at(skin, seed: int, tri: np.ndarray, j: np.ndarray) -> Roots:
    """The roots of samples ``j (Q,)`` of triangles ``tri (Q,)``, in the order given (one part of
    a groom: :mod:`core.parts`); the same ids and barycentrics :func:`sample_roots` gives them."""
    tri = np.asarray(tri, np.int64)
    j = np.asarray(j, np.int64)
    lib = native.library()
    if lib is not None:
        bary, ids = _native_points(lib, key_of("fertility.sample_roots", int(seed)), tri, j, skin.n_triangles,
                                   ids=True)
        return Roots(ids=ids, tri=tri, bary=bary)
    ids = j * skin.n_triangles + tri
    return Roots(ids=ids, tri=tri, bary=sample_points(skin, seed, tri, j))
