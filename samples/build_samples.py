#!/usr/bin/env python3
"""Build the sample assets from :mod:`fertility_usd.shapes`.

    python samples/build_samples.py            # rewrites samples/*.usda
    python samples/build_samples.py --out DIR  # writes them into DIR instead

The output is deterministic: the same sources give the same bytes (tests/test_samples.py
rebuilds into a temporary folder and compares with the committed files).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

# Build from this checkout's sources, installed or not.
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pxr import Gf, Sdf, Usd, UsdGeom, Vt  # noqa: E402

import fertility_usd  # noqa: E402,F401  (registers the groom schema before the stage is used)
from fertility_usd import shapes  # noqa: E402

#: name -> settings of each asset
ASSETS = {
    "creature_head": dict(
        build=shapes.creature_head, root="/Creature", up="Y", meters_per_unit=0.01,
        translate=(0.5, 2.0, -0.3), rotate=(10.0, 35.0, 0.0),
        spacing=0.1, n_points=6, length=0.3, seed=7, density=True,
        doc="A creature head: a quad head, two thin ear shells and an eye, four closed islands.",
    ),
    "hand": dict(
        build=shapes.hand, root="/Hand", up="Z", meters_per_unit=1.0,
        translate=(0.2, -0.4, 1.0), rotate=(-20.0, 0.0, 30.0),
        spacing=0.1, n_points=6, length=0.2, seed=11, density=False,
        doc="A hand: a palm and five finger tubes ~0.03 apart; neighbouring fingers' guides lean opposite ways.",
    ),
}


def _f32(a: np.ndarray) -> np.ndarray:
    """Round to 1e-6 before float32 so tiny float64 differences do not change the bytes."""
    return np.round(np.asarray(a, np.float64), 6).astype(np.float32)


def _export(layer, path: Path) -> Path:
    """Write ``layer`` to ``path`` through a temporary file, so a crash never leaves half a sample."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    layer.Export(str(tmp))
    tmp.replace(path)
    return path


def build_asset(name: str, out_dir: Path) -> Path:
    """Write ``out_dir/<name>.usda`` and return its path."""
    cfg = ASSETS[name]
    mesh = cfg["build"]()
    guides = shapes.sample_guides(mesh, cfg["spacing"], n_points=cfg["n_points"],
                                  length=cfg["length"], seed=cfg["seed"])
    path = out_dir / f"{name}.usda"
    layer = Sdf.Layer.CreateAnonymous(".usda")
    stage = Usd.Stage.Open(layer)
    UsdGeom.SetStageUpAxis(stage, cfg["up"])
    UsdGeom.SetStageMetersPerUnit(stage, cfg["meters_per_unit"])
    layer.documentation = cfg["doc"] + " Built by samples/build_samples.py."

    root = UsdGeom.Xform.Define(stage, cfg["root"])
    stage.SetDefaultPrim(root.GetPrim())
    root.AddTranslateOp().Set(Gf.Vec3d(*cfg["translate"]))
    root.AddRotateXYZOp().Set(Gf.Vec3f(*cfg["rotate"]))
    part_names = Vt.StringArray(list(mesh.part_names))

    skin = UsdGeom.Mesh.Define(stage, f"{cfg['root']}/Skin")
    pts = Vt.Vec3fArray.FromNumpy(_f32(mesh.points))
    skin.CreatePointsAttr(pts)
    skin.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(mesh.face_counts.astype(np.int32)))
    skin.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(mesh.face_indices.astype(np.int32)))
    skin.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    skin.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)
    skin.CreateExtentAttr(UsdGeom.Boundable.ComputeExtentFromPlugins(skin, Usd.TimeCode.Default()))
    pv = UsdGeom.PrimvarsAPI(skin)
    st = pv.CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.faceVarying)
    st.Set(Vt.Vec2fArray.FromNumpy(_f32(mesh.st)))
    part = pv.CreatePrimvar("part", Sdf.ValueTypeNames.IntArray, UsdGeom.Tokens.uniform)
    part.Set(Vt.IntArray.FromNumpy(mesh.face_part.astype(np.int32)))
    part.GetAttr().SetCustomDataByKey("partNames", part_names)
    if cfg["density"]:
        dens = pv.CreatePrimvar("density", Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.vertex)
        dens.Set(Vt.FloatArray.FromNumpy(mesh.density().astype(np.float32)))

    curves = UsdGeom.BasisCurves.Define(stage, f"{cfg['root']}/Guides")
    g, c = guides.curves.shape[:2]
    cpts = Vt.Vec3fArray.FromNumpy(_f32(guides.curves.reshape(-1, 3)))
    widths = np.tile(np.linspace(0.012, 0.004, c), g)
    vwidths = Vt.FloatArray.FromNumpy(_f32(widths))
    curves.CreateTypeAttr(UsdGeom.Tokens.cubic)
    curves.CreateBasisAttr(UsdGeom.Tokens.bspline)
    curves.CreateWrapAttr(UsdGeom.Tokens.pinned)  # the curve starts at its root on the skin
    curves.CreatePointsAttr(cpts)
    curves.CreateCurveVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(g, c, np.int32)))
    curves.CreateWidthsAttr(vwidths)
    curves.SetWidthsInterpolation(UsdGeom.Tokens.vertex)
    curves.CreateExtentAttr(UsdGeom.Curves.ComputeExtent(cpts, vwidths))
    cpv = UsdGeom.PrimvarsAPI(curves)
    gpart = cpv.CreatePrimvar("part", Sdf.ValueTypeNames.IntArray, UsdGeom.Tokens.uniform)
    gpart.Set(Vt.IntArray.FromNumpy(guides.part.astype(np.int32)))
    gpart.GetAttr().SetCustomDataByKey("partNames", part_names)

    return _export(layer, path)


#: groom descriptions in the project's schema, each a small layer over an asset built above:
#: name -> (asset it sublayers, [(groom prim, output name, settings, [(GOP type, params)])])
GROOMED = {
    "creature_groomed": ("creature_head", [
        ("Body", "BodyFur", {"density": 1500.0, "seed": 1, "densityPrimvar": "density"}, [
            ("FertilityMeshStyleGop", {}),
            ("FertilityClumpGop", {"density": 60.0, "amount": 0.45, "profile": 1.5}),
            ("FertilityCurlGop", {"radius": 0.008, "frequency": 2.0}),
            ("FertilityFrizzGop", {"amount": 0.04, "fraction": 0.25}),
            ("FertilityWidthGop", {"root": 0.004, "tip": 0.0005}),
        ]),
        ("Undercoat", "UndercoatFur", {"density": 3000.0, "seed": 2, "densityPrimvar": "density",
                                       "pointsPerCurve": 4, "curveType": "linear"}, [
            ("FertilityMeshStyleGop", {}),
            ("FertilityLengthGop", {"scale": 0.35, "random": 0.2}),
            ("FertilityWidthGop", {"root": 0.002, "tip": 0.0008}),
        ]),
    ]),
}


def _groom_layer(cfg: dict, documentation: str):
    """``(layer, stage, root)``: an anonymous groom layer with the asset's stage metadata, its
    default prim the asset's root and an empty ``/Grooms`` scope."""
    layer = Sdf.Layer.CreateAnonymous(".usda")
    layer.documentation = documentation
    stage = Usd.Stage.Open(layer)
    UsdGeom.SetStageUpAxis(stage, cfg["up"])
    UsdGeom.SetStageMetersPerUnit(stage, cfg["meters_per_unit"])
    stage.SetDefaultPrim(stage.OverridePrim(cfg["root"]))
    stage.DefinePrim("/Grooms", "Scope")
    return layer, stage, cfg["root"]


def build_groomed(name: str, out_dir: Path) -> Path:
    """Write ``out_dir/<name>.usda``: the asset sublayered, plus FertilityGroom prims under /Grooms.

    The groom lives in its own layer so it travels with the character without touching the
    model file; ``fertility-usd groom <name>.usda -o fur.usdc`` needs no other flag.
    """
    asset, grooms = GROOMED[name]
    cfg = ASSETS[asset]
    path = out_dir / f"{name}.usda"
    layer, stage, root = _groom_layer(cfg, f"Grooms for {asset}.usda in the fertility-usd schema. "
                                           "Built by samples/build_samples.py.")
    for prim_name, output, settings, gops in grooms:
        groom = stage.DefinePrim(f"/Grooms/{prim_name}", "FertilityGroom")
        groom.CreateRelationship("fertility:skin").SetTargets([Sdf.Path(f"{root}/Skin")])
        groom.CreateRelationship("fertility:guides").SetTargets([Sdf.Path(f"{root}/Guides")])
        groom.CreateAttribute("fertility:outputName", Sdf.ValueTypeNames.String).Set(output)
        for key, value in settings.items():
            type_name = {float: Sdf.ValueTypeNames.Float, int: Sdf.ValueTypeNames.Int}.get(type(value))
            if key in ("curveType",):
                type_name = Sdf.ValueTypeNames.Token
            elif key in ("densityPrimvar",):
                type_name = Sdf.ValueTypeNames.String
            groom.CreateAttribute(f"fertility:{key}", type_name).Set(value)
        for type_name, params in gops:  # evaluated in child order
            gop = stage.DefinePrim(f"/Grooms/{prim_name}/{type_name[len('Fertility'):-len('Gop')]}", type_name)
            for key, value in params.items():
                gop.CreateAttribute(f"fertility:{key}", Sdf.ValueTypeNames.Float).Set(value)
    # the sublayer last, with no stage open: an anonymous layer cannot resolve a relative path
    del stage
    layer.subLayerPaths = [f"./{asset}.usda"]
    return _export(layer, path)


#: painted grooms: name -> (asset it sublayers, groom prim, output name, settings, GOPs); their maps
#: are written by :func:`paint_maps` into ``maps/`` beside the layer (OpenImageIO)
PAINTED = {
    "creature_painted": ("creature_head", "Painted", "PaintedFur", {"seed": 5}, [
        ("FertilityMeshStyleGop", {}),
        ("FertilityClumpGop", {"density": 60.0, "profile": 1.5}),
        ("FertilityLengthGop", {}),
        ("FertilityWidthGop", {"root": 0.004, "tip": 0.0005}),
    ]),
}

#: the maps of the painted groom: (parameter owner, parameter, file, shader settings)
PAINTED_MAPS = [
    ("", "density", "./maps/density.<UDIM>.png",
     {"scale": (1500.0, 1500.0, 1500.0, 1.0), "wrapS": "clamp", "wrapT": "clamp"}),
    ("Length", "scale", "./maps/length.<UDIM>.exr", {"wrapS": "clamp", "wrapT": "clamp"}),
    ("Clump", "amount", "./maps/clump.png", {"wrapS": "repeat", "wrapT": "repeat", "sourceColorSpace": "raw"}),
]


def paint_maps(out_dir: Path) -> list[Path]:
    """Write the painted groom's maps (small, deterministic pictures) and return their paths.

    The creature's UVs put each part in its own UDIM tile (head 1001, ears 1002 and 1003, eye
    1004). Density (8-bit grey PNG tiles, 256 px): a gradient over the head with a bald disc
    (exactly 0) on the crown, ears at half density; no tile for the eye, so it takes the
    fallback 0 (bald). Length scale (half-float EXR tiles, 128 px): 0.6 at the bottom of each
    tile to 1.4 at the top. Clump amount (one 8-bit PNG, repeated over every tile): stripes.
    """
    from fertility_usd.maps.texture import write_image

    maps = out_dir / "maps"
    maps.mkdir(parents=True, exist_ok=True)
    written = []
    n = 256
    c = (np.arange(n) + 0.5) / n
    S, T = np.meshgrid(c, 1.0 - c)                       # st of each texel centre (row 0 = top)
    head = 0.35 + 0.65 * (0.5 + 0.5 * np.sin(2 * np.pi * S) * np.cos(np.pi * T))
    head[(S - 0.5) ** 2 + (T - 0.75) ** 2 < 0.09 ** 2] = 0.0
    for tile, img in ((1001, head), (1002, np.full((n, n), 0.5)), (1003, np.full((n, n), 0.5))):
        written.append(Path(write_image(maps / f"density.{tile}.png", img, "uint8")))
    m = 128
    cm = (np.arange(m) + 0.5) / m
    _, TL = np.meshgrid(cm, 1.0 - cm)
    for tile in (1001, 1002, 1003):
        written.append(Path(write_image(maps / f"length.{tile}.exr", 0.6 + 0.8 * TL, "half")))
    k = 64
    ck = (np.arange(k) + 0.5) / k
    SK, _ = np.meshgrid(ck, ck)
    written.append(Path(write_image(maps / "clump.png", 0.2 + 0.6 * (np.sin(8 * np.pi * SK) > 0), "uint8")))
    return written


def build_painted(name: str, out_dir: Path) -> Path:
    """Write ``out_dir/<name>.usda`` (the asset sublayered, one groom whose density, length and
    clump are connected to UsdUVTexture shaders under /Grooms/Maps) and its maps."""
    from pxr import UsdShade

    asset, prim_name, output, settings, gops = PAINTED[name]
    cfg = ASSETS[asset]
    paint_maps(out_dir)
    path = out_dir / f"{name}.usda"
    layer, stage, root = _groom_layer(cfg, f"A groom painted with maps (density, length, clump) for {asset}.usda, "
                                           "its parameters connected to UsdUVTexture shaders. "
                                           "Built by samples/build_samples.py.")
    groom = stage.DefinePrim(f"/Grooms/{prim_name}", "FertilityGroom")
    groom.CreateRelationship("fertility:skin").SetTargets([Sdf.Path(f"{root}/Skin")])
    groom.CreateRelationship("fertility:guides").SetTargets([Sdf.Path(f"{root}/Guides")])
    groom.CreateAttribute("fertility:outputName", Sdf.ValueTypeNames.String).Set(output)
    for key, value in settings.items():
        groom.CreateAttribute(f"fertility:{key}", Sdf.ValueTypeNames.Int).Set(value)
    for type_name, params in gops:
        gop = stage.DefinePrim(f"/Grooms/{prim_name}/{type_name[len('Fertility'):-len('Gop')]}", type_name)
        for key, value in params.items():
            gop.CreateAttribute(f"fertility:{key}", Sdf.ValueTypeNames.Float).Set(value)
    UsdShade.Material.Define(stage, "/Grooms/Maps")
    reader = UsdShade.Shader.Define(stage, "/Grooms/Maps/UV")
    reader.CreateIdAttr("UsdPrimvarReader_float2")
    reader.CreateInput("varname", Sdf.ValueTypeNames.String).Set("st")
    uv = reader.CreateOutput("result", Sdf.ValueTypeNames.Float2)
    for owner, param, file, shader_settings in PAINTED_MAPS:
        shader_name = (owner or "Density") + param[0].upper() + param[1:] if owner else "Density"
        tex = UsdShade.Shader.Define(stage, f"/Grooms/Maps/{shader_name}")
        tex.CreateIdAttr("UsdUVTexture")
        tex.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(Sdf.AssetPath(file))
        tex.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(uv)
        for key, value in shader_settings.items():
            if key == "scale":
                tex.CreateInput(key, Sdf.ValueTypeNames.Float4).Set(Gf.Vec4f(*value))
            else:
                tex.CreateInput(key, Sdf.ValueTypeNames.Token).Set(value)
        out = tex.CreateOutput("r", Sdf.ValueTypeNames.Float)
        target = groom if not owner else stage.GetPrimAtPath(f"/Grooms/{prim_name}/{owner}")
        attr = target.GetAttribute(f"fertility:{param}")
        if not attr:
            attr = target.CreateAttribute(f"fertility:{param}", Sdf.ValueTypeNames.Float)
        attr.SetConnections([out.GetAttr().GetPath()])
    del stage
    layer.subLayerPaths = [f"./{asset}.usda"]
    return _export(layer, path)


#: the animated sample: name -> (asset it sublayers, first frame, frame count)
ANIMATED = {
    "hand_closing": ("hand", 1001, 24),
}

#: how far each finger curls at the last frame (degrees), and where it leaves the palm (along its axis)
_CURL = {"index": (100.0, 0.12), "middle": (100.0, 0.12), "ring": (100.0, 0.12), "pinky": (100.0, 0.12),
         "thumb": (45.0, 0.15)}


def _bend_fingers(mesh, amount: float) -> np.ndarray:
    """The hand's points with every finger bent towards the palm side (-z) by ``amount`` of its curl.

    A bend deformer per finger: beyond the point where the finger leaves the palm, the finger's
    axis rolls onto a circle of constant curvature (lengths along the axis are kept), so the
    finger curls like a closing hand; the palm and the buried finger roots do not move.
    """
    out = mesh.points.copy()
    down = np.array([0.0, 0.0, -1.0])
    for name, base, tip, _radius in shapes._FINGERS:
        theta_max, s0 = _CURL[name]
        theta = np.radians(theta_max) * amount
        if theta <= 0.0:
            continue
        rows = np.flatnonzero(mesh.vertex_part == mesh.part_index(name))
        base, tip = np.asarray(base, float), np.asarray(tip, float)
        d = (tip - base) / np.linalg.norm(tip - base)
        h_dir = down - d * (down @ d)
        h_dir /= np.linalg.norm(h_dir)
        side = np.cross(d, h_dir)
        rel = mesh.points[rows] - base
        s, h, w = rel @ d, rel @ h_dir, rel @ side
        length = float(np.linalg.norm(tip - base)) - s0
        k = theta / length                      # curvature: the whole finger beyond s0 turns by theta
        u = np.clip(s - s0, 0.0, None)
        phi = np.minimum(k * u, theta)
        rho = 1.0 / k - h
        beyond = s - s0 - np.minimum(u, length)  # past the tip (the tip cap): carried straight on
        s_new = s0 + rho * np.sin(phi) + beyond * np.cos(phi)
        h_new = 1.0 / k - rho * np.cos(phi) + beyond * np.sin(phi)
        moved = s > s0
        s = np.where(moved, s_new, s)
        h = np.where(moved, h_new, h)
        out[rows] = base + s[:, None] * d + h[:, None] * h_dir + w[:, None] * side
    return out


def build_animated(name: str, out_dir: Path) -> Path:
    """Write ``out_dir/<name>.usda``: the asset sublayered, its skin points time-sampled.

    ``hand_closing``: the hand's fingers curl towards the palm over 24 frames (1001-1024, eased),
    the guides stay at the rest pose (frame 1001, the open hand, which is also the default value).
    """
    asset, first, count = ANIMATED[name]
    cfg = ASSETS[asset]
    mesh = cfg["build"]()
    path = out_dir / f"{name}.usda"
    layer = Sdf.Layer.CreateAnonymous(".usda")
    layer.documentation = (f"{asset}.usda animated: the fingers close over {count} frames "
                           f"({first}-{first + count - 1}). Built by samples/build_samples.py.")
    stage = Usd.Stage.Open(layer)
    UsdGeom.SetStageUpAxis(stage, cfg["up"])
    UsdGeom.SetStageMetersPerUnit(stage, cfg["meters_per_unit"])
    stage.SetStartTimeCode(first)
    stage.SetEndTimeCode(first + count - 1)
    stage.SetTimeCodesPerSecond(24.0)
    stage.SetFramesPerSecond(24.0)
    stage.SetDefaultPrim(stage.OverridePrim(cfg["root"]))
    skin = UsdGeom.Mesh(stage.OverridePrim(f"{cfg['root']}/Skin"))
    points = skin.CreatePointsAttr()
    extent = skin.CreateExtentAttr()
    for i in range(count):
        x = i / (count - 1)
        pts = Vt.Vec3fArray.FromNumpy(_f32(_bend_fingers(mesh, x * x * (3.0 - 2.0 * x))))
        points.Set(pts, first + i)
        extent.Set(UsdGeom.PointBased.ComputeExtent(pts), first + i)
    del stage
    layer.subLayerPaths = [f"./{asset}.usda"]
    return _export(layer, path)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent,
                    help="output folder (default: samples/)")
    every = sorted(ASSETS) + sorted(GROOMED) + sorted(ANIMATED) + sorted(PAINTED)
    ap.add_argument("names", nargs="*", help=f"assets to build, of {every} (default: all)")
    args = ap.parse_args(argv)
    unknown = sorted(set(args.names) - set(ASSETS) - set(GROOMED) - set(ANIMATED) - set(PAINTED))
    if unknown:
        ap.error(f"unknown assets: {unknown}")
    for name in args.names or list(ASSETS) + list(GROOMED) + list(ANIMATED) + list(PAINTED):
        if name in PAINTED:
            path = build_painted(name, args.out)
        elif name in ANIMATED:
            path = build_animated(name, args.out)
        else:
            path = build_groomed(name, args.out) if name in GROOMED else build_asset(name, args.out)
        print(f"{path} ({path.stat().st_size / 1e6:.2f} MB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
