"""A small groomed stage for the session tests: a jittered closed sphere, guides on layers of
their own, a FertilityGroom with the chain MeshStyle + Clump + Curl + Frizz + Length + Width."""

from __future__ import annotations

import os

import numpy as np

CHAIN = [
    ("FertilityMeshStyleGop", {}),
    ("FertilityClumpGop", {"density": 40.0, "amount": 0.6, "profile": 1.5}),
    ("FertilityCurlGop", {"radius": 0.004, "frequency": 2.0}),
    ("FertilityFrizzGop", {"amount": 0.05, "fraction": 0.5, "frequency": 3.0}),
    ("FertilityLengthGop", {"scale": 1.1, "random": 0.2}),
    ("FertilityWidthGop", {"root": 0.002, "tip": 0.0002}),
]


def sphere(n=10, seed=0):
    """``points (V, 3)``, ``triangles (T, 3)``: a cube sphere of ``12 n^2`` triangles, jittered."""
    from fertility_usd import shapes

    rng = np.random.default_rng(seed)
    P, T = _cube_sphere(n)
    P = P + rng.uniform(-0.15, 0.15, P.shape) * (1.0 / n)
    P /= np.linalg.norm(P, axis=1, keepdims=True)
    del shapes
    return P, T


def _cube_sphere(n):
    import sys

    here = os.path.join(os.path.dirname(__file__), "..", "benchmarks")
    sys.path.insert(0, os.path.abspath(here))
    try:
        from common import cube_sphere
    finally:
        sys.path.pop(0)
    return cube_sphere(n)


def guide_curves(roots, points=6, bend=1.2, length=0.15):
    normal = roots / np.linalg.norm(roots, axis=1, keepdims=True)
    lean = np.cross(normal, [0.0, 0.0, 1.0]) + np.cross(normal, [0.0, 1.0, 0.0]) * 0.3
    lean /= np.maximum(np.linalg.norm(lean, axis=1, keepdims=True), 1e-9)
    t = np.linspace(0, 1, points)[None, :, None]
    return roots[:, None, :] + length * (normal[:, None, :] * np.sin(t * bend)
                                         + lean[:, None, :] * (1 - np.cos(t * bend)))


def fibonacci(count):
    i = np.arange(count) + 0.5
    phi = np.arccos(1 - 2 * i / count)
    theta = np.pi * (1 + 5 ** 0.5) * i
    return np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], 1)


def set_guides(stage_or_layer_stage, path, curves, basis=None):
    """Author ``curves (G, P, 3)`` as BasisCurves ``path``: linear, or cubic with ``basis``."""
    from pxr import UsdGeom, Vt

    gc = UsdGeom.BasisCurves.Define(stage_or_layer_stage, path)
    gc.CreateTypeAttr("linear" if basis is None else "cubic")
    if basis is not None:
        gc.CreateBasisAttr(basis)
        gc.CreateWrapAttr("nonperiodic")
    gc.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(curves.reshape(-1, 3), np.float32)))
    gc.CreateCurveVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(curves), curves.shape[1], np.int32)))
    return gc


def build(folder, *, n=10, guides=40, density=3000.0, points=6, chain=CHAIN, seed=3, curve_type="linear",
          guide_basis=None):
    """Write ``folder/asset.usda`` (sublayers ``skin.usda`` and ``guides.usda``, holds the groom);
    returns its path and the guide curves ``(G, points, 3)``."""
    import fertility_usd  # noqa: F401  (the schema plugin, before pxr.Usd)
    from pxr import Sdf, Usd, UsdGeom, Vt

    P, T = sphere(n)
    skin = Usd.Stage.CreateNew(os.path.join(folder, "skin.usda"))
    mesh = UsdGeom.Mesh.Define(skin, "/Ball/Skin")
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(P.astype(np.float32)))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(T), 3, np.int32)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(T.ravel().astype(np.int32)))
    mesh.CreateSubdivisionSchemeAttr("none")
    skin.GetRootLayer().Save()
    curves = guide_curves(fibonacci(guides), points)
    gstage = Usd.Stage.CreateNew(os.path.join(folder, "guides.usda"))
    set_guides(gstage, "/Ball/Guides", curves, guide_basis)
    gstage.GetRootLayer().Save()
    root = Usd.Stage.CreateNew(os.path.join(folder, "asset.usda"))
    root.GetRootLayer().subLayerPaths = ["./guides.usda", "./skin.usda"]
    root.SetDefaultPrim(root.OverridePrim("/Ball"))
    groom = root.DefinePrim("/Ball/Groom", "FertilityGroom")
    groom.CreateRelationship("fertility:skin").SetTargets([Sdf.Path("/Ball/Skin")])
    groom.CreateRelationship("fertility:guides").SetTargets([Sdf.Path("/Ball/Guides")])
    groom.CreateAttribute("fertility:outputName", Sdf.ValueTypeNames.String).Set("Fur")
    groom.CreateAttribute("fertility:density", Sdf.ValueTypeNames.Float).Set(density)
    groom.CreateAttribute("fertility:seed", Sdf.ValueTypeNames.Int).Set(seed)
    groom.CreateAttribute("fertility:curveType", Sdf.ValueTypeNames.Token).Set(curve_type)
    for type_name, params in chain:
        gop = root.DefinePrim(f"/Ball/Groom/{type_name[len('Fertility'):-len('Gop')]}", type_name)
        for key, value in params.items():
            gop.CreateAttribute(f"fertility:{key}", Sdf.ValueTypeNames.Float).Set(value)
    root.GetRootLayer().Save()
    return os.path.join(folder, "asset.usda"), curves
