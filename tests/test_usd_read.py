"""usd.stage / usd.read on small real stages written to tmp dirs (no mocks)."""

from __future__ import annotations

import os

import numpy as np
import pytest
from pxr import Gf, Sdf, Usd, UsdGeom, Vt

from fertility_usd.errors import InputError
from fertility_usd.usd import read
from fertility_usd.usd.stage import open_stage

QUAD = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)]


def _mesh(stage, path, points=QUAD, counts=(4,), indices=(0, 1, 2, 3)):
    m = UsdGeom.Mesh.Define(stage, path)
    m.GetPointsAttr().Set(Vt.Vec3fArray([Gf.Vec3f(*p) for p in points]))
    m.GetFaceVertexCountsAttr().Set(list(counts))
    m.GetFaceVertexIndicesAttr().Set(list(indices))
    return m


def _curves(stage, path, points, counts, type_="linear"):
    c = UsdGeom.BasisCurves.Define(stage, path)
    c.GetPointsAttr().Set(Vt.Vec3fArray([Gf.Vec3f(*p) for p in points]))
    c.GetCurveVertexCountsAttr().Set(list(counts))
    c.GetTypeAttr().Set(type_)
    return c


def _new(tmp_path, name="in.usda"):
    path = str(tmp_path / name)
    return Usd.Stage.CreateNew(path), path


# ---------------------------------------------------------------------------- open_stage


def test_open_stage_path_and_stage(tmp_path):
    stage, path = _new(tmp_path)
    _mesh(stage, "/Skin")
    stage.Save()
    s, p = open_stage(path)
    assert p == os.path.realpath(path)
    assert s.GetPrimAtPath("/Skin")
    s2, p2 = open_stage(s)
    assert s2 is s and p2 == os.path.realpath(path)
    mem = Usd.Stage.CreateInMemory()
    assert open_stage(mem)[1] is None


def test_open_stage_missing_file(tmp_path):
    with pytest.raises(InputError, match="nope.usda: the input file does not exist"):
        open_stage(tmp_path / "nope.usda")


def test_open_stage_not_usd(tmp_path):
    bad = tmp_path / "bad.usda"
    bad.write_text("this is not a usd layer\n")
    with pytest.raises(InputError, match=r"bad\.usda: not a readable USD layer"):
        open_stage(bad)
    txt = tmp_path / "notes.txt"
    txt.write_text("hello")
    with pytest.raises(InputError, match=r"notes\.txt: not a USD file"):
        open_stage(txt)
    crate = tmp_path / "junk.usdc"
    crate.write_bytes(b"\x00garbage" * 20)
    with pytest.raises(InputError, match=r"junk\.usdc: not a readable USD layer"):
        open_stage(crate)
    with pytest.raises(InputError, match="is a folder"):
        open_stage(tmp_path)


def test_open_stage_missing_sublayer(tmp_path):
    stage, path = _new(tmp_path)
    stage.GetRootLayer().subLayerPaths.append("./missing_sub.usda")
    _mesh(stage, "/Skin")
    stage.GetRootLayer().Save()
    with pytest.raises(InputError, match=r"sublayer @.*missing_sub\.usda@ does not resolve"):
        open_stage(path)


def test_open_stage_missing_reference_and_payload(tmp_path):
    stage, path = _new(tmp_path)
    stage.DefinePrim("/A").GetReferences().AddReference("./missing_ref.usda")
    stage.GetRootLayer().Save()
    with pytest.raises(InputError, match=r"reference @.*missing_ref\.usda@ does not resolve \(at /A\)"):
        open_stage(path)
    stage2, path2 = _new(tmp_path, "p.usda")
    stage2.DefinePrim("/B").GetPayloads().AddPayload("./missing_payload.usda")
    stage2.GetRootLayer().Save()
    with pytest.raises(InputError, match=r"payload @.*missing_payload\.usda@ does not resolve"):
        open_stage(path2)


def test_open_stage_loads_payloads(tmp_path):
    inner, inner_path = _new(tmp_path, "inner.usda")
    _mesh(inner, "/Body/Skin")
    inner.SetDefaultPrim(inner.GetPrimAtPath("/Body"))
    inner.Save()
    outer, outer_path = _new(tmp_path, "outer.usda")
    outer.DefinePrim("/Body").GetPayloads().AddPayload("./inner.usda")
    outer.Save()
    s, _ = open_stage(outer_path)
    assert s.GetPrimAtPath("/Body/Skin").IsA(UsdGeom.Mesh)
    s2, _ = open_stage(outer_path, load_all=False)
    assert not s2.GetPrimAtPath("/Body/Skin")


# ---------------------------------------------------------------------------- read_skin


def test_identity_transform_gives_the_products_bits():
    """The identity's shortcut writes what the matrix product would: zeros of either sign come
    out +0.0 (the translation's +0.0), every other value unchanged; other matrices multiply."""
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(500, 3))
    pts[rng.random(pts.shape) < 0.2] = -0.0
    pts[rng.random(pts.shape) < 0.1] = 0.0
    eye = np.eye(4)
    with np.errstate(invalid="ignore", over="ignore"):
        product = pts @ eye[:3, :3] + eye[3, :3]
    fast = read._to_world(pts, eye)
    assert fast.tobytes() == product.tobytes() and not np.signbit(fast[fast == 0]).any()
    moved = eye.copy()
    moved[3, :3] = [1.0, -2.0, 0.5]
    assert np.array_equal(read._to_world(pts, moved), pts @ moved[:3, :3] + moved[3, :3])


def test_read_skin_world_points_under_transformed_parent(tmp_path):
    stage, _ = _new(tmp_path)
    xf = UsdGeom.Xform.Define(stage, "/Creature")
    xf.AddTranslateOp().Set(Gf.Vec3d(10, 20, 30))
    xf.AddRotateZOp().Set(90.0)
    xf.AddScaleOp().Set(Gf.Vec3f(2, 2, 2))
    m = _mesh(stage, "/Creature/Skin")
    m.AddTranslateOp().Set(Gf.Vec3d(0, 0, 1))
    skin = read.read_skin(stage, "/Creature/Skin")
    # local p -> (p + (0,0,1)) * 2, rotated 90 deg about z, + (10,20,30)
    local = np.array(QUAD, float) + [0, 0, 1]
    expected = np.stack([-2 * local[:, 1], 2 * local[:, 0], 2 * local[:, 2]], axis=1) + [10, 20, 30]
    np.testing.assert_allclose(skin.points, expected, atol=1e-9)
    assert skin.points.dtype == np.float64 and skin.points.shape == (4, 3)
    np.testing.assert_allclose(skin.parent_to_world[3, :3], [10, 20, 30])
    assert skin.prim_path == "/Creature/Skin"
    assert not skin.time_sampled and skin.time is None and skin.time_note is None
    assert not skin.mirrored and not skin.world_left_handed


def test_read_skin_holes_left_handed_ngons(tmp_path):
    stage, _ = _new(tmp_path)
    pts = QUAD + [(2, 0, 0), (2, 1, 0), (1.5, 1.5, 0)]
    m = _mesh(stage, "/Skin", pts, counts=(4, 5, 3), indices=(0, 1, 2, 3, 1, 4, 5, 6, 2, 0, 2, 3))
    m.GetHoleIndicesAttr().Set([2])
    m.GetOrientationAttr().Set(UsdGeom.Tokens.leftHanded)
    skin = read.read_skin(stage, "/Skin")
    assert skin.face_counts.tolist() == [4, 5, 3]
    assert skin.face_indices.size == 12 and skin.face_indices.dtype == np.int64
    assert skin.hole_indices.tolist() == [2]
    assert skin.left_handed and skin.world_left_handed


def test_read_skin_mirrored_transform_flips_world_winding(tmp_path):
    stage, _ = _new(tmp_path)
    UsdGeom.Xform.Define(stage, "/M").AddScaleOp().Set(Gf.Vec3f(-1, 1, 1))
    _mesh(stage, "/M/Skin")
    skin = read.read_skin(stage, "/M/Skin")
    assert not skin.left_handed and skin.mirrored and skin.world_left_handed


def test_read_skin_primvars_uvs_and_indices(tmp_path):
    stage, _ = _new(tmp_path)
    m = _mesh(stage, "/Skin")
    api = UsdGeom.PrimvarsAPI(m)
    fv = api.CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.faceVarying)
    fv.Set(Vt.Vec2fArray([(0, 0), (1, 0), (1, 1)]))
    fv.SetIndices(Vt.IntArray([0, 1, 2, 1]))
    vx = api.CreatePrimvar("uv2", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.vertex)
    vx.Set(Vt.Vec2fArray([(0, 0), (1, 0), (1, 1), (0, 1)]))
    api.CreatePrimvar("density", Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.vertex).Set([1, 2, 3, 4])
    api.CreatePrimvar("tint", Sdf.ValueTypeNames.Color3fArray, UsdGeom.Tokens.uniform).Set([(1, 0, 0)])
    api.CreatePrimvar("names", Sdf.ValueTypeNames.StringArray, UsdGeom.Tokens.constant).Set(["x"])
    api.CreatePrimvar("scale", Sdf.ValueTypeNames.Float, UsdGeom.Tokens.constant).Set(0.5)
    skin = read.read_skin(stage, "/Skin")
    assert set(skin.primvars) == {"st", "uv2", "density", "tint", "scale"}  # strings are skipped
    st = skin.primvars["st"]
    assert st.interpolation == "faceVarying" and st.type_name == "texCoord2f[]"
    assert st.values.shape == (3, 2) and st.indices.tolist() == [0, 1, 2, 1]
    np.testing.assert_allclose(st.expanded()[3], [1, 0])
    assert skin.uv_name == "st" and st.problem is None
    assert skin.primvars["uv2"].interpolation == "vertex" and skin.primvars["uv2"].indices is None
    assert skin.primvars["density"].values.shape == (4,)
    assert skin.primvars["tint"].values.shape == (1, 3)
    assert skin.primvars["scale"].values.tolist() == [0.5]


def test_read_skin_first_texcoord_when_no_st(tmp_path):
    stage, _ = _new(tmp_path)
    m = _mesh(stage, "/Skin")
    api = UsdGeom.PrimvarsAPI(m)
    api.CreatePrimvar("a_float2", Sdf.ValueTypeNames.Float2Array, UsdGeom.Tokens.vertex).Set([(0, 0)] * 4)
    api.CreatePrimvar("map1", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.vertex).Set([(0, 0)] * 4)
    assert read.read_skin(stage, "/Skin").uv_name == "map1"


def test_read_skin_bad_uv_size_is_an_error(tmp_path):
    stage, _ = _new(tmp_path)
    m = _mesh(stage, "/Skin")
    UsdGeom.PrimvarsAPI(m).CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray,
                                         UsdGeom.Tokens.faceVarying).Set([(0, 0)] * 3)
    with pytest.raises(InputError, match=r"/Skin: primvars:st has 3 values for faceVarying interpolation, expected 4"):
        read.read_skin(stage, "/Skin")


def test_read_skin_wrong_type_and_missing_path(tmp_path):
    stage, _ = _new(tmp_path)
    _mesh(stage, "/A/Body")
    _mesh(stage, "/A/Head")
    _curves(stage, "/A/Guides", [(0, 0, 0), (0, 0, 1)], [2])
    with pytest.raises(InputError) as e:
        read.read_skin(stage, "/A/Guides")
    msg = str(e.value)
    assert msg.startswith("/A/Guides: is a BasisCurves prim, not a Mesh")
    assert "/A/Body, /A/Head" in msg and "\n" not in msg
    with pytest.raises(InputError, match=r"/A/Nope: no such prim on the stage; Mesh candidates: /A/Body, /A/Head"):
        read.read_skin(stage, "/A/Nope")
    with pytest.raises(InputError, match="not an absolute prim path"):
        read.read_skin(stage, "A/Body")


def test_read_skin_time_sampled_points(tmp_path):
    stage, _ = _new(tmp_path)
    m = _mesh(stage, "/Skin")
    attr = m.GetPointsAttr()
    attr.Clear()
    attr.Set(Vt.Vec3fArray([Gf.Vec3f(*p) for p in QUAD]), 10.0)
    attr.Set(Vt.Vec3fArray([Gf.Vec3f(p[0], p[1], 5) for p in QUAD]), 20.0)
    skin = read.read_skin(stage, "/Skin")
    assert skin.time_sampled and skin.time == 10.0
    assert "first time sample 10" in skin.time_note
    assert skin.points[:, 2].tolist() == [0, 0, 0, 0]
    at = read.read_skin(stage, "/Skin", 20)
    assert at.time == 20.0 and at.time_note is None and at.points[0, 2] == 5
    stage.SetStartTimeCode(15)
    mid = read.read_skin(stage, "/Skin")
    assert mid.time == 15.0 and "startTimeCode 15" in mid.time_note
    np.testing.assert_allclose(mid.points[:, 2], 2.5)
    assert read.default_time(stage) == 15.0


def test_read_skin_instance_proxy_refused(tmp_path):
    stage, _ = _new(tmp_path)
    _mesh(stage, "/Proto/Skin")
    inst = stage.DefinePrim("/Inst")
    inst.GetReferences().AddInternalReference("/Proto")
    inst.SetInstanceable(True)
    cand = read.find_candidates(stage)
    assert "/Inst" in cand.instanced and "/Inst/Skin" not in cand.meshes
    assert "/Proto/Skin" in cand.meshes
    assert any("instance" in n for n in cand.notes())
    with pytest.raises(InputError, match=r"/Inst/Skin: is inside the instance /Inst"):
        read.read_skin(stage, "/Inst/Skin")


# ---------------------------------------------------------------------------- guides


def test_read_guides_two_prims_numbering(tmp_path):
    stage, _ = _new(tmp_path)
    UsdGeom.Xform.Define(stage, "/G").AddTranslateOp().Set(Gf.Vec3d(0, 0, 100))
    _curves(stage, "/G/A", [(0, 0, 0), (0, 0, 1), (1, 0, 0), (1, 0, 1), (1, 0, 2)], [2, 3])
    _curves(stage, "/B", [(5, 0, 0), (5, 0, 1), (5, 0, 2), (5, 0, 3)], [4], "cubic")
    g = read.read_guides(stage, ["/B", "/G/A"])
    assert g.prim_paths == ["/B", "/G/A"]
    assert g.counts.tolist() == [4, 2, 3]
    assert g.prim_of_curve.tolist() == [0, 1, 1]
    assert g.curve_in_prim.tolist() == [0, 0, 1]
    assert g.offsets.tolist() == [0, 4, 6]
    assert g.types == ["cubic", "linear"] and g.bases == ["bezier", "bezier"]
    assert g.points.shape == (9, 3) and g.points.dtype == np.float64
    np.testing.assert_allclose(g.points[4], [0, 0, 100])   # /G/A gets the parent translate
    np.testing.assert_allclose(g.points[0], [5, 0, 0])
    assert g.local_to_world.shape == (2, 4, 4)


def test_read_guides_keeps_bad_curves_but_refuses_count_mismatch(tmp_path):
    stage, _ = _new(tmp_path)
    c = _curves(stage, "/G", [(0, 0, 0), (0, 0, 0), (1, 1, 1)], [2, 1])
    pts = np.asarray(c.GetPointsAttr().Get()).copy()
    pts[2] = np.nan
    c.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(pts))
    g = read.read_guides(stage, "/G")  # zero-length, 1-point and NaN curves: the core decides
    assert g.counts.tolist() == [2, 1] and np.isnan(g.points[2]).all()
    c.GetCurveVertexCountsAttr().Set([2, 2])
    with pytest.raises(InputError, match=r"^/G: curveVertexCounts add up to 4 but the prim has 3 points$"):
        read.read_guides(stage, ["/G"])


def test_read_guides_errors(tmp_path):
    stage, _ = _new(tmp_path)
    _mesh(stage, "/Skin")
    _curves(stage, "/G", [(0, 0, 0), (0, 0, 1)], [2])
    with pytest.raises(InputError, match=r"/Skin: is a Mesh prim, not a BasisCurves; BasisCurves candidates: /G"):
        read.read_guides(stage, ["/Skin"])
    with pytest.raises(InputError, match="/G: guide prim given twice"):
        read.read_guides(stage, ["/G", "/G"])
    with pytest.raises(InputError, match="/Missing: no such prim"):
        read.read_guides(stage, ["/G", "/Missing"])


# ---------------------------------------------------------------------------- resolve / metadata


def test_resolve_sources(tmp_path):
    stage, _ = _new(tmp_path)
    _mesh(stage, "/Skin")
    _curves(stage, "/G", [(0, 0, 0), (0, 0, 1)], [2])
    assert read.resolve_sources(stage) == ("/Skin", ["/G"])
    assert read.resolve_sources(stage, skin="/X", guides="/Y") == ("/X", ["/Y"])
    # fertility's own outputs are not candidates
    out = _curves(stage, "/Fur", [(0, 0, 0), (0, 0, 1)], [2])
    out.GetPrim().CreateAttribute(read.FUR_MARKER, Sdf.ValueTypeNames.Int3Array)
    assert read.resolve_sources(stage) == ("/Skin", ["/G"])
    assert read.find_candidates(stage).outputs == ["/Fur"]
    _mesh(stage, "/Skin2")
    _curves(stage, "/G2", [(0, 0, 0), (0, 0, 1)], [2])
    with pytest.raises(InputError, match=r"found 2 Mesh prims, cannot guess the skin; pass the skin path "
                                         r"\(candidates: /Skin, /Skin2\)"):
        read.resolve_sources(stage)
    with pytest.raises(InputError, match=r"found 2 BasisCurves prims.*/G, /G2"):
        read.resolve_sources(stage, skin="/Skin")


def test_stage_metadata(tmp_path):
    stage, _ = _new(tmp_path)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetTimeCodesPerSecond(30)
    stage.SetDefaultPrim(stage.DefinePrim("/Root"))
    md = read.stage_metadata(stage)
    assert (md.up_axis, md.meters_per_unit, md.default_prim, md.time_codes_per_second) == ("Z", 1.0, "Root", 30.0)
    assert md.start_time_code is None and md.default_time is None
    stage.SetStartTimeCode(3)
    assert read.stage_metadata(stage).default_time == 3.0
