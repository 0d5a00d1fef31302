"""Sloppy-topology counts (``core.topology``) against brute force; no USD needed."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from fertility_usd.core.skin import triangulate
from fertility_usd.core.topology import topology_counts


@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_topology_counts_match_brute_force_on_round_coordinates(data):
    # grid-like points (few distinct, round values) are where cheap coordinate hashes collide
    V = data.draw(st.integers(3, 30))
    scale = data.draw(st.sampled_from([1.0, -1.0, 0.5, 1024.0]))
    pts = np.array(data.draw(st.lists(st.tuples(*[st.integers(-2, 2)] * 3), min_size=V, max_size=V)), float) * scale
    tris = np.array(data.draw(st.lists(st.tuples(*[st.integers(0, V - 1)] * 3), min_size=1, max_size=40)))
    skin = triangulate(pts, np.full(len(tris), 3), tris.ravel())
    got = topology_counts(skin)
    P = skin.points + 0.0
    dup = sum(any((P[i] == P[j]).all() for j in range(i)) for i in range(len(P)))
    half = {}
    for t in skin.triangles:
        for k in range(3):
            a, b = int(t[k]), int(t[(k + 1) % 3])
            if a != b:
                half.setdefault((min(a, b), max(a, b)), []).append(a < b)
    assert got["duplicate_points"] == dup
    assert got["non_manifold_edges"] == sum(len(v) > 2 for v in half.values())
    assert got["inconsistent_winding_edges"] == sum(len(v) == 2 and v[0] == v[1] for v in half.values())


@pytest.mark.parametrize("k", [3, 4, 5])
@pytest.mark.parametrize("left_handed", [False, True])
def test_faces_of_one_size_triangulate_as_the_general_fans(k, left_handed):
    # the regular-pattern path for meshes of one face size against the general fans (a trailing
    # 2-corner face, skipped, sends the same faces down the general path)
    rng = np.random.default_rng(k)
    points = rng.random((50, 3))
    faces = 40
    indices = rng.integers(0, 50, faces * k)
    fast = triangulate(points, np.full(faces, k), indices, left_handed=left_handed)
    general = triangulate(points, np.append(np.full(faces, k), 2), np.append(indices, [0, 1]),
                          left_handed=left_handed)
    for name in ("triangles", "tri_face", "tri_fan", "tri_face_vertex"):
        a, b = getattr(fast, name), getattr(general, name)
        assert a.dtype == b.dtype and np.array_equal(a, b), name
    assert fast.skipped_faces.size == 0 and general.skipped_faces.tolist() == [faces]


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31), faces=st.integers(1, 60), left_handed=st.booleans(), holes=st.booleans())
def test_compiled_fans_are_numpys(seed, faces, left_handed, holes):
    from fertility_usd.core import native

    if native.library() is None:
        pytest.skip(native.status())
    rng = np.random.default_rng(seed)
    counts = rng.integers(0, 7, faces)            # 0-2 corners: skipped faces
    indices = rng.integers(0, 30, int(counts.sum()))
    points = rng.random((30, 3))
    hole = rng.integers(0, faces, 3) if holes else None
    if not (counts >= 3).any():
        counts[0] = 3
        indices = rng.integers(0, 30, int(counts.sum()))
    mp = pytest.MonkeyPatch()
    try:
        mp.setenv("FERTILITY_NATIVE", "0")
        try:
            want = triangulate(points, counts, indices, hole, left_handed=left_handed)
        except Exception as exc:  # noqa: BLE001 - all faces holes: the same error both ways
            with pytest.raises(type(exc)):
                mp.delenv("FERTILITY_NATIVE")
                triangulate(points, counts, indices, hole, left_handed=left_handed)
            return
    finally:
        mp.undo()
    got = triangulate(points, counts, indices, hole, left_handed=left_handed)
    for name in ("triangles", "tri_face", "tri_fan", "tri_face_vertex", "skipped_faces"):
        a, b = getattr(got, name), getattr(want, name)
        assert a.dtype == b.dtype and np.array_equal(a, b), name
