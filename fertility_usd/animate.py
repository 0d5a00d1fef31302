"""Fur on an animated skin: bind once at rest, then evaluate any frame from the stored binding.

The binding (stored in the fur layer, see ``usd.clips``) is, per hair: its root triangle
(``surfaceFace`` + ``surfaceTriangle``) and barycentrics (``surfaceBary``), its guides and
weights, its rest shape (the rest points) and its **rest root frame**: three orthonormal rows
``(tangent, bitangent, normal)`` where the normal is the smooth skin normal at the root and the
tangent is the root triangle's first edge ``c1 - c0`` made orthogonal to it.

A frame, for every hair (numpy only, no style mesh, no GOPs):

- the root is the same barycentric point of the same triangle of the deformed skin;
- the frame is built the same way on the deformed skin, and the hair's rest offsets, expressed
  in the rest frame, are put back in the deformed frame. That rotation takes the rest normal onto
  the deformed one *and* follows the surface's twist about it (the edge tangent turns with the
  skin), so a hair keeps its angle to the skin, and every segment keeps its rest length.

Time-sampled guides (a simulation) are re-blended every frame with the stored weights: each
guide's offsets at the frame are carried from its root's deformed frame back to its rest frame,
the groom's GOP chain runs on the rest pose with those guides (``pipeline.grow_fur``), and the
result is carried to the deformed skin as above (:class:`GuideFrames`).

Array shapes: ``H`` hairs, ``C`` points per hair, ``V`` skin points, ``T`` triangles.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from fertility_usd.core.skin import _columns, vertex_normal_columns, vertex_normals  # noqa: F401 (re-exported)
from fertility_usd.core.threads import worker_count
from fertility_usd.errors import InputError

#: hairs per block in the frame loop: ~30 column temporaries of BLOCK float64 and the block's
#: output stay in a core's cache
BLOCK = 1 << 13


def _threads() -> int:
    return worker_count()


def _frame_columns(X, N, i0, i1, i2, b0, b1, b2):
    """Roots and frame rows of some hairs, all as ``(n,)`` columns: ``(root, t, bt, n)``, each a
    list of three. ``X``/``N``: point / vertex-normal columns; ``i*``: the root triangles'
    corners; ``b*``: barycentrics. Column arithmetic: the same operations in the same order for
    every hair, whatever the block it comes in."""
    c0 = [x.take(i0) for x in X]
    e1 = [x.take(i1) - c for x, c in zip(X, c0)]
    e2 = [x.take(i2) - c for x, c in zip(X, c0)]
    root = [c + b1 * u + b2 * v for c, u, v in zip(c0, e1, e2)]
    n = [b0 * m.take(i0) + b1 * m.take(i1) + b2 * m.take(i2) for m in N]
    length = np.sqrt(_dot3(n, n))
    bad = length < 1e-12
    if bad.any():
        face = _cross3([u[bad] for u in e1], [v[bad] for v in e2])
        for k in range(3):
            n[k][bad] = face[k]
        length[bad] = np.sqrt(_dot3(face, face))
    length[length <= 0] = 1.0
    for c in n:
        c /= length
    d = _dot3(e1, n)
    t = [u - d * m for u, m in zip(e1, n)]
    tl = np.sqrt(_dot3(t, t))
    weak = tl < 1e-9 * (np.sqrt(_dot3(e1, e1)) + 1e-300)
    if weak.any():  # first edge along the normal: use the second
        nw = [m[weak] for m in n]
        ew = [v[weak] for v in e2]
        dw = _dot3(ew, nw)
        t2 = [v - dw * m for v, m in zip(ew, nw)]
        for k in range(3):
            t[k][weak] = t2[k]
        tl[weak] = np.sqrt(_dot3(t2, t2))
    tl[tl <= 0] = 1.0
    for c in t:
        c /= tl
    return root, t, _cross3(n, t), n


def _dot3(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross3(u, v):
    return [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]]


def root_frames(points, triangles, normals, tri, bary):
    """Roots ``(H, 3)`` and root frames ``(H, 3, 3)`` (rows: tangent, bitangent, normal).

    ``normals``: ``(V, 3)`` vertex normals of ``points`` (:func:`vertex_normals`).
    """
    X = _columns(np.asarray(points, np.float64))
    N = _columns(np.asarray(normals, np.float64))
    corners = triangles[tri]
    bary = np.asarray(bary, np.float64)
    root, t, bt, n = _frame_columns(X, N, corners[:, 0], corners[:, 1], corners[:, 2],
                                    bary[:, 0], bary[:, 1], bary[:, 2])
    F = np.empty((tri.shape[0], 3, 3))
    for r, row in enumerate((t, bt, n)):
        for k in range(3):
            F[:, r, k] = row[k]
    return np.stack(root, axis=1), F


def face_uv_to_bary(uv: np.ndarray, left_handed: bool) -> np.ndarray:
    """``surfaceBary`` ``(u, v)`` back to barycentrics over the core's triangle (see ``core.skin``)."""
    uv = np.asarray(uv, np.float64)
    u, v = (uv[:, 1], uv[:, 0]) if left_handed else (uv[:, 0], uv[:, 1])
    return np.stack([1.0 - u - v, u, v], axis=1)


def triangles_of(skin, face: np.ndarray, fan: np.ndarray) -> np.ndarray:
    """``(H,)`` triangle index of ``(polygon, fan triangle)`` pairs on the triangulated ``skin``."""
    first = np.full(skin.n_faces, -1, np.int64)
    order = np.arange(skin.n_triangles)
    first[skin.tri_face[::-1]] = order[::-1]
    face = np.asarray(face, np.int64)
    if face.size and (face.min() < 0 or face.max() >= skin.n_faces):
        raise InputError(f"{skin.name}: the binding names face {int(face.max())}, the skin has {skin.n_faces}")
    tri = first[face] + np.asarray(fan, np.int64)
    ok = (first[face] >= 0) & (tri < skin.n_triangles)
    ok[ok] &= (skin.tri_face[tri[ok]] == face[ok]) & (skin.tri_fan[tri[ok]] == fan[ok])
    if not ok.all():
        i = int(np.flatnonzero(~ok)[0])
        raise InputError(f"{skin.name}: the binding does not fit this skin's topology (hair {i}: face "
                         f"{int(face[i])}, fan triangle {int(fan[i])}); was it bound to another mesh?")
    return tri


@dataclass(eq=False)
class FrameEvaluator:
    """One groom, ready to evaluate frames: topology, root locations, rest shapes in rest frames."""

    triangles: np.ndarray   # (T, 3)
    tri: np.ndarray         # (H,)
    bary: np.ndarray        # (H, 3)
    local: np.ndarray       # (H, C, 3) float32: rest offsets in the rest root frame
    threads: int = 0

    @classmethod
    def from_rest(cls, skin, tri, bary, rest_points_world, rest_frames, *, threads=0):
        """``rest_points_world (H, C, 3)``, ``rest_frames (H, 3, 3)``: the hairs at rest."""
        d = rest_points_world - rest_points_world[:, :1, :]
        local = np.matmul(d, np.transpose(rest_frames, (0, 2, 1))).astype(np.float32)
        return cls(triangles=skin.triangles, tri=np.asarray(tri, np.int64), bary=np.asarray(bary, np.float64),
                   local=local, threads=threads)

    @property
    def count(self) -> int:
        return int(self.tri.shape[0])

    def _binding_columns(self):
        """Root corners ``(3, H)``, barycentrics ``(3, H)`` and the skin's triangle corners
        ``(3, T)`` as contiguous rows (made once, cached)."""
        cols = self.__dict__.get("_cols")
        if cols is None or cols[0].shape[1] != self.tri.shape[0] or cols[2].shape[1] != self.triangles.shape[0]:
            cols = (np.ascontiguousarray(self.triangles[self.tri].T), np.ascontiguousarray(self.bary.T),
                    np.ascontiguousarray(self.triangles.T))
            self.__dict__["_cols"] = cols
        return cols

    def evaluate(self, points_world, parent_to_world=None, *, local=None) -> np.ndarray:
        """``(H, C, 3)`` float32 hair points in the parent's space (world if no matrix) on the
        skin posed at ``points_world (V, 3)``. ``local`` overrides the stored rest shapes."""
        local = self.local if local is None else local
        X = _columns(np.asarray(points_world, np.float64))
        if parent_to_world is None:
            inv = np.eye(4)
        else:
            inv = np.linalg.inv(np.asarray(parent_to_world, np.float64))
        rot = inv[:3, :3]
        move = inv[3, :3]
        identity = bool((rot == np.eye(3)).all())  # x * 1 + y * 0 + z * 0 == x: skip the products
        H, C = local.shape[:2]
        out = np.empty((H, C, 3), np.float32)
        corners, bary, tri_corners = self._binding_columns()
        spans = [(a, min(a + BLOCK, H)) for a in range(0, H, BLOCK)]
        threads = self.threads or _threads()
        pool = ThreadPoolExecutor(threads) if threads > 1 and len(spans) > 1 else None
        try:
            N = vertex_normal_columns(X, self.triangles, pool=pool, corners=tri_corners)

            def to_parent(v, j):  # column j of (rows v) @ rot
                return v[j] if identity else v[0] * rot[0, j] + v[1] * rot[1, j] + v[2] * rot[2, j]

            def block(a, b):
                root, t, bt, n = _frame_columns(X, N, corners[0, a:b], corners[1, a:b], corners[2, a:b],
                                                bary[0, a:b], bary[1, a:b], bary[2, a:b])
                Fp = np.empty((b - a, 3, 3), np.float32)   # frame rows in parent space
                rp = np.empty((b - a, 3), np.float32)
                for r, row in enumerate((t, bt, n)):
                    for j in range(3):
                        Fp[:, r, j] = to_parent(row, j)
                for j in range(3):
                    rp[:, j] = to_parent(root, j) + move[j]
                o = out[a:b]
                np.matmul(local[a:b], Fp, out=o)
                o.reshape(b - a, C * 3)[...] += np.tile(rp, (1, C))
                o[:, 0] = rp  # the root itself to float32 rounding

            if pool is not None:
                list(pool.map(lambda s: block(*s), spans))
            else:
                for s in spans:
                    block(*s)
        finally:
            if pool is not None:
                pool.shutdown()
        return out

    def frames_at(self, points_world):
        """``(roots (H, 3), frames (H, 3, 3))`` world, on the skin posed at ``points_world``."""
        points_world = np.asarray(points_world, np.float64)
        return root_frames(points_world, self.triangles, vertex_normals(points_world, self.triangles),
                           self.tri, self.bary)


@dataclass(eq=False)
class GuideFrames:
    """Guide roots on the skin, to carry time-sampled guides back into the rest pose."""

    triangles: np.ndarray
    tri: np.ndarray          # (G,) root triangle of each used guide
    bary: np.ndarray         # (G, 3)
    rows: np.ndarray         # (G,) guide numbers
    rest_frames: np.ndarray  # (G, 3, 3)
    rest_roots: np.ndarray   # (G, 3)

    @classmethod
    def from_style(cls, rest_skin, style):
        rows = np.flatnonzero(style.used)
        tri = np.asarray(style.root_tri, np.int64)[rows]
        bary = np.asarray(style.root_bary, np.float64)[rows]
        pts = rest_skin.points
        root, F = root_frames(pts, rest_skin.triangles, vertex_normals(pts, rest_skin.triangles), tri, bary)
        return cls(rest_skin.triangles, tri, bary, rows, F, root)

    def to_rest(self, guide_points, counts, skin_points):
        """``(P, 3)`` guide points at a frame, carried from each guide root's frame on the posed skin
        (``skin_points``) to its rest frame: the guides as the rest pose would see them."""
        guide_points = np.asarray(guide_points, np.float64)
        counts = np.asarray(counts, np.int64)
        _, F = root_frames(skin_points, self.triangles, vertex_normals(skin_points, self.triangles),
                           self.tri, self.bary)
        R = np.matmul(np.transpose(F, (0, 2, 1)), self.rest_frames)  # deformed world -> rest world
        out = guide_points.copy()
        offsets = np.cumsum(counts) - counts
        per_point = np.full(guide_points.shape[0], -1, np.int64)
        slot = np.full(counts.size, -1, np.int64)
        slot[self.rows] = np.arange(self.rows.size)
        guide_of_point = np.repeat(np.arange(counts.size), counts)
        per_point[:] = slot[guide_of_point]
        ok = per_point >= 0
        first = guide_points[offsets[guide_of_point[ok]]]
        d = guide_points[ok] - first
        out[ok] = np.einsum("pj,pjk->pk", d, R[per_point[ok]]) + self.rest_roots[per_point[ok]]
        return out


def segment_normal_angles(points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """``(H,)`` degrees between each hair's first segment and the normal at its root."""
    d = np.asarray(points[:, 1], np.float64) - np.asarray(points[:, 0], np.float64)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    c = np.clip(np.einsum("ij,ij->i", d, normals), -1.0, 1.0)
    return np.degrees(np.arccos(c))
