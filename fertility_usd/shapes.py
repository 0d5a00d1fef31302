"""Sample geometry for tests, benchmarks and the committed sample assets (numpy/scipy only).

Everything here is deterministic: the same arguments (and seed) give the same arrays. Nothing
imports ``pxr``; ``samples/build_samples.py`` turns these arrays into USD.

Shapes used throughout:

- ``points``: ``(V, 3)`` float64.
- ``face_counts``: ``(F,)`` int64 corners per polygon; ``face_indices``: ``(N,)`` int64 with
  ``N = face_counts.sum()``. Polygons wind counter-clockwise seen from outside, so the right-hand
  normal points out of every closed part.
- ``st``: ``(N, 2)`` float64 face-varying UVs; part ``k`` lies in UDIM tile ``u in [k, k+1]``.
- ``vertex_part``: ``(V,)`` int64 index into ``part_names``; every polygon lies in one part.

The sample meshes are made of separate closed islands that cut into each other, as character
models usually are: the ears and the eye of :func:`creature_head` and the fingers of
:func:`hand` poke into the head or the palm. ``Mesh.buried`` marks the vertices that lie inside
another part (no guides, no fur there).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from numpy.random import PCG64, Generator
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import Delaunay, cKDTree

__all__ = [
    "Mesh",
    "Guides",
    "creature_head",
    "hand",
    "flat_sheet",
    "fan_triangles",
    "face_normals",
    "vertex_normals",
    "signed_volume",
    "islands",
    "place_guides",
    "grow_guides",
    "sample_guides",
]


# --------------------------------------------------------------------------------------------
# Containers
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Mesh:
    """A polygon mesh with per-part bookkeeping.

    Attributes
    ----------
    points : (V, 3) float64
    face_counts : (F,) int64
    face_indices : (N,) int64
    st : (N, 2) float64
        Face-varying UVs.
    vertex_part : (V,) int64
        Part of each vertex, an index into ``part_names``.
    part_names : tuple of str
    buried : (V,) bool
        The vertex lies inside another part (hidden: no guides, zero density).
    part_lean : (P, 3) float64
        The direction the guides of each part lean towards (unit, or zero: no guides wanted).
    """

    points: np.ndarray
    face_counts: np.ndarray
    face_indices: np.ndarray
    st: np.ndarray
    vertex_part: np.ndarray
    part_names: tuple
    buried: np.ndarray
    part_lean: np.ndarray

    @property
    def face_offsets(self) -> np.ndarray:
        """``(F,)`` start of each polygon in ``face_indices``."""
        return np.cumsum(self.face_counts) - self.face_counts

    @property
    def face_part(self) -> np.ndarray:
        """``(F,)`` part of each polygon (that of its first corner)."""
        return self.vertex_part[self.face_indices[self.face_offsets]]

    @property
    def face_buried(self) -> np.ndarray:
        """``(F,)`` bool: some corner of the polygon is buried inside another part."""
        hit = self.buried[self.face_indices].astype(np.int64)
        return np.add.reduceat(hit, self.face_offsets) > 0

    def part_index(self, name: str) -> int:
        """Index of the part called ``name``."""
        return self.part_names.index(name)

    def density(self) -> np.ndarray:
        """``(V,)`` float64 fur density: 1, and 0 on buried vertices and parts without lean."""
        lean_len = np.linalg.norm(self.part_lean, axis=1)
        d = (lean_len[self.vertex_part] > 0).astype(np.float64)
        d[self.buried] = 0.0
        return d


@dataclass(frozen=True, eq=False)
class Guides:
    """Guide curves grown on a :class:`Mesh`.

    Attributes
    ----------
    roots : (G, 3) float64
        On the surface; ``curves[:, 0] == roots``.
    normals : (G, 3) float64
        Unit outward surface normal at each root.
    faces : (G,) int64
        The polygon each root lies on.
    part : (G,) int64
        Part of each guide (index into the mesh's ``part_names``).
    curves : (G, n_points, 3) float64
    """

    roots: np.ndarray
    normals: np.ndarray
    faces: np.ndarray
    part: np.ndarray
    curves: np.ndarray


# --------------------------------------------------------------------------------------------
# Mesh utilities
# --------------------------------------------------------------------------------------------


def fan_triangles(face_counts, face_indices) -> tuple[np.ndarray, np.ndarray]:
    """Split polygons into fans ``(c0, c(j+1), c(j+2))``.

    Parameters
    ----------
    face_counts : (F,) int
    face_indices : (N,) int

    Returns
    -------
    triangles : (T, 3) int64
    tri_face : (T,) int64
        The polygon each triangle comes from.
    """
    counts = np.asarray(face_counts, dtype=np.int64)
    idx = np.asarray(face_indices, dtype=np.int64)
    offsets = np.cumsum(counts) - counts
    n_tri = np.maximum(counts - 2, 0)
    tri_face = np.repeat(np.arange(counts.size, dtype=np.int64), n_tri)
    fan = np.arange(tri_face.size, dtype=np.int64) - np.repeat(np.cumsum(n_tri) - n_tri, n_tri)
    start = offsets[tri_face]
    tris = np.stack([idx[start], idx[start + fan + 1], idx[start + fan + 2]], axis=1)
    return tris, tri_face


def face_normals(points, triangles) -> np.ndarray:
    """``(T, 3)`` unit right-hand normals of ``triangles (T, 3)`` (zero rows if degenerate)."""
    p = np.asarray(points, dtype=np.float64)
    a, b, c = p[triangles[:, 0]], p[triangles[:, 1]], p[triangles[:, 2]]
    n = np.cross(b - a, c - a)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, length, out=np.zeros_like(n), where=length > 0)


def vertex_normals(points, face_counts, face_indices) -> np.ndarray:
    """``(V, 3)`` area-weighted unit vertex normals of a polygon mesh."""
    p = np.asarray(points, dtype=np.float64)
    tris, _ = fan_triangles(face_counts, face_indices)
    a, b, c = p[tris[:, 0]], p[tris[:, 1]], p[tris[:, 2]]
    w = np.cross(b - a, c - a)
    n = np.zeros_like(p)
    for k in range(3):
        np.add.at(n, tris[:, k], w)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, length, out=np.zeros_like(n), where=length > 0)


def signed_volume(points, face_counts, face_indices, faces=None) -> float:
    """Signed volume enclosed by the polygons (positive when normals point outward).

    Parameters
    ----------
    points : (V, 3)
    face_counts, face_indices : polygon arrays
    faces : (K,) int, optional
        Only these polygons (e.g. one closed part).
    """
    p = np.asarray(points, dtype=np.float64)
    tris, tri_face = fan_triangles(face_counts, face_indices)
    if faces is not None:
        tris = tris[np.isin(tri_face, np.asarray(faces))]
    a, b, c = p[tris[:, 0]], p[tris[:, 1]], p[tris[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def islands(n_points: int, face_counts, face_indices) -> np.ndarray:
    """``(V,)`` int64 connected-component label of every point (shared vertices connect)."""
    tris, _ = fan_triangles(face_counts, face_indices)
    rows = np.concatenate([tris[:, 0], tris[:, 1], tris[:, 2]])
    cols = np.concatenate([tris[:, 1], tris[:, 2], tris[:, 0]])
    g = coo_matrix((np.ones(rows.size, np.int8), (rows, cols)), shape=(n_points, n_points))
    _, labels = connected_components(g, directed=False)
    return labels.astype(np.int64)


# --------------------------------------------------------------------------------------------
# Primitive parts (each returns points, face_counts, face_indices, st)
# --------------------------------------------------------------------------------------------


def _cube_sphere(n: int, surface: Callable[[np.ndarray], np.ndarray]):
    """A quad-only closed sphere: a cube with ``n x n`` quads a side, pushed onto ``surface``.

    ``surface`` maps unit directions ``(K, 3)`` to points ``(K, 3)``; it must be star-shaped
    around the origin (so the winding stays outward).
    """
    keys: dict[tuple[int, int, int], int] = {}
    lattice = []
    counts, indices, st = [], [], []
    tile = 0
    for axis in range(3):
        for sign in (1, -1):
            a, b = (axis + 1) % 3, (axis + 2) % 3
            if sign < 0:
                a, b = b, a
            ids = np.empty((n + 1, n + 1), dtype=np.int64)
            for i in range(n + 1):
                for j in range(n + 1):
                    q = [0, 0, 0]
                    q[axis] = sign * n
                    q[a] = 2 * i - n
                    q[b] = 2 * j - n
                    key = tuple(q)
                    if key not in keys:
                        keys[key] = len(lattice)
                        lattice.append(key)
                    ids[i, j] = keys[key]
            tu, tv = tile % 3, tile // 3
            for i in range(n):
                for j in range(n):
                    corners = [(i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)]
                    counts.append(4)
                    for ci, cj in corners:
                        indices.append(ids[ci, cj])
                        st.append(((tu + 0.02 + 0.96 * ci / n) / 3.0, (tv + 0.02 + 0.96 * cj / n) / 2.0))
            tile += 1
    cube = np.asarray(lattice, dtype=np.float64) / n
    # tan warp: more even quads than a plain normalised cube
    warped = np.tan(cube * (np.pi / 4.0))
    dirs = warped / np.linalg.norm(warped, axis=1, keepdims=True)
    pts = surface(dirs)
    return (pts, np.asarray(counts, np.int64), np.asarray(indices, np.int64),
            np.asarray(st, np.float64))


def _revolution(heights: np.ndarray, radii: np.ndarray, n_around: int):
    """A closed surface of revolution around +z: poles at ``heights[0]`` and ``heights[-1]``.

    ``heights (R,)`` increasing, ``radii (R,)`` with ``radii[0] == radii[-1] == 0``. Quads
    between rings, triangle fans at the poles.
    """
    rings = heights.size - 2
    ang = 2.0 * np.pi * np.arange(n_around) / n_around
    ring_pts = [np.array([[0.0, 0.0, heights[0]]])]
    for r in range(1, rings + 1):
        ring_pts.append(np.stack([radii[r] * np.cos(ang), radii[r] * np.sin(ang),
                                  np.full(n_around, heights[r])], axis=1))
    ring_pts.append(np.array([[0.0, 0.0, heights[-1]]]))
    pts = np.concatenate(ring_pts)
    bottom, top = 0, pts.shape[0] - 1

    def vid(ring, j):  # ring in 1..rings
        return 1 + (ring - 1) * n_around + (j % n_around)

    vcoord = np.arange(heights.size) / (heights.size - 1)
    counts, indices, st = [], [], []
    for j in range(n_around):
        counts.append(3)
        indices += [bottom, vid(1, j + 1), vid(1, j)]
        st += [((j + 0.5) / n_around, 0.0), ((j + 1) / n_around, vcoord[1]), (j / n_around, vcoord[1])]
    for r in range(1, rings):
        for j in range(n_around):
            counts.append(4)
            indices += [vid(r, j), vid(r, j + 1), vid(r + 1, j + 1), vid(r + 1, j)]
            st += [(j / n_around, vcoord[r]), ((j + 1) / n_around, vcoord[r]),
                   ((j + 1) / n_around, vcoord[r + 1]), (j / n_around, vcoord[r + 1])]
    for j in range(n_around):
        counts.append(3)
        indices += [top, vid(rings, j), vid(rings, j + 1)]
        st += [((j + 0.5) / n_around, 1.0), (j / n_around, vcoord[rings]),
               ((j + 1) / n_around, vcoord[rings])]
    return pts, np.asarray(counts, np.int64), np.asarray(indices, np.int64), np.asarray(st, np.float64)


def _frame(axis, hint) -> np.ndarray:
    """Rows ``(u, v, w)`` of a right-handed orthonormal frame with ``w = axis``, ``u`` near ``hint``."""
    w = np.asarray(axis, np.float64)
    w = w / np.linalg.norm(w)
    u = np.asarray(hint, np.float64)
    u = u - w * (u @ w)
    u = u / np.linalg.norm(u)
    v = np.cross(w, u)
    return np.stack([u, v, w])


def _ellipsoid(center, frame, semi, n_around: int, n_rings: int):
    """A lat-long ellipsoid: semi-axes ``semi = (su, sv, sw)`` along ``frame`` rows; poles on w."""
    phi = np.linspace(0.0, np.pi, n_rings + 2)
    pts, fc, fi, st = _revolution(-np.cos(phi), np.sin(phi), n_around)
    pts[[0, -1], :2] = 0.0
    local = pts * np.asarray(semi, np.float64)
    world = np.asarray(center, np.float64) + local @ frame
    frame_inv = frame.T / np.asarray(semi, np.float64)  # world offset -> unit-sphere coords

    def inside(p):
        q = (np.asarray(p) - center) @ frame_inv
        return np.einsum("ij,ij->i", q, q) < 1.0

    return (world, fc, fi, st), inside


def _capsule(base, tip, radius: float, n_around: int, n_cap: int, n_body: int, hint):
    """A closed capsule (cylinder with hemispherical caps) whose axis runs from ``base`` to ``tip``."""
    base = np.asarray(base, np.float64)
    tip = np.asarray(tip, np.float64)
    length = float(np.linalg.norm(tip - base))
    frame = _frame(tip - base, hint)
    a = np.linspace(-np.pi / 2, 0.0, n_cap + 1)
    h_low, r_low = radius * np.sin(a), radius * np.cos(a)
    h_body = np.linspace(0.0, length, n_body + 1)[1:-1]
    heights = np.concatenate([h_low, h_body, length - h_low[::-1]])
    radii = np.concatenate([r_low, np.full(h_body.size, radius), r_low[::-1]])
    radii[[0, -1]] = 0.0
    pts, fc, fi, st = _revolution(heights, radii, n_around)
    world = base + pts @ frame
    seg = tip - base

    def inside(p):
        d = np.asarray(p) - base
        t = np.clip(d @ seg / (length * length), 0.0, 1.0)
        return np.linalg.norm(d - t[:, None] * seg, axis=1) < radius

    return (world, fc, fi, st), inside


def _assemble(parts, names, insides, leans) -> Mesh:
    """Concatenate parts into one :class:`Mesh`, flagging vertices buried in another part."""
    pts, fcs, fis, sts, vpart = [], [], [], [], []
    offset = 0
    for k, (p, fc, fi, st) in enumerate(parts):
        if signed_volume(p, fc, fi) <= 0:
            raise AssertionError(f"part {names[k]} winds inward")
        pts.append(p)
        fcs.append(fc)
        fis.append(fi + offset)
        sts.append(st + np.array([float(k), 0.0]))
        vpart.append(np.full(p.shape[0], k, np.int64))
        offset += p.shape[0]
    points = np.concatenate(pts)
    vertex_part = np.concatenate(vpart)
    buried = np.zeros(points.shape[0], bool)
    for k, inside in enumerate(insides):
        other = vertex_part != k
        buried[other] |= inside(points[other])
    lean = np.asarray(leans, np.float64)
    ln = np.linalg.norm(lean, axis=1, keepdims=True)
    lean = np.divide(lean, ln, out=np.zeros_like(lean), where=ln > 0)
    return Mesh(points=points, face_counts=np.concatenate(fcs), face_indices=np.concatenate(fis),
                st=np.concatenate(sts), vertex_part=vertex_part, part_names=tuple(names),
                buried=buried, part_lean=lean)


# --------------------------------------------------------------------------------------------
# Sample meshes
# --------------------------------------------------------------------------------------------

_HEAD_SCALE = np.array([0.92, 1.0, 1.06])
_SNOUT = np.array([0.0, -0.25, 1.0]) / np.linalg.norm([0.0, -0.25, 1.0])


def _head_radius(dirs: np.ndarray) -> np.ndarray:
    """Radius of the (unscaled) head along unit directions ``(K, 3)``: a sphere with a snout."""
    d2 = np.sum((dirs - _SNOUT) ** 2, axis=1)
    return 1.0 + 0.16 * np.exp(-d2 / 0.18) + 0.04 * dirs[:, 1]


def _head_surface(dirs: np.ndarray) -> np.ndarray:
    return dirs * _head_radius(dirs)[:, None] * _HEAD_SCALE


def _head_inside(p: np.ndarray) -> np.ndarray:
    q = np.asarray(p) / _HEAD_SCALE
    r = np.linalg.norm(q, axis=1)
    dirs = q / np.maximum(r, 1e-12)[:, None]
    return r < _head_radius(dirs)


def creature_head(resolution: int = 24) -> Mesh:
    """A creature head with two thin ears and an eye, as four separate closed islands.

    The head is a deformed quad sphere (radius ~1, a snout towards +z, up is +y, ``6 *
    resolution**2`` quads: 3456 by default). Each ear is a flattened closed shell (~0.03
    thick, ~0.6 long) sticking out of a side of the head and cutting ~0.12 into it. The eye is a
    small closed sphere (radius 0.13) half sunk into the front of the head.

    Parameters
    ----------
    resolution : int
        Quads along each cube edge of the head.

    Returns
    -------
    Mesh
        Parts ``("head", "ear_l", "ear_r", "eye")``; the eye has zero lean (no guides).
    """
    head = _cube_sphere(resolution, _head_surface)
    parts, insides = [head], [_head_inside]
    leans = [(0.0, -0.35, -1.0)]
    for side in (1.0, -1.0):  # ear_l on +x (the creature's left when it faces +z)
        axis = np.array([0.78 * side, 0.62, -0.12])
        axis /= np.linalg.norm(axis)
        base = _head_surface(axis[None])[0]
        # u across the ear, v through its thickness (the flat sides face front and back)
        frame = _frame(axis, np.cross((0.0, 0.0, 1.0), axis))
        center = base + 0.18 * axis
        ear, inside = _ellipsoid(center, frame, (0.13, 0.015, 0.30), n_around=20, n_rings=14)
        parts.append(ear)
        insides.append(inside)
        leans.append(tuple(axis))  # ear hair runs towards the tip
    eye_dir = np.array([0.0, 0.32, 1.0]) / np.linalg.norm([0.0, 0.32, 1.0])
    eye_center = _head_surface(eye_dir[None])[0] - 0.06 * eye_dir
    eye, eye_inside = _ellipsoid(eye_center, _frame(eye_dir, (1.0, 0.0, 0.0)), (0.13, 0.13, 0.13),
                                 n_around=16, n_rings=9)
    parts.append(eye)
    insides.append(eye_inside)
    leans.append((0.0, 0.0, 0.0))
    return _assemble(parts, ("head", "ear_l", "ear_r", "eye"), insides, leans)


#: ``(name, base, tip, radius)`` of each finger of :func:`hand` (the palm spans x in +-0.40).
_FINGERS = (
    ("index", (0.27, 0.30, 0.0), (0.27, 0.90, 0.0), 0.075),
    ("middle", (0.09, 0.30, 0.0), (0.09, 0.97, 0.0), 0.075),
    ("ring", (-0.09, 0.30, 0.0), (-0.09, 0.92, 0.0), 0.075),
    ("pinky", (-0.27, 0.30, 0.0), (-0.27, 0.78, 0.0), 0.075),
    ("thumb", (0.30, -0.15, -0.02), (0.72, 0.22, -0.06), 0.09),
)

#: Lean of each part's guides: neighbouring fingers lean opposite ways along their length.
_HAND_LEAN = {
    "palm": (0.35, -1.0, 0.0),
    "index": (0.0, 1.0, 0.0),
    "middle": (0.0, -1.0, 0.0),
    "ring": (0.0, 1.0, 0.0),
    "pinky": (0.0, -1.0, 0.0),
    "thumb": (1.0, 0.9, 0.0),
}

_PALM_SEMI = np.array([0.40, 0.42, 0.10])
_PALM_POWER = 4.0


def _palm_surface(dirs: np.ndarray) -> np.ndarray:
    q = dirs / _PALM_SEMI
    s = np.sum(np.abs(q) ** _PALM_POWER, axis=1) ** (1.0 / _PALM_POWER)
    return dirs / s[:, None]


def _palm_inside(p: np.ndarray) -> np.ndarray:
    q = np.asarray(p) / _PALM_SEMI
    return np.sum(np.abs(q) ** _PALM_POWER, axis=1) < 1.0


def finger_gap() -> float:
    """The air gap between the surfaces of neighbouring fingers of :func:`hand` (analytic)."""
    gaps = []
    for (_, b0, _, r0), (_, b1, _, r1) in zip(_FINGERS[:3], _FINGERS[1:4]):
        gaps.append(abs(b0[0] - b1[0]) - r0 - r1)
    return float(min(gaps))


def hand(resolution: int = 12, n_around: int = 16) -> Mesh:
    """A hand: a rounded-box palm and five capsule fingers, six closed islands.

    The palm lies in the xy plane (0.8 wide, 0.84 long, 0.2 thick, its back facing +z); the four
    fingers run along +y with an air gap of ~0.03 between neighbours (see :func:`finger_gap`),
    the thumb sticks out towards +x. Every finger cuts ~0.1 into the palm.

    Returns
    -------
    Mesh
        Parts ``("palm", "index", "middle", "ring", "pinky", "thumb")``.
    """
    parts = [_cube_sphere(resolution, _palm_surface)]
    insides = [_palm_inside]
    names = ["palm"]
    for name, base, tip, radius in _FINGERS:
        geom, inside = _capsule(base, tip, radius, n_around=n_around, n_cap=4, n_body=10,
                                hint=(0.0, 0.0, 1.0))
        parts.append(geom)
        insides.append(inside)
        names.append(name)
    return _assemble(parts, names, insides, [_HAND_LEAN[n] for n in names])


def flat_sheet(n: int = 400, seed: int = 0, irregular: bool = True) -> Mesh:
    """A flat triangulated unit square in the z = 0 plane (normals +z).

    Parameters
    ----------
    n : int
        About this many points, ``m = round(sqrt(n))``. Irregular: the four corners, ``4 (m-2)``
        jittered border points and an ``(m-2) x (m-2)`` jittered grid inside, Delaunay
        triangulated; regular: an ``m x m`` grid, each square split along one diagonal.
    seed : int
    irregular : bool

    Returns
    -------
    Mesh
        One part ``("sheet",)``, triangles only, leaning +x.
    """
    m = max(int(round(np.sqrt(n))), 2)
    if irregular:
        # jittered grid inside, jittered even spacing on the border: irregular, no slivers
        rng = Generator(PCG64(seed))
        q = max(m - 2, 1)
        cell = (np.arange(q) + 0.5) / q
        t = np.clip(cell + rng.uniform(-0.3, 0.3, size=(4, q)) / q, 0.5 / (2 * q + 2), 1.0 - 0.5 / (2 * q + 2))
        zeros, ones = np.zeros(q), np.ones(q)
        border = np.concatenate([
            np.stack([t[0], zeros], 1), np.stack([ones, t[1]], 1),
            np.stack([t[2], ones], 1), np.stack([zeros, t[3]], 1),
        ])
        corners = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
        gx, gy = np.meshgrid(cell, cell, indexing="xy")
        inner = np.stack([gx.ravel(), gy.ravel()], 1) + rng.uniform(-0.35, 0.35, size=(q * q, 2)) / q
        xy = np.concatenate([corners, border, inner])
        tri = Delaunay(xy).simplices.astype(np.int64)
        a, b, c = xy[tri[:, 0]], xy[tri[:, 1]], xy[tri[:, 2]]
        cross = (b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0]
        tri[cross < 0] = tri[cross < 0][:, [0, 2, 1]]
        tri = tri[np.abs(cross) > 1e-12]
    else:
        g = np.linspace(0.0, 1.0, m)
        gx, gy = np.meshgrid(g, g, indexing="xy")
        xy = np.stack([gx.ravel(), gy.ravel()], axis=1)
        i, j = np.meshgrid(np.arange(m - 1), np.arange(m - 1), indexing="xy")
        v0 = (j * m + i).ravel()
        tri = np.concatenate([np.stack([v0, v0 + 1, v0 + m + 1], 1),
                              np.stack([v0, v0 + m + 1, v0 + m], 1)]).astype(np.int64)
    points = np.concatenate([xy, np.zeros((xy.shape[0], 1))], axis=1)
    fi = tri.ravel()
    return Mesh(points=points, face_counts=np.full(tri.shape[0], 3, np.int64), face_indices=fi,
                st=xy[fi].copy(), vertex_part=np.zeros(points.shape[0], np.int64),
                part_names=("sheet",), buried=np.zeros(points.shape[0], bool),
                part_lean=np.array([[1.0, 0.0, 0.0]]))


# --------------------------------------------------------------------------------------------
# Guides
# --------------------------------------------------------------------------------------------


def place_guides(points, face_counts, face_indices, spacing: float, seed: int = 0, *,
                 face_mask=None, oversample: float = 30.0, return_faces: bool = False):
    """Spread guide roots evenly over a surface (Poisson-disk elimination of area samples).

    Candidates are drawn area-weighted on the triangles (so every root lies exactly on the
    surface), then accepted in a random order when no accepted root of the same island lies
    within ``spacing``. The distance also counts half ``spacing`` per unit of normal difference,
    so the two sides of a thin shell (an ear) both get guides. Each island is sampled on its own.

    Parameters
    ----------
    points : (V, 3) float
    face_counts : (F,) int
    face_indices : (N,) int
    spacing : float
        Minimum distance between roots of one island (roughly the guide spacing).
    seed : int
    face_mask : (F,) bool, optional
        Only polygons where True get roots.
    oversample : float
        Candidates per ``spacing**2`` of area.
    return_faces : bool
        Also return the polygon of each root.

    Returns
    -------
    roots : (G, 3) float64
    normals : (G, 3) float64
        Unit outward normals (vertex normals interpolated at the root).
    faces : (G,) int64
        Only with ``return_faces=True``.
    """
    p = np.asarray(points, dtype=np.float64)
    tris, tri_face = fan_triangles(face_counts, face_indices)
    if face_mask is not None:
        keep = np.asarray(face_mask, bool)[tri_face]
        tris, tri_face = tris[keep], tri_face[keep]
    a, b, c = p[tris[:, 0]], p[tris[:, 1]], p[tris[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    total = float(area.sum())
    if total <= 0.0 or spacing <= 0.0:
        empty = np.zeros((0, 3))
        return (empty, empty.copy(), np.zeros(0, np.int64)) if return_faces else (empty, empty.copy())
    rng = Generator(PCG64(seed))
    n_cand = int(min(max(np.ceil(oversample * total / spacing**2), 64), 2_000_000))
    t = rng.choice(tris.shape[0], size=n_cand, p=area / total)
    r1 = np.sqrt(rng.random(n_cand))
    r2 = rng.random(n_cand)
    bary = np.stack([1.0 - r1, r1 * (1.0 - r2), r1 * r2], axis=1)
    cand = np.einsum("ij,ijk->ik", bary, p[tris[t]])
    vn = vertex_normals(p, face_counts, face_indices)
    nrm = np.einsum("ij,ijk->ik", bary, vn[tris[t]])
    fn = face_normals(p, tris[t])
    ln = np.linalg.norm(nrm, axis=1, keepdims=True)
    bad = (ln[:, 0] < 1e-9) | (np.einsum("ij,ij->i", nrm, fn) <= 0.0)
    nrm = np.divide(nrm, ln, out=fn.copy(), where=ln > 1e-9)
    nrm[bad] = fn[bad]
    island = islands(p.shape[0], face_counts, face_indices)[tris[t, 0]]
    extent = float(np.ptp(p, axis=0).max()) if p.size else 1.0
    feat = np.concatenate([cand, 0.5 * spacing * nrm,
                           (island * (10.0 * extent + 10.0 * spacing))[:, None]], axis=1)
    order = rng.permutation(n_cand)
    feat = feat[order]
    tree = cKDTree(feat)
    neighbours = tree.query_ball_point(feat, r=spacing)
    removed = np.zeros(n_cand, bool)
    accepted = []
    for i in range(n_cand):
        if removed[i]:
            continue
        accepted.append(i)
        removed[neighbours[i]] = True
    sel = order[np.asarray(accepted, np.int64)]
    roots, normals = cand[sel], nrm[sel]
    if return_faces:
        return roots, normals, tri_face[t[sel]]
    return roots, normals


def farthest_point_roots(points, face_counts, face_indices, count: int, seed: int = 0):
    """``count`` guide roots at skin points, each the point farthest (straight line) from those before.

    Farthest-point sampling spreads roots evenly at any density without a spacing to choose:
    the way a groomer's well-spaced guides look. The first point is drawn with ``seed``; only
    points that belong to a face are candidates.

    Returns
    -------
    roots : (count, 3) float64
    normals : (count, 3) float64, unit vertex normals there
    """
    p = np.asarray(points, np.float64)
    idx = np.asarray(face_indices, np.int64)
    cand = np.unique(idx)
    count = int(min(count, cand.size))
    d = np.full(cand.size, np.inf)
    pick = np.empty(count, np.int64)
    pick[0] = Generator(PCG64(seed)).integers(cand.size) if count else 0
    for k in range(count):   # count steps of a whole-array update (count is small: guides)
        if k:
            pick[k] = int(np.argmax(d))
        np.minimum(d, np.linalg.norm(p[cand] - p[cand[pick[k]]], axis=1), out=d)
    vn = vertex_normals(p, face_counts, face_indices)
    return p[cand[pick]], vn[cand[pick]]


def grow_guides(roots, normals, n_points: int = 6, length=0.25, lean=(0.0, -1.0, 0.0),
                seed: int = 0, *, bend: float = 1.1, jitter: float = 0.15) -> np.ndarray:
    """Grow guide curves: each leaves the skin along its normal and arcs towards ``lean``.

    The curve is a circular arc in the plane of the normal and the lean direction (projected on
    the tangent plane): its direction turns from the normal by ``bend`` radians over its length,
    so the first segment points straight out of the skin. Length, bend and lean direction get a
    small per-guide random variation (``jitter``, seeded).

    Parameters
    ----------
    roots : (G, 3) float
    normals : (G, 3) float
        Outward normals (normalised here).
    n_points : int
        Points per curve, >= 2.
    length : float or (G,) float
        Arc length of each curve.
    lean : (3,) or (G, 3) float
        Direction to lean towards; a zero vector grows a straight guide along the normal.
    seed : int
    bend : float
        Total turn of the direction along the curve (radians).
    jitter : float
        Relative random variation of length and bend (and, in radians, of the lean direction).

    Returns
    -------
    (G, n_points, 3) float64
        ``curves[:, 0] == roots``.
    """
    roots = np.asarray(roots, np.float64).reshape(-1, 3)
    g = roots.shape[0]
    if n_points < 2:
        raise ValueError("n_points must be >= 2")
    n = np.asarray(normals, np.float64).reshape(g, 3)
    n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    lean = np.broadcast_to(np.asarray(lean, np.float64), (g, 3))
    lengths = np.broadcast_to(np.asarray(length, np.float64), (g,))
    rng = Generator(PCG64(seed))
    u = rng.uniform(-1.0, 1.0, size=(g, 3))
    lengths = lengths * (1.0 + jitter * u[:, 0])
    bends = bend * (1.0 + jitter * u[:, 1])
    # tangent direction: lean projected on the tangent plane (fallback for lean along the normal)
    tan = lean - n * np.einsum("ij,ij->i", lean, n)[:, None]
    tl = np.linalg.norm(tan, axis=1)
    straight = np.linalg.norm(lean, axis=1) < 1e-12
    fallback = tl < 1e-6 * np.maximum(np.linalg.norm(lean, axis=1), 1e-300)
    if np.any(fallback & ~straight):
        axis = np.eye(3)[np.argmin(np.abs(n), axis=1)]
        alt = np.cross(n, axis)
        tan = np.where(fallback[:, None], alt, tan)
        tl = np.linalg.norm(tan, axis=1)
    tan = tan / np.maximum(tl, 1e-300)[:, None]
    # twist the lean direction a little around the normal
    tw = jitter * u[:, 2]
    tan = np.cos(tw)[:, None] * tan + np.sin(tw)[:, None] * np.cross(n, tan)
    bends = np.where(straight, 0.0, bends)
    s = np.linspace(0.0, 1.0, n_points)  # arc-length fraction
    theta = bends[:, None] * s[None, :]  # (G, P)
    # position on a circular arc: integral of cos/sin of the turning angle
    with np.errstate(divide="ignore", invalid="ignore"):
        k = np.where(bends > 1e-9, lengths / bends, 0.0)[:, None]
        along_n = np.where(bends[:, None] > 1e-9, k * np.sin(theta), lengths[:, None] * s[None, :])
        along_t = np.where(bends[:, None] > 1e-9, k * (1.0 - np.cos(theta)), 0.0)
    curves = roots[:, None, :] + along_n[..., None] * n[:, None, :] + along_t[..., None] * tan[:, None, :]
    curves[:, 0] = roots
    return curves


def sample_guides(mesh: Mesh, spacing: float, n_points: int = 6, length: float = 0.25,
                  seed: int = 0, **grow) -> Guides:
    """Place and grow guides on a sample :class:`Mesh`, each part leaning its own way.

    Buried polygons and parts without lean (the eye) get no guides.

    Parameters
    ----------
    mesh : Mesh
    spacing : float
    n_points : int
    length : float
    seed : int
    **grow
        Passed to :func:`grow_guides` (``bend``, ``jitter``).

    Returns
    -------
    Guides
    """
    wants = np.linalg.norm(mesh.part_lean, axis=1) > 0
    mask = wants[mesh.face_part] & ~mesh.face_buried
    roots, normals, faces = place_guides(mesh.points, mesh.face_counts, mesh.face_indices, spacing,
                                         seed, face_mask=mask, return_faces=True)
    part = mesh.face_part[faces]
    curves = grow_guides(roots, normals, n_points, length, mesh.part_lean[part], seed + 1, **grow)
    return Guides(roots=roots, normals=normals, faces=faces, part=part, curves=curves)


def uv_sphere(n_around: int = 48, n_rings: int = 24, radius: float = 1.0):
    """A latitude-longitude sphere: quads, and triangle fans at the poles (thin pole triangles).

    Returns ``points (V, 3)``, ``face_counts (F,)``, ``face_indices (N,)``, wound outward.
    """
    nu, nv, r = int(n_around), int(n_rings), float(radius)
    th = np.linspace(0, np.pi, nv + 1)[1:-1]
    ph = np.linspace(0, 2 * np.pi, nu, endpoint=False)
    T, P = np.meshgrid(th, ph, indexing="ij")
    pts = np.c_[np.sin(T).ravel() * np.cos(P).ravel(), np.sin(T).ravel() * np.sin(P).ravel(),
                np.cos(T).ravel()] * r
    pts = np.vstack([pts, [0, 0, r], [0, 0, -r]])
    n = len(pts)
    i, j = np.meshgrid(np.arange(nv - 2), np.arange(nu), indexing="ij")
    i, j = i.ravel(), j.ravel()
    a, b = i * nu + j, i * nu + (j + 1) % nu
    c, d = (i + 1) * nu + (j + 1) % nu, (i + 1) * nu + j
    quads = np.stack([a, d, c, b], 1)
    jj = np.arange(nu)
    base = (nv - 2) * nu
    top = np.stack([np.full(nu, n - 2), jj, (jj + 1) % nu], 1)
    bot = np.stack([np.full(nu, n - 1), base + (jj + 1) % nu, base + jj], 1)
    counts = np.concatenate([np.full(len(quads), 4), np.full(2 * nu, 3)])
    return pts, counts, np.concatenate([quads.ravel(), top.ravel(), bot.ravel()])
