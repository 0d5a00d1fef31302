"""Cubic guides groom the shape their curves have (type / basis / wrap as USD evaluates them)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import fertility_usd  # noqa: F401  (registers the schema plugin first)
from fertility_usd.core import curves as cv

pxr = pytest.importorskip("pxr")
from pxr import Sdf, Usd, UsdGeom, Vt  # noqa: E402

# an S-bend in the x-z plane, 0.3 long, rising from the skin (z = 0)
S_BEND = np.array([[0, 0, 0], [.02, 0, .05], [.04, 0, .1], [0, 0, .15], [-.04, 0, .2], [-.02, 0, .25], [0, 0, .3]])
# a bezier: knots at the root, half way, the tip; handles aside
BEZIER = np.array([[0, 0, 0], [0, 0, .075], [.09, 0, .075], [.09, 0, .15], [.09, 0, .225], [0, 0, .225], [0, 0, .3]])
FORMS = [("cubic", "bezier", "nonperiodic", BEZIER), ("cubic", "bspline", "pinned", S_BEND),
         ("cubic", "catmullRom", "pinned", S_BEND), ("linear", "bspline", "nonperiodic", S_BEND)]
IDS = [f"{b}-{w}" if t == "cubic" else t for t, b, w, _ in FORMS]


def _stage(path, type_, basis, wrap, shape, counts=None):
    """A flat 1 x 1 skin of 10 x 10 quads, 9 guides of the same ``shape`` on a 3 x 3 grid."""
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, "Z")
    n = 10
    xs = np.linspace(0, 1, n + 1)
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    pts = np.stack([X.ravel(), Y.ravel(), 0 * X.ravel()], 1)
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    quads = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], -1).reshape(-1)
    skin = UsdGeom.Mesh.Define(stage, "/A/Skin")
    skin.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(pts.astype(np.float32)))
    skin.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(n * n, 4, np.int32)))
    skin.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(quads.astype(np.int32)))
    g = np.array([(x, y, 0.0) for x in (.2, .5, .8) for y in (.2, .5, .8)])
    cvs = (g[:, None, :] + shape[None]).reshape(-1, 3)
    counts = np.full(9, len(shape)) if counts is None else np.asarray(counts)
    if counts.sum() != len(cvs):
        cvs = cvs[:counts.sum()]  # the last guide loses its last points
    curves = UsdGeom.BasisCurves.Define(stage, "/A/Guides")
    curves.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(cvs.astype(np.float32)))
    curves.CreateCurveVertexCountsAttr(Vt.IntArray.FromNumpy(counts.astype(np.int32)))
    curves.CreateTypeAttr(type_)
    curves.CreateBasisAttr(basis)
    curves.CreateWrapAttr(wrap)
    stage.GetRootLayer().Save()
    return str(path)


def _fur(path):
    """``[(CurveSet, CurveBasis, phantoms)]``: the fur the entry layer ``path`` composes, every
    fur prim (one, or the parts of one groom) read through ``usd.fur_curves`` in the form it was
    written (explicit phantom end points: the pinned curve with Hydra's repeated ends; pinned:
    the spec's reflected phantoms), proxies left out."""
    from fertility_usd.usd.fur_curves import read_fur_curves

    stage = Usd.Stage.Open(str(path))
    prims = [p for p in Usd.PrimRange(stage.GetPseudoRoot())
             if p.IsA(UsdGeom.BasisCurves) and p.HasAttribute("primvars:fertility:guideIndices")
             and not p.GetName().endswith("Proxy")]
    pts, forms = [], set()
    for p in prims:
        fc = read_fur_curves(p)
        forms.add(fc.form)
        pts.append(np.asarray(fc.points, np.float64))
    (form,) = forms
    pts = np.concatenate(pts)
    curves = cv.CurveSet(pts.reshape(-1, 3), np.full(pts.shape[0], pts.shape[1]))
    if form == "linear":
        return [(curves, cv.CurveBasis("linear"), "reflect")]
    return [(curves, cv.CurveBasis("cubic", "bspline", "pinned"), "repeat" if form == "explicit" else "reflect")]


def _guide_offsets(type_, basis, wrap, shape, n):
    form = cv.CurveBasis(type_, basis, wrap)
    r = cv.resample_basis(cv.CurveSet(shape, [len(shape)]), form, n)[0]
    return r - r[0]


@pytest.mark.parametrize("type_,basis,wrap,shape", FORMS, ids=IDS)
def test_linear_fur_is_the_guide_curve_resampled(tmp_path, type_, basis, wrap, shape):
    """Every hair blends nine copies of one curve: it is that curve, at the fur's point count."""
    from fertility_usd.pipeline import groom

    src = _stage(tmp_path / "a.usda", type_, basis, wrap, shape)
    groom(src, str(tmp_path / "fur.usdc"), density=300, cvs=12, curve_type="linear", quiet=True)
    (fur, form, _), = _fur(tmp_path / "fur.entry.usda")
    assert not form.cubic and fur.n_curves > 100
    hairs = fur.points.reshape(fur.n_curves, 12, 3)
    want = _guide_offsets(type_, basis, wrap, shape, 12)
    np.testing.assert_allclose(hairs - hairs[:, :1], np.broadcast_to(want, hairs.shape), atol=2e-6)
    if type_ == "cubic":  # and not the control polygon any more
        poly = cv.resample(cv.CurveSet(shape, [len(shape)]), 12)[0]
        assert np.abs(want - (poly - poly[0])).max() > 0.002  # catmullRom runs through its points: closest


@pytest.mark.parametrize("curve_form", ["explicit", "pinned"])
@pytest.mark.parametrize("type_,basis,wrap,shape", FORMS, ids=IDS)
def test_cubic_fur_follows_the_guide_curve(tmp_path, type_, basis, wrap, shape, curve_form):
    """The written cubic fur, in either form and evaluated as that form is drawn, stays within
    2% of the guide's length of the guide's curve (the cubic through 16 points smooths a little)."""
    from fertility_usd.pipeline import groom

    src = _stage(tmp_path / "a.usda", type_, basis, wrap, shape)
    groom(src, str(tmp_path / "fur.usdc"), density=300, cvs=16, curve_form=curve_form, quiet=True)
    (fur, form, phantoms), = _fur(tmp_path / "fur.entry.usda")
    assert form.cubic and phantoms == ("repeat" if curve_form == "explicit" else "reflect")
    hair = cv.resample_cubic(fur, form, 101, per_segment=32, phantoms=phantoms)
    guide = _guide_offsets(type_, basis, wrap, shape, 101)
    length = np.linalg.norm(np.diff(guide, axis=0), axis=1).sum()
    err = np.linalg.norm(hair - hair[:, :1] - guide, axis=2).max(axis=1) / length
    assert np.median(err) < 0.02 and err.max() < 0.03
    # the layer's own tokens and points, evaluated as they stand, draw the same curve
    stage = Usd.Stage.Open(str(tmp_path / "fur.entry.usda"))
    prim = next(p for p in Usd.PrimRange(stage.GetPseudoRoot()) if p.IsA(UsdGeom.BasisCurves)
                and p.HasAttribute("primvars:fertility:guideIndices") and not p.GetName().endswith("Proxy"))
    c = UsdGeom.BasisCurves(prim)
    raw = cv.CurveSet(np.asarray(c.GetPointsAttr().Get(), np.float64), np.asarray(c.GetCurveVertexCountsAttr().Get()))
    tokens = cv.CurveBasis(str(c.GetTypeAttr().Get()), str(c.GetBasisAttr().Get()), str(c.GetWrapAttr().Get()))
    np.testing.assert_allclose(cv.resample_cubic(raw, tokens, 101, per_segment=32), hair, atol=1e-9)


def test_guide_with_a_count_usd_rejects_is_dropped_with_the_rule(tmp_path):
    from fertility_usd.pipeline import groom

    counts = [7] * 8 + [5]  # a bezier needs 4 + 3k points
    src = _stage(tmp_path / "a.usda", "cubic", "bezier", "nonperiodic", BEZIER, counts=counts)
    groom(src, str(tmp_path / "fur.usdc"), density=100, report=str(tmp_path / "r.json"), quiet=True)
    r = json.loads((tmp_path / "r.json").read_text())
    assert r["guides"]["used"] == 8
    (d,) = r["guides"]["dropped"]
    assert d["index"] == 8 and d["prim"] == "/A/Guides" and "5 points" in d["reason"] and "4 + 3k" in d["reason"]


def test_unknown_basis_is_an_input_error(tmp_path):
    from fertility_usd.errors import InputError
    from fertility_usd.pipeline import groom

    src = _stage(tmp_path / "a.usda", "cubic", "bspline", "pinned", S_BEND)
    stage = Usd.Stage.Open(src)
    stage.GetPrimAtPath("/A/Guides").GetAttribute("basis").Set("hermite")
    with pytest.raises(InputError, match="/A/Guides.*hermite"):
        groom(stage, str(tmp_path / "fur.usdc"), density=100, quiet=True)
    assert not (tmp_path / "fur.usdc").exists()
