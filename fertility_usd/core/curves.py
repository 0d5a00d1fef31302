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


def resample(curves: CurveSet, n_points: int, rows=None) -> np.ndarray:
    """``(N, n_points, 3)``: each curve resampled at ``n_points`` evenly spaced arc lengths.

    Curves may have different counts. A 1-point or zero-length curve gives its first point
    repeated; a curve with no points raises :class:`InputError`. ``rows``: only those curves
    (``(len(rows), n_points, 3)``), the very values the whole call gives them (the arc lengths
    are summed over the whole set either way).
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
    counts = curves.counts
    cum = np.cumsum(_segment_lengths(curves))            # global, flat inside no curve boundary
    if rows is not None:
        rows = np.asarray(rows, np.int64)
        off, counts = off[rows], counts[rows]
        n = rows.size
    last = off + counts - 1
    start = cum[off]
    total = cum[last] - start
    t = np.linspace(0.0, 1.0, n_points)
    s = start[:, None] + total[:, None] * t[None, :]     # (N, n_points)
    # targets are sorted curve by curve, so searchsorted over the flat cum is per curve
    j = np.searchsorted(cum, s.ravel(), side="right").reshape(n, n_points)
    j = np.minimum(np.maximum(j, (off + 1)[:, None]), last[:, None])
    i0 = np.maximum(j - 1, 0)
    single = counts == 1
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


# ============================================================================================
# Guide shapes: curves evaluated as UsdGeomBasisCurves defines them
#
# A cubic segment over the four control points ``W (4, 3)`` of its window is
# ``P(t) = [t^3, t^2, t, 1] @ M @ W`` for ``t`` in [0, 1], ``M`` the basis matrix; a curve's
# segments start every ``vstep`` control points (bezier 3, bspline and catmullRom 1).
# ``periodic`` closes the curve by reusing its first ``4 - vstep`` control points;
# ``pinned`` (bspline, catmullRom only; a pinned bezier is nonperiodic) adds one phantom point at
# each end, ``P[-1] = 2 P[0] - P[1]`` and ``P[n] = 2 P[n-1] - P[n-2]``, so the curve starts at
# ``P[0]`` and ends at ``P[n-1]``. (Hydra's Storm and its pinned-curve expansion repeat the end
# points instead, twice for bspline and once for catmullRom: the same ends, other end segments;
# ``phantoms="repeat"`` evaluates that way.) Linear curves are polylines (``wrap`` ignored).
# ============================================================================================

#: USD's cubic basis matrices, rows for ``[t^3, t^2, t, 1]``
BASIS_MATRICES = {
    "bezier": np.array([[-1, 3, -3, 1], [3, -6, 3, 0], [-3, 3, 0, 0], [1, 0, 0, 0]], np.float64),
    "bspline": np.array([[-1, 3, -3, 1], [3, -6, 3, 0], [-3, 0, 3, 0], [1, 4, 1, 0]], np.float64) / 6.0,
    "catmullRom": np.array([[-1, 3, -3, 1], [2, -5, 4, -1], [-1, 0, 1, 0], [0, 2, 0, 0]], np.float64) / 2.0,
}
#: control points between the starts of two segments
VSTEP = {"bezier": 3, "bspline": 1, "catmullRom": 1}
WRAPS = ("nonperiodic", "periodic", "pinned")
#: samples per segment of the arc-length table the resampling inverts: the points returned lie
#: on the curve exactly, at arc lengths measured piece by piece (chord and control polygon of
#: each piece between table samples, error ~ARC_SAMPLES^-4)
ARC_SAMPLES = 8
#: Newton steps from the table's linear guess to the arc length asked for (converging
#: quadratically from within a table interval: one leaves up to ~1e-5 of the length where the
#: speed changes fast, two ~1e-9)
NEWTON_STEPS = 2


@dataclass(frozen=True)
class CurveBasis:
    """How a BasisCurves prim's control points make a curve: ``type``, ``basis``, ``wrap`` tokens."""

    type: str = "linear"
    basis: str = "bezier"
    wrap: str = "nonperiodic"

    @property
    def cubic(self) -> bool:
        return self.type == "cubic"

    def check(self, where: str = "") -> None:
        """InputError for a type, basis or wrap USD does not define (naming ``where``)."""
        at = f"{where}: " if where else ""
        if self.type not in ("linear", "cubic"):
            raise InputError(f"{at}curve type {self.type!r} is not linear or cubic")
        if self.wrap not in WRAPS:
            raise InputError(f"{at}curve wrap {self.wrap!r} is not one of {', '.join(WRAPS)}")
        if self.cubic and self.basis not in BASIS_MATRICES:
            raise InputError(f"{at}cubic basis {self.basis!r} is not one of {', '.join(BASIS_MATRICES)}")

    def describe(self) -> str:
        return "linear" if not self.cubic else f"cubic {self.basis} {self.wrap}"


def basis_weights(basis: str, t, derivative: bool = False) -> np.ndarray:
    """``(..., 4)`` weights of a segment's four control points at parameters ``t`` in [0, 1]
    (with ``derivative``: of the tangent ``dP/dt``)."""
    t = np.asarray(t, np.float64)
    M = BASIS_MATRICES[basis]
    out = np.empty(t.shape + (4,))
    for k in range(4):  # Horner per column: a (n, 4) @ (4, 4) matmul is ~10x slower here
        if derivative:
            out[..., k] = (3.0 * M[0, k] * t + 2.0 * M[1, k]) * t + M[2, k]
        else:
            out[..., k] = ((M[0, k] * t + M[1, k]) * t + M[2, k]) * t + M[3, k]
    return out


def cubic_count_problems(counts, basis: CurveBasis) -> tuple[np.ndarray, list]:
    """Which curves have a vertex count USD's rules accept for ``basis`` (always all for linear).

    Returns ``(ok (N,) bool, reasons [(index, reason)])``. Cubic rules (UsdGeomBasisCurves):
    nonperiodic ``count >= 4`` and ``(count - 4) % vstep == 0``; periodic ``count % vstep == 0``
    (and at least 3 points); pinned bspline / catmullRom ``count >= 2``.
    """
    counts = np.asarray(counts, np.int64)
    if not basis.cubic:
        return np.ones(counts.shape, bool), []
    v = VSTEP[basis.basis]
    wrap = _effective_wrap(basis)
    if wrap == "pinned":
        ok, rule = counts >= 2, "at least 2 points"
    elif wrap == "periodic":
        ok, rule = (counts >= 3) & (counts % v == 0), ("a multiple of 3 points" if v == 3 else "at least 3 points")
    else:
        ok = (counts >= 4) & ((counts - 4) % v == 0)
        rule = "4 + 3k points (k >= 0)" if v == 3 else "at least 4 points"
    bad = np.flatnonzero(~ok & (counts > 0))
    return ok, [(int(i), f"is {basis.describe()} with {int(counts[i])} points; it needs {rule}") for i in bad]


def _effective_wrap(basis: CurveBasis) -> str:
    return "nonperiodic" if basis.wrap == "pinned" and basis.basis == "bezier" else basis.wrap


def _expand_cubic(curves: CurveSet, basis: CurveBasis, phantoms: str = "reflect"):
    """Control points as a plain nonperiodic curve set: ``(points (E, 3), counts (N,))``.

    Pinned curves get their phantom end points, periodic ones their first ``4 - vstep`` points
    again. Counts must satisfy :func:`cubic_count_problems`.
    """
    p, n = curves.points, curves.counts
    off = curves.offsets
    wrap = _effective_wrap(basis)
    if wrap == "nonperiodic":
        return p, n
    cid = curves.curve_index()
    if wrap == "periodic":
        extra = 4 - VSTEP[basis.basis]
        m = n + extra
        eoff = np.cumsum(m) - m
        out = np.empty((int(m.sum()), 3))
        out[np.arange(p.shape[0]) + extra * cid] = p
        k = np.arange(extra)
        src = off[:, None] + (k[None, :] % n[:, None])       # a 3-point bspline wraps twice over its start
        out[(eoff + n)[:, None] + k[None, :]] = p[src]
        return out, m
    if phantoms == "reflect":
        lead, tail = 1, 1
    elif phantoms == "repeat":
        lead = tail = 2 if basis.basis == "bspline" else 1
    else:
        raise InputError(f"phantoms must be 'reflect' or 'repeat', got {phantoms!r}")
    m = n + lead + tail
    eoff = np.cumsum(m) - m
    out = np.empty((int(m.sum()), 3))
    out[np.arange(p.shape[0]) + lead + (lead + tail) * cid] = p
    first, last = p[off], p[off + n - 1]
    if phantoms == "reflect":
        out[eoff] = 2.0 * first - p[off + 1]
        out[eoff + m - 1] = 2.0 * last - p[off + n - 2]
    else:
        for k in range(lead):  # one or two columns, not per curve
            out[eoff + k] = first
            out[eoff + m - 1 - k] = last
    return out, m


def segment_counts(counts, basis: CurveBasis) -> np.ndarray:
    """``(N,)`` segments of each curve (USD's table; pinned counts ``count - 1``)."""
    counts = np.asarray(counts, np.int64)
    if not basis.cubic:
        return np.maximum(counts - 1, 0) if basis.wrap != "periodic" else counts.copy()
    v = VSTEP[basis.basis]
    wrap = _effective_wrap(basis)
    if wrap == "periodic":
        return counts // v
    if wrap == "pinned":
        return counts - 1
    return (counts - 4) // v + 1


class _Cubic:
    """A cubic curve set ready to evaluate at global parameters ``u`` in ``[0, segments]``."""

    def __init__(self, curves: CurveSet, basis: CurveBasis, phantoms: str = "reflect"):
        pts, m = _expand_cubic(curves, basis, phantoms)
        self.points = pts
        self.offsets = np.cumsum(m) - m
        self.segments = (m - 4) // VSTEP[basis.basis] + 1
        self.vstep = VSTEP[basis.basis]
        self.basis = basis.basis

    def at(self, curve: np.ndarray, u: np.ndarray, derivative: bool = False, segment=None) -> np.ndarray:
        """``(..., 3)`` points of curves ``curve`` (int, any shape) at parameters ``u`` (same
        shape), or with ``derivative`` the tangents ``dP/du``; ``segment`` picks the segment
        (default ``floor(u)``: at a knot, the one that starts there; a bezier's tangent may jump)."""
        S = self.segments[curve]
        s = np.floor(u).astype(np.int64) if segment is None else np.asarray(segment, np.int64)
        s = np.minimum(s, S - 1)
        np.maximum(s, 0, out=s)
        w = basis_weights(self.basis, u - s, derivative)
        start = self.offsets[curve] + s * self.vstep
        out = w[..., 0, None] * self.points[start]
        for k in range(1, 4):
            out += w[..., k, None] * self.points[start + k]
        return out

    def at_with_tangent(self, curve, u, segment):
        """``(points, tangents)`` as :meth:`at` gives them, from one gather of the windows."""
        s = np.maximum(np.minimum(np.asarray(segment, np.int64), self.segments[curve] - 1), 0)
        t = u - s
        w = basis_weights(self.basis, t)
        dw = basis_weights(self.basis, t, True)
        start = self.offsets[curve] + s * self.vstep
        p = self.points[start]
        out, tan = w[..., 0, None] * p, dw[..., 0, None] * p
        for k in range(1, 4):
            p = self.points[start + k]
            out += w[..., k, None] * p
            tan += dw[..., k, None] * p
        return out, tan

    def table(self, k: int):
        """Every curve at ``k`` even parameters per segment plus its end: ``(polyline, u)``.

        The weights at ``j / k`` are the same for every segment: one ``(k, 4) @ (4, 3 S)``
        product instead of a gather per sample.
        """
        S = self.segments
        N = S.size
        seg_curve = np.repeat(np.arange(N, dtype=np.int64), S)
        seg_first = np.cumsum(S) - S
        seg_in = np.arange(seg_curve.size, dtype=np.int64) - seg_first[seg_curve]
        start = self.offsets[seg_curve] + seg_in * self.vstep
        win = self.points[start[None, :] + np.arange(4)[:, None]].reshape(4, -1)  # (4, Sg * 3)
        cnt = S * k + 1
        first = np.cumsum(cnt) - cnt
        ends = self.offsets + (S - 1) * self.vstep
        t = np.arange(k) / float(k)
        after = (seg_first + S) * k      # where each curve's last sample goes in the flat samples
        Sg = seg_curve.size

        def samples(weights):            # (Sg * k, 3): segment after segment, curve after curve
            v = (weights @ win).reshape(k, Sg, 3)
            return np.ascontiguousarray(v.transpose(1, 0, 2)).reshape(-1, 3)

        wend = basis_weights(self.basis, 1.0)
        last = sum(wend[j] * self.points[ends + j] for j in range(4))
        pts = np.insert(samples(basis_weights(self.basis, t)), after, last, axis=0)
        cid = np.repeat(np.arange(N, dtype=np.int64), cnt)
        u = (np.arange(cid.size, dtype=np.int64) - first[cid]) / float(k)
        return CurveSet(pts, cnt), u


def _arc_between(pa, da, pb, db, h):
    """Arc length of a cubic piece from its ends ``pa``, ``pb`` and tangents ``da``, ``db`` over a
    parameter span ``h`` (Gravesen: the mean of the chord and of the Bezier control polygon of the
    piece; the error falls ~16x per halving, against 4x for the chord alone)."""
    a = da * (h / 3.0)[..., None]
    b = db * (h / 3.0)[..., None]
    chord = pb - pa
    mid = chord - b - a
    poly = _norm(a) + _norm(mid) + _norm(b)
    poly += _norm(chord)
    poly *= 0.5
    return poly


def _norm(v):
    return np.sqrt(np.einsum("...k,...k->...", v, v))  # ~3x np.linalg.norm on (n, 3)


def cubic_polyline(curves: CurveSet, basis: CurveBasis, per_segment: int = ARC_SAMPLES,
                   phantoms: str = "reflect") -> tuple[CurveSet, np.ndarray]:
    """Each cubic curve sampled ``per_segment`` times per segment, as a polyline.

    Returns ``(polyline CurveSet, u (P',))``: ``segments * per_segment + 1`` points per curve
    (a periodic curve ends where it starts), and the curve parameter of every sample.
    """
    return _Cubic(curves, basis, phantoms).table(int(per_segment))


def resample_cubic(curves: CurveSet, basis: CurveBasis, n_points: int, per_segment: int = ARC_SAMPLES,
                   phantoms: str = "reflect") -> np.ndarray:
    """``(N, n_points, 3)``: points *on* each cubic curve at ``n_points`` even arc lengths.

    Arc lengths come from a table of ``per_segment`` pieces per segment (each measured from its
    ends and tangents, :func:`_arc_between`), refined by Newton steps inside the piece; the
    parameter found is evaluated on the cubic itself, so every point returned lies on the curve
    the renderer draws. Counts must satisfy :func:`cubic_count_problems`.
    """
    n_points = int(n_points)
    if n_points < 2:
        raise InputError(f"n_points must be >= 2, got {n_points}")
    N = curves.n_curves
    if N == 0:
        return np.zeros((0, n_points, 3))
    cub = _Cubic(curves, basis, phantoms)
    k = int(per_segment)
    S = cub.segments
    seg_curve = np.repeat(np.arange(N, dtype=np.int64), S)
    seg_first = np.cumsum(S) - S
    seg_in = np.arange(seg_curve.size, dtype=np.int64) - seg_first[seg_curve]
    Sg = seg_curve.size
    win = cub.points[(cub.offsets[seg_curve] + seg_in * cub.vstep)[None, :] + np.arange(4)[:, None]].reshape(4, -1)
    # a table per segment, (k + 1) samples with both ends: no curve-end bookkeeping, and each
    # interval's tangents are its own segment's (one-sided at a bezier knot)
    t = np.arange(k + 1) / float(k)
    P = (basis_weights(cub.basis, t) @ win).reshape(k + 1, Sg, 3)
    D = (basis_weights(cub.basis, t, True) @ win).reshape(k + 1, Sg, 3)
    cw = np.zeros((k + 1, Sg))
    np.cumsum(_arc_between(P[:-1], D[:-1], P[1:], D[1:], np.full((k, Sg), 1.0 / k)), axis=0, out=cw[1:])
    run = np.cumsum(cw[-1])
    seg_start = run - cw[-1]
    seg_start[1:] = run[:-1]          # exactly the running sum: segment g ends where g + 1 starts
    keys = (seg_start[None, :] + cw).T.ravel()   # (Sg * (k + 1),) in curve, segment, sample order
    c_first = seg_first * (k + 1)
    c_last = (seg_first + S) * (k + 1) - 2        # the last interval's first sample
    start = keys[c_first]
    total = keys[c_last + 1] - start
    s = start[:, None] + total[:, None] * np.linspace(0.0, 1.0, n_points)[None, :]
    J = np.searchsorted(keys, s.ravel(), side="right").reshape(N, n_points) - 1
    np.clip(J, c_first[:, None], c_last[:, None], out=J)
    g, i0 = np.divmod(J, k + 1)
    at_end = i0 == k                  # on a segment's last sample: its last interval
    i0[at_end] = k - 1
    J[at_end] -= 1
    c0, c1 = keys[J], keys[J + 1]
    d = c1 - c0
    f = np.divide(s - c0, d, out=np.zeros_like(s), where=d > 0)
    np.clip(f, 0.0, 1.0, out=f)
    lo = i0 / float(k)
    tt = lo + f / k
    hi = lo + 1.0 / k
    rows = np.broadcast_to(np.arange(N)[:, None], tt.shape)
    piece = seg_in[g]
    # Newton on the arc length inside the table interval, measured the same way as the table
    pa, da = P[i0, g], D[i0, g]
    for _ in range(NEWTON_STEPS):
        pb, db = cub.at_with_tangent(rows, piece + tt, piece)
        arc = _arc_between(pa, da, pb, db, tt - lo)
        speed = _norm(db)
        step = np.divide(c0 + arc - s, speed, out=np.zeros_like(s), where=speed > 0)
        tt = np.clip(tt - step, lo, hi)
    return cub.at(rows, piece + tt, segment=piece)


def resample_basis(curves: CurveSet, basis: CurveBasis, n_points: int, phantoms: str = "reflect") -> np.ndarray:
    """``(N, n_points, 3)`` even arc-length points of curves of one ``basis``: linear ones by
    :func:`resample` (bytes as before), cubic ones by :func:`resample_cubic`."""
    if not basis.cubic:
        return resample(curves, n_points)
    return resample_cubic(curves, basis, n_points, phantoms=phantoms)


def start_points(curves: CurveSet, basis: CurveBasis, phantoms: str = "reflect") -> np.ndarray:
    """``(N, 3)`` where each curve starts (its first point unless cubic nonperiodic bspline /
    catmullRom, whose curves start inside their control polygon). Empty curves give NaN."""
    out = np.full((curves.n_curves, 3), np.nan)
    has = curves.counts > 0
    out[has] = curves.points[curves.offsets[has]]
    if basis.cubic and _effective_wrap(basis) in ("nonperiodic", "periodic") and basis.basis != "bezier":
        ok, _ = cubic_count_problems(curves.counts, basis)
        rows = np.flatnonzero(ok)
        if rows.size:
            sub = subset(curves, rows)
            out[rows] = _Cubic(sub, basis, phantoms).at(np.arange(rows.size), np.zeros(rows.size))
    return out


def subset(curves: CurveSet, rows) -> CurveSet:
    """The curves ``rows`` (int indices, in that order) as a curve set of their own."""
    rows = np.asarray(rows, np.int64)
    cnt = curves.counts[rows]
    first = np.cumsum(cnt) - cnt
    idx = np.repeat(curves.offsets[rows] - first, cnt) + np.arange(int(cnt.sum()), dtype=np.int64)
    return CurveSet(curves.points[idx], cnt)


def resample_bases(curves: CurveSet, bases, basis_of_curve, n_points: int, rows=None,
                   phantoms: str = "reflect") -> np.ndarray:
    """``(len(rows), n_points, 3)``: curves of several bases (``bases`` a list of
    :class:`CurveBasis`, ``basis_of_curve (N,)`` indices into it) resampled by arc length.

    ``rows``: the curves to resample (default all); they must have valid counts for their basis.
    One pass per basis present, not per curve.
    """
    rows = np.arange(curves.n_curves) if rows is None else np.asarray(rows, np.int64)
    fo = np.asarray(basis_of_curve, np.int64)[rows]
    out = np.empty((rows.size, int(n_points), 3))
    for f in np.unique(fo):
        sel = np.flatnonzero(fo == f)
        out[sel] = resample_basis(subset(curves, rows[sel]), bases[int(f)], n_points, phantoms=phantoms)
    return out


def drawn_polylines(curves: CurveSet, bases, basis_of_curve, per_segment: int = 4) -> CurveSet:
    """The curves as polylines to draw, in their order: cubic ones sampled ``per_segment`` times
    a segment (:func:`cubic_polyline`), linear ones and cubic ones whose counts USD rejects as
    their control points."""
    fo = np.asarray(basis_of_curve, np.int64)
    counts = curves.counts.copy()
    pts, owner = [], []
    for f, basis in enumerate(bases):
        rows = np.flatnonzero(fo == f)
        plain = rows
        if basis.cubic and rows.size:
            ok, _ = cubic_count_problems(curves.counts[rows], basis)
            plain, cubic = rows[~ok], rows[ok]
            if cubic.size:
                line, _ = cubic_polyline(subset(curves, cubic), basis, per_segment)
                counts[cubic] = line.counts
                pts.append(line.points)
                owner.append(np.repeat(cubic, line.counts))
        if plain.size:
            sub = subset(curves, plain)
            pts.append(sub.points)
            owner.append(np.repeat(plain, sub.counts))
    if not pts:
        return CurveSet(np.zeros((0, 3)), counts)
    order = np.argsort(np.concatenate(owner), kind="stable")
    return CurveSet(np.concatenate(pts)[order], counts)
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
