"""The sample geometry: closed, outward-facing parts, thin features, guides on the surface."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from fertility_usd import shapes as S


@pytest.fixture(scope="module")
def head():
    return S.creature_head()


@pytest.fixture(scope="module")
def hand():
    return S.hand()


@pytest.fixture(scope="module")
def head_guides(head):
    return S.sample_guides(head, 0.1, seed=7)


@pytest.fixture(scope="module")
def hand_guides(hand):
    return S.sample_guides(hand, 0.1, seed=11)


def _directed_edges(mesh, faces):
    counts = mesh.face_counts[faces]
    starts = mesh.face_offsets[faces]
    a, b = [], []
    for s, c in zip(starts, counts):
        ring = mesh.face_indices[s:s + c]
        a.append(ring)
        b.append(np.roll(ring, -1))
    return np.concatenate(a), np.concatenate(b)


def test_shapes_does_not_import_pxr():
    # (the package __init__ may load pxr to register the schema; this module itself must not)
    tree = ast.parse(Path(S.__file__).read_text())
    names = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    names += [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    assert names and not [m for m in names if m == "pxr" or m.startswith("pxr.")]


@pytest.mark.parametrize("builder", [S.creature_head, S.hand])
def test_parts_are_closed_and_consistently_wound(builder):
    mesh = builder()
    for k, name in enumerate(mesh.part_names):
        faces = np.nonzero(mesh.face_part == k)[0]
        a, b = _directed_edges(mesh, faces)
        n = mesh.points.shape[0]
        fwd = a * n + b
        rev = b * n + a
        # each directed edge once, and its reverse present: closed, manifold, oriented
        assert np.unique(fwd).size == fwd.size, name
        assert np.array_equal(np.sort(fwd), np.sort(rev)), name
        assert S.signed_volume(mesh.points, mesh.face_counts, mesh.face_indices, faces) > 0, name


@pytest.mark.parametrize("builder", [S.creature_head, S.hand])
def test_normals_point_outward(builder):
    mesh = builder()
    vn = S.vertex_normals(mesh.points, mesh.face_counts, mesh.face_indices)
    tris, tri_face = S.fan_triangles(mesh.face_counts, mesh.face_indices)
    fn = S.face_normals(mesh.points, tris)
    for k, name in enumerate(mesh.part_names):
        sel = mesh.vertex_part == k
        centre = mesh.points[sel].mean(axis=0)
        # every part is star-shaped around its centre
        assert np.all(np.einsum("ij,ij->i", vn[sel], mesh.points[sel] - centre) > 0), name
        tsel = mesh.face_part[tri_face] == k
        tc = mesh.points[tris[tsel]].mean(axis=1)
        assert np.all(np.einsum("ij,ij->i", fn[tsel], tc - centre) > 0), name


def test_mesh_arrays_are_consistent(head, hand):
    for mesh in (head, hand, S.flat_sheet(200, seed=1)):
        n_corners = int(mesh.face_counts.sum())
        assert mesh.face_indices.shape == (n_corners,)
        assert mesh.st.shape == (n_corners, 2)
        assert mesh.points.dtype == np.float64 and mesh.points.shape[1] == 3
        assert mesh.vertex_part.shape == mesh.buried.shape == (mesh.points.shape[0],)
        assert mesh.face_indices.min() == 0 and mesh.face_indices.max() == mesh.points.shape[0] - 1
        assert set(np.unique(mesh.face_counts)) <= {3, 4}
        # one part per polygon
        vp = mesh.vertex_part[mesh.face_indices]
        assert np.array_equal(np.minimum.reduceat(vp, mesh.face_offsets),
                              np.maximum.reduceat(vp, mesh.face_offsets))


def test_creature_head_layout(head):
    assert head.part_names == ("head", "ear_l", "ear_r", "eye")
    n_head_faces = int(np.sum(head.face_part == 0))
    assert 2000 <= n_head_faces <= 6000
    assert np.mean(head.face_counts == 4) > 0.9
    lab = S.islands(head.points.shape[0], head.face_counts, head.face_indices)
    assert lab.max() + 1 == 4
    for k in range(4):  # one island per part
        assert np.unique(lab[head.vertex_part == k]).size == 1
    r = np.linalg.norm(head.points[head.vertex_part == 0], axis=1)
    assert 0.8 < r.min() and r.max() < 1.3


@pytest.mark.parametrize("ear", ["ear_l", "ear_r"])
def test_ears_are_thin_shells_cutting_into_the_head(head, ear):
    k = head.part_index(ear)
    p = head.points[head.vertex_part == k]
    c = p.mean(axis=0)
    _, sv, vt = np.linalg.svd(p - c, full_matrices=False)
    ext = np.ptp((p - c) @ vt.T, axis=0)  # long, wide, thin
    assert 0.4 < ext[0] < 0.7
    assert 0.02 < ext[2] < 0.04
    assert ext[1] > 5 * ext[2]
    # part of it is buried in the head, most of it sticks out
    buried = head.buried[head.vertex_part == k]
    assert 0 < buried.sum() < 0.5 * buried.size
    # sticks out of a side: +x for the left ear
    side = 1.0 if ear == "ear_l" else -1.0
    assert side * c[0] > 0.5


def test_eye_is_partly_sunk_into_the_front(head):
    k = head.part_index("eye")
    p = head.points[head.vertex_part == k]
    buried = head.buried[head.vertex_part == k]
    assert 0.2 * buried.size < buried.sum() < 0.8 * buried.size
    assert p.mean(axis=0)[2] > 0.8
    assert np.all(head.density()[head.vertex_part == k] == 0)
    assert np.all(head.part_lean[k] == 0)


def test_finger_gap_smaller_than_guide_spacing(hand, hand_guides):
    names = ["index", "middle", "ring", "pinky"]
    gaps = []
    for a, b in zip(names, names[1:]):
        pa = hand.points[(hand.vertex_part == hand.part_index(a)) & ~hand.buried]
        pb = hand.points[(hand.vertex_part == hand.part_index(b)) & ~hand.buried]
        d, _ = cKDTree(pb).query(pa)
        gaps.append(d.min())
    gaps = np.array(gaps)
    assert np.all((gaps > 0.02) & (gaps < 0.05)), gaps
    # spacing of guides within one finger
    spacing = []
    for name in names:
        r = hand_guides.roots[hand_guides.part == hand.part_index(name)]
        assert r.shape[0] >= 8, name
        d, _ = cKDTree(r).query(r, k=2)
        spacing.append(np.median(d[:, 1]))
    assert gaps.max() < 0.5 * min(spacing)
    assert 0.08 <= min(spacing) and max(spacing) <= 0.2
    assert abs(S.finger_gap() - 0.03) < 1e-12


def test_neighbouring_fingers_lean_differently(hand):
    names = ["index", "middle", "ring", "pinky"]
    for a, b in zip(names, names[1:]):
        la, lb = hand.part_lean[hand.part_index(a)], hand.part_lean[hand.part_index(b)]
        assert la @ lb < -0.5


def _root_on_face(mesh, roots, faces):
    """Distance from each root to the plane of the fan triangle of its face that contains it."""
    tris, tri_face = S.fan_triangles(mesh.face_counts, mesh.face_indices)
    out = np.full(roots.shape[0], np.inf)
    first = np.searchsorted(tri_face, faces)
    for j in range(2):  # quads and triangles: at most two fan triangles
        t = np.minimum(first + j, tris.shape[0] - 1)
        ok = tri_face[t] == faces
        a, b, c = (mesh.points[tris[t, i]] for i in range(3))
        nrm = np.cross(b - a, c - a)
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
        d = np.abs(np.einsum("ij,ij->i", roots - a, nrm))
        v0, v1, v2 = b - a, c - a, roots - a  # barycentrics of the root (in the plane)
        d00 = np.einsum("ij,ij->i", v0, v0)
        d01 = np.einsum("ij,ij->i", v0, v1)
        d11 = np.einsum("ij,ij->i", v1, v1)
        d20 = np.einsum("ij,ij->i", v2, v0)
        d21 = np.einsum("ij,ij->i", v2, v1)
        den = d00 * d11 - d01 * d01
        v = (d11 * d20 - d01 * d21) / den
        w = (d00 * d21 - d01 * d20) / den
        inside = ok & (v >= -1e-9) & (w >= -1e-9) & (v + w <= 1 + 1e-9)
        out = np.where(inside, np.minimum(out, d), out)
    return out


@pytest.mark.parametrize("which", ["head", "hand"])
def test_guides_start_on_the_surface_and_point_outward(which, head, hand, head_guides, hand_guides):
    mesh, g = (head, head_guides) if which == "head" else (hand, hand_guides)
    assert g.curves.shape == (g.roots.shape[0], 6, 3)
    assert np.array_equal(g.curves[:, 0], g.roots)
    assert np.all(_root_on_face(mesh, g.roots, g.faces) < 1e-9)
    assert np.allclose(np.linalg.norm(g.normals, axis=1), 1.0)
    seg = g.curves[:, 1] - g.curves[:, 0]
    seg /= np.linalg.norm(seg, axis=1, keepdims=True)
    assert np.all(np.einsum("ij,ij->i", seg, g.normals) > 0.95)
    # against the flat normal of the polygon the root lies on
    vn = S.vertex_normals(mesh.points, mesh.face_counts, mesh.face_indices)
    fnorm = np.add.reduceat(vn[mesh.face_indices], mesh.face_offsets)[g.faces]
    assert np.all(np.einsum("ij,ij->i", seg, fnorm) > 0)
    # no guides on buried polygons or on the eye
    assert not np.any(mesh.face_buried[g.faces])
    assert np.all(np.linalg.norm(mesh.part_lean[g.part], axis=1) > 0)
    # the tip has leaned towards the part's lean direction
    tip = g.curves[:, -1] - g.curves[:, 0]
    lean = mesh.part_lean[g.part]
    tang = lean - g.normals * np.einsum("ij,ij->i", lean, g.normals)[:, None]
    strong = np.linalg.norm(tang, axis=1) > 0.3
    assert np.mean(np.einsum("ij,ij->i", tip[strong], tang[strong]) > 0) > 0.98


def test_both_sides_of_an_ear_get_guides(head, head_guides):
    for ear in ("ear_l", "ear_r"):
        k = head.part_index(ear)
        p = head.points[head.vertex_part == k]
        _, _, vt = np.linalg.svd(p - p.mean(axis=0), full_matrices=False)
        side = head_guides.normals[head_guides.part == k] @ vt[2]
        assert np.sum(side > 0.5) >= 3 and np.sum(side < -0.5) >= 3


def test_place_guides_respects_spacing_and_covers(hand):
    spacing = 0.1
    roots, normals, faces = S.place_guides(hand.points, hand.face_counts, hand.face_indices,
                                           spacing, seed=3, return_faces=True)
    part = hand.face_part[faces]
    for k in range(len(hand.part_names)):
        sel = part == k
        feat = np.concatenate([roots[sel], 0.5 * spacing * normals[sel]], axis=1)
        d, _ = cKDTree(feat).query(feat, k=2)
        assert d[:, 1].min() >= spacing * (1 - 1e-9)
    # roughly one root per spacing**2 of area (Poisson-disk packing ~ 0.5-0.9 of that)
    tris, _ = S.fan_triangles(hand.face_counts, hand.face_indices)
    a, b, c = (hand.points[tris[:, i]] for i in range(3))
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1).sum()
    assert 0.3 * area / spacing**2 < roots.shape[0] < 1.2 * area / spacing**2


def test_deterministic(head):
    a = S.sample_guides(head, 0.15, seed=5)
    b = S.sample_guides(S.creature_head(), 0.15, seed=5)
    c = S.sample_guides(head, 0.15, seed=6)
    assert np.array_equal(a.curves, b.curves)
    assert a.curves.shape != c.curves.shape or not np.array_equal(a.curves, c.curves)
    assert np.array_equal(S.flat_sheet(300, seed=2).points, S.flat_sheet(300, seed=2).points)
    assert not np.array_equal(S.flat_sheet(300, seed=2).points, S.flat_sheet(300, seed=3).points)


@pytest.mark.parametrize("irregular", [True, False])
@pytest.mark.parametrize("n", [9, 100, 1000])
def test_flat_sheet(n, irregular):
    m = S.flat_sheet(n, seed=4, irregular=irregular)
    assert np.all(m.points[:, 2] == 0)
    assert np.all((m.points[:, :2] >= 0) & (m.points[:, :2] <= 1))
    assert np.all(m.face_counts == 3)
    tris = m.face_indices.reshape(-1, 3)
    assert np.unique(tris).size == m.points.shape[0]  # every point used
    fn = S.face_normals(m.points, tris)
    assert np.allclose(fn, [0, 0, 1])
    a, b, c = (m.points[tris[:, i]] for i in range(3))
    assert np.isclose(0.5 * np.cross(b - a, c - a)[:, 2].sum(), 1.0)
    e = np.sort(np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]]), axis=1)
    assert m.points.shape[0] - np.unique(e, axis=0).shape[0] + tris.shape[0] == 1  # a disk
    assert abs(m.points.shape[0] - n) <= 2 * np.sqrt(n) + 2
    if irregular and n >= 100:
        lengths = np.linalg.norm(m.points[e[:, 0]] - m.points[e[:, 1]], axis=1)
        assert lengths.std() / lengths.mean() > 0.15


def test_grow_guides_special_leans():
    roots = np.zeros((3, 3))
    normals = np.array([[0, 0, 1.0], [0, 0, 2.0], [0, 1.0, 0]])
    lean = np.array([[0, 0, 0.0], [0, 0, -1.0], [0, 1.0, 0]])  # none, against, along
    c = S.grow_guides(roots, normals, 4, length=np.array([1.0, 2.0, 3.0]), lean=lean, jitter=0.0)
    assert c.shape == (3, 4, 3) and np.all(np.isfinite(c))
    assert np.allclose(c[0, :, :2], 0) and np.isclose(c[0, -1, 2], 1.0)  # straight
    arc = np.linalg.norm(np.diff(c, axis=1), axis=2).sum(axis=1)
    assert np.all(arc <= np.array([1.0, 2.0, 3.0]) + 1e-9)
    assert np.all(arc > 0.9 * np.array([1.0, 2.0, 3.0]))
    with pytest.raises(ValueError):
        S.grow_guides(roots, normals, 1)


unit = st.tuples(*[st.floats(-1, 1, allow_nan=False)] * 3).filter(lambda v: np.linalg.norm(v) > 0.1)


@settings(max_examples=60, deadline=None)
@given(normal=unit, lean=unit, n_points=st.integers(2, 12), length=st.floats(0.01, 5.0),
       seed=st.integers(0, 2**32 - 1))
def test_grow_guides_leaves_along_normal(normal, lean, n_points, length, seed):
    n = np.asarray(normal)[None] / np.linalg.norm(normal)
    root = np.array([[0.5, -1.0, 2.0]])
    c = S.grow_guides(root, n, n_points, length, np.asarray(lean), seed, bend=1.1, jitter=0.15)
    seg = np.diff(c[0], axis=0)
    first = seg[0] / np.linalg.norm(seg[0])
    # the chord of the first step turns at most half the first step's bend from the normal
    assert first @ n[0] >= np.cos(1.1 * 1.15 / (n_points - 1) / 2) - 1e-9
    # equal steps, total arc length within the jitter
    steps = np.linalg.norm(seg, axis=1)
    assert np.allclose(steps, steps[0], rtol=1e-9)
    assert np.all(c[0] @ n[0] >= root[0] @ n[0] - 1e-12)  # never dips below the tangent plane
    assert sys.float_info.epsilon < steps.sum() <= length * 1.15 + 1e-9
