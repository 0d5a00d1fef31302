"""The codeless USD schema: regeneration, registration, reading grooms, installed copy."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import textwrap
from pathlib import Path

import pytest

pxr = pytest.importorskip("pxr")

import fertility_usd  # noqa: E402,F401  (registers the schema before USD's registry is used)
from pxr import Sdf, Usd, UsdGeom  # noqa: E402

from fertility_usd.errors import InputError  # noqa: E402
from fertility_usd.usd import schema as S  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SCHEMAS = REPO / "schemas"

GROOM_DEFAULTS = {
    "fertility:density": 1000.0, "fertility:seed": 0, "fertility:pointsPerCurve": 0,
    "fertility:curveType": "cubic", "fertility:curveForm": "explicit", "fertility:outputName": "", "fertility:densityPrimvar": "",
    "fertility:islandsWithoutGuides": "bald",
}
GOP_DEFAULTS = {
    "FertilityMeshStyleGop": {"method": "geodesic", "tolerance": 0.0},
    "FertilityLengthGop": {"scale": 1.0, "random": 0.0},
    "FertilityCutGop": {"amount": 0.0},
    "FertilityWidthGop": {"root": 0.01, "tip": 0.001, "profile": 1.0},
    "FertilityClumpGop": {"density": 50.0, "amount": 0.5, "profile": 1.0},
    "FertilityCurlGop": {"radius": 0.01, "frequency": 4.0, "randomPhase": 1.0},
    "FertilityFrizzGop": {"amount": 0.05, "fraction": 0.3, "frequency": 6.0},
    "FertilityCollideGop": {"offset": 0.001},
}


# ------------------------------------------------------------------------------------------
# generated files
# ------------------------------------------------------------------------------------------

def test_regenerating_gives_the_committed_files(tmp_path):
    pytest.importorskip("jinja2")
    sys.path.insert(0, str(SCHEMAS))
    try:
        import regenerate
    finally:
        sys.path.remove(str(SCHEMAS))
    regenerate.regenerate(tmp_path)
    for name in regenerate.OUTPUTS:
        assert (tmp_path / name).read_bytes() == (SCHEMAS / name).read_bytes(), (
            f"schemas/{name} is stale: run python schemas/regenerate.py")
    assert b"@PLUG_INFO_" not in (tmp_path / "plugInfo.json").read_bytes()


def test_plugin_dir_holds_the_schema():
    d = S.plugin_dir()
    assert (d / "plugInfo.json").is_file() and (d / "generatedSchema.usda").is_file()


# ------------------------------------------------------------------------------------------
# registry
# ------------------------------------------------------------------------------------------

def test_types_known_to_the_schema_registry():
    reg = Usd.SchemaRegistry()
    for type_name in ["FertilityGroom", *GOP_DEFAULTS]:
        assert reg.FindConcretePrimDefinition(type_name) is not None, type_name
    assert Usd.SchemaRegistry.IsAbstract(Usd.SchemaRegistry.GetTypeFromName("FertilityGop"))
    assert set(S.GOP_TYPES) == set(GOP_DEFAULTS)


def test_register_is_idempotent():
    assert S.register_plugins() == S.register_plugins()
    assert S.PLUGIN_NAME in S.register_plugins()
    assert S.register_plugins_if_available() is True


def test_fallbacks_readable_from_a_defined_prim():
    stage = Usd.Stage.CreateInMemory()
    groom = stage.DefinePrim("/Groom", "FertilityGroom")
    for name, value in GROOM_DEFAULTS.items():
        assert groom.GetAttribute(name).Get() == pytest.approx(value) if isinstance(value, float) \
            else groom.GetAttribute(name).Get() == value, name
    assert groom.GetRelationship("fertility:skin")
    assert groom.GetRelationship("fertility:guides")
    curve_type = groom.GetAttribute("fertility:curveType")
    assert list(curve_type.GetMetadata("allowedTokens")) == ["cubic", "linear"]
    assert list(groom.GetAttribute("fertility:curveForm").GetMetadata("allowedTokens")) == ["explicit", "pinned"]
    for type_name, params in GOP_DEFAULTS.items():
        gop = stage.DefinePrim(f"/Groom/{type_name}", type_name)
        assert gop.IsA(Usd.SchemaRegistry.GetTypeFromName("FertilityGop"))
        for p, value in params.items():
            got = gop.GetAttribute(f"fertility:{p}").Get()
            assert got == pytest.approx(value) if isinstance(value, float) else got == value, (type_name, p)


def test_every_numeric_gop_param_has_a_primvar_companion():
    reg = Usd.SchemaRegistry()
    for type_name, params in GOP_DEFAULTS.items():
        if type_name == "FertilityMeshStyleGop":
            continue  # its parameters describe the whole style mesh, not one hair
        names = reg.FindConcretePrimDefinition(type_name).GetPropertyNames()
        for p, value in params.items():
            if isinstance(value, (int, float)):
                assert f"fertility:{p}:primvar" in names, (type_name, p)


def test_late_registration_fails_clearly():
    code = textwrap.dedent("""
        from pxr import Usd
        Usd.SchemaRegistry()                     # USD's registry is built first
        import warnings
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            import fertility_usd                 # must not raise
        assert any("registered after" in str(w.message) for w in caught), [str(w.message) for w in caught]
        from fertility_usd.usd import schema
        try:
            schema.ensure_schema()
        except fertility_usd.InputError as e:
            assert "PXR_PLUGINPATH_NAME" in str(e)
            print("OK")
    """)
    env = dict(os.environ, PYTHONPATH=str(REPO))
    env.pop("PXR_PLUGINPATH_NAME", None)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                          cwd=str(REPO))
    assert proc.returncode == 0, proc.stderr
    assert "OK" in proc.stdout


def test_pxr_pluginpath_alone_registers_the_schema():
    code = "from pxr import Usd; assert Usd.SchemaRegistry().FindConcretePrimDefinition('FertilityGroom'); print('OK')"
    env = dict(os.environ, PXR_PLUGINPATH_NAME=str(S.plugin_dir()))
    env.pop("PYTHONPATH", None)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                          cwd="/")
    assert proc.returncode == 0, proc.stderr


def test_import_without_pxr_works():
    code = textwrap.dedent("""
        import sys
        sys.modules["pxr"] = None                # behaves as if usd-core were not installed
        import fertility_usd
        from fertility_usd.usd import schema
        assert schema.register_plugins_if_available() is False
        print(schema.plugin_dir())
    """)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=dict(os.environ, PYTHONPATH=str(REPO)), cwd=str(REPO))
    assert proc.returncode == 0, proc.stderr


# ------------------------------------------------------------------------------------------
# read_grooms
# ------------------------------------------------------------------------------------------

def _asset() -> Usd.Stage:
    stage = Usd.Stage.CreateInMemory()
    skin = UsdGeom.Mesh.Define(stage, "/Char/Skin")
    skin.CreatePointsAttr([(0, 0, 0), (1, 0, 0), (0, 1, 0)])
    skin.CreateFaceVertexCountsAttr([3])
    skin.CreateFaceVertexIndicesAttr([0, 1, 2])
    for name in ("GuidesB", "GuidesA"):
        g = UsdGeom.BasisCurves.Define(stage, f"/Char/{name}")
        g.CreateCurveVertexCountsAttr([2])
        g.CreatePointsAttr([(0, 0, 0), (0, 0, 1)])
    groom = stage.DefinePrim("/Char/Fur", "FertilityGroom")
    groom.GetRelationship("fertility:skin").SetTargets(["/Char/Skin"])
    groom.GetRelationship("fertility:guides").SetTargets(["/Char/GuidesB", "/Char/GuidesA"])
    return stage


def test_read_groom_with_fallbacks_and_child_order():
    stage = _asset()
    groom = stage.GetPrimAtPath("/Char/Fur")
    groom.GetAttribute("fertility:density").Set(250.0)
    stage.DefinePrim("/Char/Fur/Curl", "FertilityCurlGop").GetAttribute("fertility:radius").Set(0.2)
    length = stage.DefinePrim("/Char/Fur/Length", "FertilityLengthGop")
    length.GetAttribute("fertility:scale:primvar").Set("lengthMap")
    stage.DefinePrim("/Char/Fur/Notes", "Scope")
    off = stage.DefinePrim("/Char/Fur/Frizz", "FertilityFrizzGop")
    off.SetActive(False)

    (spec,) = S.read_grooms(stage)
    assert spec.path == "/Char/Fur" and spec.name == "Fur"
    assert spec.skin == "/Char/Skin"
    assert spec.guides == ["/Char/GuidesB", "/Char/GuidesA"]  # target order kept
    assert spec.density == 250.0 and spec.seed == 0 and spec.points_per_curve == 0
    assert spec.curve_type == "cubic" and spec.islands_without_guides == "bald"
    assert spec.output_name == "Fur" and spec.density_primvar == ""
    assert [g.gop_name for g in spec.gops] == ["Curl", "Length", "Frizz"]
    curl, length_spec, frizz = spec.gops
    assert curl.type_name == "FertilityCurlGop" and curl.prim_path == "/Char/Fur/Curl"
    assert curl.params == pytest.approx({"radius": 0.2, "frequency": 4.0, "randomPhase": 1.0})
    assert length_spec.params == {"scale": {"primvar": "lengthMap"}, "random": 0.0}
    assert frizz.active is False and curl.active is True
    assert spec.ignored_children == ["/Char/Fur/Notes"]


def test_read_groom_generic_primvar_override_without_declaration():
    stage = _asset()
    cut = stage.DefinePrim("/Char/Fur/Cut", "FertilityCutGop")
    cut.CreateAttribute("fertility:amount:primvar", Sdf.ValueTypeNames.String).Set("cutMap")
    (spec,) = S.read_grooms(stage)
    assert spec.gops[0].params == {"amount": {"primvar": "cutMap"}}


@pytest.mark.parametrize("edit,needle", [
    (lambda s: s.GetPrimAtPath("/Char/Fur").GetRelationship("fertility:skin").ClearTargets(True),
     "fertility:skin has no target"),
    (lambda s: s.GetPrimAtPath("/Char/Fur").GetRelationship("fertility:skin").SetTargets(
        ["/Char/GuidesA"]), "not a Mesh"),
    (lambda s: s.GetPrimAtPath("/Char/Fur").GetRelationship("fertility:skin").SetTargets(
        ["/Char/Nope"]), "does not exist"),
    (lambda s: s.GetPrimAtPath("/Char/Fur").GetRelationship("fertility:guides").ClearTargets(True),
     "fertility:guides has no target"),
    (lambda s: s.GetPrimAtPath("/Char/Fur").GetRelationship("fertility:guides").SetTargets(
        ["/Char/Skin"]), "not a BasisCurves"),
    (lambda s: s.GetPrimAtPath("/Char/Fur").GetAttribute("fertility:curveType").Set("bezier"),
     "fertility:curveType"),
    (lambda s: s.GetPrimAtPath("/Char/Fur").GetAttribute("fertility:curveForm").Set("periodic"),
     "fertility:curveForm is 'periodic'; allowed: explicit, pinned"),
    (lambda s: s.GetPrimAtPath("/Char/Fur").GetAttribute("fertility:pointsPerCurve").Set(1),
     "pointsPerCurve"),
])
def test_read_groom_errors_name_the_prim(edit, needle):
    stage = _asset()
    edit(stage)
    with pytest.raises(InputError, match=needle) as info:
        S.read_grooms(stage)
    assert str(info.value).startswith("/Char/Fur: ")


def test_output_name_authored():
    stage = _asset()
    stage.GetPrimAtPath("/Char/Fur").GetAttribute("fertility:outputName").Set("Hair")
    assert S.read_grooms(stage)[0].output_name == "Hair"


def test_groom_round_trips_through_a_file(tmp_path):
    stage = _asset()
    stage.DefinePrim("/Char/Fur/Width", "FertilityWidthGop")
    path = tmp_path / "groom.usda"
    stage.GetRootLayer().Export(str(path))
    assert 'def FertilityGroom "Fur"' in path.read_text()
    (spec,) = S.read_grooms(Usd.Stage.Open(str(path)))
    assert spec.gops[0].params == pytest.approx({"root": 0.01, "tip": 0.001, "profile": 1.0})


# ------------------------------------------------------------------------------------------
# a non-editable install
# ------------------------------------------------------------------------------------------

def _can_build_wheels_offline(python) -> bool:
    """Whether ``python``'s own setuptools can build a wheel without fetching anything (asked of
    the venv that builds: its setuptools comes before the test environment's on its path)."""
    code = textwrap.dedent("""
        import importlib.util, sys
        try:
            import setuptools
        except ImportError:
            sys.exit(1)
        major, minor = (int(x) for x in setuptools.__version__.split(".")[:2])
        # bdist_wheel ships inside setuptools from 70.1 on; before, the wheel package adds it
        sys.exit(0 if (major, minor) >= (70, 1) or importlib.util.find_spec("wheel") else 1)
    """)
    return subprocess.run([str(python), "-c", code]).returncode == 0


@pytest.mark.slow
def test_schema_registers_from_a_non_editable_install(tmp_path):
    if not (REPO / "pyproject.toml").is_file():
        pytest.skip("pyproject.toml not written yet")
    # Build from a copy so the shared checkout gets no build/ or *.egg-info folders.
    src = tmp_path / "src"
    shutil.copytree(REPO, src, ignore=shutil.ignore_patterns(
        ".git", "build", "dist", "*.egg-info", "__pycache__", ".pytest_cache", ".hypothesis",
        "*.usdc", "out", ".venv", "venv"))
    venv = tmp_path / "venv"
    # Not --system-site-packages: that shows the *base* interpreter's packages, not this test
    # environment's (usd-core is then missing wherever the base Python lacks it). The new venv
    # sees this environment's site-packages through a .pth line instead: appended after its own,
    # and without running this environment's .pth files, so an editable install stays hidden.
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    py = venv / ("Scripts/python.exe" if os.name == "nt" else "bin/python")
    venv_site = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip()
    ours = dict.fromkeys(sysconfig.get_paths()[k] for k in ("purelib", "platlib"))
    (Path(venv_site) / "_test_environment.pth").write_text("".join(f"{p}\n" for p in ours))
    # Build with the setuptools already installed when it can make wheels (no network needed);
    # otherwise let pip set up its usual isolated build environment.
    isolation = ["--no-build-isolation"] if _can_build_wheels_offline(py) else []
    proc = subprocess.run([str(py), "-m", "pip", "install", "--no-deps", "--quiet", *isolation,
                           str(src)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    code = textwrap.dedent("""
        import sys
        import fertility_usd
        from fertility_usd.usd import schema
        from pxr import Usd
        venv = sys.argv[1]
        assert fertility_usd.__file__.startswith(venv), fertility_usd.__file__
        d = schema.plugin_dir()
        assert str(d).startswith(venv), d
        assert Usd.SchemaRegistry().FindConcretePrimDefinition("FertilityGroom") is not None
        s = Usd.Stage.CreateInMemory()
        assert s.DefinePrim("/G", "FertilityGroom").GetAttribute("fertility:density").Get() == 1000
        vinfo = schema.validator_plugin_dir() / "plugInfo.json"
        assert vinfo.is_file(), f"{vinfo} not installed: package fertility_usd.usd.plugin_validators missing"
        from fertility_usd.usd import validators
        how = validators.register_validators()
        assert set(how.values()) <= {"plugin", "already"}, how
        from fertility_usd.core import native
        print("KERNELS", native.status())
        print("OK", d)
    """)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PXR_PLUGINPATH_NAME")}
    proc = subprocess.run([str(py), "-c", code, str(venv)], capture_output=True, text=True,
                          env=env, cwd=str(tmp_path))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "OK" in proc.stdout
    if shutil.which("gcc") or shutil.which("cc"):  # a wheel built with a compiler carries the kernels
        assert "KERNELS compiled kernels" in proc.stdout, proc.stdout
