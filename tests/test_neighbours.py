"""k-th neighbour distances (core.neighbours): the compiled grid search against scipy's k-d tree."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.spatial import cKDTree

from fertility_usd.core import native
from fertility_usd.core.neighbours import _kth_distance_tree, kth_distance
from fertility_usd.core.style_mesh import _close_pairs

needs_kernels = pytest.mark.skipif(native.library() is None, reason=native.status())


def test_hand_case():
    p = np.array([[0.0, 0, 0], [1, 0, 0], [0, 2, 0], [0, 0, 3]])
    assert kth_distance(p, 1).tolist() == [1.0, 1.0, 2.0, 3.0]
    assert kth_distance(p, 3).tolist() == [3.0, np.sqrt(10.0), np.sqrt(13.0), np.sqrt(13.0)]
    assert kth_distance(p[:2], 2).tolist() == [np.inf, np.inf]
    assert kth_distance(np.zeros((0, 3)), 1).shape == (0,)
    with pytest.raises(ValueError, match="k must be >= 1"):
        kth_distance(p, 0)


@needs_kernels
@settings(max_examples=80, deadline=None)
@given(n=st.integers(2, 600), kind=st.sampled_from(["box", "sphere", "lattice", "flat", "line"]),
       k=st.sampled_from([1, 3, 5]), scale=st.floats(-3, 3), seed=st.integers(0, 2**31), threads=st.sampled_from([1, 2]))
def test_grid_gives_the_trees_distances_bit_for_bit(n, kind, k, scale, seed, threads):
    rng = np.random.default_rng(seed)
    p = rng.random((n, 3))
    if kind == "sphere":
        p = rng.normal(size=(n, 3))
        p /= np.linalg.norm(p, axis=1, keepdims=True)
    elif kind == "lattice":                       # exact ties and duplicates
        p = np.round(p * 4) / 4
    elif kind == "flat":
        p[:, 2] = 0.0
    elif kind == "line":
        p[:, 1:] = 0.0
    p = p * 10.0 ** scale + rng.uniform(-50, 50, 3)
    assert kth_distance(p, k, threads=threads).tobytes() == _kth_distance_tree(p, k).tobytes()


def test_close_pairs_are_the_trees_pairs():
    rng = np.random.default_rng(3)
    p = rng.random((500, 3))
    p[10] = p[20]
    p[30] = p[20] + 1e-9
    p[40] = p[41] + [2e-9, 0, 0]
    want = cKDTree(p).query_pairs(1e-8, output_type="ndarray")
    got = _close_pairs(p, 1e-8)
    assert sorted(map(tuple, np.sort(got, axis=1))) == sorted(map(tuple, np.sort(want, axis=1)))
    assert _close_pairs(rng.random((100, 3)), 1e-9).shape == (0, 2)
