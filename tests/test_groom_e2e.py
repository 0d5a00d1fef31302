"""End to end: the installed ``fertility-usd groom`` on every sample, checked on real stages."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from installed import exe  # tests/ is on sys.path under pytest

pxr = pytest.importorskip("pxr")
from pxr import Sdf, Usd, UsdGeom  # noqa: E402

from fertility_usd.usd.fur_curves import read_fur_curves  # noqa: E402

SAMPLES = ["creature_head.usda", "hand.usda"]


def fertility_cmd():
    return [exe()]


def run(args, **kw):
    return subprocess.run(fertility_cmd() + list(args), capture_output=True, text=True, timeout=600, **kw)


def sha(path):
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


@pytest.fixture(scope="module", params=SAMPLES)
def groomed(request, tmp_path_factory, samples_dir):
    src = os.path.join(samples_dir, request.param)
    work = tmp_path_factory.mktemp(request.param.split(".")[0])
    asset = os.path.join(work, request.param)
    shutil.copy(src, asset)
    before = sha(asset)
    out = os.path.join(work, "fur.usdc")
    report = os.path.join(work, "report.json")
    proc = run(["groom", asset, "-o", out, "--report", report, "--crosstalk", "300"])
    assert proc.returncode == 0, proc.stderr
    return {"asset": asset, "out": out, "report": report, "proc": proc, "before": before,
            "entry": os.path.join(work, "fur.entry.usda")}


def skin_world(stage, path):
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath(path))
    pts = np.asarray(mesh.GetPointsAttr().Get(), np.float64)
    m = np.asarray(mesh.ComputeLocalToWorldTransform(Usd.TimeCode.Default()), np.float64)
    world = pts @ m[:3, :3] + m[3, :3]
    counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get())
    indices = np.asarray(mesh.GetFaceVertexIndicesAttr().Get())
    return world, counts, indices


def fur_prims(stage):
    return [p for p in stage.Traverse() if p.IsA(UsdGeom.BasisCurves) and p.HasAttribute("primvars:fertility:id")]


def test_input_untouched_and_report(groomed):
    assert sha(groomed["asset"]) == groomed["before"]
    rep = json.load(open(groomed["report"]))
    for key in ("read", "style_mesh", "roots", "weights", "gops", "write", "total"):
        assert rep["timings"][key] >= 0
    assert rep["guides"]["count"] > 0 and rep["guides"]["used"] > 0
    assert isinstance(rep["guides"]["dropped"], list)
    assert rep["style_mesh"]["triangles"] > 0 and rep["style_mesh"]["components"] >= 1
    assert rep["fur"]["count"] > 1000 and rep["fur"]["points_per_curve"] >= 2
    assert rep["grooms"][0]["style_mesh"]["cross_talk"]["share"] == 0.0
    assert "hairs x" in groomed["proc"].stderr and "Traceback" not in groomed["proc"].stderr


def test_layer_contract(groomed):
    layer_stage = Usd.Stage.Open(groomed["out"])  # opens alone
    assert layer_stage
    composed = Usd.Stage.Open(groomed["entry"])
    furs = fur_prims(composed)
    assert len(furs) == 1
    curves = UsdGeom.BasisCurves(furs[0])
    for attr in ("type", "basis", "wrap"):
        assert furs[0].GetAttribute(attr).HasAuthoredValue(), attr
    # the default curve form: a nonperiodic bspline with each hair's root and tip twice more
    assert curves.GetTypeAttr().Get() == "cubic" and curves.GetWrapAttr().Get() == "nonperiodic"
    assert furs[0].GetCustomDataByKey("fertility:curveForm") == "explicit"
    counts = np.asarray(curves.GetCurveVertexCountsAttr().Get())
    H = counts.size
    pts = np.asarray(curves.GetPointsAttr().Get())
    assert counts.sum() == len(pts) and (counts == counts[0]).all()
    hairs = read_fur_curves(furs[0])
    assert hairs.form == "explicit" and hairs.points.shape == (H, counts[0] - 4, 3)
    assert curves.GetWidthsAttr().HasAuthoredValue()
    assert curves.GetWidthsInterpolation() in ("vertex", "constant")
    assert not furs[0].HasAttribute("primvars:widths")
    assert curves.GetExtentAttr().HasAuthoredValue()
    api = UsdGeom.PrimvarsAPI(furs[0])
    expect = {"fertility:guideIndices": "int3[]", "fertility:guideWeights": "float3[]",
              "fertility:surfaceFace": "int[]", "fertility:surfaceTriangle": "int[]",
              "fertility:surfaceBary": "float2[]", "fertility:id": "int[]", "st": "texCoord2f[]"}
    for name, type_name in expect.items():
        pv = api.GetPrimvar(name)
        assert pv, name
        assert pv.GetInterpolation() == "uniform", name
        assert str(pv.GetTypeName()) == type_name, name
        assert len(pv.Get()) == H, name
    for pv in api.GetPrimvars():
        assert pv.GetInterpolation() != "varying"
    w = np.asarray(api.GetPrimvar("fertility:guideWeights").Get())
    gi = np.asarray(api.GetPrimvar("fertility:guideIndices").Get())
    assert (w >= 0).all() and np.allclose(w.sum(axis=1), 1, atol=1e-5)
    ids = np.asarray(api.GetPrimvar("fertility:id").Get())
    assert np.unique(ids).size == H
    # the style mesh and the cell primvar on the skin
    style = [p for p in composed.Traverse() if p.IsA(UsdGeom.Mesh) and p.HasAttribute("primvars:fertility:guideIndex")]
    assert len(style) == 1
    sm = UsdGeom.Mesh(style[0])
    assert sm.GetPurposeAttr().Get() == "guide" and sm.GetSubdivisionSchemeAttr().Get() == "none"
    gidx = np.asarray(UsdGeom.PrimvarsAPI(style[0]).GetPrimvar("fertility:guideIndex").Get())
    assert set(np.unique(gi)) <= set(gidx.tolist())
    skins = [p for p in composed.Traverse() if p.HasAttribute("primvars:fertility:cell")]
    assert len(skins) == 1
    cell = UsdGeom.PrimvarsAPI(skins[0]).GetPrimvar("fertility:cell")
    assert cell.GetInterpolation() == "vertex"
    assert len(cell.Get()) == len(UsdGeom.Mesh(skins[0]).GetPointsAttr().Get())
    # metadata copied from the input
    src = Usd.Stage.Open(groomed["asset"])
    assert UsdGeom.GetStageUpAxis(layer_stage) == UsdGeom.GetStageUpAxis(src)
    assert UsdGeom.GetStageMetersPerUnit(layer_stage) == UsdGeom.GetStageMetersPerUnit(src)
    assert "fertility" in Sdf.Layer.FindOrOpen(groomed["out"]).customLayerData


def test_roots_on_skin_and_hairs_grow_out(groomed):
    composed = Usd.Stage.Open(groomed["entry"])
    fur = fur_prims(composed)[0]
    curves = UsdGeom.BasisCurves(fur)
    m = np.asarray(curves.ComputeLocalToWorldTransform(Usd.TimeCode.Default()), np.float64)
    pts = read_fur_curves(fur).points.astype(np.float64) @ m[:3, :3] + m[3, :3]
    api = UsdGeom.PrimvarsAPI(fur)
    face = np.asarray(api.GetPrimvar("fertility:surfaceFace").Get())
    fan = np.asarray(api.GetPrimvar("fertility:surfaceTriangle").Get())
    uv = np.asarray(api.GetPrimvar("fertility:surfaceBary").Get(), np.float64)
    skin_path = [p for p in composed.Traverse() if p.HasAttribute("primvars:fertility:cell")][0].GetPath()
    world, fcounts, findices = skin_world(composed, skin_path)
    starts = np.cumsum(fcounts) - fcounts
    c0 = world[findices[starts[face]]]
    c1 = world[findices[starts[face] + fan + 1]]
    c2 = world[findices[starts[face] + fan + 2]]
    on_skin = (1 - uv[:, 0] - uv[:, 1])[:, None] * c0 + uv[:, :1] * c1 + uv[:, 1:2] * c2
    size = np.linalg.norm(world.max(0) - world.min(0))
    assert np.abs(pts[:, 0] - on_skin).max() <= 1e-4 * size
    normal = np.cross(c1 - c0, c2 - c0)
    first = pts[:, 1] - pts[:, 0]
    out = np.einsum("ij,ij->i", normal, first)
    assert (out > 0).all(), f"{int((out <= 0).sum())} hairs start into the skin"


def test_usd_validators_report_no_errors(groomed):
    from pxr import UsdValidation

    stage = Usd.Stage.Open(groomed["entry"])
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    errors = UsdValidation.ValidationContext(validators).Validate(stage)
    bad = [e for e in errors if e.GetType() == UsdValidation.ValidationErrorType.Error]
    assert not bad, [e.GetMessage() for e in bad[:5]]


def test_validate_command_passes_our_output(groomed):
    proc = run(["validate", groomed["entry"]])
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_python_module_and_api_with_open_stage(tmp_path, samples_dir):
    from fertility_usd.pipeline import groom

    asset = tmp_path / "hand.usda"
    shutil.copy(os.path.join(samples_dir, "hand.usda"), asset)
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    proc = subprocess.run([sys.executable, "-m", "fertility_usd", "groom", str(asset), "-o",
                           str(tmp_path / "a" / "fur.usda"), "--density", "200", "-q"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    stage = Usd.Stage.Open(str(asset))
    rep = groom(stage, tmp_path / "b" / "fur.usda", density=200, quiet=True)
    assert rep["fur"]["count"] > 0
    # same input, same seed: same bytes, whichever way it is called (the fur layer names its
    # parts folder after itself: same names in two folders)
    for name in ("fur.usda", "fur.parts/Fur.part0000.usda"):
        assert open(tmp_path / "a" / name, "rb").read() == open(tmp_path / "b" / name, "rb").read(), name


def test_same_seed_same_bytes(tmp_path, samples_dir):
    asset = os.path.join(samples_dir, "hand.usda")
    for name in ("one", "two"):
        (tmp_path / name).mkdir()
        proc = run(["groom", asset, "-o", str(tmp_path / name / "fur.usdc"), "--seed", "3", "-q"])
        assert proc.returncode == 0, proc.stderr
    for name in ("fur.usdc", "fur.entry.usda", "fur.parts/Fur.part0000.usdc"):
        assert sha(tmp_path / "one" / name) == sha(tmp_path / "two" / name), name


def test_curve_form_flag_same_hairs_same_bytes(tmp_path, samples_dir):
    """--curve-form pinned and the explicit default hold the same hairs; each form gives the
    same bytes run after run; a bad form is a usage error."""
    asset = os.path.join(samples_dir, "hand.usda")
    for name, extra in (("e1", []), ("e2", ["--curve-form", "explicit"]),
                        ("p1", ["--curve-form", "pinned"]), ("p2", ["--curve-form", "pinned"])):
        (tmp_path / name).mkdir()  # one folder each: a fur layer names its parts folder after itself
        proc = run(["groom", asset, "-o", str(tmp_path / name / "fur.usdc"), "--density", "300", "-q", *extra])
        assert proc.returncode == 0, proc.stderr
    for f in ("fur.usdc", "fur.parts/Fur.part0000.usdc"):
        assert sha(tmp_path / "p1" / f) == sha(tmp_path / "p2" / f)
    # the hairs of the default and of the form asked for: the same bytes (the provenance differs)
    assert sha(tmp_path / "e1" / "fur.parts/Fur.part0000.usdc") == sha(tmp_path / "e2" / "fur.parts/Fur.part0000.usdc")
    stages = [Usd.Stage.Open(str(tmp_path / n / "fur.entry.usda")) for n in ("e1", "p1")]
    explicit, pinned = (st.GetPrimAtPath("/Hand/Fur/Part0000") for st in stages)
    assert explicit.GetAttribute("wrap").Get() == "nonperiodic" and pinned.GetAttribute("wrap").Get() == "pinned"
    a, b = read_fur_curves(explicit), read_fur_curves(pinned)
    assert (a.form, b.form) == ("explicit", "pinned")
    np.testing.assert_array_equal(a.points, b.points)
    assert len(explicit.GetAttribute("points").Get()) == len(pinned.GetAttribute("points").Get()) + 4 * b.hairs
    params = Sdf.Layer.FindOrOpen(str(tmp_path / "p1" / "fur.usdc")).customLayerData["fertility"]
    assert params["parameters"]["curveForm"] == "pinned" and params["grooms"]["/Hand/Fur"]["curveForm"] == "pinned"
    proc = run(["groom", asset, "-o", str(tmp_path / "x.usdc"), "--curve-form", "bezier"])
    assert proc.returncode == 2 and "--curve-form" in proc.stderr and not os.path.exists(tmp_path / "x.usdc")


def test_usage_errors_exit_2_one_line(tmp_path, samples_dir):
    asset = os.path.join(samples_dir, "hand.usda")
    for args, fragment in [(["groom", asset, "-o", str(tmp_path / "x.usdc"), "--density", "0"], "density"),
                           (["groom", asset, "-o", str(tmp_path / "x.usdc"), "--cvs", "1"], "cvs"),
                           (["groom", str(tmp_path / "missing.usda"), "-o", str(tmp_path / "x.usdc")], "missing.usda"),
                           (["groom", asset, "-o", str(tmp_path / "nofolder" / "x.usdc")], "nofolder"),
                           (["groom", asset, "-o", asset], "input"),
                           (["groom", asset, "-o", str(tmp_path / "x.usdc"), "--skin", "/Hand/Nope"], "/Hand/Nope")]:
        proc = run(args)
        assert proc.returncode == 2, (args, proc.stderr)
        lines = [l for l in proc.stderr.splitlines() if l.startswith("fertility-usd: error")]
        assert len(lines) == 1 and fragment in lines[0], (args, proc.stderr)
        assert "Traceback" not in proc.stderr
        assert not os.path.exists(tmp_path / "x.usdc")
