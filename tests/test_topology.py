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
