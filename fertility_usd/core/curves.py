"""Flat curve arrays and arc-length resampling.

A curve set is flat: ``points (P, 3)`` float64 and ``counts (N,)`` int64 with
``offsets = cumsum(counts) - counts`` (curve ``i`` is ``points[offsets[i]:offsets[i] + counts[i]]``).
Fur, where every hair has the same point count ``C``, is a dense ``(H, C, 3)`` block instead;
:func:`resample_dense` and :func:`sample_dense_at` work on that.

Pinned ends written out (:func:`pin_ends`, :func:`unpin_ends`, :func:`has_pinned_ends`): a
cubic ``bspline`` whose first and last points are each repeated :data:`BSPLINE_PHANTOMS` more
times starts exactly at its first point and ends exactly at its last as a plain ``nonperiodic``
curve, in any reader, which is what ``wrap = pinned`` asks of the readers that honour it (USD's
``HdsiPinnedCurveExpandingSceneIndex`` makes the same phantom points: two per end for a bspline,
one for a catmullRom).

Every function here is whole-array numpy (``searchsorted`` over one cumulative arc-length array
with per-curve offsets), chunked over rows where the temporaries would otherwise be large.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fertility_usd.errors import InputError

#: rows per chunk in the dense functions (bounded temporaries: ~CHUNK * C * 3 doubles each)
CHUNK = 1 << 16


@dataclass(eq=False)
class CurveSet:
    """Flat curves: ``points (P, 3)`` float64, ``counts (N,)`` int64, ``sum(counts) == P``."""

    points: np.ndarray
    counts: np.ndarray

    def __post_init__(self):
        self.points = np.asarray(self.points, dtype=np.float64).reshape(-1, 3)
        self.counts = np.asarray(self.counts, dtype=np.int64).reshape(-1)
        if (self.counts < 0).any():
            raise InputError(f"curve {int(np.flatnonzero(self.counts < 0)[0])} has a negative point count")
        if int(self.counts.sum()) != self.points.shape[0]:
            raise InputError(f"curve vertex counts add up to {int(self.counts.sum())} but there are "
                             f"{self.points.shape[0]} points")

    @property
    def n_curves(self) -> int:
        return int(self.counts.shape[0])

    @property
    def offsets(self) -> np.ndarray:
        """``(N,)`` index of each curve's first point."""
        return np.cumsum(self.counts) - self.counts

    def curve_index(self) -> np.ndarray:
        """``(P,)`` the curve each point belongs to."""
        return np.repeat(np.arange(self.n_curves, dtype=np.int64), self.counts)

    def curve(self, i: int) -> np.ndarray:
        o = int(self.offsets[i])
        return self.points[o:o + int(self.counts[i])]


def _segment_lengths(curves: CurveSet) -> np.ndarray:
    """``(P,)`` length of the segment ending at each point (0 at every curve's first point)."""
    p = curves.points
    seg = np.zeros(p.shape[0], np.float64)
    if p.shape[0] > 1:
        seg[1:] = np.linalg.norm(p[1:] - p[:-1], axis=1)
        first = curves.offsets[curves.counts > 0]
        seg[first] = 0.0
    return seg


def arc_lengths(curves: CurveSet) -> np.ndarray:
    """``(N,)`` total arc length of each curve (0 for curves with fewer than 2 points)."""
    seg = _segment_lengths(curves)
    return np.bincount(curves.curve_index(), weights=seg, minlength=curves.n_curves).astype(np.float64)


def validate_guides(curves: CurveSet, min_length: float = 0.0):
    """Which curves can drive fur.

    Returns ``(usable (N,) bool, reasons list[(index, reason)])``; a curve is unusable when any
    of its points is NaN/inf, it has fewer than 2 points, or its arc length is <= ``min_length``
    (zero length by default). ``reasons`` names each unusable curve once, first rule broken.
    """
    n = curves.n_curves
    idx = curves.curve_index()
    finite_pt = np.isfinite(curves.points).all(axis=1)
    bad_pt = np.bincount(idx[~finite_pt], minlength=n)
    nonfinite = bad_pt > 0
    short = curves.counts < 2
    pts = np.where(finite_pt[:, None], curves.points, 0.0)
    length = arc_lengths(CurveSet(pts, curves.counts))
    zero = ~nonfinite & ~short & ~(length > min_length)
    usable = ~(nonfinite | short | zero)
    reasons = []
    for i in np.flatnonzero(~usable):  # one entry per bad curve (reporting, not per-hair work)
        i = int(i)
        if nonfinite[i]:
            reasons.append((i, f"{int(bad_pt[i])} point(s) are NaN or infinite"))
        elif short[i]:
            reasons.append((i, f"has {int(curves.counts[i])} point(s); a guide needs at least 2"))
        else:
            reasons.append((i, f"has zero length ({length[i]:.3g})" if min_length == 0 else
                            f"is shorter than {min_length:g} ({length[i]:.3g})"))
    return usable, reasons


def resample(curves: CurveSet, n_points: int) -> np.ndarray:
    """``(N, n_points, 3)``: each curve resampled at ``n_points`` evenly spaced arc lengths.

    Curves may have different counts. A 1-point or zero-length curve gives its first point
    repeated; a curve with no points raises :class:`InputError`.
    """
    n_points = int(n_points)
    if n_points < 2:
        raise InputError(f"n_points must be >= 2, got {n_points}")
    n = curves.n_curves
    if n == 0:
        return np.zeros((0, n_points, 3))
    if (curves.counts == 0).any():
        raise InputError(f"curve {int(np.flatnonzero(curves.counts == 0)[0])} has no points")
    p = curves.points
    off = curves.offsets
    last = off + curves.counts - 1
    cum = np.cumsum(_segment_lengths(curves))            # global, flat inside no curve boundary
    start = cum[off]
    total = cum[last] - start
    t = np.linspace(0.0, 1.0, n_points)
    s = start[:, None] + total[:, None] * t[None, :]     # (N, n_points)
    # targets are sorted curve by curve, so searchsorted over the flat cum is per curve
    j = np.searchsorted(cum, s.ravel(), side="right").reshape(n, n_points)
    j = np.minimum(np.maximum(j, (off + 1)[:, None]), last[:, None])
    i0 = np.maximum(j - 1, 0)
    single = curves.counts == 1
    c0, c1 = cum[i0], cum[j]
    d = c1 - c0
    f = np.divide(s - c0, d, out=np.zeros_like(s), where=d > 0)
    np.clip(f, 0.0, 1.0, out=f)
    out = p[i0] + f[..., None] * (p[j] - p[i0])
    if single.any():
        out[single] = p[off[single]][:, None, :]
    return out


def dense_arc(points: np.ndarray) -> np.ndarray:
    """``(H, C)`` cumulative arc length along each row of ``points (H, C, 3)`` (0 at the root), in the points' float type."""
    seg = points[:, 1:] - points[:, :-1]
    seg *= seg
    s = np.empty(points.shape[:2], np.result_type(points.dtype, np.float32))  # float32 stays float32
    s[:, 0] = 0.0
    rest = s[:, 1:]
    np.add(seg[..., 0], seg[..., 1], out=rest)
    rest += seg[..., 2]
    np.sqrt(rest, out=rest)
    for i in range(2, s.shape[1]):  # running sum by columns: ~3x faster than np.cumsum(axis=1) on short rows
        s[:, i] += s[:, i - 1]
    return s


def dense_arc_cm(points: np.ndarray) -> np.ndarray:
    """``(C, n)`` cumulative arc length along component-major curves ``points (3, C, n)``.

    The layout per-hair operators work in (``gops.hair_block``): every step is a contiguous
    ``(n,)`` row operation.
    """
    _, C, n = points.shape
    seg = points[:, 1:] - points[:, :-1]
    seg *= seg
    s = np.empty((C, n), np.result_type(points.dtype, np.float32))
    s[0] = 0.0
    rest = s[1:]
    np.add(seg[0], seg[1], out=rest)
    rest += seg[2]
    np.sqrt(rest, out=rest)
    for i in range(2, C):  # a running sum over C rows: ~10x faster than np.cumsum(axis=0) here
        s[i] += s[i - 1]
    return s


def locate_dense(points: np.ndarray, u, arc: np.ndarray | None = None):
    """Where normalised arc parameters ``u (H, K)`` (or ``(K,)``) fall along ``points (H, C, 3)``.

    Returns ``(i0 (H, K) int64, f (H, K) float64)``: the parameter lies at
    ``(1 - f) * row[i0] + f * row[i0 + 1]``; any per-point attribute interpolates the same way.
    Zero-length rows give ``f = 0``. ``arc`` may pass precomputed :func:`dense_arc` values.
    """
    H, C, _ = points.shape
    u = np.clip(np.broadcast_to(np.asarray(u, np.float64), (H, np.shape(u)[-1])), 0.0, 1.0)
    K = u.shape[1]
    s = dense_arc(points) if arc is None else arc
    L = s[:, -1:]
    sn = np.divide(s, L, out=np.zeros_like(s), where=L > 0)
    rows = np.arange(H, dtype=np.float64)[:, None]
    # one flat searchsorted: row r occupies keys [2r, 2r + 1], sorted row after row
    keys = (sn + 2.0 * rows).ravel()
    j = np.searchsorted(keys, (u + 2.0 * rows).ravel(), side="right").reshape(H, K)
    j -= (np.arange(H, dtype=np.int64) * C)[:, None]
    np.clip(j, 1, C - 1, out=j)
    i0 = j - 1
    s0 = np.take_along_axis(sn, i0, axis=1)
    d = np.take_along_axis(sn, j, axis=1) - s0
    f = np.divide(u - s0, d, out=np.zeros_like(s0), where=d > 0)
    np.clip(f, 0.0, 1.0, out=f)
    return i0, f


def interpolate_dense(values: np.ndarray, i0: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Per-point ``values (H, C, ...)`` at the locations from :func:`locate_dense`."""
    extra = values.shape[2:]
    idx = i0.reshape(i0.shape + (1,) * len(extra))
    v0 = np.take_along_axis(values, idx, axis=1)
    v1 = np.take_along_axis(values, idx + 1, axis=1)
    ff = f.reshape(f.shape + (1,) * len(extra))
    return v0 + ff * (v1 - v0)


def sample_dense_at(points: np.ndarray, u, arc: np.ndarray | None = None,
                    out: np.ndarray | None = None) -> np.ndarray:
    """Points at normalised arc parameters ``u (H, K)`` or ``(K,)`` in ``[0, 1]`` along
    ``points (H, C, 3)``: ``(H, K, 3)``. Zero-length rows give their first point. Chunked."""
    H = points.shape[0]
    u = np.asarray(u, np.float64)
    K = u.shape[-1]
    if out is None:
        out = np.empty((H, K, 3), np.float64)
    for a in range(0, H, CHUNK):
        b = min(H, a + CHUNK)
        uu = u[a:b] if u.ndim == 2 else u[None, :]
        i0, f = locate_dense(points[a:b], uu, None if arc is None else arc[a:b])
        out[a:b] = interpolate_dense(points[a:b], i0, f)
    return out


def resample_dense(points: np.ndarray, n: int) -> np.ndarray:
    """``(H, n, 3)``: every row of ``points (H, C, 3)`` resampled at ``n`` even arc lengths."""
    n = int(n)
    if n < 2:
        raise InputError(f"n must be >= 2, got {n}")
    points = np.asarray(points, np.float64)
    if points.ndim != 3 or points.shape[2] != 3 or points.shape[1] < 2:
        raise InputError(f"points must be (H, C >= 2, 3), found shape {points.shape}")
    return sample_dense_at(points, np.linspace(0.0, 1.0, n)[None, :])


#: phantom points per end that make a nonperiodic cubic bspline start and end at its end points:
#: the uniform cubic B-spline over ``(P0, P0, P0, P1)`` evaluates to ``P0`` at its start
BSPLINE_PHANTOMS = 2


def pin_ends(values: np.ndarray, repeat: int = BSPLINE_PHANTOMS) -> np.ndarray:
    """``(H, C, ...)`` -> ``(H, C + 2 * repeat, ...)``: every row's first value ``repeat`` more
    times before it and its last value ``repeat`` more times after it.

    Works on any per-point array of a dense curve set (points ``(H, C, 3)``, widths ``(H, C)``),
    so every vertex array of a curve gets the same phantom values. Same dtype; ``repeat = 0``
    returns ``values`` itself.
    """
    values = np.asarray(values)
    repeat = int(repeat)
    if repeat < 0:
        raise InputError(f"repeat must be >= 0, got {repeat}")
    if repeat == 0:
        return values
    if values.ndim < 2 or (values.shape[0] and values.shape[1] < 1):
        raise InputError(f"values must be (H, C >= 1, ...), found shape {values.shape}")
    H, C = values.shape[:2]
    out = np.empty((H, C + 2 * repeat) + values.shape[2:], values.dtype)
    out[:, repeat:repeat + C] = values
    out[:, :repeat] = values[:, :1]
    out[:, repeat + C:] = values[:, -1:]
    return out


def unpin_ends(values: np.ndarray, repeat: int = BSPLINE_PHANTOMS) -> np.ndarray:
    """The inverse of :func:`pin_ends`: ``(H, K, ...)`` -> ``(H, K - 2 * repeat, ...)`` (a view),
    the phantom values dropped. ``K - 2 * repeat`` must be at least 1."""
    values = np.asarray(values)
    repeat = int(repeat)
    if repeat == 0:
        return values
    if values.ndim < 2 or values.shape[1] < 2 * repeat + 1:
        raise InputError(f"values must be (H, K >= {2 * repeat + 1}, ...) to drop {repeat} phantom "
                         f"value(s) per end, found shape {values.shape}")
    return values[:, repeat:values.shape[1] - repeat]


def has_pinned_ends(values: np.ndarray, repeat: int = BSPLINE_PHANTOMS) -> np.ndarray:
    """``(H,)`` bool: rows of ``values (H, K, ...)`` whose first ``repeat + 1`` values are equal
    and whose last ``repeat + 1`` are (exactly: phantom values are copies)."""
    values = np.asarray(values)
    H = values.shape[0] if values.ndim else 0
    repeat = int(repeat)
    if values.ndim < 2 or values.shape[1] < 2 * repeat + 1:
        return np.zeros(H, bool)
    K = values.shape[1]
    flat = values.reshape(H, K, int(np.prod(values.shape[2:], dtype=np.int64)))
    ok = np.ones(H, bool)
    # one (H,) column at a time: ~3x faster than reducing over the small trailing axes
    for j in range(flat.shape[2]):
        for k in range(repeat):
            ok &= flat[:, k, j] == flat[:, repeat, j]
            ok &= flat[:, K - 1 - k, j] == flat[:, K - 1 - repeat, j]
    return ok
