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

from dataclasses import dataclass
import zlib

import numpy as np

from fertility_usd.errors import InputError, UsageError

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


def hash_u64(key: int, values, stream=0) -> np.ndarray:
    """uint64 hashes of integer ``values`` (any shape) under ``key`` and ``stream``.

    ``stream`` may be a sequence of S streams: the result is then ``(S,) + values.shape``, row
    ``i`` equal to ``hash_u64(key, values, stream[i])`` (one pass over larger arrays).
    """
    streams = np.asarray(stream, dtype=np.uint64)
    v = np.asarray(values).astype(np.uint64, copy=False)
    k = splitmix64(np.uint64(int(key) & 0xFFFFFFFFFFFFFFFF) ^ splitmix64(streams))
    if streams.ndim:
        k = k.reshape(k.shape + (1,) * v.ndim)
    return splitmix64(splitmix64(v ^ k) + k)


def hash_uniform(key: int, values, stream: int = 0) -> np.ndarray:
    """Uniform floats in ``[0, 1)`` from :func:`hash_u64` (53 bits), same shape as ``values``."""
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
    index = np.arange(T, dtype=np.uint64)
    # high 32 bits hashed, low 32 bits the triangle (T < 2**31: ids are int32): unique keys, so
    # one plain sort gives the hashed order, ties broken by index, the same on every platform
    keys = hash_u64(key, index, stream=0)
    keys &= np.uint64(0xFFFFFFFF00000000)
    keys |= index
    keys.sort()
    keys &= np.uint64(0xFFFFFFFF)
    rank = np.empty(T, np.float64)
    rank[keys.astype(np.int64)] = np.arange(T, dtype=np.float64)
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
    expected = density * skin.triangle_areas()
    if density_map is not None:
        expected = expected * _triangle_map(skin, density_map)
    key = key_of("fertility.sample_roots", int(seed))
    u = _triangle_offsets(key, T)
    too_many = ~(expected < INT32_MAX)  # NaN / inf / astronomically large areas too: no int64 wrap-around
    if too_many.any():
        t = int(np.flatnonzero(too_many)[0])
        area = float(skin.triangle_areas()[t])
        raise InputError(f"{skin.name}: face {int(skin.tri_face[t])} would get {float(expected[t]):.3g} hairs "
                         f"(area {area:.3g} at density {density:g} hairs per unit area; hair ids are int32: "
                         f"at most {INT32_MAX} per triangle); check the skin's points and scale, or lower the density")
    return np.floor(expected + u).astype(np.int64)


def sample_points(skin, seed: int, tri: np.ndarray, j: np.ndarray) -> np.ndarray:
    """``(Q, 3)`` barycentrics of sample ``j`` of triangle ``tri`` (independent of the density)."""
    key = key_of("fertility.sample_roots", int(seed))
    tri = np.asarray(tri, dtype=np.int64)
    jf = np.asarray(j, dtype=np.float64)
    tu = tri.astype(np.uint64)
    r1 = hash_uniform(key, tu, stream=1)
    r1 += jf * _R2_A1
    r2 = hash_uniform(key, tu, stream=2)
    r2 += jf * _R2_A2
    np.subtract(r1, np.floor(r1), out=r1)
    np.subtract(r2, np.floor(r2), out=r2)
    s = np.sqrt(r1)
    bary = np.empty((tri.shape[0], 3), np.float64)
    bary[:, 0] = 1.0 - s
    bary[:, 1] = s * (1.0 - r2)
    bary[:, 2] = s * r2
    return bary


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
    ids = j * skin.n_triangles + tri
    return Roots(ids=ids, tri=tri, bary=sample_points(skin, seed, tri, j))
