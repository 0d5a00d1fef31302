"""The skin: a polygon mesh turned into triangles, with the bookkeeping back to its faces.

Shapes used throughout the core:

- ``points``: ``(V, 3)`` float64, world space.
- ``face_counts``: ``(F,)`` int, vertices per polygon; ``face_indices``: ``(sum(face_counts),)`` int.
- ``triangles``: ``(T, 3)`` int64 point indices, counter-clockwise seen from outside (a
  ``leftHanded`` mesh is flipped on the way in, so the core sees one convention).
- ``tri_face``: ``(T,)`` the polygon each triangle comes from; ``tri_fan``: ``(T,)`` which fan
  triangle of that polygon it is. Polygon ``f`` with corners ``c0..c(k-1)`` becomes the fan
  ``(c0, c(j+1), c(j+2))`` for ``j = 0..k-3``; a point ``(face, fan, u, v)`` is
  ``(1-u-v)*c0 + u*c(j+1) + v*c(j+2)`` (for a left-handed face the same corners apply: only
  the winding used for normals is flipped).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fertility_usd.core import native
from fertility_usd.core.arrays import surely_finite
from fertility_usd.core.threads import run_blocks
from fertility_usd.errors import InputError

native.declare("fu_triangulate", None, native.c_void_p, native.c_void_p, native.c_int64, native.c_void_p,
               native.c_int64, native.c_void_p, native.c_void_p, native.c_void_p, native.c_void_p)
native.declare("fu_vertex_normals", None, native.c_void_p, native.c_void_p, native.c_int64, native.c_int64,
               native.c_void_p, native.c_void_p)
native.declare("fu_area_vectors", None, native.c_void_p, native.c_void_p, native.c_int64, native.c_int64,
               native.c_void_p)
native.declare("fu_face_normals", None, native.c_void_p, native.c_void_p, native.c_int64, native.c_void_p)
native.declare("fu_smooth_normals", native.c_int64, native.c_void_p, native.c_void_p, native.c_void_p,
               native.c_void_p, native.c_int64, native.c_int64, native.c_void_p, native.c_void_p)
native.declare("fu_bbox", native.c_int64, native.c_int64, native.c_void_p, native.c_void_p)
native.declare("fu_corner_gather", native.c_int64, native.c_int64, native.c_int64, native.c_void_p, native.c_int64,
               native.c_void_p, native.c_int64, native.c_void_p, native.c_int64, native.c_int64, native.c_int64,
               native.c_int64, native.c_void_p)


#: rows per block in whole-skin loops: ~1.5 MB temporaries, reused from cache instead of fresh
#: pages (a fresh page costs more than the arithmetic on it)
_BLOCK = 1 << 16


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Row-wise cross product of ``(N, 3)`` arrays (np.cross is several times slower on big N)."""
    out = np.empty_like(u)
    out[:, 0] = u[:, 1] * v[:, 2] - u[:, 2] * v[:, 1]
    out[:, 1] = u[:, 2] * v[:, 0] - u[:, 0] * v[:, 2]
    out[:, 2] = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
    return out


def _columns(a: np.ndarray) -> list[np.ndarray]:
    """The three columns of an ``(N, 3)`` array as contiguous ``(N,)`` arrays."""
    return [np.ascontiguousarray(a[:, k]) for k in range(3)]


def _area_block(X, corners, w, s, e):
    """Rows ``s:e`` of the three area-vector columns ``w``, from point columns ``X`` and the
    triangles' corner columns ``corners (3, T)``."""
    i0, i1, i2 = corners[0, s:e], corners[1, s:e], corners[2, s:e]
    a = [x.take(i0) for x in X]
    u = [x.take(i1) - ak for x, ak in zip(X, a)]
    v = [x.take(i2) - ak for x, ak in zip(X, a)]
    tmp = a[0]  # scratch
    for k in range(3):
        k1, k2 = (k + 1) % 3, (k + 2) % 3
        o = w[k][s:e]
        np.multiply(u[k1], v[k2], out=o)
        np.multiply(u[k2], v[k1], out=tmp)
        o -= tmp


def area_vector_columns(X, triangles: np.ndarray, pool=None, corners=None) -> list[np.ndarray]:
    """:func:`area_vectors` as three ``(T,)`` columns, from point columns ``X`` (three ``(V,)``).

    Column arithmetic in blocks (the same operations, in the same order, as :func:`_cross` on
    rows: bitwise the same result); ``pool`` (an executor) spreads the blocks over threads;
    ``corners``: ``triangles.T`` made contiguous, when the caller keeps it (gathers are faster).
    """
    nt = triangles.shape[0]
    if corners is None:
        corners = np.ascontiguousarray(triangles.T)
    w = [np.empty(nt) for _ in range(3)]
    spans = [(s, min(s + _BLOCK, nt)) for s in range(0, nt, _BLOCK)]
    if pool is not None and len(spans) > 1:
        list(pool.map(lambda se: _area_block(X, corners, w, *se), spans))
    else:
        for se in spans:
            _area_block(X, corners, w, *se)
    return w


def area_vectors(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """``(T, 3)`` cross product of two edges of every triangle (length: twice its area)."""
    return np.stack(area_vector_columns(_columns(np.asarray(points, np.float64)), triangles), axis=1)


def vertex_normal_columns(X, triangles: np.ndarray, weighted=None, pool=None, corners=None) -> list[np.ndarray]:
    """:func:`vertex_normals` as three ``(V,)`` columns, from point columns ``X`` (bitwise the same).

    The per-point sums are ``np.bincount`` per axis and corner slot (it holds the GIL: serial;
    three calls over the ``(T,)`` corner columns cost ~2x less than one over the repeated
    ``(3T,)`` weights); ``pool``/``corners`` as for :func:`area_vector_columns`."""
    if corners is None:
        corners = np.ascontiguousarray(triangles.T)
    if weighted is None:
        weighted = area_vector_columns(X, triangles, pool, corners)
    nv = X[0].shape[0]
    n = []
    for w in weighted:
        total = np.bincount(corners[0], weights=w, minlength=nv)
        total += np.bincount(corners[1], weights=w, minlength=nv)
        total += np.bincount(corners[2], weights=w, minlength=nv)
        n.append(total)
    length = n[0] * n[0]
    length += n[1] * n[1]
    length += n[2] * n[2]
    np.sqrt(length, out=length)
    ok = length > 0
    return [np.divide(c, length, out=np.zeros_like(c), where=ok) for c in n]


def vertex_normals(points: np.ndarray, triangles: np.ndarray, weighted: np.ndarray | None = None) -> np.ndarray:
    """``(V, 3)`` area-weighted unit vertex normals of ``points`` (zero rows for lone points).

    ``weighted``: the triangles' :func:`area_vectors`, when the caller has them. A function of
    the points alone, so an animated skin gets its normals per frame without a new ``Skin``.
    """
    X = _columns(np.asarray(points, np.float64))
    w = None if weighted is None else _columns(np.asarray(weighted, np.float64))
    return np.stack(vertex_normal_columns(X, triangles, w), axis=1)


@dataclass(eq=False)
class Skin:
    """A triangulated skin. Build it with :func:`triangulate`, not by hand."""

    points: np.ndarray
    triangles: np.ndarray
    tri_face: np.ndarray
    tri_fan: np.ndarray
    n_faces: int
    name: str = "skin"
    #: faces with fewer than 3 corners, or listed in holeIndices: no triangle, no fur
    skipped_faces: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    left_handed: bool = False
    #: (T, 3) face-vertex index (into faceVertexIndices) of each triangle corner, for reading
    #: faceVarying primvars at triangle corners
    tri_face_vertex: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.int64))
    _cache: dict = field(default_factory=dict, repr=False)

    @property
    def n_points(self) -> int:
        return int(self.points.shape[0])

    @property
    def n_triangles(self) -> int:
        return int(self.triangles.shape[0])

    def triangle_corners(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The three corner positions of every triangle, each ``(T, 3)``."""
        tri = self.triangles
        return (np.take(self.points, tri[:, 0], axis=0), np.take(self.points, tri[:, 1], axis=0),
                np.take(self.points, tri[:, 2], axis=0))

    def _area_vectors(self) -> np.ndarray:
        """``(T, 3)`` cross products of two triangle edges (length = twice the area). Cached."""
        if "area_vectors" not in self._cache:
            lib = native.library()
            if lib is not None:
                p = np.ascontiguousarray(self.points, np.float64)
                tri = np.ascontiguousarray(self.triangles, np.int64)
                out = np.empty((tri.shape[0], 3), np.float64)
                rows = 4 * _BLOCK

                def block(s):
                    lib.fu_area_vectors(native.ptr(p, np.float64), native.ptr(tri, np.int64), s,
                                        min(s + rows, tri.shape[0]), out.ctypes.data)

                run_blocks(block, range(0, tri.shape[0], rows))
                self._cache["area_vectors"] = out
            else:
                self._cache["area_vectors"] = area_vectors(self.points, self.triangles)
        return self._cache["area_vectors"]

    def triangle_areas(self) -> np.ndarray:
        """``(T,)`` triangle areas (zero for degenerate triangles)."""
        if "areas" not in self._cache:
            n = self._area_vectors()
            self._cache["areas"] = 0.5 * np.sqrt(np.einsum("ij,ij->i", n, n))
        return self._cache["areas"]

    def face_normals(self) -> np.ndarray:
        """``(T, 3)`` unit triangle normals; zero rows for degenerate triangles."""
        if "face_normals" not in self._cache:
            n = self._area_vectors()
            lib = native.library()
            if lib is not None:
                n = np.ascontiguousarray(n, np.float64)
                areas = np.ascontiguousarray(self.triangle_areas(), np.float64)
                out = np.empty_like(n)
                lib.fu_face_normals(native.ptr(n, np.float64), native.ptr(areas, np.float64), n.shape[0],
                                    out.ctypes.data)
                self._cache["face_normals"] = out
                return out
            length = (2.0 * self.triangle_areas())[:, None]
            self._cache["face_normals"] = np.divide(n, length, out=np.zeros_like(n), where=length > 0)
        return self._cache["face_normals"]

    def vertex_normals(self) -> np.ndarray:
        """``(V, 3)`` area-weighted unit vertex normals (zero where a point has no triangle).

        Smooth normals matter: hair frames built from them turn continuously across edges, so
        neighbouring hairs on a curved patch never jump in direction.
        """
        if "vertex_normals" not in self._cache:
            lib = native.library()
            if lib is not None:
                w = np.ascontiguousarray(self._area_vectors(), np.float64)
                tri = np.ascontiguousarray(self.triangles, np.int64)
                out = np.empty((self.n_points, 3), np.float64)
                scratch = np.empty_like(out)
                lib.fu_vertex_normals(native.ptr(tri, np.int64), native.ptr(w, np.float64), tri.shape[0],
                                      self.n_points, out.ctypes.data, scratch.ctypes.data)
                del scratch
                self._cache["vertex_normals"] = out
            else:
                self._cache["vertex_normals"] = vertex_normals(self.points, self.triangles, self._area_vectors())
        return self._cache["vertex_normals"]

    def evaluate(self, tri: np.ndarray, bary: np.ndarray, values: np.ndarray | None = None) -> np.ndarray:
        """Interpolate per-point ``values`` (default: positions) at ``(tri (Q,), bary (Q,3))``."""
        values = self.points if values is None else values
        out = np.empty((tri.shape[0],) + values.shape[1:], np.result_type(values, bary))

        def block(s):  # blocks: temporaries stay in cache; large gathers, so threads gain
            out[s:s + _BLOCK] = self._interpolate_block(values, tri, bary, slice(s, s + _BLOCK))

        run_blocks(block, range(0, tri.shape[0], _BLOCK))
        return out

    def _interpolate_block(self, values, tri, bary, rows: slice) -> np.ndarray:
        """``values`` interpolated at the queries ``rows`` of ``(tri, bary)`` (a new array)."""
        corners = self.triangles[tri[rows]]
        b = bary[rows]
        o = b[:, 0:1] * np.take(values, corners[:, 0], axis=0)
        o += b[:, 1:2] * np.take(values, corners[:, 1], axis=0)
        o += b[:, 2:3] * np.take(values, corners[:, 2], axis=0)
        return o

    def smooth_normals_at(self, tri: np.ndarray, bary: np.ndarray) -> np.ndarray:
        """``(Q, 3)`` unit normals interpolated from vertex normals (face normal as fallback)."""
        normals = self.vertex_normals()
        lib = native.library()
        if lib is not None:
            return self._native_smooth_normals(lib, normals, tri, bary)
        out = np.empty((tri.shape[0], 3))
        fallback = []

        def block(s):  # interpolate and normalise block by block, on the worker threads
            sl = slice(s, s + _BLOCK)
            n = self._interpolate_block(normals, tri, bary, sl)
            length = n[:, 0] * n[:, 0]
            length += n[:, 1] * n[:, 1]
            length += n[:, 2] * n[:, 2]
            np.sqrt(length, out=length)
            bad = length < 1e-12
            if bad.any():  # opposite normals cancelled: the triangle's own normal
                fallback.append(s + np.flatnonzero(bad))
                length[bad] = 1.0
            np.divide(n, length[:, None], out=out[sl])

        run_blocks(block, range(0, tri.shape[0], _BLOCK))
        if fallback:
            rows = np.concatenate(fallback)
            out[rows] = self.face_normals()[tri[rows]]
        return out

    def _native_smooth_normals(self, lib, normals, tri, bary) -> np.ndarray:
        """:meth:`smooth_normals_at` by the kernel, in blocks over the worker threads."""
        tri = np.ascontiguousarray(tri, np.int64)
        bary = np.ascontiguousarray(bary, np.float64)
        corners = np.ascontiguousarray(self.triangles, np.int64)
        n = tri.shape[0]
        out = np.empty((n, 3))
        bad = np.empty(n, bool)
        found = []
        args = (native.ptr(corners, np.int64), native.ptr(normals, np.float64), native.ptr(tri, np.int64),
                native.ptr(bary, np.float64))

        def block(s):
            found.append(lib.fu_smooth_normals(*args, s, min(s + 4 * _BLOCK, n), out.ctypes.data, bad.ctypes.data))

        run_blocks(block, range(0, n, 4 * _BLOCK))
        if sum(found):  # opposite normals cancelled: the triangle's own normal
            rows = np.flatnonzero(bad)
            out[rows] = self.face_normals()[tri[rows]]
        return out

    def bounding_size(self) -> float:
        """Length of the bounding box diagonal: the scale that tolerances are relative to."""
        if "size" not in self._cache:
            if self.n_points == 0:
                self._cache["size"] = 0.0
            else:
                # one pass in C where the kernels are built (the same extremes as numpy's
                # max/min along axis 0, which take ~30 ms each on a 500k-point skin)
                lib = native.library()
                box = np.empty(6)
                if not (lib is not None and self.points.dtype == np.float64 and self.points.flags.c_contiguous
                        and lib.fu_bbox(self.n_points, native.ptr(self.points, np.float64),
                                        native.ptr(box, np.float64)) == 0):
                    box = np.concatenate([self.points.min(axis=0), self.points.max(axis=0)])
                self._cache["size"] = float(np.linalg.norm(box[3:] - box[:3]))
        return self._cache["size"]


def triangulate(points, face_counts, face_indices, hole_indices=None, *, left_handed=False,
                name="skin") -> Skin:
    """Validate a polygon mesh and fan-triangulate it.

    Parameters
    ----------
    points : (V, 3) array_like of float
    face_counts : (F,) array_like of int
    face_indices : (sum(face_counts),) array_like of int
    hole_indices : (H,) array_like of int, optional
        Faces to leave out (USD ``holeIndices``).
    left_handed : bool
        USD ``orientation = "leftHanded"``: triangles are re-wound so normals point outward.
    name : str
        Where the mesh comes from (a prim path); every error message starts with it.

    Raises
    ------
    InputError
        No faces, counts that do not add up, indices out of range, or non-finite points.
        Degenerate faces (fewer than 3 corners) are not errors: they are skipped and listed.
    """
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(f"{name}: points must be an (N, 3) array, found shape {points.shape}")
    bad = None if surely_finite(points) else ~np.isfinite(points).all(axis=1)
    if bad is not None and bad.any():
        raise InputError(f"{name}: {int(bad.sum())} point(s) are NaN or infinite, first at point index "
                         f"{int(np.flatnonzero(bad)[0])}")
    counts = np.asarray(face_counts, dtype=np.int64).reshape(-1)
    indices = np.asarray(face_indices, dtype=np.int64).reshape(-1)
    if counts.size == 0:
        raise InputError(f"{name}: the mesh has no faces (faceVertexCounts is empty)")
    if (counts < 0).any():
        f = int(np.flatnonzero(counts < 0)[0])
        raise InputError(f"{name}: face {f} has a negative vertex count ({int(counts[f])})")
    if int(counts.sum()) != indices.size:
        raise InputError(f"{name}: faceVertexCounts add up to {int(counts.sum())} but faceVertexIndices "
                         f"has {indices.size} entries")
    if indices.size and (int(indices.min()) < 0 or int(indices.max()) >= points.shape[0]):
        out_of_range = (indices < 0) | (indices >= points.shape[0])
        i = int(np.flatnonzero(out_of_range)[0])
        face = int(np.searchsorted(np.cumsum(counts), i, side="right"))
        raise InputError(f"{name}: face {face} uses point index {int(indices[i])}, but the mesh has "
                         f"{points.shape[0]} points")
    n_faces = counts.size
    keep = counts >= 3
    if hole_indices is not None and len(hole_indices):
        holes = np.asarray(hole_indices, dtype=np.int64).reshape(-1)
        holes = holes[(holes >= 0) & (holes < n_faces)]
        keep[holes] = False
    skipped = np.flatnonzero(~keep)

    k = int(counts[0])
    lib = native.library()
    if lib is not None:
        # the general fans in one compiled pass (the same arrays as the numpy ways below)
        n_tri = int(np.where(keep, counts - 2, 0).sum())
        face_vertex = np.empty((n_tri, 3), np.int64)
        triangles = np.empty((n_tri, 3), np.int64)
        tri_face = np.empty(n_tri, np.int64)
        tri_fan = np.empty(n_tri, np.int64)
        keep8 = keep.view(np.uint8)
        counts, indices = np.ascontiguousarray(counts), np.ascontiguousarray(indices)
        lib.fu_triangulate(native.ptr(counts, np.int64), native.ptr(keep8, np.uint8), n_faces,
                           native.ptr(indices, np.int64), int(bool(left_handed)), native.ptr(face_vertex, np.int64),
                           native.ptr(triangles, np.int64), native.ptr(tri_face, np.int64), native.ptr(tri_fan, np.int64))
    elif skipped.size == 0 and (counts == k).all():
        # every face has k corners (all triangles, all quads: what exporters write): the fans
        # are a regular pattern, without the repeats and gathers of the general case
        fan = k - 2
        tri_face = np.repeat(np.arange(n_faces, dtype=np.int64), fan) if fan > 1 else np.arange(n_faces, dtype=np.int64)
        tri_fan = np.tile(np.arange(fan, dtype=np.int64), n_faces) if fan > 1 else np.zeros(n_faces, np.int64)
        base = tri_face * k
    else:
        starts = np.zeros(n_faces, np.int64)
        np.cumsum(counts[:-1], out=starts[1:])
        fans = np.where(keep, counts - 2, 0)
        tri_face = np.repeat(np.arange(n_faces, dtype=np.int64), fans)
        first_of_face = np.repeat(np.cumsum(fans) - fans, fans)
        tri_fan = (np.arange(tri_face.size, dtype=np.int64) - first_of_face)
        base = starts[tri_face]
    if lib is None:
        face_vertex = np.stack([base, base + tri_fan + 1, base + tri_fan + 2], axis=1)
        if left_handed:
            face_vertex = face_vertex[:, [0, 2, 1]]
        triangles = indices[face_vertex]
    if triangles.shape[0] == 0:
        raise InputError(f"{name}: the mesh has no usable faces ({n_faces} faces, all holes or with "
                         f"fewer than 3 corners)")
    return Skin(points=points, triangles=np.ascontiguousarray(triangles), tri_face=tri_face,
                tri_fan=tri_fan.astype(np.int32), n_faces=n_faces, name=name, skipped_faces=skipped,
                left_handed=left_handed, tri_face_vertex=face_vertex)


def corner_values(skin: Skin, values, interpolation: str, indices=None) -> np.ndarray:
    """A USD-style primvar as ``(T, 3, ...)`` values at the triangle corners.

    ``interpolation`` is ``constant``, ``uniform`` (per face), ``vertex``/``varying`` (per point)
    or ``faceVarying`` (per face-vertex); ``indices`` (for indexed primvars) maps elements to
    ``values`` rows. Raises ``InputError`` when the element count does not fit the mesh.
    Float64 out; ``values`` float32 or float64 (any other type is converted first).
    """
    out = _native_corner_values(skin, values, interpolation, indices)
    if out is not None:
        return out
    values = np.asarray(values, np.float64)
    if indices is not None and len(indices):
        idx = np.asarray(indices, np.int64)
        if (idx < 0).any() or (idx >= len(values)).any():
            raise InputError(f"{skin.name}: primvar indices out of range [0, {len(values)})")
        values = values[idx]
    n = values.shape[0] if values.ndim else 1
    if interpolation == "constant":
        flat = values.reshape(1, -1)[0] if values.ndim else values
        return np.broadcast_to(flat, (skin.n_triangles, 3) + np.shape(flat)).copy()
    expected = {"uniform": skin.n_faces, "vertex": skin.n_points, "varying": skin.n_points,
                "faceVarying": int(skin.tri_face_vertex.max(initial=-1)) + 1}
    if interpolation not in expected:
        raise InputError(f"{skin.name}: primvar interpolation {interpolation!r} is not one of "
                         f"constant, uniform, vertex, varying, faceVarying")
    if interpolation == "faceVarying":
        if n < expected["faceVarying"]:
            raise InputError(f"{skin.name}: faceVarying primvar has {n} values, the mesh needs "
                             f"{expected['faceVarying']}")
        return values[skin.tri_face_vertex]
    if n != expected[interpolation]:
        raise InputError(f"{skin.name}: {interpolation} primvar has {n} values, the mesh needs "
                         f"{expected[interpolation]}")
    if interpolation == "uniform":
        return np.repeat(values[skin.tri_face][:, None], 3, axis=1)
    return values[skin.triangles]


def _native_corner_values(skin: Skin, values, interpolation: str, indices):
    """:func:`corner_values` by the compiled gather (float32 values read as they are, no float64
    copy first), in blocks over the workers; None where it does not apply or numpy must raise."""
    lib = native.library()
    if lib is None or interpolation not in ("faceVarying", "vertex", "varying", "uniform"):
        return None
    v = np.asarray(values)
    if v.ndim not in (1, 2) or v.dtype not in (np.float32, np.float64) or 0 in v.shape:
        return None
    item = v.itemsize
    if v.strides[0] < 0 or v.strides[0] % item or (v.ndim == 2 and v.strides[1] != item):
        return None  # rows of contiguous values, any row step (a view of some columns)
    idx = None
    if indices is not None and len(indices):
        idx = np.ascontiguousarray(indices, np.int64)
        if (idx < 0).any() or (idx >= v.shape[0]).any():
            return None
    n = v.shape[0] if idx is None else idx.shape[0]
    if interpolation == "faceVarying":
        rows, per_corner = skin.tri_face_vertex, 1
    elif interpolation == "uniform":
        rows, per_corner = skin.tri_face, 0
        if n != skin.n_faces:
            return None
    else:
        rows, per_corner = skin.triangles, 1
        if n != skin.n_points:
            return None
    rows = np.ascontiguousarray(rows, np.int64)
    T = skin.n_triangles
    width = 1 if v.ndim == 1 else v.shape[1]
    out = np.empty((T, 3) + v.shape[1:], np.float64)
    step = 4 * _BLOCK
    failed = []
    args = (native.ptr(rows, np.int64), per_corner, 0 if idx is None else idx.ctypes.data,
            0 if idx is None else idx.shape[0], v.ctypes.data, int(v.dtype == np.float32), v.shape[0],
            v.strides[0] // item, width, out.ctypes.data)

    def block(s):
        failed.append(lib.fu_corner_gather(s, min(s + step, T), *args))

    run_blocks(block, range(0, T, step))
    return None if any(failed) else out


def interpolate_corners(corner: np.ndarray, tri: np.ndarray, bary: np.ndarray) -> np.ndarray:
    """Interpolate ``(T, 3, ...)`` corner values at ``(tri (Q,), bary (Q, 3))``."""
    c = corner[tri]
    return np.einsum("qk,qk...->q...", bary, c)


def triangle_bary_to_face_uv(skin: Skin, tri: np.ndarray, bary: np.ndarray) -> np.ndarray:
    """``(Q, 2)`` the ``(u, v)`` stored in ``surfaceBary``: weights of fan corners j+1 and j+2.

    For a left-handed skin the core's triangles are re-wound ``(c0, c(j+2), c(j+1))``, so the two
    weights swap back to the polygon's own corner order here.
    """
    if skin.left_handed:
        return np.ascontiguousarray(bary[:, [2, 1]])
    return np.ascontiguousarray(bary[:, 1:3])
