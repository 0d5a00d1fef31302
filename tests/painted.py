"""A small painted groom for the map tests: a unit plane with UVs, guides, and maps written
with OpenImageIO (``write_image``), its parameters connected to UsdUVTexture shaders."""

from __future__ import annotations

import numpy as np

import fertility_usd  # noqa: F401  (schema registered before pxr.Usd is used)
from fertility_usd.maps.texture import write_image

from pxr import Gf, Sdf, Usd, UsdGeom, UsdShade, Vt  # noqa: E402


def plane_asset(path, *, n=40, density=None, params=None, uv_name="st", uv=None, guides=6, guide_length=0.1,
                gops=None, seed=3, base_density=1000.0):
    """Write ``path``: /Plane/Skin (unit square in XY, ``st`` = (x, y) per point), /Plane/Guides,
    /Grooms/Fur. ``density``: a dict of shader settings (``file``, ``output``, ``scale``...)
    connected to ``fertility:density``; ``params``: ``{(gop type, param): shader settings}``;
    ``gops``: ``{gop type: {param: value}}`` (MeshStyle first always)."""
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, "Z")
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    xs = np.linspace(0.0, 1.0, n + 1)
    X, Y = np.meshgrid(xs, xs)
    pts = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], 1)
    idx = []
    for i in range(n):
        for j in range(n):
            a = i * (n + 1) + j
            idx += [a, a + 1, a + n + 2, a + n + 1]
    stage.SetDefaultPrim(UsdGeom.Xform.Define(stage, "/Plane").GetPrim())
    skin = UsdGeom.Mesh.Define(stage, "/Plane/Skin")
    skin.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(pts.astype(np.float32)))
    skin.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(n * n, 4, np.int32)))
    skin.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(np.asarray(idx, np.int32)))
    skin.CreateSubdivisionSchemeAttr("none")
    if uv_name:
        values = pts[:, :2] if uv is None else uv(pts[:, :2])
        pv = UsdGeom.PrimvarsAPI(skin).CreatePrimvar(uv_name, Sdf.ValueTypeNames.TexCoord2fArray, "vertex")
        pv.Set(Vt.Vec2fArray.FromNumpy(np.asarray(values, np.float32)))
    g = np.linspace(0.5 / guides, 1 - 0.5 / guides, guides)
    GX, GY = np.meshgrid(g, g)
    C = 4
    roots = np.stack([GX.ravel(), GY.ravel(), np.zeros(GX.size)], 1)
    gp = roots[:, None, :] + np.linspace(0, guide_length, C)[None, :, None] * np.array([0.0, 0.0, 1.0])
    curves = UsdGeom.BasisCurves.Define(stage, "/Plane/Guides")
    curves.CreateTypeAttr("linear")
    curves.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(gp.reshape(-1, 3).astype(np.float32)))
    curves.CreateCurveVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(roots.shape[0], C, np.int32)))
    curves.CreateWidthsAttr(Vt.FloatArray([0.01]))
    curves.SetWidthsInterpolation("constant")
    curves.CreateExtentAttr(UsdGeom.Curves.ComputeExtent(curves.GetPointsAttr().Get(), Vt.FloatArray([0.01])))
    stage.DefinePrim("/Plane/Maps", "Scope")
    groom = stage.DefinePrim("/Grooms/Fur", "FertilityGroom")
    groom.CreateRelationship("fertility:skin").SetTargets([Sdf.Path("/Plane/Skin")])
    groom.CreateRelationship("fertility:guides").SetTargets([Sdf.Path("/Plane/Guides")])
    groom.CreateAttribute("fertility:seed", Sdf.ValueTypeNames.Int).Set(seed)
    groom.CreateAttribute("fertility:curveType", Sdf.ValueTypeNames.Token).Set("linear")
    dens = groom.CreateAttribute("fertility:density", Sdf.ValueTypeNames.Float)
    dens.Set(float(base_density))
    count = [0]

    def texture(settings):
        count[0] += 1
        name = settings.get("name", f"Tex{count[0]}")
        sh = UsdShade.Shader.Define(stage, f"/Plane/Maps/{name}")
        sh.CreateIdAttr("UsdUVTexture")
        sh.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(settings["file"])
        for key, tname in (("scale", Sdf.ValueTypeNames.Float4), ("bias", Sdf.ValueTypeNames.Float4),
                           ("fallback", Sdf.ValueTypeNames.Float4)):
            if key in settings:
                sh.CreateInput(key, tname).Set(Gf.Vec4f(*settings[key]))
        for key in ("wrapS", "wrapT", "sourceColorSpace"):
            if key in settings:
                sh.CreateInput(key, Sdf.ValueTypeNames.Token).Set(settings[key])
        if settings.get("varname"):
            rd = UsdShade.Shader.Define(stage, f"/Plane/Maps/{name}UV")
            rd.CreateIdAttr("UsdPrimvarReader_float2")
            rd.CreateInput("varname", Sdf.ValueTypeNames.String).Set(settings["varname"])
            sh.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(
                rd.CreateOutput("result", Sdf.ValueTypeNames.Float2))
        out = settings.get("output", "r")
        sh.CreateOutput(out, Sdf.ValueTypeNames.Float)
        return Sdf.Path(f"/Plane/Maps/{name}.outputs:{out}")

    if density is not None:
        dens.SetConnections([texture(density)])
    all_gops = {"FertilityMeshStyleGop": {}}
    all_gops.update(gops or {})
    for (gtype, _), _s in (params or {}).items():
        all_gops.setdefault(gtype, {})
    for gtype, values in all_gops.items():
        gop = stage.DefinePrim(f"/Grooms/Fur/{gtype[len('Fertility'):-len('Gop')]}", gtype)
        for key, value in values.items():
            gop.CreateAttribute(f"fertility:{key}", Sdf.ValueTypeNames.Float).Set(value)
        for (ptype, param), settings in (params or {}).items():
            if ptype == gtype:
                a = gop.GetAttribute(f"fertility:{param}") or gop.CreateAttribute(f"fertility:{param}",
                                                                                  Sdf.ValueTypeNames.Float)
                a.SetConnections([texture(settings)])
    stage.GetRootLayer().Save()
    return path


def fur(path):
    """``(ids, root st (H, 2), points (H, C, 3))`` of the groom written to ``path``."""
    from fertility_usd.usd.write import entry_path_for

    stage = Usd.Stage.Open(str(entry_path_for(path)))
    for prim in stage.Traverse():
        if prim.HasAttribute("primvars:fertility:id") and UsdGeom.Imageable(prim).GetPurposeAttr().Get() != "proxy":
            c = UsdGeom.BasisCurves(prim)
            counts = np.asarray(c.GetCurveVertexCountsAttr().Get())
            pts = np.asarray(c.GetPointsAttr().Get(), np.float64).reshape(counts.size, -1, 3) if counts.size \
                else np.zeros((0, 2, 3))
            api = UsdGeom.PrimvarsAPI(prim)
            ids = np.asarray(api.GetPrimvar("fertility:id").Get())
            st = np.asarray(api.GetPrimvar("st").Get(), np.float64) if api.GetPrimvar("st") else None
            return ids, st, pts
    raise AssertionError(f"no fur in {path}")


__all__ = ["plane_asset", "fur", "write_image"]
