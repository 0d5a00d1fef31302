"""The per-hair kernels (core/native/hairs.c): MeshStyle and the layer's pinned points, bit for
bit against their numpy counterparts, and a groom writing the same bytes with and without them."""

from __future__ import annotations

import os
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fertility_usd.core import native
from fertility_usd.core.curves import pin_ends
from fertility_usd.core.frames import minimal_rotations
from fertility_usd.core.sampling import sample_roots
from fertility_usd.core.skin import triangulate
from fertility_usd import shapes
from fertility_usd.gops import GroomContext, straight_fur
from fertility_usd.gops.mesh_style import MIN_ELEVATION, GuideShapes, _styled_block, mesh_style

pytestmark = pytest.mark.skipif(native.library() is None and os.environ.get("CI") != "true",
                                reason=native.status())

SKIN = triangulate(*shapes.uv_sphere(24, 12, 1.0))


def unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def styled(fur, ctx, monkeypatch, threads=2, numpy=False):
    monkeypatch.setenv("FERTILITY_THREADS", str(threads))
    monkeypatch.setenv("FERTILITY_NATIVE", "0" if numpy else "1")
    return mesh_style(fur, ctx)


def case(seed, hairs=2000, C=6, G=40, flat=0.0, opposite=0.0, unused=0.0):
    """A fur on a sphere with random guides: ``flat`` of the guides lie along the skin (lifted),
    ``opposite`` of the hairs' guides have the opposite normal, ``unused`` of the slots -1."""
    rng = np.random.default_rng(seed)
    fur = straight_fur(SKIN, sample_roots(SKIN, hairs / (4 * np.pi), seed), 0.2, C)
    H = fur.count
    normals = unit(rng.normal(size=(G, 3)))
    offsets = np.cumsum(rng.normal(size=(G, C, 3)) * 0.05, axis=1)
    offsets[:, 0] = 0.0
    offsets += np.linspace(0, 0.2, C)[None, :, None] * normals[:, None, :]
    lie = rng.random(G) < flat
    tangent = unit(np.cross(normals, rng.normal(size=(G, 3))))
    offsets[lie] = np.linspace(0, 0.2, C)[None, :, None] * (tangent[lie, None, :] - 0.02 * normals[lie, None, :])
    gi = rng.integers(0, G, (H, 3))
    gw = rng.dirichlet(np.ones(3), H)
    turn = rng.random(H) < opposite
    normals_h = fur.root_normal.copy()
    normals[gi[turn, 0]] = -normals_h[turn]
    drop = rng.random((H, 3)) < unused
    gi[drop], gw[drop] = -1, 0.0
    fur = replace(fur, guide_indices=gi, guide_weights=gw)
    ctx = GroomContext(skin=SKIN)
    ctx.guides = GuideShapes(offsets=offsets, normals=normals)
    return fur, ctx


def same(a, b):
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), C=st.sampled_from([2, 3, 6, 11]), flat=st.sampled_from([0.0, 0.5, 1.0]),
       opposite=st.sampled_from([0.0, 0.3]), unused=st.sampled_from([0.0, 0.4]), threads=st.sampled_from([1, 2]))
def test_mesh_style_kernel_gives_numpy_bits(seed, C, flat, opposite, unused, threads):
    with pytest.MonkeyPatch.context() as mp:
        fur, ctx = case(seed, C=C, flat=flat, opposite=opposite, unused=unused)
        ref = styled(fur, ctx, mp, numpy=True)
        got = styled(fur, ctx, mp, threads=threads)
    assert same(got.points, ref.points)
    assert same(got.widths, ref.widths)


def test_mesh_style_blocks_threads_and_edges(monkeypatch):
    fur, ctx = case(3, hairs=40000, flat=0.5, opposite=0.1, unused=0.2)  # several blocks
    assert fur.count > 2 * 16384
    ref = styled(fur, ctx, monkeypatch, numpy=True)
    for threads in (1, 2):
        assert same(styled(fur, ctx, monkeypatch, threads=threads).points, ref.points)
    one = fur.subset(np.arange(1))
    assert same(styled(one, ctx, monkeypatch).points, styled(one, ctx, monkeypatch, numpy=True).points)
    none = fur.subset(np.arange(0))
    assert styled(none, ctx, monkeypatch).points.shape == (0, 6, 3)
    # the lift ran: every first segment rises at least MIN_ELEVATION (less float32 error)
    d = ref.points[:, 1] - ref.points[:, 0]
    keep = np.linalg.norm(d, axis=1) > 0
    d = d[keep]  # not the hairs whose three slots are all unused
    rise = np.einsum("ij,ij->i", d, fur.root_normal[keep]) / np.linalg.norm(d, axis=1)
    assert rise.min() > MIN_ELEVATION - 1e-4


def test_mesh_style_kernel_on_awkward_rotations(monkeypatch):
    # exactly opposite normals (the identity), equal normals, a normal one float32 step from
    # opposite, and zero weights: the C takes numpy's branches
    fur, ctx = case(5, hairs=300, G=4)
    H = fur.count
    n_h = np.zeros((H, 3))
    n_h[:, 2] = 1.0
    normals = np.array([[0, 0, -1.0], [0, 0, 1.0], unit(np.array([1e-4, 0, -1.0])), [1.0, 0, 0]])
    fur = replace(fur, root_normal=n_h, guide_indices=np.tile([0, 1, 2], (H, 1)),
                  guide_weights=np.tile([0.5, 0.5, 0.0], (H, 1)))
    fur.guide_indices[::3] = [3, 2, -1]
    ctx.guides = GuideShapes(offsets=ctx.guides.offsets[:4], normals=normals)
    assert same(styled(fur, ctx, monkeypatch).points, styled(fur, ctx, monkeypatch, numpy=True).points)


def test_mesh_style_bad_guide_index_raises_like_numpy(monkeypatch):
    fur, ctx = case(6, hairs=100, G=10)
    fur.guide_indices[7, 1] = 10
    for numpy in (True, False):
        with pytest.raises(IndexError):
            styled(fur, ctx, monkeypatch, numpy=numpy)


def test_fixed_order_product_is_the_matrix_product():
    rng = np.random.default_rng(0)
    M = rng.normal(size=(50, 3, 3, 3)).astype(np.float32)   # [hair, i, guide, j]
    O = rng.normal(size=(50, 3, 3, 7)).astype(np.float32)   # [hair, guide, j, point]
    want = np.matmul(M.reshape(50, 3, 9).astype(np.float64), O.reshape(50, 9, 7).astype(np.float64))
    got = _styled_block(np.ascontiguousarray(M.transpose(1, 2, 3, 0)), np.ascontiguousarray(O.transpose(2, 3, 1, 0)))
    np.testing.assert_allclose(got.transpose(2, 0, 1), want, rtol=1e-5, atol=1e-5)


def test_rotation_semantics_kept():
    # exactly opposite in float32 (c == -1): the identity, which the kernel reproduces above
    a = np.array([[0, 0, 1], [1, 0, 0], [0, -1, 0]], np.float32)
    R = minimal_rotations(a, -a)
    assert np.array_equal(R, np.broadcast_to(np.eye(3, dtype=np.float32), R.shape))


# ---------------------------------------------------------------------- pinned points

def test_pin_ends_kernel_gives_pin_ends_bits():
    from fertility_usd.usd.write import _pin_into

    rng = np.random.default_rng(2)
    for h, c, phantoms in [(0, 4, 1), (1, 2, 0), (1, 2, 3), (7, 5, 1), (70000, 6, 1), (3, 1, 2)]:
        for shape in ((h, c, 3), (h, c)):
            values = rng.normal(size=shape).astype(np.float32)
            want = pin_ends(values, phantoms) if phantoms else values
            for threads in (1, 2):
                out = np.full((h, c + 2 * phantoms) + shape[2:], np.nan, np.float32)
                _pin_into(out, values, phantoms, threads=threads)
                assert same(out, want)


def test_pinned_vt_same_bytes_with_and_without(monkeypatch):
    from pxr import Vt

    from fertility_usd.usd.write import _pinned_vt, _widths_values

    rng = np.random.default_rng(3)
    pts = rng.normal(size=(5000, 6, 3)).astype(np.float32)
    w = rng.random((5000, 6)).astype(np.float32)
    out = {}
    for flag in ("0", "1"):
        monkeypatch.setenv("FERTILITY_NATIVE", flag)
        vt = _pinned_vt(Vt.Vec3fArray, pts, 1)
        vw, interp, widths = _widths_values(w, 6, 1)
        out[flag] = (np.asarray(vt).tobytes(), np.asarray(vw).tobytes(), interp, widths.tobytes())
    assert out["0"] == out["1"]
    assert out["1"][0] == pin_ends(pts, 1).tobytes()


# ---------------------------------------------------------------------- end to end
