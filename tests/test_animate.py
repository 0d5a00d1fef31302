"""Fur on an animated skin: bound once at rest, evaluated per frame from the stored binding."""

from __future__ import annotations

import numpy as np
import pytest

import fertility_usd  # noqa: F401  (registers the schema plugin first)
from fertility_usd import animate, farm
from fertility_usd.core.closest import closest_points_on_mesh
from fertility_usd.core.skin import triangulate

pxr = pytest.importorskip("pxr")
from pxr import Gf, Sdf, Usd, UsdGeom, Vt  # noqa: E402

from fertility_usd.usd.fur_curves import read_fur_curves  # noqa: E402

FRAMES = list(range(1001, 1025))
DENSITY = 1500.0


def _world(stage, path, t):
    m = np.array(UsdGeom.XformCache(Usd.TimeCode(t)).GetLocalToWorldTransform(stage.GetPrimAtPath(path)))
    return m


FUR = "/Hand/Fur/Part0000"  # the hand's groom fits in one part


def _fur_world(stage, t, fur=FUR):
    prim = stage.GetPrimAtPath(fur)
    hairs = read_fur_curves(prim, Usd.TimeCode(t)).points.astype(np.float64)   # hair points, any curve form
    m = np.array(UsdGeom.XformCache(Usd.TimeCode(t)).GetLocalToWorldTransform(prim))
    return hairs @ m[:3, :3] + m[3, :3]


def _skin_world(stage, t, path="/Hand/Skin"):
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath(path))
    local = np.asarray(mesh.GetPointsAttr().Get(t), np.float64)
    m = _world(stage, path, t)
    skin = triangulate(local @ m[:3, :3] + m[3, :3], np.asarray(mesh.GetFaceVertexCountsAttr().Get()),
                       np.asarray(mesh.GetFaceVertexIndicesAttr().Get()))
    return skin


@pytest.fixture(scope="module")
def closing(samples_dir, tmp_path_factory):
    """The closing hand, every frame, as per-frame layers + the stitch layer (a serial run)."""
    out = tmp_path_factory.mktemp("closing")
    farm.run_shot(str(samples_dir / "hand_closing.usda"), str(out / "cache.usda"), frames="1001-1024",
                  per_frame_layers=str(out / "frames"), density=DENSITY, quiet=True)
    return out


def test_roots_follow_the_deformed_skin_and_hairs_keep_their_angle(closing):
    stage = Usd.Stage.Open(str(closing / "cache.usda"))  # plain USD: the value-clip cache
    rest_skin = _skin_world(stage, 1001)
    rest = _fur_world(stage, 1001)
    # the angle is measured against the skin at each hair's own bound root (the binding the
    # layer stores), not at the nearest surface: where two parts of the hand touch, the
    # nearest surface to a root can be the other part
    prim = stage.GetPrimAtPath(FUR)
    face = np.asarray(prim.GetAttribute("primvars:fertility:surfaceFace").Get(1001), np.int64)
    fan = np.asarray(prim.GetAttribute("primvars:fertility:surfaceTriangle").Get(1001), np.int64)
    uv = np.asarray(prim.GetAttribute("primvars:fertility:surfaceBary").Get(1001), np.float64)
    by_face_fan = {(int(f), int(j)): i for i, (f, j) in enumerate(zip(rest_skin.tri_face, rest_skin.tri_fan))}
    b_tri = np.array([by_face_fan[(int(f), int(j))] for f, j in zip(face, fan)])
    b_bary = np.c_[1.0 - uv.sum(axis=1), uv]
    np.testing.assert_allclose(rest_skin.evaluate(b_tri, b_bary), rest[:, 0], atol=1e-5 * rest_skin.bounding_size())
    rest_angle = animate.segment_normal_angles(rest, rest_skin.smooth_normals_at(b_tri, b_bary))
    rest_len = np.linalg.norm(np.diff(rest, axis=1), axis=2)
    size = rest_skin.bounding_size()
    moved = 0.0
    for t in FRAMES:
        skin = _skin_world(stage, t)
        fur = _fur_world(stage, t)
        assert fur.shape == rest.shape
        _, _, dist = closest_points_on_mesh(skin.points, skin.triangles, fur[:, 0])
        assert dist.max() < 1e-4 * size, f"frame {t}: a root is {dist.max():.2e} off the skin"
        np.testing.assert_allclose(skin.evaluate(b_tri, b_bary), fur[:, 0], atol=1e-4 * size)
        angle = animate.segment_normal_angles(fur, skin.smooth_normals_at(b_tri, b_bary))
        assert np.abs(angle - rest_angle).max() < 1.0, f"frame {t}: {np.abs(angle - rest_angle).max():.3f} deg"
        lengths = np.linalg.norm(np.diff(fur, axis=1), axis=2)
        np.testing.assert_allclose(lengths, rest_len, rtol=1e-4, atol=1e-6 * size)
        moved = max(moved, float(np.abs(fur - rest).max()))
    assert moved > 0.2 * size  # the fingers did close


def test_proxy_fur_follows_too(closing):
    stage = Usd.Stage.Open(str(closing / "cache.usda"))
    if not stage.GetPrimAtPath("/Hand/FurProxy"):
        pytest.skip("no proxy fur written")
    from fertility_usd.core.parts import proxy_mask

    share = stage.GetPrimAtPath("/Hand/FurProxy").GetCustomDataByKey("fertility:proxyShare")
    ids = np.asarray(stage.GetPrimAtPath(FUR).GetAttribute("primvars:fertility:id").Get())
    rows = proxy_mask(ids, share)
    assert 0 < rows.sum() < ids.size
    for t in (1001, 1012, 1024):
        fur = _fur_world(stage, t)
        proxy = _fur_world(stage, t, "/Hand/FurProxy")
        np.testing.assert_array_equal(proxy, fur[rows])


def test_rest_frame_gives_the_rest_groom(closing):
    bind = Usd.Stage.Open(str(closing / "frames" / "bind.usdc"))
    rest_pts = np.asarray(UsdGeom.BasisCurves(bind.GetPrimAtPath(FUR)).GetPointsAttr().Get())
    layer = Sdf.Layer.FindOrOpen(str(closing / "frames" / "frame.1001.usdc"))
    at_rest = np.asarray(layer.QueryTimeSample(FUR + ".points", 1001.0))
    np.testing.assert_allclose(at_rest, rest_pts, atol=2e-6)


def test_binding_is_stored_in_the_fur_layer(closing):
    layer = Sdf.Layer.FindOrOpen(str(closing / "frames" / "bind.usdc"))
    fur = layer.GetPrimAtPath(FUR)  # the rest frames: on the part prim of the binding layer
    part_layer = Sdf.Layer.FindOrOpen(str(closing / "frames" / "bind.parts" / "Fur.part0000.usdc"))
    part = part_layer.GetPrimAtPath("/Part0000")  # the rest: in the part's own layer
    for name in ("surfaceFace", "surfaceTriangle", "surfaceBary", "guideIndices", "guideWeights",
                 "restNormal", "restTangent"):
        spec = fur if name.startswith("rest") else part
        attr = spec.attributes[f"primvars:fertility:{name}"]
        assert attr.GetInfo("interpolation") == "uniform"
    n = np.asarray(fur.attributes["primvars:fertility:restNormal"].default)
    t = np.asarray(fur.attributes["primvars:fertility:restTangent"].default)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-5)
    assert np.abs(np.einsum("ij,ij->i", n, t)).max() < 1e-5
    shot = layer.customLayerData["fertility"]["shot"]
    assert list(shot["frames"]) == FRAMES and shot["restTime"] == 1001.0


def _over_hand(samples_dir, path, *, skin_points=None, guide_points=None, start=1, end=3):
    """A layer over samples/hand.usda with time-sampled skin and/or guide points."""
    layer = Sdf.Layer.CreateNew(str(path))
    stage = Usd.Stage.Open(layer)
    stage.SetStartTimeCode(start)
    stage.SetEndTimeCode(end)
    for prim_path, samples in (("/Hand/Skin", skin_points), ("/Hand/Guides", guide_points)):
        if samples:
            attr = UsdGeom.PointBased(stage.OverridePrim(prim_path)).CreatePointsAttr()
            for t, pts in samples.items():
                attr.Set(Vt.Vec3fArray.FromNumpy(np.asarray(pts, np.float32)), t)
    stage.GetRootLayer().subLayerPaths.append(str(samples_dir / "hand.usda"))
    stage.GetRootLayer().Save()
    return str(path)


def test_twist_about_the_normal_is_followed(samples_dir, tmp_path):
    """A rigid turn of the whole skin: every hair turns with it exactly (a normal-only minimal
    rotation would leave the twist about each normal out)."""
    base = Usd.Stage.Open(str(samples_dir / "hand.usda"))
    rest = np.asarray(UsdGeom.Mesh(base.GetPrimAtPath("/Hand/Skin")).GetPointsAttr().Get(), np.float64)
    R = np.array(Gf.Matrix3d(Gf.Rotation(Gf.Vec3d(0.3, -0.5, 0.8), 70.0)))  # row-vector convention
    move = np.array([0.1, 0.2, -0.3])
    src = _over_hand(samples_dir, tmp_path / "turn.usda", skin_points={1: rest, 2: rest @ R + move})
    out = tmp_path / "fur.usdc"
    farm.run_shot(src, str(out), frames="1-2", rest_time=1, density=800.0, quiet=True)
    layer = Sdf.Layer.FindOrOpen(str(out))
    p1 = np.asarray(layer.QueryTimeSample(FUR + ".points", 1.0), np.float64)
    p2 = np.asarray(layer.QueryTimeSample(FUR + ".points", 2.0), np.float64)
    np.testing.assert_allclose(p2, p1 @ R + move, atol=2e-5)


def test_time_sampled_guides_are_reblended(samples_dir, tmp_path):
    base = Usd.Stage.Open(str(samples_dir / "hand.usda"))
    curves = UsdGeom.BasisCurves(base.GetPrimAtPath("/Hand/Guides"))
    g = np.asarray(curves.GetPointsAttr().Get(), np.float64)
    counts = np.asarray(curves.GetCurveVertexCountsAttr().Get())
    first = np.repeat(np.cumsum(counts) - counts, counts)
    sim = g[first] + (g - g[first]) * 1.4 + 0.3 * np.linalg.norm(g - g[first], axis=1, keepdims=True) * [1, 0, 0]
    src = _over_hand(samples_dir, tmp_path / "sim.usda", guide_points={1: g, 2: sim})
    out = tmp_path / "fur.usdc"
    farm.run_shot(src, str(out), frames="1-2", rest_time=1, density=800.0, quiet=True)
    layer = Sdf.Layer.FindOrOpen(str(out))
    p1 = np.asarray(layer.QueryTimeSample(FUR + ".points", 1.0), np.float64)
    p2 = np.asarray(layer.QueryTimeSample(FUR + ".points", 2.0), np.float64)
    # the skin does not move: frame 2 is the groom made with the frame-2 guides
    from fertility_usd.pipeline import groom
    groom(src, str(tmp_path / "at2.usdc"), time=2, density=800.0, quiet=True, validate=False)
    ref_layer = Sdf.Layer.FindOrOpen(str(tmp_path / "at2.parts" / "Fur.part0000.usdc"))
    ref = np.asarray(ref_layer.GetAttributeAtPath("/Part0000.points").default)
    assert np.abs(p2 - p1).max() > 0.01
    np.testing.assert_allclose(p2, ref, atol=2e-5)


def test_hand_closing_sample_rebuilds_identically(samples_dir, tmp_path):
    import subprocess
    import sys
    subprocess.run([sys.executable, str(samples_dir / "build_samples.py"), "--out", str(tmp_path), "hand_closing"],
                   check=True, capture_output=True)
    assert (tmp_path / "hand_closing.usda").read_bytes() == (samples_dir / "hand_closing.usda").read_bytes()
    assert (samples_dir / "hand_closing.usda").stat().st_size < 3_000_000
    stage = Usd.Stage.Open(str(samples_dir / "hand_closing.usda"))
    attr = UsdGeom.Mesh(stage.GetPrimAtPath("/Hand/Skin")).GetPointsAttr()
    assert attr.GetTimeSamples() == [float(f) for f in FRAMES]


def test_frames_from_a_rotated_rigid_sheet_keep_lengths():
    """The evaluator alone: rest shapes in rest frames, put back on a moved skin."""
    rng = np.random.default_rng(1)
    from fertility_usd import shapes
    m = shapes.flat_sheet(200, irregular=False)
    skin = triangulate(m.points, m.face_counts, m.face_indices)
    H, C = 50, 5
    tri = rng.integers(0, skin.n_triangles, H)
    bary = rng.dirichlet([1, 1, 1], H)
    root, F = animate.root_frames(skin.points, skin.triangles, animate.vertex_normals(skin.points, skin.triangles),
                                  tri, bary)
    hairs = root[:, None] + np.cumsum(rng.normal(size=(H, C, 3)) * 0.01 + [0, 0, 0.02], axis=1)
    hairs[:, 0] = root
    ev = animate.FrameEvaluator.from_rest(skin, tri, bary, hairs, F)
    np.testing.assert_allclose(ev.evaluate(skin.points), hairs, atol=1e-6)
    bent = skin.points.copy()
    bent[:, 2] = 0.3 * np.sin(3 * bent[:, 0])
    out = ev.evaluate(bent).astype(np.float64)
    np.testing.assert_allclose(np.linalg.norm(np.diff(out, axis=1), axis=2),
                               np.linalg.norm(np.diff(hairs, axis=1), axis=2), rtol=1e-5)


def test_rest_primvar_binds_at_rest_whatever_the_rest_time(samples_dir, tmp_path):
    """A skin with primvars:pref is bound on it: binding at a bent frame gives the same fur as
    binding at the unbent one (where pref is the pose)."""
    import shutil

    for name in ("hand.usda", "hand_closing.usda"):
        shutil.copy(samples_dir / name, tmp_path / name)
    shot = tmp_path / "hand_closing.usda"
    layer = Sdf.Layer.FindOrOpen(str(shot))
    stage = Usd.Stage.Open(layer)
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Hand/Skin"))
    rest = mesh.GetPointsAttr().Get(1001)
    pv = UsdGeom.PrimvarsAPI(mesh.GetPrim()).CreatePrimvar("pref", Sdf.ValueTypeNames.Point3fArray,
                                                           UsdGeom.Tokens.vertex)
    pv.Set(rest)
    stage.GetRootLayer().Save()
    del stage
    frames = "1001-1004"
    farm.run_shot(str(shot), str(tmp_path / "a.usda"), frames=frames, rest_time=1001,
                  per_frame_layers=str(tmp_path / "a"), density=300.0, quiet=True)
    farm.run_shot(str(shot), str(tmp_path / "b.usda"), frames=frames, rest_time=1020,
                  per_frame_layers=str(tmp_path / "b"), density=300.0, quiet=True)
    sa = Usd.Stage.Open(str(tmp_path / "a.usda"))
    sb = Usd.Stage.Open(str(tmp_path / "b.usda"))
    for t in (1001, 1004):
        a, b = _fur_world(sa, t), _fur_world(sb, t)
        assert a.shape == b.shape
        np.testing.assert_allclose(a, b, atol=1e-4)
