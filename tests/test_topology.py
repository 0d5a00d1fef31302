"""Sloppy-topology counts (``core.topology``) against brute force; no USD needed."""

from __future__ import annotations

import numpy as np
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
