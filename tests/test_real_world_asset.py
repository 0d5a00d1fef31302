"""A skin exported by another tool (Blender 4.5's USD exporter): Z up, an Xform above the mesh,
quads, faceVarying normals and UVs, a head and two thin ears cutting into it (three islands).

It ships without guides; the test places its own on the skin, in a layer over the file (the
file itself is never written), and grooms that through the installed command.
"""

from __future__ import annotations

import hashlib
import subprocess
from pathlib import Path

import numpy as np
import pytest

import fertility_usd  # noqa: F401  (schema registered before pxr.Usd is used)

pxr = pytest.importorskip("pxr")
from pxr import Sdf, Usd, UsdGeom, Vt  # noqa: E402

from installed import exe  # noqa: E402

ASSET = Path(__file__).resolve().parents[1].parent / "shared" / "assets" / "blender_creature_head.usda"

pytestmark = pytest.mark.skipif(not ASSET.exists(), reason=f"{ASSET} is not beside the checkout")


@pytest.fixture(scope="module")
def groomed(tmp_path_factory):
    from fertility_usd import shapes
    from fertility_usd.usd import read
    from fertility_usd.usd.stage import open_stage

    before = hashlib.sha256(ASSET.read_bytes()).hexdigest()
    work = tmp_path_factory.mktemp("blender")
    stage, _ = open_stage(str(ASSET))
    skin = read.read_skin(stage, "/root/Creature/Sphere")
    size = float(np.linalg.norm(skin.points.max(0) - skin.points.min(0)))
    # guides ~4 skin edges apart: the regime the method is for (vertices denser than guides)
    edges = np.linalg.norm(np.diff(skin.points[skin.face_indices[:2000].reshape(-1, 4)], axis=1), axis=2)
    spacing = 4.0 * float(np.median(edges))
    roots, normals = shapes.place_guides(skin.points, skin.face_counts, skin.face_indices, spacing=spacing, seed=1)
    curves = shapes.grow_guides(roots, normals, n_points=5, length=0.04 * size, lean=(0.0, 0.0, -1.0), seed=2)
    # the guides in a layer of their own over the Blender file, in the skin's parent space
    layer_path = work / "groom.usda"
    layer = Sdf.Layer.CreateNew(str(layer_path))
    layer.subLayerPaths = [str(ASSET)]
    src_layer = Sdf.Layer.FindOrOpen(str(ASSET))  # a groom layer carries its asset's conventions
    layer.pseudoRoot.SetInfo("upAxis", src_layer.pseudoRoot.GetInfo("upAxis"))
    layer.pseudoRoot.SetInfo("metersPerUnit", src_layer.pseudoRoot.GetInfo("metersPerUnit"))
    layer.defaultPrim = src_layer.defaultPrim
    groom_stage = Usd.Stage.Open(layer)
    parent = np.asarray(read.parent_to_world(groom_stage, "/root/Creature/Sphere"))
    inv = np.linalg.inv(parent)
    local = curves.reshape(-1, 3) @ inv[:3, :3] + inv[3, :3]
    guides = UsdGeom.BasisCurves.Define(groom_stage, "/root/Creature/Guides")
    guides.CreateTypeAttr("linear")
    guides.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(local.astype(np.float32)))
    guides.CreateCurveVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(curves), 5, np.int32)))
    guides.CreateWidthsAttr(Vt.FloatArray([0.002]))
    guides.SetWidthsInterpolation(UsdGeom.Tokens.constant)
    guides.CreateExtentAttr(UsdGeom.Curves.ComputeExtent(guides.GetPointsAttr().Get(), Vt.FloatArray([0.002])))
    layer.Save()
    out = work / "fur.usdc"
    proc = subprocess.run([exe(), "groom", str(layer_path), "-o", str(out), "--density", "3000",
                           "--report", str(work / "report.json"), "--crosstalk", "600"],
                          capture_output=True, text=True, timeout=600)
    return {"proc": proc, "out": out, "work": work, "before": before, "guides": len(curves)}


def test_grooms_and_leaves_the_file_alone(groomed):
    import json

    assert groomed["proc"].returncode == 0, groomed["proc"].stderr
    assert hashlib.sha256(ASSET.read_bytes()).hexdigest() == groomed["before"]
    rep = json.load(open(groomed["work"] / "report.json"))
    g = rep["grooms"][0]
    assert g["guides"]["used"] == groomed["guides"] and not g["guides"]["dropped"]
    assert g["style_mesh"]["components"] == 3 and not g["style_mesh"]["islands_without_guides"]
    assert g["style_mesh"]["cross_talk"]["share"] == 0.0
    assert rep["fur"]["count"] > 1000


def test_layer_follows_the_files_conventions(groomed):
    entry = Usd.Stage.Open(str(groomed["out"]).replace(".usdc", ".entry.usda"))
    assert UsdGeom.GetStageUpAxis(entry) == "Z"
    assert UsdGeom.GetStageMetersPerUnit(entry) == 1.0
    from fertility_usd.usd.read import fur_parts, is_groom_prim

    groom = entry.GetPrimAtPath("/root/Creature/Fur")
    assert groom and is_groom_prim(groom)
    parts = fur_parts(groom)
    assert parts and all(p.IsA(UsdGeom.BasisCurves) for p in parts)
    st = np.concatenate([np.asarray(UsdGeom.PrimvarsAPI(p).GetPrimvar("st").Get()) for p in parts])  # from the file's faceVarying UVs
    assert st.shape[1] == 2 and np.isfinite(st).all() and st.min() >= -1e-6 and st.max() <= 1 + 1e-6
    proc = subprocess.run([exe(), "validate", str(groomed["out"]).replace(".usdc", ".entry.usda")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
