"""usd.write: a small synthetic groom written, reopened, composed and validated (no mocks)."""

from __future__ import annotations

import os
import shutil

import numpy as np
import pytest
from pxr import Gf, Sdf, Usd, UsdGeom, UsdValidation, Vt

from fertility_usd.errors import OutputError
from fertility_usd.usd import read, write
from fertility_usd.usd.fur_curves import read_fur_curves
from fertility_usd.usd.stage import open_stage

H, C = 5, 4


def _build_input(folder, mirrored=False):
    path = os.path.join(str(folder), "creature.usda")
    stage = Usd.Stage.CreateNew(path)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 0.01)
    stage.SetTimeCodesPerSecond(30)
    stage.SetFramesPerSecond(30)
    root = UsdGeom.Xform.Define(stage, "/Creature")
    stage.SetDefaultPrim(root.GetPrim())
    root.AddTranslateOp().Set(Gf.Vec3d(1, -2, 3))
    root.AddRotateXYZOp().Set(Gf.Vec3f(20, 30, 40))
    root.AddScaleOp().Set(Gf.Vec3f(-2 if mirrored else 2, 2, 2))
    mesh = UsdGeom.Mesh.Define(stage, "/Creature/Skin")
    mesh.AddTranslateOp().Set(Gf.Vec3d(0, 0, 0.5))
    mesh.GetPointsAttr().Set([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (2, 0, 0), (2, 1, 0)])
    mesh.GetFaceVertexCountsAttr().Set([4, 4])
    mesh.GetFaceVertexIndicesAttr().Set([0, 1, 2, 3, 1, 4, 5, 2])
    mesh.CreateExtentAttr().Set(UsdGeom.PointBased.ComputeExtent(mesh.GetPointsAttr().Get()))
    guides = UsdGeom.BasisCurves.Define(stage, "/Creature/Guides")
    guides.GetPointsAttr().Set([(0, 0, 0), (0, 0, 1), (2, 1, 0), (2, 1, 1), (1, 0, 0), (1, 0, 1)])
    guides.GetCurveVertexCountsAttr().Set([2, 2, 2])
    guides.GetTypeAttr().Set("linear")
    guides.CreateWidthsAttr().Set([0.01])
    guides.SetWidthsInterpolation(UsdGeom.Tokens.constant)
    guides.CreateExtentAttr().Set(UsdGeom.Curves.ComputeExtent(guides.GetPointsAttr().Get(),
                                                               guides.GetWidthsAttr().Get()))
    stage.Save()
    return path


def _groom(skin, *, widths=None, curve_type="cubic", name="Fur", curve_form="explicit"):
    rng = np.random.default_rng(7)
    roots = skin.points[[0, 1, 2, 4, 5]]
    up = np.array([0.0, 0.0, 1.0])
    points = roots[:, None, :] + np.linspace(0.0, 0.3, C)[None, :, None] * up + rng.normal(0, 0.01, (H, C, 3))
    points[:, 0] = roots
    if widths is None:
        widths = np.linspace(0.02, 0.002, C)[None, :].repeat(H, 0)
    weights = rng.random((H, 3))
    weights /= weights.sum(axis=1, keepdims=True)
    return write.GroomLayerContent(
        name=name, skin_path=skin.prim_path, points=points, widths=widths, curve_type=curve_type,
        curve_form=curve_form,
        guide_indices=rng.integers(0, 3, (H, 3)), guide_weights=weights,
        surface_face=np.array([0, 0, 0, 1, 1]), surface_triangle=np.array([0, 0, 1, 0, 1]),
        surface_bary=rng.random((H, 2)) * 0.5, ids=np.array([3, 8, 13, 21, 34]), st=rng.random((H, 2)),
        style_points=skin.points[[0, 5, 4]], style_triangles=np.array([[0, 2, 1]]),
        style_guide_index=np.array([0, 1, 2]), skin_cell=np.array([0, 0, 1, 0, 2, 1]),
        skin_local_to_world=skin.local_to_world, parent_to_world=skin.parent_to_world)


@pytest.fixture()
def setup(tmp_path):
    in_path = _build_input(tmp_path)
    stage, input_path = open_stage(in_path)
    skin = read.read_skin(stage, "/Creature/Skin")
    return tmp_path, stage, input_path, skin


def _write(tmp_path, stage, input_path, grooms, name="creature_fur.usdc", **kw):
    return write.write_groom_layers(tmp_path / name, input_path, read.stage_metadata(stage), grooms,
                                    {"parameters": {"density": 100.0, "seed": 1, "method": "geodesic"}},
                                    input_stage=stage, **kw)


def _world(prim, time=Usd.TimeCode.Default()):
    """World points of a mesh, or world *hair* points of fur (whatever its curve form)."""
    m = np.array(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(time))
    if prim.IsA(UsdGeom.BasisCurves):
        p = read_fur_curves(prim, time).points.reshape(-1, 3).astype(np.float64)
    else:
        p = np.asarray(UsdGeom.PointBased(prim).GetPointsAttr().Get(), dtype=np.float64)
    return p @ m[:3, :3] + m[3, :3]


def _part_spec(fur_path, groom="Fur", index=0):
    """``(layer, spec)`` of part ``index`` of ``groom`` in the part layers beside ``fur_path``."""
    folder = write.parts_folder_for(fur_path)
    ext = os.path.splitext(str(fur_path))[1]
    layer = Sdf.Layer.FindOrOpen(os.path.join(folder, write.part_file_name(groom, index, ext)))
    return layer, layer.GetPrimAtPath("/" + write.part_name(index))


def _no_temp_files(folder):
    return [f for f in os.listdir(folder) if ".tmp-" in f or f.startswith(".fertility-probe")]


def test_written_attributes_types_interpolations_counts(setup):
    tmp_path, stage, input_path, skin = setup
    g = _groom(skin)
    written = _write(tmp_path, stage, input_path, [g])
    assert written == [str(tmp_path / "creature_fur.usdc"), str(tmp_path / "creature_fur.entry.usda")]
    layer = Sdf.Layer.FindOrOpen(written[0])
    groom = layer.GetPrimAtPath("/Creature/Fur")
    assert groom.specifier == Sdf.SpecifierDef and groom.typeName == "Xform"
    assert groom.attributes["purpose"].default == "render"
    assert groom.customData["fertility"]["parts"] == 1 and groom.customData["fertility"]["hairs"] == H
    assert list(groom.relationships["proxyPrim"].targetPathList.explicitItems) == [Sdf.Path("/Creature/FurProxy")]
    part_in_fur = layer.GetPrimAtPath("/Creature/Fur/Part0000")
    assert part_in_fur.typeName == "BasisCurves"
    assert [p.assetPath for p in part_in_fur.payloadList.explicitItems] == ["./creature_fur.parts/Fur.part0000.usdc"]
    assert layer.GetPrimAtPath("/Creature").specifier == Sdf.SpecifierOver
    part_layer, fur = _part_spec(written[0])
    assert fur.specifier == Sdf.SpecifierDef and fur.typeName == "BasisCurves" and part_layer.defaultPrim == "Part0000"
    assert list(part_in_fur.attributes["extent"].default) == list(fur.attributes["extent"].default)
    a = fur.attributes
    # the default curve form: explicit, each hair's root and tip twice more (C + 4 points)
    for key, value in (("type", "cubic"), ("basis", "bspline"), ("wrap", "nonperiodic")):
        assert a[key].default == value and a[key].variability == Sdf.VariabilityUniform
    assert fur.customData["fertility"]["curveForm"] == "explicit"
    assert a["points"].typeName == Sdf.ValueTypeNames.Point3fArray and len(a["points"].default) == H * (C + 4)
    assert list(a["curveVertexCounts"].default) == [C + 4] * H
    assert a["widths"].typeName == Sdf.ValueTypeNames.FloatArray
    assert a["widths"].GetInfo("interpolation") == "vertex" and len(a["widths"].default) == H * (C + 4)
    pts = np.asarray(a["points"].default).reshape(H, C + 4, 3)
    w = np.asarray(a["widths"].default).reshape(H, C + 4)
    for k in (0, 1):   # the phantom points and widths are copies of the root's and the tip's
        np.testing.assert_array_equal(pts[:, k], pts[:, 2])
        np.testing.assert_array_equal(pts[:, -1 - k], pts[:, -3])
        np.testing.assert_array_equal(w[:, k], w[:, 2])
        np.testing.assert_array_equal(w[:, -1 - k], w[:, -3])
    np.testing.assert_allclose(w[:, 2:-2], g.widths, rtol=1e-6)
    assert len(a["extent"].default) == 2
    expected = {
        "primvars:fertility:guideIndices": Sdf.ValueTypeNames.Int3Array,
        "primvars:fertility:guideWeights": Sdf.ValueTypeNames.Float3Array,
        "primvars:fertility:surfaceFace": Sdf.ValueTypeNames.IntArray,
        "primvars:fertility:surfaceTriangle": Sdf.ValueTypeNames.IntArray,
        "primvars:fertility:surfaceBary": Sdf.ValueTypeNames.Float2Array,
        "primvars:fertility:id": Sdf.ValueTypeNames.IntArray,
        "primvars:st": Sdf.ValueTypeNames.TexCoord2fArray,
    }
    for name, type_name in expected.items():
        assert a[name].typeName == type_name, name
        assert a[name].GetInfo("interpolation") == "uniform", name
        assert len(a[name].default) == H, name
    assert not any(k.startswith("primvars:widths") for k in a.keys())
    assert all(s.GetInfo("interpolation") != "varying" for s in a)
    assert list(a["primvars:fertility:id"].default) == [3, 8, 13, 21, 34]
    np.testing.assert_allclose(np.asarray(a["primvars:fertility:guideWeights"].default), g.guide_weights, atol=1e-6)

    style = layer.GetPrimAtPath("/Creature/FurStyleMesh")
    s = style.attributes
    assert style.typeName == "Mesh"
    assert s["purpose"].default == "guide" and s["subdivisionScheme"].default == "none"
    assert list(s["faceVertexCounts"].default) == [3] and list(s["faceVertexIndices"].default) == [0, 2, 1]
    assert s["primvars:fertility:guideIndex"].GetInfo("interpolation") == "vertex"
    assert list(s["primvars:fertility:guideIndex"].default) == [0, 1, 2]
    colors = np.asarray(s["primvars:displayColor"].default)
    assert s["primvars:displayColor"].typeName == Sdf.ValueTypeNames.Color3fArray
    assert colors.shape == (3, 3) and len({tuple(c) for c in colors.round(3)}) == 3
    assert "orientation" not in s  # the parent does not mirror

    over = layer.GetPrimAtPath("/Creature/Skin")
    assert over.specifier == Sdf.SpecifierOver and over.typeName == ""
    cell = over.attributes["primvars:fertility:cell"]
    assert cell.typeName == Sdf.ValueTypeNames.IntArray and cell.GetInfo("interpolation") == "vertex"
    assert list(cell.default) == [0, 0, 1, 0, 2, 1]

    root = layer.pseudoRoot
    assert root.GetInfo("upAxis") == "Z" and root.GetInfo("metersPerUnit") == 0.01
    assert layer.defaultPrim == "Creature" and layer.timeCodesPerSecond == 30
    info = layer.customLayerData["fertility"]
    assert info["input"] == "./creature.usda" and info["parameters"]["density"] == 100.0
    assert info["grooms"]["/Creature/Fur"]["hairs"] == H
    assert _no_temp_files(tmp_path) == []


def test_composed_world_points_match(setup):
    tmp_path, stage, input_path, skin = setup
    g = _groom(skin)
    fur_path, entry_path = _write(tmp_path, stage, input_path, [g])
    entry = Usd.Stage.Open(entry_path)
    assert entry.GetRootLayer().subLayerPaths == ["./creature_fur.usdc", "./creature.usda"]
    assert UsdGeom.GetStageUpAxis(entry) == "Z" and entry.GetTimeCodesPerSecond() == 30
    fur = entry.GetPrimAtPath("/Creature/Fur/Part0000")
    assert fur.IsA(UsdGeom.BasisCurves) and UsdGeom.Imageable(fur).ComputePurpose() == "render"
    np.testing.assert_allclose(_world(fur), g.points.reshape(-1, 3), atol=1e-5)
    style = entry.GetPrimAtPath("/Creature/FurStyleMesh")
    np.testing.assert_allclose(_world(style), g.style_points, atol=1e-5)
    # the skin is untouched apart from the cell primvar
    composed_skin = read.read_skin(entry, "/Creature/Skin")
    np.testing.assert_allclose(composed_skin.points, skin.points)
    assert UsdGeom.PrimvarsAPI(entry.GetPrimAtPath("/Creature/Skin")).GetPrimvar("fertility:cell").GetInterpolation() == "vertex"
    # extent covers the curves in their own space
    ext = np.asarray(UsdGeom.Boundable(fur).GetExtentAttr().Get())
    local = np.asarray(UsdGeom.PointBased(fur).GetPointsAttr().Get())
    assert (local >= ext[0] - 1e-6).all() and (local <= ext[1] + 1e-6).all()
    # our outputs are not offered as inputs when the entry layer is the input
    assert read.resolve_sources(entry) == ("/Creature/Skin", ["/Creature/Guides"])


def test_layer_opens_alone_and_sublayered(setup):
    tmp_path, stage, input_path, skin = setup
    g = _groom(skin)
    fur_path, _ = _write(tmp_path, stage, input_path, [g])
    alone = Usd.Stage.Open(fur_path)
    assert alone.GetPrimAtPath("/Creature/Fur").GetTypeName() == "Xform"
    assert alone.GetPrimAtPath("/Creature/Fur/Part0000").GetTypeName() == "BasisCurves"
    composed = Usd.Stage.CreateInMemory()
    composed.GetRootLayer().subLayerPaths = [fur_path, input_path]
    fur = composed.GetPrimAtPath("/Creature/Fur/Part0000")
    np.testing.assert_allclose(_world(fur), g.points.reshape(-1, 3), atol=1e-5)
    assert composed.GetPrimAtPath("/Creature/Skin").GetTypeName() == "Mesh"


def test_validation_reports_no_errors(setup):
    tmp_path, stage, input_path, skin = setup
    _, entry_path = _write(tmp_path, stage, input_path, [_groom(skin)])
    entry = Usd.Stage.Open(entry_path)
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    assert len(validators) > 10
    errors = [e for e in UsdValidation.ValidationContext(validators).Validate(entry)
              if e.GetType() == UsdValidation.ValidationErrorType.Error]
    assert errors == [], [(e.GetName(), e.GetMessage()) for e in errors]
    assert entry.GetCompositionErrors() == []


@pytest.mark.parametrize("name", ["fur.usdc", "fur.usda"])
def test_deterministic_bytes(setup, name):
    tmp_path, stage, input_path, skin = setup
    g = _groom(skin)
    first = [open(p, "rb").read() for p in _write(tmp_path, stage, input_path, [g], name=name)]
    second = [open(p, "rb").read() for p in _write(tmp_path, stage, input_path, [g], name=name)]
    assert first == second
    assert _no_temp_files(tmp_path) == []


def test_rewrite_replaces_file_seen_by_open_layers(setup):
    tmp_path, stage, input_path, skin = setup
    g = _groom(skin)
    fur_path, entry_path = _write(tmp_path, stage, input_path, [g])
    held = Usd.Stage.Open(entry_path)  # keeps both layers open in this process
    g.points = g.points + np.array([0.0, 0.0, 1.0])
    g.points[:, 0] -= [0.0, 0.0, 1.0]  # roots stay on the skin
    _write(tmp_path, stage, input_path, [g])
    again = Usd.Stage.Open(entry_path)
    np.testing.assert_allclose(_world(again.GetPrimAtPath("/Creature/Fur/Part0000")), g.points.reshape(-1, 3), atol=1e-5)
    assert held  # still usable


def test_widths_constant_and_per_hair_and_linear(setup):
    tmp_path, stage, input_path, skin = setup
    g = _groom(skin, widths=np.full((H, C), 0.01), curve_type="linear")
    fur_path, _ = _write(tmp_path, stage, input_path, [g], name="c.usda")
    layer, spec = _part_spec(fur_path)  # keep the layer alive while its specs are used
    a = spec.attributes
    assert a["widths"].GetInfo("interpolation") == "constant" and list(a["widths"].default) == [pytest.approx(0.01)]
    assert a["type"].default == "linear" and a["basis"].default == "bspline" and a["wrap"].default == "nonperiodic"
    g2 = _groom(skin, widths=np.linspace(0.01, 0.05, H))
    fur_path, _ = _write(tmp_path, stage, input_path, [g2], name="d.usda")
    layer2, spec2 = _part_spec(fur_path)
    w = spec2.attributes["widths"]
    assert w.GetInfo("interpolation") == "vertex"
    np.testing.assert_allclose(np.asarray(w.default).reshape(H, C + 4), np.linspace(0.01, 0.05, H)[:, None].repeat(C + 4, 1),
                               rtol=1e-6)


def test_two_grooms_on_one_skin_and_dropped_style_points(setup):
    tmp_path, stage, input_path, skin = setup
    a = _groom(skin, name="Body")
    b = _groom(skin, name="Mane")
    b.style_points = b.style_points.copy()
    b.style_points = np.vstack([b.style_points, [np.nan, np.nan, np.nan]])  # a dropped guide
    b.style_guide_index = np.array([0, 1, 2, 3])
    fur_path, entry_path = _write(tmp_path, stage, input_path, [b, a])
    entry = Usd.Stage.Open(entry_path)
    assert entry.GetPrimAtPath("/Creature/Body") and entry.GetPrimAtPath("/Creature/Mane")
    attrs = entry.GetPrimAtPath("/Creature/Skin").GetAuthoredPropertyNames()
    assert "primvars:fertility:cell:Body" in attrs and "primvars:fertility:cell:Mane" in attrs
    mane = UsdGeom.Mesh(entry.GetPrimAtPath("/Creature/ManeStyleMesh"))
    assert len(mane.GetPointsAttr().Get()) == 3
    assert list(UsdGeom.PrimvarsAPI(mane).GetPrimvar("fertility:guideIndex").Get()) == [0, 1, 2]


def test_mirrored_parent_sets_left_handed_style_mesh(tmp_path):
    stage, input_path = open_stage(_build_input(tmp_path, mirrored=True))
    skin = read.read_skin(stage, "/Creature/Skin")
    g = _groom(skin)
    _, entry_path = _write(tmp_path, stage, input_path, [g])
    entry = Usd.Stage.Open(entry_path)
    np.testing.assert_allclose(_world(entry.GetPrimAtPath("/Creature/Fur/Part0000")), g.points.reshape(-1, 3), atol=1e-5)
    assert UsdGeom.Mesh(entry.GetPrimAtPath("/Creature/FurStyleMesh")).GetOrientationAttr().Get() == "leftHanded"


def test_parent_to_world_computed_from_input_when_missing(setup):
    tmp_path, stage, input_path, skin = setup
    g = _groom(skin)
    g.parent_to_world = None
    _, entry_path = write.write_groom_layers(tmp_path / "x.usdc", input_path, read.stage_metadata(stage), g, {})
    entry = Usd.Stage.Open(entry_path)
    np.testing.assert_allclose(_world(entry.GetPrimAtPath("/Creature/Fur/Part0000")), g.points.reshape(-1, 3), atol=1e-5)


def test_output_path_refusals(setup):
    tmp_path, stage, input_path, skin = setup
    g = _groom(skin)
    md = read.stage_metadata(stage)
    before = open(input_path, "rb").read()
    with pytest.raises(OutputError, match="would overwrite the input"):
        write.write_groom_layers(input_path, input_path, md, [g], {})
    with pytest.raises(OutputError, match="would overwrite the input"):
        write.check_output_path(tmp_path / "sub" / ".." / "creature.usda", input_path)
    with pytest.raises(OutputError, match=r"output folder .*missing_dir does not exist"):
        write.check_output_path(tmp_path / "missing_dir" / "fur.usdc", input_path)
    with pytest.raises(OutputError, match=r"must end in \.usdc or \.usda, found '\.abc'"):
        write.check_output_path(tmp_path / "fur.abc", input_path)
    (tmp_path / "dir.usdc").mkdir()
    with pytest.raises(OutputError, match="is a folder"):
        write.check_output_path(tmp_path / "dir.usdc", input_path)
    # a layer the input stage uses (the previous fur layer, when the entry layer is the input)
    _, entry_path = _write(tmp_path, stage, input_path, [g])
    entry_stage, entry_input = open_stage(entry_path)
    with pytest.raises(OutputError, match="a layer the input uses"):
        write.check_output_path(tmp_path / "creature_fur.usdc", entry_input, stage=entry_stage)
    assert open(input_path, "rb").read() == before
    assert _no_temp_files(tmp_path) == []


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root ignores folder permissions")
def test_read_only_folder_refused(setup):
    tmp_path, stage, input_path, skin = setup
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        with pytest.raises(OutputError, match="is read-only"):
            write.check_output_path(ro / "fur.usdc", input_path)
    finally:
        ro.chmod(0o755)


def test_bad_arrays_refused_before_writing(setup):
    tmp_path, stage, input_path, skin = setup
    g = _groom(skin)
    g.points = g.points.copy()
    g.points[3, 2, 1] = np.nan
    with pytest.raises(OutputError, match=r"groom 'Fur': points has 1 non-finite hair\(s\), first at hair 3"):
        _write(tmp_path, stage, input_path, [g])
    g = _groom(skin)
    g.guide_indices = g.guide_indices[:-1]
    with pytest.raises(OutputError, match=r"guide_indices must have shape \(5, 3\), found \(4, 3\)"):
        _write(tmp_path, stage, input_path, [g])
    g = _groom(skin)
    g.ids = np.array([0, 1, 2, 3, 2 ** 40])
    with pytest.raises(OutputError, match=r"ids does not fit int32 \(row 4\)"):
        _write(tmp_path, stage, input_path, [g])
    g = _groom(skin, name="Guides")  # clashes with the input's guide prim
    with pytest.raises(OutputError, match=r"/Creature/Guides already holds a BasisCurves prim in the input"):
        _write(tmp_path, stage, input_path, [g])
    assert not (tmp_path / "creature_fur.usdc").exists()
    assert _no_temp_files(tmp_path) == []


def test_in_memory_input_writes_fur_layer_only(tmp_path):
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.Mesh.Define(stage, "/Skin").GetPointsAttr().Set([(0, 0, 0), (1, 0, 0), (0, 1, 0)])
    skin_prim = UsdGeom.Mesh(stage.GetPrimAtPath("/Skin"))
    skin_prim.GetFaceVertexCountsAttr().Set([3])
    skin_prim.GetFaceVertexIndicesAttr().Set([0, 1, 2])
    s, input_path = open_stage(stage)
    skin = read.read_skin(s, "/Skin")
    g = write.GroomLayerContent(
        name="Fur", skin_path="/Skin", points=np.array([[[0.2, 0.2, 0], [0.2, 0.2, 1]]]), widths=np.array([0.1]),
        guide_indices=np.zeros((1, 3), int), guide_weights=np.array([[1.0, 0, 0]]), surface_face=np.zeros(1, int),
        surface_triangle=np.zeros(1, int), surface_bary=np.array([[0.2, 0.2]]), ids=np.zeros(1, int),
        style_points=skin.points[:1], style_triangles=np.zeros((0, 3), int), style_guide_index=np.zeros(1, int),
        skin_cell=np.zeros(3, int), parent_to_world=skin.parent_to_world)
    written = write.write_groom_layers(tmp_path / "f.usda", input_path, read.stage_metadata(s), [g], {})
    assert written == [str(tmp_path / "f.usda")]
    layer = Sdf.Layer.FindOrOpen(written[0])
    assert layer.GetPrimAtPath("/Fur") and layer.defaultPrim == "Skin"


def test_guide_colors_distinct_and_deterministic():
    c = write.guide_colors(np.arange(50))
    assert c.shape == (50, 3) and c.dtype == np.float32
    assert ((c >= 0) & (c <= 1)).all()
    assert np.array_equal(c, write.guide_colors(np.arange(50)))
    d = np.linalg.norm(c[1:] - c[:-1], axis=1)
    assert d.min() > 0.1  # neighbouring guide numbers get clearly different colours


def test_guide_count_written_and_fertility_validators_pass(setup):
    from fertility_usd.usd import validators

    tmp_path, stage, input_path, skin = setup
    g = _groom(skin)
    g.guide_count = 3
    fur_path, entry_path = _write(tmp_path, stage, input_path, [g])
    layer = Sdf.Layer.FindOrOpen(fur_path)
    assert layer.GetPrimAtPath("/Creature/Fur").customData["fertility"]["guideCount"] == 3
    entry = Usd.Stage.Open(entry_path)
    assert entry.GetPrimAtPath("/Creature/Fur").GetCustomDataByKey("fertility:guideCount") == 3
    issues = validators.errors_in(validators.validate_stage(entry))
    assert issues == []
    g.guide_count = 2
    with pytest.raises(OutputError, match="guide_indices use guide 2, but guide_count is 2"):
        _write(tmp_path, stage, input_path, [g], name="other.usdc")


@pytest.mark.slow
def test_one_million_curves_write_and_read_back(tmp_path):
    """1M hairs x 6 points as .usdc through a transformed parent (its speed: benchmarks/bench_groom.py)."""
    hairs, cpc, n_guides = 1_000_000, 6, 5000
    rng = np.random.default_rng(0)
    roots = rng.random((hairs, 3))
    points = roots[:, None, :] + np.linspace(0, 0.1, cpc)[None, :, None] * np.array([0, 0, 1.0])
    g = write.GroomLayerContent(
        name="Fur", skin_path="/Creature/Skin", points=points,
        widths=np.broadcast_to(np.linspace(0.01, 0.001, cpc), (hairs, cpc)),
        guide_indices=rng.integers(0, n_guides, (hairs, 3)), guide_weights=rng.random((hairs, 3)),
        surface_face=np.sort(rng.integers(0, 500_000, hairs)), surface_triangle=rng.integers(0, 2, hairs),
        surface_bary=rng.random((hairs, 2)) * 0.5, ids=np.arange(hairs), st=rng.random((hairs, 2)),
        style_points=rng.random((n_guides, 3)), style_triangles=rng.integers(0, n_guides, (2 * n_guides, 3)),
        style_guide_index=np.arange(n_guides), skin_cell=np.repeat(np.arange(n_guides), 100),
        parent_to_world=np.array([[0, 2.0, 0, 0], [-2, 0, 0, 0], [0, 0, 2, 0], [1, 2, 3, 1]]))
    input_path = tmp_path / "in.usda"
    input_path.write_text("#usda 1.0\n")
    write.write_groom_layers(tmp_path / "fur.usdc", input_path, {"up_axis": "Z"}, [g], {})
    layer = Sdf.Layer.FindOrOpen(str(tmp_path / "fur.usdc"))
    assert layer.GetPrimAtPath(g.fur_path).customData["fertility"]["parts"] == 1
    part_layer, fur = _part_spec(tmp_path / "fur.usdc")
    assert fur is not None
    counts = np.asarray(fur.attributes["curveVertexCounts"].default)
    assert counts.shape == (hairs,) and (counts == cpc + 4).all()   # explicit: 2 phantom points per end
    curves = read_fur_curves(fur)
    assert curves.form == "explicit" and curves.points.shape == (hairs, cpc, 3)
    local = curves.points.reshape(-1, 3)
    # world = local x parent_to_world: the parent's space undone on the way in
    world = np.c_[local.astype(np.float64), np.ones(len(local))] @ g.parent_to_world
    np.testing.assert_allclose(world[:, :3], points.reshape(-1, 3), atol=1e-5)


def test_skin_cell_size_checked_against_input(setup):
    tmp_path, stage, input_path, skin = setup
    g = _groom(skin)
    g.skin_cell = np.zeros(5, int)
    with pytest.raises(OutputError, match=r"skin_cell has 5 values but /Creature/Skin has 6 points"):
        _write(tmp_path, stage, input_path, [g])
    g = _groom(skin)
    g.skin_path = "/Creature/Guides"
    with pytest.raises(OutputError, match=r"skin_path /Creature/Guides is a BasisCurves prim in the input, not a Mesh"):
        _write(tmp_path, stage, input_path, [g], name="x.usdc")


@pytest.mark.parametrize("curve_type,curve_form,wrap,per_hair", [
    ("cubic", "explicit", "nonperiodic", C + 4), ("cubic", "pinned", "pinned", C),
    ("linear", "explicit", "nonperiodic", C), ("linear", "pinned", "nonperiodic", C)])
def test_curve_forms_read_back_the_same_hairs(setup, curve_type, curve_form, wrap, per_hair):
    """Every form (and the proxy, and the layer opened alone or composed) gives back our hair
    points and widths through the one reader; the form is recorded on cubic fur only."""
    tmp_path, stage, input_path, skin = setup
    g = _groom(skin, curve_type=curve_type, curve_form=curve_form)
    fur_path, entry_path = _write(tmp_path, stage, input_path, [g], name=f"{curve_type}_{curve_form}.usdc")
    layer = Sdf.Layer.FindOrOpen(fur_path)
    part_layer, spec = _part_spec(fur_path)
    assert spec.attributes["wrap"].default == wrap
    assert list(spec.attributes["curveVertexCounts"].default) == [per_hair] * H
    recorded = (spec.customData.get("fertility") or {}).get("curveForm")
    assert recorded == (curve_form if curve_type == "cubic" else None)
    assert layer.customLayerData["fertility"]["grooms"]["/Creature/Fur"]["pointsPerCurve"] == C
    entry = Usd.Stage.Open(entry_path)
    for fur in (spec, entry.GetPrimAtPath("/Creature/Fur/Part0000")):
        curves = read_fur_curves(fur)
        assert curves.form == (curve_form if curve_type == "cubic" else "linear")
        assert curves.points.shape == (H, C, 3) and curves.widths.shape == (H, C)
        np.testing.assert_allclose(curves.widths, g.widths, rtol=1e-6)
    part = entry.GetPrimAtPath("/Creature/Fur/Part0000")
    m = np.array(UsdGeom.Xformable(part).ComputeLocalToWorldTransform(Usd.TimeCode.Default()))
    world = read_fur_curves(part).points.reshape(-1, 3).astype(np.float64) @ m[:3, :3] + m[3, :3]
    np.testing.assert_allclose(world, g.points.reshape(-1, 3), atol=1e-5)
    proxy_prim = entry.GetPrimAtPath("/Creature/FurProxy")
    proxy = read_fur_curves(proxy_prim)
    from fertility_usd.core.parts import proxy_mask
    rows = proxy_mask(g.ids, proxy_prim.GetCustomDataByKey("fertility:proxyShare"))
    rows = rows if rows.any() else np.arange(H) == 0  # the first hair when the hash picks none
    np.testing.assert_array_equal(proxy.points, read_fur_curves(spec).points[rows])
    from fertility_usd.usd import validators
    assert validators.errors_in(validators.validate_stage(entry)) == []


def test_curve_form_detected_without_the_record_and_contradictions_refused(setup):
    from fertility_usd.errors import InputError
    from fertility_usd.usd import validators

    tmp_path, stage, input_path, skin = setup
    g = _groom(skin)
    fur_path, entry_path = _write(tmp_path, stage, input_path, [g])
    layer, spec = _part_spec(fur_path)
    expected = read_fur_curves(spec).points
    spec.customData = {"fertility": {"guideCount": 3}}        # a layer without the record
    found = read_fur_curves(spec)
    assert found.form == "explicit" and found.recorded is None
    np.testing.assert_array_equal(found.points, expected)
    spec.customData = {"fertility": {"curveForm": "pinned"}}   # recorded, but wrap says otherwise
    with pytest.raises(InputError, match=r"^/Part0000: records fertility:curveForm = 'pinned' but wrap is 'nonperiodic'$"):
        read_fur_curves(spec)
    spec.customData = {"fertility": {"curveForm": "explicit"}}
    pts = np.array(spec.attributes["points"].default).reshape(H, C + 4, 3)
    pts[3, 1] += 0.01                                          # curve 3 lost a phantom root
    spec.attributes["points"].default = Vt.Vec3fArray.FromNumpy(pts.reshape(-1, 3))
    with pytest.raises(InputError, match=r"curve 3 of 5 does not repeat its first and last points 2 more times"):
        read_fur_curves(spec)
    layer.Save()
    issues = validators.errors_in(validators.validate_stage(Usd.Stage.Open(entry_path)))
    assert [(i.rule, i.prim) for i in issues] == [("CurveForm", "/Creature/Fur/Part0000")]
    assert "curve 3 of 5" in issues[0].message
    spec.customData = {"fertility": {"curveForm": "bogus"}}
    with pytest.raises(InputError, match=r"fertility:curveForm is 'bogus'; expected one of explicit, pinned"):
        read_fur_curves(spec)


def test_points_written_into_the_vt_buffer_equal_pin_ends_then_from_numpy():
    """The layer's curve form written straight into the new Vt array: pin_ends' bytes exactly."""
    from pxr import Vt

    from fertility_usd.core.curves import pin_ends
    from fertility_usd.usd.write import _pinned_vt

    rng = np.random.default_rng(3)
    for h, c, r in ((0, 6, 2), (1, 2, 2), (7, 6, 2), (5, 4, 0), (1000, 16, 2)):
        pts = rng.normal(size=(h, c, 3)).astype(np.float32)
        want = np.asarray(Vt.Vec3fArray.FromNumpy(pin_ends(pts, r).reshape(-1, 3)))
        got = np.asarray(_pinned_vt(Vt.Vec3fArray, pts, r))
        assert got.shape == want.shape and got.tobytes() == want.tobytes()
        w = rng.random((h, c)).astype(np.float32)
        want_w = np.asarray(Vt.FloatArray.FromNumpy(pin_ends(w, r).reshape(-1)))
        got_w = np.asarray(_pinned_vt(Vt.FloatArray, w, r))
        assert got_w.shape == want_w.shape and got_w.tobytes() == want_w.tobytes()


def test_floats_checked_on_the_values_written_leave_the_output_as_it_was(setup):
    """Points, weights and barycentrics are checked as written (after a part's export): a bad
    value in a later part still fails the whole run, names the field and the hair, and leaves
    the previous output and no temporary file behind."""
    import hashlib

    tmp_path, stage, input_path, skin = setup
    _write(tmp_path, stage, input_path, [_groom(skin)])
    before = {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(tmp_path.rglob("creature_fur*")) if p.is_file()}
    for field, row, message in (("guide_weights", 3, r"guide_weights has 1 non-finite hair\(s\), first at hair 1"),
                                ("surface_bary", 4, r"surface_bary has 1 non-finite hair\(s\), first at hair 0"),
                                ("points", 2, r"points has 1 non-finite hair\(s\), first at hair 0")):
        g = _groom(skin)
        value = getattr(g, field).astype(np.float64 if field != "points" else getattr(g, field).dtype, copy=True)
        value.reshape(value.shape[0], -1)[row, 0] = np.inf
        setattr(g, field, value)
        with pytest.raises(OutputError, match=message):
            _write(tmp_path, stage, input_path, [g], hairs_per_part=2)  # the bad hair is in part 1 or 2
        after = {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(tmp_path.rglob("creature_fur*")) if p.is_file()}
        assert after == before, field
        assert _no_temp_files(tmp_path) == []


def test_part_checks_run_before_any_replace_and_a_failed_one_leaves_nothing(setup):
    """validate_part sees every part; the last one is checked once the fur layer is exported
    (beside its fsync), still before any target exists; a check that fails writes nothing."""
    tmp_path, stage, input_path, skin = setup
    seen = []

    def check(path):
        seen.append((os.path.basename(path).split(".tmp-")[0],
                     sorted(p.name.split(".tmp-")[0] for p in tmp_path.rglob("*.tmp-*")),
                     (tmp_path / "creature_fur.usdc").exists()))

    def make(validate_part):
        return write.FurWriter(tmp_path / "creature_fur.usdc", input_path, read.stage_metadata(stage),
                               {"parameters": {"density": 100.0, "seed": 1, "method": "geodesic"}},
                               input_stage=stage, validate_part=validate_part)

    w = make(check)
    g = _groom(skin)
    w.begin_groom(g)
    w.add_part(g)
    w.add_part(_groom(skin))
    w.finish()
    assert [name for name, _, _ in seen] == [".Fur.part0000", ".Fur.part0001"]
    assert seen[0][1] == [".Fur.part0000", ".Fur.part0001"]              # at the second part
    assert seen[1][1] == [".Fur.part0000", ".Fur.part0001", ".creature_fur", ".creature_fur.entry"]
    assert not any(there for _, _, there in seen)
    for path in tmp_path.rglob("creature_fur*"):
        path.unlink() if path.is_file() else shutil.rmtree(path)

    def failing(path):
        raise OutputError(f"{path}: broken on purpose")

    w = make(failing)
    w.begin_groom(g)
    w.add_part(g)
    with pytest.raises(OutputError, match="broken on purpose"):
        w.finish()
    assert not (tmp_path / "creature_fur.usdc").exists() and _no_temp_files(tmp_path) == []


def test_while_flushing_runs_once_every_layer_is_exported_and_before_any_replace(setup):
    """FurWriter's while_flushing: the caller's work beside the last fsyncs (the command trims
    its heap there): called once, when every layer is a temporary file and no target exists."""
    tmp_path, stage, input_path, skin = setup
    seen = []

    def during():
        seen.append((sorted(p.name for p in tmp_path.rglob("*.tmp-*")),
                     (tmp_path / "creature_fur.usdc").exists(), (tmp_path / "creature_fur.entry.usda").exists()))

    w = write.FurWriter(tmp_path / "creature_fur.usdc", input_path, read.stage_metadata(stage),
                        {"parameters": {"density": 100.0, "seed": 1, "method": "geodesic"}}, input_stage=stage,
                        while_flushing=during)
    g = _groom(skin)
    w.begin_groom(g)
    w.add_part(g)
    w.finish()
    assert len(seen) == 1
    temps, fur_there, entry_there = seen[0]
    assert [t.split(".tmp-")[0] for t in temps] == [".Fur.part0000", ".creature_fur.entry", ".creature_fur"]
    assert not fur_there and not entry_there
    assert (tmp_path / "creature_fur.usdc").exists() and _no_temp_files(tmp_path) == []
