"""Minimal rotations between unit vectors (the root frames MeshStyle turns guides with)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from fertility_usd.core.frames import minimal_rotations


def unit(rng, n):
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_rotations_map_a_onto_b_and_are_minimal(seed):
    rng = np.random.default_rng(seed)
    a = unit(rng, 200)
    b = unit(rng, 200)
    b[:50] = a[:50] + 0.05 * rng.normal(size=(50, 3))  # neighbours, as guides and hairs are
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    keep = np.einsum("ij,ij->i", a, b) > -0.99
    a, b = a[keep], b[keep]
    R = minimal_rotations(a, b)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", R, a), b, atol=1e-9)
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-9)
    # minimal: the axis a x b is left where it is (no twist about it)
    axis = np.cross(a, b)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", R, axis), axis, atol=1e-9)


def test_scale_and_out_and_the_opposite_case():
    rng = np.random.default_rng(3)
    a, b = unit(rng, 10), unit(rng, 10)
    w = rng.random(10)
    out = np.empty((10, 3, 2, 3), np.float32)
    got = minimal_rotations(a, b, scale=w, out=out[:, :, 1, :])
    np.testing.assert_allclose(out[:, :, 1, :], minimal_rotations(a, b) * w[:, None, None], atol=1e-6)
    assert got.base is not None
    np.testing.assert_allclose(minimal_rotations(a[:1], -a[:1])[0], np.eye(3))
    np.testing.assert_allclose(minimal_rotations(a, a), np.broadcast_to(np.eye(3), (10, 3, 3)), atol=1e-12)
