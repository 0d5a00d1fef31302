"""Issue 13: skins animated by a skeleton (UsdSkel).

Small hand-made skinned stages check the posing against ``UsdSkel.BakeSkinning`` (linear and
dual-quaternion skinning, blend shapes, a geomBindTransform, transformed prims, weights that
UsdSkel normalises) and every bad binding (exit 2, one line). The Blender-exported sample
(``samples/tail_groomed.usda``) runs through the installed command in every frame mode and
with ``--skel-bind``.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys

import numpy as np
import pytest

import fertility_usd  # noqa: F401  (registers the schema plugin first)
from installed import exe  # tests/ is on sys.path under pytest

pxr = pytest.importorskip("pxr")
from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt  # noqa: E402

import skel_reference as R  # noqa: E402
from fertility_usd.usd import read, skel  # noqa: E402

SAMPLE = "tail_groomed.usda"
SKIN = "/root/Armature/Tail/Tail"
FUR = "/root/Armature/Tail/Fur"
PART = FUR + "/Part0000"   # the fur is written in parts (one part here)
DENSITY = ["--density", "400"]


def run(args, timeout=600):
    return subprocess.run([exe()] + [str(a) for a in args], capture_output=True, text=True, timeout=timeout)


def one_error_line(r, *words):
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("fertility-usd: error: ")]
    assert len(errors) == 1 and "Traceback" not in r.stderr, r.stderr
    for w in words:
        assert w in errors[0], (w, errors[0])
    return errors[0]


# --------------------------------------------------------------------------------------------
# a small skinned sheet, built by hand


NX, NY = 12, 3


def sheet_stage(path, *, method=None, blend=False, geom_bind=None, bound_guides=False, edit=None):
    """A sheet 3 x 0.75 along x under ``/Root`` (a SkelRoot, translated), two joints A and A/B
    (B at x = 1.5 bends about y over frames 1-5), smooth weights across x = 1.5, 8 guides."""
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, "Z")
    stage.SetStartTimeCode(1)
    stage.SetEndTimeCode(5)
    root = UsdSkel.Root.Define(stage, "/Root")
    root.AddTranslateOp().Set(Gf.Vec3d(0.5, -1.0, 0.25))
    sk = UsdSkel.Skeleton.Define(stage, "/Root/Skel")
    sk.CreateJointsAttr(["A", "A/B"])
    bind = [Gf.Matrix4d(1), Gf.Matrix4d(1).SetTranslate(Gf.Vec3d(1.5, 0, 0))]
    sk.CreateBindTransformsAttr(bind)
    sk.CreateRestTransformsAttr([Gf.Matrix4d(1), Gf.Matrix4d(1).SetTranslate(Gf.Vec3d(1.5, 0, 0))])
    anim = UsdSkel.Animation.Define(stage, "/Root/Skel/Anim")
    anim.CreateJointsAttr(["A", "A/B"])
    anim.CreateTranslationsAttr(Vt.Vec3fArray([(0, 0, 0), (1.5, 0, 0)]))
    anim.CreateScalesAttr(Vt.Vec3hArray([(1, 1, 1), (1, 1, 1)]))
    rot = anim.CreateRotationsAttr()
    for f in range(1, 6):
        a = np.radians(15.0 * (f - 1))
        q = Gf.Quatf(float(np.cos(a / 2)), 0.0, float(np.sin(a / 2)), 0.0)
        q0 = Gf.Quatf(float(np.cos(a / 6)), float(np.sin(a / 6)), 0.0, 0.0)
        rot.Set(Vt.QuatfArray([q0, q]), f)
    UsdSkel.BindingAPI.Apply(sk.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPath()])

    xs, ys = np.linspace(0, 3, NX + 1), np.linspace(0, 0.75, NY + 1)
    pts = np.array([(x, y, 0.0) for y in ys for x in xs])
    faces = [(j * (NX + 1) + i, j * (NX + 1) + i + 1, (j + 1) * (NX + 1) + i + 1, (j + 1) * (NX + 1) + i)
             for j in range(NY) for i in range(NX)]
    xf = UsdGeom.Xform.Define(stage, "/Root/Body")
    xf.AddRotateZOp().Set(0.0)  # an identity op: the mesh's space is its parent's
    mesh = UsdGeom.Mesh.Define(stage, "/Root/Body/Skin")
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(pts.astype(np.float32)))
    mesh.CreateFaceVertexCountsAttr([4] * len(faces))
    mesh.CreateFaceVertexIndicesAttr([int(i) for f in faces for i in f])
    mesh.CreateSubdivisionSchemeAttr("none")
    api = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
    api.CreateSkeletonRel().SetTargets([sk.GetPath()])
    t = np.clip((pts[:, 0] - 1.0) / 1.0, 0, 1)
    idx = np.stack([np.zeros(len(pts)), np.ones(len(pts))], 1).astype(np.int32)
    w = np.stack([1 - t, t], 1).astype(np.float32)
    api.CreateJointIndicesPrimvar(False, 2).Set(Vt.IntArray.FromNumpy(idx.reshape(-1)))
    api.CreateJointWeightsPrimvar(False, 2).Set(Vt.FloatArray.FromNumpy(w.reshape(-1)))
    if geom_bind is not None:
        api.CreateGeomBindTransformAttr(geom_bind)
    if method:
        api.CreateSkinningMethodAttr(method)
    if blend:
        shape = UsdSkel.BlendShape.Define(stage, "/Root/Body/Skin/Bulge")
        shape.CreateOffsetsAttr(Vt.Vec3fArray([(0, 0, 0.2)] * 4))
        shape.CreatePointIndicesAttr(Vt.IntArray([5, 6, 18, 19]))
        api.CreateBlendShapesAttr(["bulge"])
        api.CreateBlendShapeTargetsRel().SetTargets([shape.GetPath()])
        anim.CreateBlendShapesAttr(["bulge"])
        bw = anim.CreateBlendShapeWeightsAttr()
        for f in range(1, 6):
            bw.Set(Vt.FloatArray([0.25 * (f - 1)]), f)

    g = UsdGeom.BasisCurves.Define(stage, "/Root/Guides")
    roots = np.array([(x, y, 0.0) for x in (0.3, 1.1, 1.9, 2.7) for y in (0.2, 0.55)])
    curves = np.concatenate([roots[:, None, :] + np.array([0, 0, 0.1 * k]) for k in range(4)], axis=1)
    g.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(curves.reshape(-1, 3).astype(np.float32)))
    g.CreateCurveVertexCountsAttr([4] * len(roots))
    g.CreateTypeAttr("linear")
    if bound_guides:
        gapi = UsdSkel.BindingAPI.Apply(g.GetPrim())
        gapi.CreateSkeletonRel().SetTargets([sk.GetPath()])
        tg = np.clip((roots[:, 0] - 1.0) / 1.0, 0, 1)
        gi = np.repeat(np.stack([np.zeros(8), np.ones(8)], 1), 4, axis=0).astype(np.int32)
        gw = np.repeat(np.stack([1 - tg, tg], 1), 4, axis=0).astype(np.float32)
        gapi.CreateJointIndicesPrimvar(False, 2).Set(Vt.IntArray.FromNumpy(gi.reshape(-1)))
        gapi.CreateJointWeightsPrimvar(False, 2).Set(Vt.FloatArray.FromNumpy(gw.reshape(-1)))
    if edit:
        edit(stage)
    stage.GetRootLayer().Save()
    return str(path)


def _baked_world(path, prim, frames):
    baked = R.baked_stage(path, min(frames), max(frames))
    return {f: R.world_points(baked, prim, f) for f in frames}


@pytest.mark.parametrize("case", ["linear", "dualQuaternion", "blend+geomBind", "weights x2"])
def test_skinned_skin_equals_bake_skinning(tmp_path, case):
    kw = {}
    edit = None
    if case == "dualQuaternion":
        kw["method"] = "dualQuaternion"
    if case == "blend+geomBind":
        kw["blend"] = True
        kw["geom_bind"] = Gf.Matrix4d(1).SetRotate(Gf.Rotation(Gf.Vec3d(0, 0, 1), 20)).SetTranslateOnly(
            Gf.Vec3d(0.1, 0.2, 0.0))

    if case == "weights x2":  # weights summing to 2: UsdSkel's own handling, followed as is
        def edit(stage):
            wp = UsdSkel.BindingAPI(stage.GetPrimAtPath("/Root/Body/Skin")).GetJointWeightsPrimvar()
            wp.Set(Vt.FloatArray.FromNumpy(2 * np.asarray(wp.Get(), np.float32)))
    path = sheet_stage(tmp_path / "s.usda", edit=edit, **kw)
    frames = [1, 3, 5]
    ref = _baked_world(path, "/Root/Body/Skin", frames)
    stage = Usd.Stage.Open(path)
    for f in frames:
        got = read.read_skin(stage, "/Root/Body/Skin", f).points
        assert np.abs(got - ref[f]).max() < 2e-6, (case, f, np.abs(got - ref[f]).max())
    assert np.abs(ref[5] - ref[1]).max() > 0.3  # it does move
    if case == "weights x2":  # measured: UsdSkel skins with the weights as they are (no normalising)
        plain = sheet_stage(tmp_path / "p.usda")
        assert np.abs(read.read_skin(Usd.Stage.Open(plain), "/Root/Body/Skin", 5).points - ref[5]).max() > 0.5


def test_time_note_bind_pose_and_guides(tmp_path):
    path = sheet_stage(tmp_path / "s.usda", bound_guides=True)
    stage = Usd.Stage.Open(path)
    src = read.read_skin(stage, "/Root/Body/Skin")
    assert src.time == 1.0 and "animated" in src.time_note and "startTimeCode 1" in src.time_note
    rest = read.read_skin(stage, "/Root/Body/Skin", 5, bind_pose=True)
    authored = np.asarray(UsdGeom.Mesh(stage.GetPrimAtPath("/Root/Body/Skin")).GetPointsAttr().Get(), np.float64)
    assert np.allclose(rest.points, authored + (0.5, -1.0, 0.25)) and "bind pose" in rest.time_note
    # bound guides deform with the skeleton, like USD skins them
    ref = _baked_world(path, "/Root/Guides", [5])[5]
    assert np.abs(read.read_guides(stage, ["/Root/Guides"], 5).points - ref).max() < 2e-6
    assert np.abs(read.read_guides(stage, ["/Root/Guides"], 5, bind_pose=True).points - ref).max() > 0.1
    # unbound guides stay as authored
    plain = Usd.Stage.Open(sheet_stage(tmp_path / "p.usda"))
    g = read.read_guides(plain, ["/Root/Guides"], 5)
    authored = np.asarray(UsdGeom.BasisCurves(plain.GetPrimAtPath("/Root/Guides")).GetPointsAttr().Get())
    assert np.allclose(g.points, authored + (0.5, -1.0, 0.25)) and g.time_note is None


def test_inherited_bindings(tmp_path):
    """A prop under the SkelRoot that only inherits skel:skeleton is not skinned (UsdSkel draws it
    as authored); constant influences inherited from a parent skin it rigidly, like BakeSkinning."""
    def edit(stage):
        UsdSkel.BindingAPI.Apply(stage.GetPrimAtPath("/Root")).CreateSkeletonRel().SetTargets(["/Root/Skel"])
        prop = UsdGeom.Mesh.Define(stage, "/Root/Prop")
        prop.CreatePointsAttr([(0, 0, 1), (1, 0, 1), (0, 1, 1)])
        prop.CreateFaceVertexCountsAttr([3])
        prop.CreateFaceVertexIndicesAttr([0, 1, 2])
        rigid = UsdGeom.Xform.Define(stage, "/Root/Rigid")
        api = UsdSkel.BindingAPI.Apply(rigid.GetPrim())
        api.CreateJointIndicesPrimvar(True, 1).Set(Vt.IntArray([1]))
        api.CreateJointWeightsPrimvar(True, 1).Set(Vt.FloatArray([1.0]))
        tri = UsdGeom.Mesh.Define(stage, "/Root/Rigid/Tri")
        tri.CreatePointsAttr([(2, 0, 0), (3, 0, 0), (2, 1, 0)])
        tri.CreateFaceVertexCountsAttr([3])
        tri.CreateFaceVertexIndicesAttr([0, 1, 2])
    path = sheet_stage(tmp_path / "s.usda", edit=edit)
    stage = Usd.Stage.Open(path)
    assert skel.skinned_prim(stage, "/Root/Prop") is None
    assert np.allclose(read.read_skin(stage, "/Root/Prop", 5).points[0], (0.5, -1.0, 1.25))
    ref = _baked_world(path, "/Root/Rigid/Tri", [5])[5]
    got = read.read_skin(Usd.Stage.Open(path), "/Root/Rigid/Tri", 5).points
    assert np.abs(got - ref).max() < 2e-6 and np.abs(got - (np.array([(2, 0, 0)]) + (0.5, -1, 0.25))).max() > 0.1


def test_frames_alone_take_the_animation_range(tmp_path):
    def edit(stage):
        stage.GetRootLayer().ClearStartTimeCode()
        stage.GetRootLayer().ClearEndTimeCode()
    path = sheet_stage(tmp_path / "s.usda", edit=edit)
    r = run(["groom", path, "-o", tmp_path / "fur.usdc", "--frames", "--density", "50"])
    assert r.returncode == 0, r.stderr[-2000:]
    assert "--frames: 1-5 (the skeleton animation's range)" in r.stderr
    layer = Sdf.Layer.FindOrOpen(str(tmp_path / "fur.usdc"))
    assert layer.ListTimeSamplesForPath("/Root/Body/Fur/Part0000.points") == [1.0, 2.0, 3.0, 4.0, 5.0]


def test_root_influences_by_hand():
    # corner 0: joint 0 only; corner 1: joints 1, 2 half each; corner 2: joint 2 only
    vi = np.array([[0, 0], [1, 2], [2, 0]])
    vw = np.array([[1.0, 0.0], [0.5, 0.5], [1.0, 0.0]])
    i, w = skel.root_influences(vi, vw, np.array([[0, 1, 2], [2, 2, 2]]), np.array([[0.5, 0.25, 0.25], [0, 0, 1]]))
    assert i.shape == (2, 3)
    assert i[0].tolist() == [0, 2, 1] and np.allclose(w[0], [0.5, 0.375, 0.125])
    assert i[1, 0] == 2 and np.allclose(w[1], [1, 0, 0])
    # weights are interpolated as they are (UsdSkel does not normalise them either)
    _, w = skel.root_influences(vi, 2 * vw, np.array([[0, 1, 2]]), np.array([[0.5, 0.25, 0.25]]))
    assert np.allclose(w[0], [1.0, 0.75, 0.25])


# --------------------------------------------------------------------------------------------
# bad bindings: one clear line, exit 2, no output


def _anim_extra_joint(stage):
    anim = UsdSkel.Animation(stage.GetPrimAtPath("/Root/Skel/Anim"))
    anim.GetJointsAttr().Set(["A", "A/B", "A/C"])
    anim.GetTranslationsAttr().Set(Vt.Vec3fArray([(0, 0, 0), (1.5, 0, 0), (0, 0, 0)]))
    anim.GetScalesAttr().Set(Vt.Vec3hArray([(1, 1, 1)] * 3))
    rot = anim.GetRotationsAttr()
    for t in rot.GetTimeSamples():
        rot.Set(Vt.QuatfArray(list(rot.Get(t)) + [Gf.Quatf(1)]), t)


def _set(path, name, value):
    def edit(stage):
        stage.GetPrimAtPath(path).GetAttribute(name).Set(value)
    return edit


def _rel(path, name, target):
    def edit(stage):
        stage.GetPrimAtPath(path).GetRelationship(name).SetTargets([target])
    return edit


def _no_skelroot(stage):
    stage.GetPrimAtPath("/Root").SetTypeName("Xform")


def _no_skeleton_rel(stage):
    stage.GetPrimAtPath("/Root/Body/Skin").GetRelationship("skel:skeleton").ClearTargets(True)
    stage.GetPrimAtPath("/Root/Body/Skin").RemoveProperty("skel:skeleton")


BAD = {
    "joint index out of range": (_set("/Root/Body/Skin", "primvars:skel:jointIndices",
                                      Vt.IntArray([0, 1] * 51 + [0, 7])), ["/Root/Body/Skin", "jointIndices", "7",
                                                                          "2 joints"]),
    "missing skeleton": (_rel("/Root/Body/Skin", "skel:skeleton", "/Root/Nope"),
                         ["/Root/Body/Skin", "skel:skeleton", "/Root/Nope", "not a Skeleton"]),
    "missing animation": (_rel("/Root/Skel", "skel:animationSource", "/Root/Skel/Gone"),
                          ["/Root/Skel", "skel:animationSource", "/Root/Skel/Gone", "not a SkelAnimation"]),
    "animation joints the skeleton lacks": (_anim_extra_joint, ["/Root/Skel/Anim", "A/C", "lacks"]),
    "weights of the wrong count": (_set("/Root/Body/Skin", "primvars:skel:jointWeights", Vt.FloatArray([0.5] * 10)),
                                   ["/Root/Body/Skin", "jointWeights", "10", "104"]),
    "influences without a skeleton": (_no_skeleton_rel, ["/Root/Body/Skin", "no skel:skeleton"]),
    "not under a SkelRoot": (_no_skelroot, ["/Root/Body/Skin", "SkelRoot"]),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_binding_is_one_error_line(tmp_path, case):
    edit, words = BAD[case]
    path = sheet_stage(tmp_path / "bad.usda", edit=edit)
    out = tmp_path / "fur.usdc"
    for extra in ([], ["--frames", "1-3"], ["--skel-bind"]):
        r = run(["groom", path, "-o", out, "--density", "50"] + extra)
        one_error_line(r, *words)
        assert not out.exists() and not [p for p in os.listdir(tmp_path) if p.startswith(".")]


def test_skel_bind_refusals(tmp_path, samples_dir):
    r = run(["groom", samples_dir / "hand.usda", "-o", tmp_path / "f.usdc", "--density", "50", "--skel-bind"])
    one_error_line(r, "--skel-bind needs a skin bound to a skeleton", "/Hand/Skin")
    r = run(["groom", samples_dir / SAMPLE, "-o", tmp_path / "f.usdc", "--skel-bind", "--frames", "1-3"])
    one_error_line(r, "--skel-bind", "--frames")
    assert not list(tmp_path.iterdir())


# --------------------------------------------------------------------------------------------
# the Blender sample, through the installed command


@pytest.fixture(scope="module")
def baked(samples_dir):
    return R.baked_stage(samples_dir / SAMPLE, 1, 24)


@pytest.fixture(scope="module")
def shot(samples_dir, tmp_path_factory):
    """The sample's whole animation: time samples (``--frames`` alone) and per-frame layers."""
    out = tmp_path_factory.mktemp("tail")
    ts = run(["groom", samples_dir / SAMPLE, "-o", out / "fur.usdc", "--frames"] + DENSITY)
    assert ts.returncode == 0, ts.stderr[-3000:]
    assert "--frames: 1-24 (the stage's startTimeCode-endTimeCode)" in ts.stderr
    pf = run(["groom", samples_dir / SAMPLE, "-o", out / "cache.usda", "--frames", "1-24",
              "--per-frame-layers", out / "frames", "-q"] + DENSITY)
    assert pf.returncode == 0, pf.stderr[-3000:]
    return out


def _check_acceptance(rows):
    for f, dist, angle, size in rows:
        assert dist < 1e-4, (f, dist)       # root within 1e-4 of the size of its spot
        assert angle < 1.0, (f, angle)      # first segment keeps its angle to the smooth normal


def test_sample_time_samples_follow_bake_skinning(shot, baked):
    rows = R.measure(Usd.Stage.Open(str(shot / "fur.entry.usda")), baked, SKIN, PART, range(1, 25))
    _check_acceptance(rows)
    far = R.world_points(baked, SKIN, 24) - R.world_points(baked, SKIN, 1)
    assert np.linalg.norm(far, axis=1).max() > 1.0  # the tail does bend


def test_sample_clips_follow_bake_skinning_and_equal_time_samples(shot, baked):
    clips = Usd.Stage.Open(str(shot / "cache.usda"))
    _check_acceptance(R.measure(clips, baked, SKIN, PART, range(1, 25)))
    ts = Usd.Stage.Open(str(shot / "fur.entry.usda"))
    for f in (1, 12, 24):
        a = np.asarray(UsdGeom.BasisCurves(clips.GetPrimAtPath(PART)).GetPointsAttr().Get(f))
        b = np.asarray(UsdGeom.BasisCurves(ts.GetPrimAtPath(PART)).GetPointsAttr().Get(f))
        assert np.array_equal(a, b)


def _frame_bytes(folder):
    return {p: (folder / p).read_bytes() for p in sorted(os.listdir(folder)) if p.startswith("frame.")}


def test_sample_chunks_assemble_and_dask_equal_serial(shot, samples_dir, tmp_path):
    serial = _frame_bytes(shot / "frames")
    assert len(serial) == 24
    common = ["groom", samples_dir / SAMPLE, "-o", tmp_path / "c.usda", "--frames", "1-24", "-q"] + DENSITY
    for i in range(2):
        r = run(common + ["--per-frame-layers", tmp_path / "chunks", "--chunk", f"{i}/2"])
        assert r.returncode == 0, r.stderr[-2000:]
    r = run(["assemble", tmp_path / "chunks", "-o", tmp_path / "assembled.usda"])
    assert r.returncode == 0, r.stderr
    assert _frame_bytes(tmp_path / "chunks") == serial
    assert (tmp_path / "chunks" / "bind.usdc").read_bytes() == (shot / "frames" / "bind.usdc").read_bytes()
    pytest.importorskip("dask.distributed")
    r = run(common + ["--per-frame-layers", tmp_path / "dask", "--workers", "2"])
    assert r.returncode == 0, r.stderr[-2000:]
    assert _frame_bytes(tmp_path / "dask") == serial


def test_sample_rest_time_binds_on_the_skinned_pose(samples_dir, baked, tmp_path):
    """``--rest-time T``: the groom is bound on the skin skinned at T (not the bind pose)."""
    r = run(["groom", samples_dir / SAMPLE, "-o", tmp_path / "fur.usdc", "--frames", "10-14", "--rest-time", "12"]
            + DENSITY)
    assert r.returncode == 0, r.stderr[-2000:]
    stage = Usd.Stage.Open(str(tmp_path / "fur.entry.usda"))
    _check_acceptance(R.measure(stage, baked, SKIN, PART, range(10, 15), rest_time=12))
    rest = R.fur_world(stage, PART, Usd.TimeCode.Default())
    at12 = R.fur_world(stage, PART, 12)
    assert np.abs(rest - at12).max() < 1e-5  # the rest pose is frame 12's


def test_sample_without_frames_reports_the_time(samples_dir, tmp_path):
    r = run(["groom", samples_dir / SAMPLE, "-o", tmp_path / "f.usdc"] + DENSITY)
    assert r.returncode == 0, r.stderr[-2000:]
    assert f"{SKIN} is animated and no time was given: read at startTimeCode 1" in r.stderr


def test_sample_skel_bind(samples_dir, baked, tmp_path):
    r = run(["groom", samples_dir / SAMPLE, "-o", tmp_path / "fur.usdc", "--skel-bind"] + DENSITY)
    assert r.returncode == 0, r.stderr[-2000:]
    layer = Sdf.Layer.FindOrOpen(str(tmp_path / "fur.usdc"))
    part_layer = Sdf.Layer.FindOrOpen(str(tmp_path / "fur.parts" / "Fur.part0000.usdc"))
    specs = [(layer.GetPrimAtPath(FUR + "Proxy"), layer.GetPrimAtPath(FUR + "Proxy")),
             (layer.GetPrimAtPath(FUR + "StyleMesh"), layer.GetPrimAtPath(FUR + "StyleMesh")),
             # a part: influences in its own layer, skel:skeleton on the prim holding the payload
             (part_layer.GetPrimAtPath("/" + part_layer.defaultPrim), layer.GetPrimAtPath(PART))]
    for spec, holder in specs:
        assert "SkelBindingAPI" in spec.GetInfo("apiSchemas").prependedItems
        assert list(holder.relationships["skel:skeleton"].targetPathList.explicitItems) == \
            [Sdf.Path("/root/Armature/Armature")]
        idx = spec.attributes["primvars:skel:jointIndices"]
        m = idx.GetInfo("elementSize")
        n = len(spec.attributes["points"].default)
        assert len(idx.default) == m * n == len(spec.attributes["primvars:skel:jointWeights"].default)
        assert "primvars:skel:geomBindTransform" in spec.attributes
        assert not spec.attributes["points"].GetInfo("timeSamples")  # one layer, at rest
    stage = Usd.Stage.Open(str(tmp_path / "fur.entry.usda"))
    assert UsdSkel.Root.Find(stage.GetPrimAtPath(PART))  # under the SkelRoot: UsdSkel skins it
    v = run(["validate", tmp_path / "fur.entry.usda"])  # ours and USD's validators (UsdSkel's among them)
    assert v.returncode == 0 and "0 error(s)" in v.stdout + v.stderr, v.stdout + v.stderr
    fur_baked = R.baked_stage(tmp_path / "fur.entry.usda", 1, 24)
    rows = R.measure(fur_baked, baked, SKIN, PART, range(1, 25))
    worst = max(d for _, d, _, _ in rows)
    assert worst < 0.005, worst            # the documented bound: under 0.5% of the size
    assert worst > 1e-6                    # (it is skinned rigidly per hair, not per frame)
    from fertility_usd.core.closest import closest_points_on_mesh
    size = rows[0][3]
    for f in (12, 24):  # the style mesh stays on the skin too
        sm = R.world_points(fur_baked, FUR + "StyleMesh", f)
        skin = R.skin_at(fur_baked, SKIN, f)
        tri, bary, _ = closest_points_on_mesh(skin.points, skin.triangles, sm)
        on = np.einsum("hk,hkj->hj", bary, skin.points[skin.triangles[tri]])
        assert np.linalg.norm(on - sm, axis=1).max() < 0.005 * size


def _bpy_or_skip():
    try:
        import importlib.util
        found = importlib.util.find_spec("bpy") is not None
    except (ImportError, ValueError):
        found = False
    if not found:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail("bpy is missing: CI installs the interop extra (pip install '.[interop]')")
        pytest.skip("bpy is not installed (pip install '.[interop]')")


def test_blender_importer_leaves_bound_fur_at_rest(samples_dir, tmp_path):
    """What docs/skel.md says Blender 4.5 shows of --skel-bind fur: the skin is skinned (an
    Armature modifier), the curves are not (they stay at the bind pose)."""
    _bpy_or_skip()
    r = run(["groom", samples_dir / SAMPLE, "-o", tmp_path / "fur.usdc", "--skel-bind", "-q"] + DENSITY)
    assert r.returncode == 0, r.stderr[-2000:]
    import json
    b = subprocess.run([sys.executable, os.path.join(os.path.dirname(__file__), "blender_skinned.py"),
                        str(tmp_path / "fur.entry.usda"), "1", "24"], capture_output=True, text=True, timeout=600)
    assert b.returncode == 0, b.stderr[-3000:]
    frames = {d["frame"]: d["objects"] for d in map(json.loads, [ln for ln in b.stdout.splitlines()
                                                                 if ln.startswith("{")])}
    fur = [k for k, v in frames[1].items() if v["type"] == "CURVES"]
    skin = [k for k, v in frames[1].items() if v["type"] == "MESH"]
    assert fur and skin
    assert "ARMATURE" in frames[1][skin[0]]["modifiers"] and not frames[1][fur[0]]["modifiers"]
    moved = np.subtract(frames[24][skin[0]]["first"], frames[1][skin[0]]["first"])
    still = np.subtract(frames[24][fur[0]]["first"], frames[1][fur[0]]["first"])
    assert np.linalg.norm(moved) > 1.0 and np.linalg.norm(still) < 1e-6


def _without_exporter_stamp(data: bytes) -> bytes:
    """The layer's bytes but the exporter's own release in its ``doc`` (``Blender v4.5.17 LTS``):
    the interop extra takes the newest 4.5 patch, which stamps its number and nothing else."""
    return re.sub(rb'doc = "Blender v4\.5\.\d+( LTS)?"', b'doc = "Blender v4.5"', data, count=1)


def test_sample_rebuilds_with_blender(tmp_path, samples_dir):
    """The committed sample is what samples/build_skinned_sample.py makes (Blender 4.5's exporter),
    byte for byte but the patch release in the exporter's stamp."""
    _bpy_or_skip()
    r = subprocess.run([sys.executable, str(samples_dir / "build_skinned_sample.py"), "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    for name in ("tail_skinned.usda", "tail_groomed.usda"):
        made, committed = (tmp_path / name).read_bytes(), (samples_dir / name).read_bytes()
        assert _without_exporter_stamp(made) == _without_exporter_stamp(committed), name


def test_the_stamp_is_all_the_sample_comparison_leaves_out():
    a = b'#usda 1.0\n(\n    doc = "Blender v4.5.17 LTS"\n    upAxis = "Z"\n)\n'
    assert _without_exporter_stamp(a) == _without_exporter_stamp(a.replace(b"4.5.17", b"4.5.18"))
    assert _without_exporter_stamp(a) != _without_exporter_stamp(a.replace(b'"Z"', b'"Y"'))
    assert _without_exporter_stamp(a) != _without_exporter_stamp(a.replace(b"4.5.17", b"5.0.1"))
