"""The fertility-usd USD validators: one deliberately broken curve layer per defect."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pxr = pytest.importorskip("pxr")

import fertility_usd  # noqa: E402,F401  (registers the plugins first)
from pxr import Sdf, Usd, UsdGeom, UsdValidation, Vt  # noqa: E402

from fertility_usd.errors import InputError, ValidationError  # noqa: E402
from fertility_usd.usd import validators as V  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
N_CURVES = 3
N_POINTS = 4  # cubic bspline nonperiodic: >= 4


def good_stage(*, curve_type="cubic", basis="bspline", wrap="nonperiodic", counts=None,
               guide_count=5) -> Usd.Stage:
    """A correct fur layer: 3 cubic curves x 4 points with all our primvars, plus a style mesh."""
    stage = Usd.Stage.CreateInMemory("good.usda")
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 0.01)
    root = UsdGeom.Xform.Define(stage, "/Groom")
    stage.SetDefaultPrim(root.GetPrim())
    counts = [N_POINTS] * N_CURVES if counts is None else counts
    pts = [(float(c), float(i) * 0.1, 0.0) for c, n in enumerate(counts) for i in range(n)]
    widths = [0.01] * len(pts)
    fur = UsdGeom.BasisCurves.Define(stage, "/Groom/Fur")
    fur.CreateTypeAttr(curve_type)
    fur.CreateBasisAttr(basis)
    fur.CreateWrapAttr(wrap)
    fur.CreateCurveVertexCountsAttr(counts)
    fur.CreatePointsAttr(pts)
    fur.CreateWidthsAttr(widths)
    fur.SetWidthsInterpolation(UsdGeom.Tokens.vertex)
    fur.CreateExtentAttr(UsdGeom.Curves.ComputeExtent(Vt.Vec3fArray(pts), Vt.FloatArray(widths)))
    api = UsdGeom.PrimvarsAPI(fur)
    n = len(counts)
    api.CreatePrimvar("fertility:guideWeights", Sdf.ValueTypeNames.Float3Array,
                      UsdGeom.Tokens.uniform).Set([(0.5, 0.25, 0.25)] * n)
    api.CreatePrimvar("fertility:guideIndices", Sdf.ValueTypeNames.Int3Array,
                      UsdGeom.Tokens.uniform).Set([(0, 1, 2)] * n)
    api.CreatePrimvar("fertility:id", Sdf.ValueTypeNames.IntArray,
                      UsdGeom.Tokens.uniform).Set(list(range(100, 100 + n)))
    api.CreatePrimvar("displayColor", Sdf.ValueTypeNames.Color3fArray,
                      UsdGeom.Tokens.constant).Set([(0.4, 0.3, 0.2)])
    style = UsdGeom.Mesh.Define(stage, "/Groom/StyleMesh")
    style.CreatePointsAttr([(0, 0, 0), (1, 0, 0), (0, 1, 0), (1, 1, 0), (2, 0, 0)][:guide_count])
    style.CreateFaceVertexCountsAttr([3])
    style.CreateFaceVertexIndicesAttr([0, 1, 2])
    style.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    style.CreatePurposeAttr(UsdGeom.Tokens.guide)
    style.CreateExtentAttr([(0, 0, 0), (2, 1, 0)])
    UsdGeom.PrimvarsAPI(style).CreatePrimvar(
        "fertility:guideIndex", Sdf.ValueTypeNames.IntArray, UsdGeom.Tokens.vertex
    ).Set(list(range(guide_count)))
    return stage


def fur(stage) -> UsdGeom.BasisCurves:
    return UsdGeom.BasisCurves(stage.GetPrimAtPath("/Groom/Fur"))


def our_errors(stage, **kw):
    return [i for i in V.validate_stage(stage, **kw) if i.severity == "error"]


def rules(issues):
    return {i.rule for i in issues}


# ------------------------------------------------------------------------------------------
# registration
# ------------------------------------------------------------------------------------------

def test_every_rule_is_registered_and_discoverable_by_keyword():
    how = V.register_validators()
    assert set(how) == {r.validator_name for r in V.RULES}
    reg = UsdValidation.ValidationRegistry()
    names = {m.name for m in reg.GetValidatorMetadataForKeyword(V.KEYWORD)}
    assert {r.validator_name for r in V.RULES} <= names
    # imported fertility_usd before anything used USD's ValidationRegistry: the plugin path
    assert set(how.values()) <= {"plugin", "already"}


def test_plugin_info_declares_exactly_the_rules():
    info = json.loads((REPO / "fertility_usd/usd/plugin_validators/plugInfo.json").read_text())
    (plugin,) = info["Plugins"]
    assert plugin["Type"] == "python"
    assert plugin["Name"] == "fertility_usd.usd.plugin_validators"
    declared = plugin["Info"]["Validators"]
    assert list(declared) == list(V.RULE_NAMES)
    for rule in V.RULES:
        assert declared[rule.name]["schemaTypes"] == list(rule.schema_types)
        assert declared[rule.name]["doc"] == rule.doc


def _run(code: str, **env):
    import os

    e = dict(os.environ, PYTHONPATH=str(REPO), **env)
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                          text=True, env=e, cwd=str(REPO))


def test_validators_discovered_as_a_plugin_through_pxr_pluginpath_alone():
    """A process that never imports fertility_usd itself finds our validators via the plugin."""
    vdir = REPO / "fertility_usd" / "usd" / "plugin_validators"
    proc = _run("""
        import sys
        from pxr import UsdValidation
        reg = UsdValidation.ValidationRegistry()
        name = "fertility_usd.usd.plugin_validators:CurveCounts"
        assert reg.GetValidatorMetadata(name) is not None, "metadata not discovered"
        assert "fertility_usd" not in sys.modules
        v = reg.GetOrLoadValidatorByName(name)   # imports the python plugin module
        assert v is not None
        assert "fertility_usd.usd.plugin_validators" in sys.modules
        print("OK")
    """, PXR_PLUGINPATH_NAME=str(vdir))
    assert proc.returncode == 0, proc.stderr
    assert "OK" in proc.stdout


def test_late_import_registers_programmatically():
    proc = _run("""
        from pxr import UsdValidation
        UsdValidation.ValidationRegistry().GetOrLoadAllValidators()   # registry built first
        import warnings
        warnings.simplefilter("ignore")
        from fertility_usd.usd import validators as V
        how = V.register_validators()
        assert set(how.values()) == {"programmatic"}, how
        from pxr import Usd, UsdGeom
        s = Usd.Stage.CreateInMemory()
        c = UsdGeom.BasisCurves.Define(s, "/C")
        c.CreateCurveVertexCountsAttr([4]); c.CreatePointsAttr([(0, 0, 0)] * 3)
        assert "CurveCounts" in {i.rule for i in V.validate_stage(s, include_builtin=False)}
        print("OK")
    """)
    assert proc.returncode == 0, proc.stderr
    assert "OK" in proc.stdout


# ------------------------------------------------------------------------------------------
# the good layer
# ------------------------------------------------------------------------------------------

def test_correct_layer_has_no_errors_with_builtin_validators():
    issues = V.validate_stage(good_stage())
    assert V.errors_in(issues) == [], [str(i) for i in issues]


@pytest.mark.parametrize("curve_type,basis,wrap,counts", [
    ("linear", "bspline", "nonperiodic", [2, 3, 5]),
    ("linear", "bspline", "periodic", [3, 4]),
    ("cubic", "bezier", "nonperiodic", [4, 7, 10]),
    ("cubic", "bezier", "periodic", [6, 9, 3]),
    ("cubic", "bspline", "nonperiodic", [4, 5, 6]),
    ("cubic", "catmullRom", "pinned", [2, 3, 8]),
    ("cubic", "bspline", "periodic", [3, 4]),
])
def test_valid_topologies_pass(curve_type, basis, wrap, counts):
    stage = good_stage(curve_type=curve_type, basis=basis, wrap=wrap, counts=counts)
    assert our_errors(stage, include_builtin=False) == []


def test_save_and_validate_layer_file(tmp_path):
    path = tmp_path / "fur.usda"
    stage = good_stage()  # keep the stage alive: its root layer dies with it
    stage.GetRootLayer().Export(str(path))
    assert V.errors_in(V.validate_layer_file(path)) == []


def test_a_fur_layer_on_its_own_is_checked_below_its_over_root(tmp_path):
    """A fur layer's prims sit under the input's root, an ``over`` in the fur layer alone, which
    USD's own traversal skips: the groom's check (``under_overs``) still sees a defect there."""
    stage = good_stage()
    fur(stage).GetCurveVertexCountsAttr().Set([N_POINTS, N_POINTS])  # 2 counts for 12 points
    layer = stage.GetRootLayer()
    layer.GetPrimAtPath("/Groom").specifier = Sdf.SpecifierOver
    path = tmp_path / "fur_alone.usda"
    layer.Export(str(path))
    assert V.errors_in(V.validate_layer_file(path, include_builtin=False, load_payloads=False)) == []
    found = V.errors_in(V.validate_layer_file(path, include_builtin=False, load_payloads=False, under_overs=True))
    assert any(i.prim == "/Groom/Fur" for i in found)
    from fertility_usd.pipeline import _output_validator

    with pytest.raises(ValidationError, match="/Groom/Fur"):
        _output_validator()(str(path))


def test_validate_layer_file_missing_raises_input_error(tmp_path):
    with pytest.raises(InputError, match="no such layer"):
        V.validate_layer_file(tmp_path / "nope.usda")


def test_raise_for_errors():
    stage = good_stage()
    fur(stage).GetExtentAttr().Clear()
    with pytest.raises(ValidationError, match="Extent"):
        V.raise_for_errors(V.validate_stage(stage), "fur.usda")


# ------------------------------------------------------------------------------------------
# one defect each
# ------------------------------------------------------------------------------------------

def _counts_not_adding_up(s):
    fur(s).GetCurveVertexCountsAttr().Set([4, 4, 5])


def _too_few_points_for_cubic(s):
    s.GetPrimAtPath("/Groom/Fur").GetAttribute("basis").Set("bezier")
    fur(s).GetCurveVertexCountsAttr().Set([4, 5, 3])


def _missing_extent(s):
    fur(s).GetExtentAttr().Clear()


def _nan_point(s):
    pts = list(fur(s).GetPointsAttr().Get())
    pts[5] = (math.nan, 0.0, 0.0)
    fur(s).GetPointsAttr().Set(pts)


def _negative_width(s):
    w = list(fur(s).GetWidthsAttr().Get())
    w[2] = -0.01
    fur(s).GetWidthsAttr().Set(w)


def _primvar_wrong_length(s):
    UsdGeom.PrimvarsAPI(fur(s)).GetPrimvar("fertility:id").Set([1, 2])


def _missing_interpolation(s):
    fur(s).GetPrim().CreateAttribute("primvars:age", Sdf.ValueTypeNames.FloatArray).Set([1.0])


def _weights_not_summing_to_1(s):
    UsdGeom.PrimvarsAPI(fur(s)).GetPrimvar("fertility:guideWeights").Set(
        [(0.5, 0.25, 0.25), (0.5, 0.5, 0.5), (1, 0, 0)])


def _negative_weight(s):
    UsdGeom.PrimvarsAPI(fur(s)).GetPrimvar("fertility:guideWeights").Set(
        [(0.5, 0.25, 0.25), (1.5, -0.5, 0.0), (1, 0, 0)])


def _duplicate_ids(s):
    UsdGeom.PrimvarsAPI(fur(s)).GetPrimvar("fertility:id").Set([7, 8, 7])


def _index_out_of_range(s):
    UsdGeom.PrimvarsAPI(fur(s)).GetPrimvar("fertility:guideIndices").Set(
        [(0, 1, 2), (0, 1, 5), (2, 3, 4)])  # the style mesh has 5 guides: 5 is out of range


def _negative_index(s):
    UsdGeom.PrimvarsAPI(fur(s)).GetPrimvar("fertility:guideIndices").Set(
        [(0, 1, 2), (0, -1, 2), (2, 3, 4)])


def _varying_wrong_length(s):
    # cubic bspline nonperiodic, 3 curves x 4 points: 1 segment each -> 2 varying values each
    fur(s).SetWidthsInterpolation(UsdGeom.Tokens.varying)
    fur(s).GetWidthsAttr().Set([0.01] * 12)


def _style_mesh_subdivided(s):
    UsdGeom.Mesh(s.GetPrimAtPath("/Groom/StyleMesh")).GetSubdivisionSchemeAttr().Set("catmullClark")


def _style_mesh_renderable(s):
    UsdGeom.Mesh(s.GetPrimAtPath("/Groom/StyleMesh")).GetPurposeAttr().Set("default")


DEFECTS = [
    (_counts_not_adding_up, "CurveCounts", "/Groom/Fur", "sum to 13 but points has 12"),
    (_too_few_points_for_cubic, "CurveTopology", "/Groom/Fur", "4 + 3k"),
    (_missing_extent, "Extent", "/Groom/Fur", "extent is not authored"),
    (_nan_point, "FiniteValues", "/Groom/Fur", "points has 1 non-finite entries at indices 5"),
    (_negative_width, "PositiveWidths", "/Groom/Fur", "-0.01"),
    (_primvar_wrong_length, "PrimvarSize", "/Groom/Fur", "fertility:id (uniform) has 2 elements, expected 3"),
    (_missing_interpolation, "PrimvarInterpolation", "/Groom/Fur", "primvar age has no authored interpolation"),
    (_weights_not_summing_to_1, "GuideWeights", "/Groom/Fur", "curves 1 sum to 1.5"),
    (_negative_weight, "GuideWeights", "/Groom/Fur", "negative"),
    (_duplicate_ids, "UniqueIds", "/Groom/Fur", "id 7 on curves 0, 2"),
    (_index_out_of_range, "GuideIndices", "/Groom/Fur", ">= the guide count 5"),
    (_negative_index, "GuideIndices", "/Groom/Fur", "negative"),
    (_varying_wrong_length, "PrimvarSize", "/Groom/Fur", "widths (varying) has 12 elements, expected 6"),
    (_style_mesh_subdivided, "StyleMesh", "/Groom/StyleMesh", "catmullClark"),
    (_style_mesh_renderable, "StyleMesh", "/Groom/StyleMesh", "purpose is 'default'"),
]


@pytest.mark.parametrize("breaker,rule,prim,needle", DEFECTS, ids=[d[0].__name__[1:] for d in DEFECTS])
def test_each_defect_is_flagged_with_its_rule(breaker, rule, prim, needle):
    stage = good_stage()
    breaker(stage)
    errors = our_errors(stage)
    flagged = [i for i in errors if i.rule == rule]
    assert flagged, f"{rule} not flagged; got {[str(i) for i in errors]}"
    issue = flagged[0]
    assert issue.prim == prim
    assert issue.message.startswith(f"{prim}: {rule}: ")  # names the prim and the rule
    assert any(needle in i.message for i in flagged), [i.message for i in flagged]


@pytest.mark.parametrize("breaker,rule,prim,needle", DEFECTS, ids=[d[0].__name__[1:] for d in DEFECTS])
def test_each_defect_is_found_in_a_saved_layer(tmp_path, breaker, rule, prim, needle):
    stage = good_stage()
    breaker(stage)
    path = tmp_path / "broken.usda"
    stage.GetRootLayer().Export(str(path))
    assert rule in rules(V.errors_in(V.validate_layer_file(path)))


def test_guide_count_from_custom_layer_data_wins_over_style_mesh():
    stage = good_stage()
    stage.GetRootLayer().customLayerData = {V.GUIDE_COUNT_KEY: 2}
    errors = our_errors(stage, include_builtin=False)
    assert [i.rule for i in errors] == ["GuideIndices"]
    assert "guide count 2" in errors[0].message


def test_guide_indices_without_known_count_only_checks_sign():
    stage = good_stage()
    stage.RemovePrim("/Groom/StyleMesh")
    UsdGeom.PrimvarsAPI(fur(stage)).GetPrimvar("fertility:guideIndices").Set([(0, 1, 99)] * 3)
    assert our_errors(stage, include_builtin=False) == []


def test_indexed_primvar_sized_by_its_indices():
    stage = good_stage()
    pv = UsdGeom.PrimvarsAPI(fur(stage)).CreatePrimvar(
        "tint", Sdf.ValueTypeNames.Color3fArray, UsdGeom.Tokens.uniform)
    pv.Set([(1, 0, 0), (0, 1, 0)])
    pv.SetIndices(Vt.IntArray([0, 1, 0]))
    assert our_errors(stage, include_builtin=False) == []
    pv.SetIndices(Vt.IntArray([0, 1]))
    assert "PrimvarSize" in rules(our_errors(stage, include_builtin=False))


def test_composition_error_reported():
    stage = good_stage()
    stage.GetRootLayer().subLayerPaths.append("/no/such/layer.usda")
    assert "CompositionError" in rules(V.validate_stage(stage))
