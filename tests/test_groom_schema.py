"""Grooms described in the schema, overrides, stable hair ids and local guide edits (end to end)."""

from __future__ import annotations

import os
import shutil
import subprocess

import numpy as np
import pytest

import fertility_usd  # noqa: F401  (schema registered before pxr.Usd is used)

pxr = pytest.importorskip("pxr")
from pxr import Sdf, Usd, UsdGeom, Vt  # noqa: E402

from fertility_usd.pipeline import groom  # noqa: E402
from fertility_usd.usd.fur_curves import read_fur_curves  # noqa: E402


def fur_arrays(path):
    """name -> dict(ids, roots (H,3) world, points (H,C,3) world, gi, gw) for every fur prim."""
    from fertility_usd.usd.write import entry_path_for

    stage = Usd.Stage.Open(entry_path_for(path))
    out = {}
    for prim in stage.Traverse():
        if not (prim.IsA(UsdGeom.BasisCurves) and prim.HasAttribute("primvars:fertility:id")):
            continue
        if UsdGeom.Imageable(prim).GetPurposeAttr().Get() == "proxy":
            continue
        c = UsdGeom.BasisCurves(prim)
        m = np.asarray(c.ComputeLocalToWorldTransform(Usd.TimeCode.Default()), np.float64)
        hairs = read_fur_curves(prim)   # hair points and widths, whatever the curve form
        pts = hairs.points.astype(np.float64) @ m[:3, :3] + m[3, :3]
        api = UsdGeom.PrimvarsAPI(prim)
        part = {
            "ids": np.asarray(api.GetPrimvar("fertility:id").Get()),
            "points": pts,
            "gi": np.asarray(api.GetPrimvar("fertility:guideIndices").Get()),
            "gw": np.asarray(api.GetPrimvar("fertility:guideWeights").Get()),
            "widths": hairs.widths,
            "type": c.GetTypeAttr().Get(),
        }
        parent = prim.GetParent()
        name = parent.GetName() if parent.GetCustomDataByKey("fertility:parts") is not None else prim.GetName()
        if name in out:  # the next part of the groom
            for k in ("ids", "points", "gi", "gw", "widths"):
                out[name][k] = np.concatenate([out[name][k], part[k]])
        else:
            out[name] = part
    return out


@pytest.fixture()
def groomed_asset(tmp_path, samples_dir):
    for name in ("creature_head.usda", "creature_groomed.usda"):
        shutil.copy(os.path.join(samples_dir, name), tmp_path / name)
    return tmp_path / "creature_groomed.usda"


def test_every_groom_in_the_asset_with_no_flags(groomed_asset, tmp_path):
    exe = shutil.which("fertility-usd")
    assert exe, "fertility-usd is not installed"
    proc = subprocess.run([exe, "groom", str(groomed_asset), "-o", str(tmp_path / "fur.usdc")],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    furs = fur_arrays(tmp_path / "fur.usdc")
    assert sorted(furs) == ["BodyFur", "UndercoatFur"]
    body, under = furs["BodyFur"], furs["UndercoatFur"]
    assert body["type"] == "cubic" and under["type"] == "linear"
    assert under["points"].shape[1] == 4 and body["points"].shape[1] == 6
    # Width: root 0.004 -> tip 0.0005 along every body hair
    w = body["widths"].reshape(body["points"].shape[:2])
    np.testing.assert_allclose(w[:, 0], 0.004, rtol=1e-5)
    np.testing.assert_allclose(w[:, -1], 0.0005, rtol=1e-5)
    # Length 0.35: the undercoat is much shorter than the body fur
    def lengths(p):
        return np.linalg.norm(np.diff(p, axis=1), axis=2).sum(axis=1)
    assert np.median(lengths(under["points"])) < 0.5 * np.median(lengths(body["points"]))


def test_flags_override_the_groom(groomed_asset, tmp_path):
    a = groom(groomed_asset, tmp_path / "a.usdc", quiet=True)
    b = groom(groomed_asset, tmp_path / "b.usdc", density=500.0, quiet=True)
    ca = {g["name"]: g["fur"]["count"] for g in a["grooms"]}
    cb = {g["name"]: g["fur"]["count"] for g in b["grooms"]}
    assert cb["BodyFur"] < ca["BodyFur"] and cb["UndercoatFur"] < ca["UndercoatFur"]
    assert all(g["fur"]["density"] == 500.0 for g in b["grooms"])


def test_density_map_zero_is_bald(groomed_asset, tmp_path):
    groom(groomed_asset, tmp_path / "fur.usdc", quiet=True)
    stage = Usd.Stage.Open(str(tmp_path / "fur.entry.usda"))
    fur = stage.GetPrimAtPath("/Creature/BodyFur/Part0000")  # one part: under 2**20 hairs
    face = np.asarray(UsdGeom.PrimvarsAPI(fur).GetPrimvar("fertility:surfaceFace").Get())
    skin = UsdGeom.Mesh(stage.GetPrimAtPath("/Creature/Skin"))
    density = np.asarray(UsdGeom.PrimvarsAPI(skin.GetPrim()).GetPrimvar("density").Get())
    counts = np.asarray(skin.GetFaceVertexCountsAttr().Get())
    idx = np.asarray(skin.GetFaceVertexIndicesAttr().Get())
    starts = np.cumsum(counts) - counts
    face_max = np.maximum.reduceat(density[idx], starts)
    zero_faces = np.flatnonzero(face_max == 0)
    assert zero_faces.size > 0
    assert not np.isin(face, zero_faces).any()


def test_doubling_density_keeps_every_hair(tmp_path, samples_dir):
    asset = os.path.join(samples_dir, "hand.usda")
    groom(asset, tmp_path / "one.usdc", density=300.0, quiet=True)
    groom(asset, tmp_path / "two.usdc", density=600.0, quiet=True)
    one = fur_arrays(tmp_path / "one.usdc")["Fur"]
    two = fur_arrays(tmp_path / "two.usdc")["Fur"]
    assert two["ids"].size > 1.8 * one["ids"].size
    pos = {int(i): k for k, i in enumerate(two["ids"])}
    assert all(int(i) in pos for i in one["ids"])
    rows = np.array([pos[int(i)] for i in one["ids"]])
    np.testing.assert_allclose(two["points"][rows, 0], one["points"][:, 0], atol=1e-6)
    np.testing.assert_array_equal(two["gi"][rows], one["gi"])


def test_editing_one_guide_changes_only_the_hairs_that_weight_it(tmp_path, samples_dir):
    asset = tmp_path / "hand.usda"
    shutil.copy(os.path.join(samples_dir, "hand.usda"), asset)
    groom(asset, tmp_path / "before.usdc", quiet=True)
    layer = Sdf.Layer.FindOrOpen(str(asset))
    stage = Usd.Stage.Open(layer)
    curves = UsdGeom.BasisCurves(stage.GetPrimAtPath("/Hand/Guides"))
    pts = np.array(curves.GetPointsAttr().Get())
    counts = np.asarray(curves.GetCurveVertexCountsAttr().Get())
    edited = 17
    start = int(counts[:edited].sum())
    pts[start + 1:start + counts[edited]] += np.array([0.0, 0.05, 0.02], np.float32)  # shape, not root
    curves.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(pts))
    layer.Save()
    del stage
    groom(asset, tmp_path / "after.usdc", quiet=True)
    before = fur_arrays(tmp_path / "before.usdc")["Fur"]
    after = fur_arrays(tmp_path / "after.usdc")["Fur"]
    np.testing.assert_array_equal(before["ids"], after["ids"])
    np.testing.assert_array_equal(before["gi"], after["gi"])
    weights_it = ((before["gi"] == edited) & (before["gw"] > 0)).any(axis=1)
    moved = np.abs(before["points"] - after["points"]).max(axis=(1, 2)) > 0
    assert weights_it.any()
    assert not (moved & ~weights_it).any(), "a hair that does not weight the edited guide moved"
    assert moved[weights_it].mean() > 0.99


def test_gops_command_lists_operators():
    exe = shutil.which("fertility-usd")
    proc = subprocess.run([exe, "gops"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0
    for name in ("MeshStyle", "Length", "Cut", "Width", "Clump", "Curl", "Frizz", "Collide"):
        assert f"{name}:" in proc.stdout
    assert "radius=" in proc.stdout and "[" in proc.stdout  # parameters with their ranges


def test_unknown_gop_parameter_is_a_usage_error(groomed_asset, tmp_path):
    layer = Sdf.Layer.FindOrOpen(str(groomed_asset))
    stage = Usd.Stage.Open(layer)
    stage.GetPrimAtPath("/Grooms/Body/Curl").CreateAttribute("fertility:wiggle", Sdf.ValueTypeNames.Float).Set(1.0)
    layer.Save()
    del stage
    exe = shutil.which("fertility-usd")
    proc = subprocess.run([exe, "groom", str(groomed_asset), "-o", str(tmp_path / "x.usdc")],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 2
    assert "wiggle" in proc.stderr and "radius" in proc.stderr
    assert not (tmp_path / "x.usdc").exists()


def test_groom_beside_its_skin_writes_name_fur(tmp_path, samples_dir):
    asset = tmp_path / "hand.usda"
    shutil.copy(os.path.join(samples_dir, "hand.usda"), asset)
    layer = Sdf.Layer.FindOrOpen(str(asset))
    stage = Usd.Stage.Open(layer)
    g = stage.DefinePrim("/Hand/Coat", "FertilityGroom")
    g.CreateRelationship("fertility:skin").SetTargets([Sdf.Path("/Hand/Skin")])
    g.CreateRelationship("fertility:guides").SetTargets([Sdf.Path("/Hand/Guides")])
    g.CreateAttribute("fertility:density", Sdf.ValueTypeNames.Float).Set(200.0)
    layer.Save()
    del stage
    rep = groom(asset, tmp_path / "fur.usdc", quiet=True)
    assert [r["name"] for r in rep["grooms"]] == ["CoatFur"]
    assert sorted(fur_arrays(tmp_path / "fur.usdc")) == ["CoatFur"]
