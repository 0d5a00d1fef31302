"""The committed sample assets: rebuilt byte for byte, and shaped as documented."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial import cKDTree

import fertility_usd  # noqa: F401  (registers the schema plugin before pxr.Usd is first used)
from fertility_usd import shapes

pxr = pytest.importorskip("pxr")
from pxr import Usd, UsdGeom  # noqa: E402

ASSETS = {
    # name: (root prim, up axis, meters per unit, has density)
    "creature_head": ("/Creature", "Y", 0.01, True),
    "hand": ("/Hand", "Z", 1.0, False),
}


def _build(samples_dir, out, *names):
    cmd = [sys.executable, str(samples_dir / "build_samples.py"), "--out", str(out), *names]
    return subprocess.run(cmd, capture_output=True, text=True, check=True)


@pytest.fixture(scope="module")
def rebuilt(samples_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("samples")
    _build(samples_dir, out)
    return out


@pytest.mark.parametrize("name", sorted(ASSETS))
def test_rebuild_is_byte_identical(name, samples_dir, rebuilt):
    committed = (samples_dir / f"{name}.usda").read_bytes()
    fresh = (rebuilt / f"{name}.usda").read_bytes()
    assert fresh == committed, (
        f"samples/{name}.usda is out of date with its sources: run "
        "`python samples/build_samples.py` and commit the result")


def test_rebuild_twice_is_identical(samples_dir, rebuilt, tmp_path):
    _build(samples_dir, tmp_path, "hand")
    assert (tmp_path / "hand.usda").read_bytes() == (rebuilt / "hand.usda").read_bytes()
    assert not (tmp_path / "creature_head.usda").exists()


@pytest.mark.parametrize("name", sorted(ASSETS))
def test_asset_is_small(name, samples_dir):
    assert (samples_dir / f"{name}.usda").stat().st_size < 2_000_000


@pytest.mark.parametrize("name", sorted(ASSETS))
def test_asset_layout(name, samples_dir):
    root_path, up, mpu, has_density = ASSETS[name]
    stage = Usd.Stage.Open(str(samples_dir / f"{name}.usda"))
    assert stage is not None
    assert UsdGeom.GetStageUpAxis(stage) == up
    assert UsdGeom.GetStageMetersPerUnit(stage) == pytest.approx(mpu)
    assert stage.GetDefaultPrim().GetPath() == root_path

    root = UsdGeom.Xform(stage.GetPrimAtPath(root_path))
    assert root
    xf = np.array(root.ComputeLocalToWorldTransform(Usd.TimeCode.Default()))
    assert not np.allclose(xf, np.eye(4))
    assert not np.allclose(xf[:3, :3], np.eye(3))  # rotated, not only moved

    skin = UsdGeom.Mesh(stage.GetPrimAtPath(f"{root_path}/Skin"))
    assert skin
    points = np.asarray(skin.GetPointsAttr().Get())
    counts = np.asarray(skin.GetFaceVertexCountsAttr().Get())
    indices = np.asarray(skin.GetFaceVertexIndicesAttr().Get())
    assert counts.sum() == indices.size and indices.max() < points.shape[0]
    assert skin.GetSubdivisionSchemeAttr().Get() == UsdGeom.Tokens.none
    ext = np.asarray(skin.GetExtentAttr().Get())
    assert np.allclose(ext, [points.min(0), points.max(0)])
    pv = UsdGeom.PrimvarsAPI(skin)
    st = pv.GetPrimvar("st")
    assert st.GetInterpolation() == UsdGeom.Tokens.faceVarying
    assert str(st.GetTypeName()) == "texCoord2f[]"
    assert len(st.Get()) == indices.size
    dens = pv.GetPrimvar("density")
    assert bool(dens) == has_density
    if has_density:
        d = np.asarray(dens.Get())
        assert dens.GetInterpolation() == UsdGeom.Tokens.vertex and d.size == points.shape[0]
        part = np.asarray(pv.GetPrimvar("part").Get())
        names = pv.GetPrimvar("part").GetAttr().GetCustomDataByKey("partNames")
        eye_faces = part == list(names).index("eye")
        eye_points = np.unique(indices[np.repeat(eye_faces, counts)])
        assert np.all(d[eye_points] == 0)
        assert np.mean(d == 1) > 0.8

    guides = UsdGeom.BasisCurves(stage.GetPrimAtPath(f"{root_path}/Guides"))
    assert guides
    assert guides.GetTypeAttr().Get() == UsdGeom.Tokens.cubic
    assert guides.GetBasisAttr().Get() == UsdGeom.Tokens.bspline
    assert guides.GetWrapAttr().Get() == UsdGeom.Tokens.pinned  # the drawn curve starts at the root
    gpts = np.asarray(guides.GetPointsAttr().Get())
    gcounts = np.asarray(guides.GetCurveVertexCountsAttr().Get())
    widths = np.asarray(guides.GetWidthsAttr().Get())
    assert gcounts.sum() == gpts.shape[0] and np.all(gcounts >= 4)
    assert widths.size == gpts.shape[0] and guides.GetWidthsInterpolation() == UsdGeom.Tokens.vertex
    gext = np.asarray(guides.GetExtentAttr().Get())
    assert np.all(gext[0] <= gpts.min(0)) and np.all(gext[1] >= gpts.max(0))
    assert 50 <= gcounts.size <= 2000


@pytest.mark.parametrize("name", sorted(ASSETS))
def test_guide_roots_lie_on_the_skin(name, samples_dir):
    root_path = ASSETS[name][0]
    stage = Usd.Stage.Open(str(samples_dir / f"{name}.usda"))
    skin = UsdGeom.Mesh(stage.GetPrimAtPath(f"{root_path}/Skin"))
    guides = UsdGeom.BasisCurves(stage.GetPrimAtPath(f"{root_path}/Guides"))
    points = np.asarray(skin.GetPointsAttr().Get(), np.float64)
    counts = np.asarray(skin.GetFaceVertexCountsAttr().Get())
    indices = np.asarray(skin.GetFaceVertexIndicesAttr().Get())
    gpts = np.asarray(guides.GetPointsAttr().Get(), np.float64)
    gcounts = np.asarray(guides.GetCurveVertexCountsAttr().Get())
    roots = gpts[np.cumsum(gcounts) - gcounts]
    assert np.all(_distance_to_mesh(roots, points, counts, indices) < 1e-5)


def _distance_to_mesh(q, points, counts, indices, k=24):
    """Distance from each query to the nearest of its ``k`` nearest triangles (by centroid)
    whose interior contains its projection; ``inf`` where none does."""
    tris, _ = shapes.fan_triangles(counts, indices)
    cen = points[tris].mean(axis=1)
    _, cand = cKDTree(cen).query(q, k=k)
    best = np.full(q.shape[0], np.inf)
    for j in range(k):
        t = tris[cand[:, j]]
        a, b, c = points[t[:, 0]], points[t[:, 1]], points[t[:, 2]]
        n = np.cross(b - a, c - a)
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        d = np.einsum("ij,ij->i", q - a, n)
        p = q - d[:, None] * n
        inside = np.ones(q.shape[0], bool)
        for u, v in ((a, b), (b, c), (c, a)):
            inside &= np.einsum("ij,ij->i", np.cross(v - u, p - u), n) >= -1e-6
        best = np.where(inside, np.minimum(best, np.abs(d)), best)
    return best


def test_groomed_sample_rebuilds_byte_identical(samples_dir, rebuilt):
    committed = (samples_dir / "creature_groomed.usda").read_bytes()
    assert (rebuilt / "creature_groomed.usda").read_bytes() == committed, (
        "samples/creature_groomed.usda is out of date: run `python samples/build_samples.py` and commit")
    stage = Usd.Stage.Open(str(samples_dir / "creature_groomed.usda"))
    grooms = [p for p in stage.Traverse() if p.GetTypeName() == "FertilityGroom"]
    assert [g.GetName() for g in grooms] == ["Body", "Undercoat"]
