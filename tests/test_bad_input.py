"""Issue 5, "bad input": every row of the table, through the installed ``fertility-usd`` command.

Each user error must end with exit 2 and exactly one line ``fertility-usd: error: ...`` naming
the rule, the value found and where; never a traceback; no output file (nor temp file) left.
Rows where the tool proceeds check exit 0 and what it reports.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile

import numpy as np
import pytest

from installed import exe  # tests/ is on sys.path under pytest

pxr = pytest.importorskip("pxr")
from pxr import Sdf, Usd, UsdGeom, Vt  # noqa: E402

HAND = "hand.usda"
HEAD = "creature_head.usda"
LOW = ["--density", "50"]


# --------------------------------------------------------------------------------------------
# helpers




def run(args, *, prefix=(), timeout=300):
    return subprocess.run(list(prefix) + [exe()] + [str(a) for a in args], capture_output=True, text=True,
                          timeout=timeout)


def sha(path):
    with open(path, "rb") as fh:
        return hashlib.sha256(fh.read()).hexdigest()


def error_lines(proc):
    return [line for line in proc.stderr.splitlines() if line.startswith("fertility-usd: error")]


def leftovers(folder, keep=()):
    """Files in ``folder`` the tool may have written (fur, entry, temp files, reports)."""
    out = []
    for name in os.listdir(folder):
        if name in keep:
            continue
        if name.endswith((".usdc", ".entry.usda", ".json")) or ".tmp-" in name or name.startswith(".fertility"):
            out.append(name)
    return sorted(out)


def assert_user_error(proc, *fragments, folder=None, keep=()):
    """Exit 2, one error line holding every fragment, no traceback, nothing written."""
    assert proc.returncode == 2, f"exit {proc.returncode}\n{proc.stderr}"
    lines = error_lines(proc)
    assert len(lines) == 1, proc.stderr
    for f in fragments:
        assert f in lines[0], f"{f!r} not in {lines[0]!r}"
    assert "Traceback" not in proc.stderr and "Traceback" not in proc.stdout, proc.stderr
    if folder is not None:
        assert leftovers(folder, keep) == [], proc.stderr
    return lines[0]


def assert_ok(proc, out):
    assert proc.returncode == 0, proc.stderr
    assert not error_lines(proc) and "Traceback" not in proc.stderr
    assert Sdf.Layer.FindOrOpen(str(out)) is not None
    assert [n for n in os.listdir(os.path.dirname(str(out))) if ".tmp-" in n] == []


def copy_sample(samples_dir, folder, name=HAND):
    dst = os.path.join(folder, name)
    shutil.copy(os.path.join(samples_dir, name), dst)
    return dst


def edit_asset(samples_dir, folder, fn, name=HAND, target=None):
    """Copy a sample to ``folder``, apply ``fn(stage)`` and save it; returns the path."""
    path = copy_sample(samples_dir, folder, name) if target is None else target
    if target is not None:
        shutil.copy(os.path.join(samples_dir, name), target)
    stage = Usd.Stage.Open(path)
    fn(stage)
    stage.GetRootLayer().Save()
    return path


def mesh(stage, path="/Hand/Skin"):
    return UsdGeom.Mesh(stage.GetPrimAtPath(path))


def curves(stage, path="/Hand/Guides"):
    return UsdGeom.BasisCurves(stage.GetPrimAtPath(path))


def report_of(folder):
    with open(os.path.join(folder, "report.json")) as fh:
        return json.load(fh)


@pytest.fixture
def work(tmp_path):
    return tmp_path


# --------------------------------------------------------------------------------------------
# row: file missing, unreadable, not USD, composition errors


def test_file_missing(work):
    proc = run(["groom", work / "nope.usda", "-o", work / "fur.usdc"])
    assert_user_error(proc, "nope.usda", "does not exist", folder=work)


def test_input_is_a_folder(work):
    (work / "d.usda").mkdir()
    proc = run(["groom", work / "d.usda", "-o", work / "fur.usdc"])
    assert_user_error(proc, "d.usda", "folder", folder=work)


@pytest.mark.parametrize("content, suffix", [
    ("this is not a usd file {{{\n", ".usda"),
    ("#usda 1.0\ndef Mesh \"Skin\" {\n  point3f[] points = [(0, 0, 0), (1, 0\n", ".usda"),
    (b"PXR-USDC\x00\x07\x00\x00garbage-garbage-garbage" * 4, ".usdc"),
    (b"\x89PNG\r\n\x1a\n not usd at all", ".usd"),
    ("just text", ".txt"),
])
def test_not_usd(work, content, suffix):
    path = work / f"bad{suffix}"
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    proc = run(["groom", path, "-o", work / "fur.usdc"])
    line = assert_user_error(proc, f"bad{suffix}", folder=work, keep=(f"bad{suffix}",))
    assert "not" in line


def test_empty_layer_says_no_mesh(work):
    path = work / "empty.usda"
    path.write_text("#usda 1.0\n")
    proc = run(["groom", path, "-o", work / "fur.usdc"])
    assert_user_error(proc, "empty.usda", "0 Mesh prims", folder=work)


def _as_nobody():
    """Run without the power to ignore file permissions (root keeps its uid, loses DAC override)."""
    if os.geteuid() != 0:
        return ()
    setpriv = shutil.which("setpriv")
    if setpriv is None:
        pytest.skip("running as root without setpriv: permissions cannot be tested")
    caps = "-dac_override,-dac_read_search"
    return (setpriv, f"--inh-caps={caps}", f"--bounding-set={caps}")


@pytest.fixture
def open_folder():
    """A folder any user can enter (tmp_path is private to its owner)."""
    folder = tempfile.mkdtemp(prefix="fertility-perm-")
    os.chmod(folder, 0o777)
    yield folder
    shutil.rmtree(folder, ignore_errors=True)


def test_file_unreadable(open_folder, samples_dir):
    asset = copy_sample(samples_dir, open_folder)
    os.chmod(asset, 0o000)
    proc = run(["groom", asset, "-o", os.path.join(open_folder, "fur.usdc")], prefix=_as_nobody())
    assert_user_error(proc, asset, "not readable", folder=open_folder)


@pytest.mark.parametrize("arc", ["sublayer", "reference", "payload"])
def test_composition_errors_name_the_asset(work, samples_dir, arc):
    copy_sample(samples_dir, work)
    top = work / "top.usda"
    if arc == "sublayer":
        top.write_text('#usda 1.0\n(\n    subLayers = [@./hand.usda@, @./gone_sub.usda@]\n)\n')
        missing = "gone_sub.usda"
    else:
        kind = "references" if arc == "reference" else "payload"
        top.write_text('#usda 1.0\n(\n    subLayers = [@./hand.usda@]\n)\n'
                       f'def Xform "Extra" (\n    {kind} = @./gone_{arc}.usda@\n)\n{{\n}}\n')
        missing = f"gone_{arc}.usda"
    before = sha(top)
    proc = run(["groom", top, "-o", work / "fur.usdc"])
    line = assert_user_error(proc, missing, folder=work)
    assert "does not resolve" in line
    assert sha(top) == before


# --------------------------------------------------------------------------------------------
# row: --skin / --guides missing or of the wrong type


@pytest.mark.parametrize("flag, path, fragments", [
    ("--skin", "/Hand/Nope", ["/Hand/Nope", "no such prim", "Mesh candidates: /Hand/Skin"]),
    ("--skin", "/Hand/Guides", ["/Hand/Guides", "BasisCurves", "not a Mesh", "candidates: /Hand/Skin"]),
    ("--skin", "/Hand", ["/Hand", "Xform", "not a Mesh", "candidates: /Hand/Skin"]),
    ("--skin", "Hand/Skin", ["Hand/Skin", "not an absolute prim path", "/Hand/Skin"]),
    ("--skin", "/Hand/Sk in", ["/Hand/Sk in", "/Hand/Skin"]),
    ("--guides", "/Hand/Nope", ["/Hand/Nope", "no such prim", "BasisCurves candidates: /Hand/Guides"]),
    ("--guides", "/Hand/Skin", ["/Hand/Skin", "is a Mesh prim", "not a BasisCurves", "/Hand/Guides"]),
])
def test_wrong_prim(work, samples_dir, flag, path, fragments):
    asset = copy_sample(samples_dir, work)
    proc = run(["groom", asset, "-o", work / "fur.usdc", flag, path])
    assert_user_error(proc, *fragments, folder=work)


def test_guides_given_twice(work, samples_dir):
    asset = copy_sample(samples_dir, work)
    proc = run(["groom", asset, "-o", work / "fur.usdc", "--guides", "/Hand/Guides", "/Hand/Guides"])
    assert_user_error(proc, "/Hand/Guides", "twice", folder=work)


def test_cannot_guess_between_two_meshes(work, samples_dir):
    def add_mesh(stage):
        UsdGeom.Mesh.Define(stage, "/Hand/Other")
    asset = edit_asset(samples_dir, work, add_mesh)
    proc = run(["groom", asset, "-o", work / "fur.usdc"])
    assert_user_error(proc, "2 Mesh prims", "/Hand/Skin", "/Hand/Other", folder=work)


# --------------------------------------------------------------------------------------------
# row: mesh with no faces, counts that do not add up, indices out of range


def _set_topology(counts=None, indices=None, points=None):
    def fn(stage):
        m = mesh(stage)
        if counts is not None:
            m.GetFaceVertexCountsAttr().Set(Vt.IntArray(counts(list(m.GetFaceVertexCountsAttr().Get()))))
        if indices is not None:
            m.GetFaceVertexIndicesAttr().Set(Vt.IntArray(indices(list(m.GetFaceVertexIndicesAttr().Get()))))
        if points is not None:
            p = np.array(m.GetPointsAttr().Get(), np.float32)
            m.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(points(p)))
    return fn


def _bad_index(i, value):
    def f(idx):
        idx[i] = value
        return idx
    return f


@pytest.mark.parametrize("edit, fragments", [
    (_set_topology(counts=lambda c: [], indices=lambda i: []), ["/Hand/Skin", "no faces"]),
    (_set_topology(counts=lambda c: c[:-1]), ["/Hand/Skin", "add up to", "entries"]),
    (_set_topology(indices=lambda i: i + [0, 1]), ["/Hand/Skin", "add up to", "entries"]),
    (_set_topology(indices=_bad_index(4 * 12 + 1, 9001)), ["/Hand/Skin", "face 12", "9001", "points"]),
    (_set_topology(indices=_bad_index(4 * 3, -1)), ["/Hand/Skin", "face 3", "-1"]),
    (_set_topology(counts=lambda c: [-4] + c[1:]), ["/Hand/Skin", "face 0", "negative"]),
    (_set_topology(counts=lambda c: [2] * 1000, indices=lambda i: i[:2000]),
     ["/Hand/Skin", "no usable faces"]),
    (lambda st: mesh(st).GetPointsAttr().Set(Vt.Vec3fArray()), ["/Hand/Skin"]),
    (lambda st: mesh(st).GetPointsAttr().Block(), ["/Hand/Skin", "no points"]),
])
def test_bad_topology(work, samples_dir, edit, fragments):
    asset = edit_asset(samples_dir, work, edit)
    before = sha(asset)
    proc = run(["groom", asset, "-o", work / "fur.usdc"] + LOW)
    assert_user_error(proc, *fragments, folder=work)
    assert sha(asset) == before


# --------------------------------------------------------------------------------------------
# row: NaN or infinite points in the skin


def _nan_points(p):
    p[7] = np.nan
    p[20, 1] = np.inf
    p[33, 2] = -np.inf
    return p


def test_nan_skin_points(work, samples_dir):
    asset = edit_asset(samples_dir, work, _set_topology(points=_nan_points))
    proc = run(["groom", asset, "-o", work / "fur.usdc"] + LOW)
    assert_user_error(proc, "/Hand/Skin", "3 point(s)", "NaN or infinite", "point index 7", folder=work)


def test_nan_in_transform(work, samples_dir):
    def fn(stage):
        stage.GetPrimAtPath("/Hand").GetAttribute("xformOp:translate").Set((float("nan"), 0.0, 0.0))
    asset = edit_asset(samples_dir, work, fn)
    proc = run(["groom", asset, "-o", work / "fur.usdc"] + LOW)
    assert_user_error(proc, "/Hand/Skin", "NaN or infinite", folder=work)


# --------------------------------------------------------------------------------------------
# row: bad guides are skipped and reported; exit 2 only if none is left


def _break_guides(stage, which=(3, 4, 5, 6)):
    c = curves(stage)
    counts = list(c.GetCurveVertexCountsAttr().Get())
    pts = np.array(c.GetPointsAttr().Get(), np.float32)
    off = np.concatenate([[0], np.cumsum(counts)])
    assert counts[3] == counts[4] == counts[5] == counts[6] == 6
    if 3 in which:
        pts[off[3] + 2] = np.nan                        # NaN point
    if 5 in which:
        pts[off[5]:off[6]] = pts[off[5]]               # zero length
    if 6 in which:
        pts[off[6]:off[7]] += np.float32(25.0)         # far from the skin
    if 4 in which:                                     # a single point
        keep = np.ones(len(pts), bool)
        keep[off[4] + 1:off[5]] = False
        pts = pts[keep]
        counts[4] = 1
    c.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(pts))
    c.GetCurveVertexCountsAttr().Set(Vt.IntArray(counts))
    w = c.GetWidthsAttr()
    if w.HasAuthoredValue():
        w.Block()


def test_bad_guides_skipped_and_reported(work, samples_dir):
    asset = edit_asset(samples_dir, work, _break_guides)
    out = work / "fur.usdc"
    proc = run(["groom", asset, "-o", out, "--report", work / "report.json"] + LOW)
    assert_ok(proc, out)
    err = proc.stderr
    for i, why in [(3, "NaN"), (4, "1 point"), (5, "zero length"), (6, "from the skin")]:
        line = [l for l in err.splitlines() if f"dropped guide {i} " in l]
        assert line and why in line[0], err
    rep = report_of(work)
    dropped = {d["index"]: d for d in rep["guides"]["dropped"]}
    assert set(dropped) == {3, 4, 5, 6}
    assert all(d["prim"] == "/Hand/Guides" for d in dropped.values())
    assert rep["guides"]["used"] == rep["guides"]["count"] - 4
    layer = Usd.Stage.Open(str(out))
    fur = UsdGeom.BasisCurves(layer.GetPrimAtPath("/Hand/Fur/Part0000"))
    gi = np.asarray(fur.GetPrim().GetAttribute("primvars:fertility:guideIndices").Get())
    gw = np.asarray(fur.GetPrim().GetAttribute("primvars:fertility:guideWeights").Get())
    used = gi[gw > 0]
    assert not np.isin(used, [3, 4, 5, 6]).any()


def test_all_guides_bad_is_an_error(work, samples_dir):
    def fn(stage):
        c = curves(stage)
        pts = np.array(c.GetPointsAttr().Get(), np.float32)
        pts[::6] = np.nan
        c.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(pts))
    asset = edit_asset(samples_dir, work, fn)
    proc = run(["groom", asset, "-o", work / "fur.usdc"] + LOW)
    assert_user_error(proc, "no usable guide", "/Hand/Guides", "guide 0", "NaN", folder=work)


def test_all_guides_far_is_an_error(work, samples_dir):
    def fn(stage):
        c = curves(stage)
        pts = np.array(c.GetPointsAttr().Get(), np.float32) + np.float32(100)
        c.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(pts))
    asset = edit_asset(samples_dir, work, fn)
    proc = run(["groom", asset, "-o", work / "fur.usdc"] + LOW)
    assert_user_error(proc, "no usable guide", "guide 0", "from the skin", folder=work)


def test_guides_with_no_curves(work, samples_dir):
    def fn(stage):
        c = curves(stage)
        c.GetPointsAttr().Set(Vt.Vec3fArray())
        c.GetCurveVertexCountsAttr().Set(Vt.IntArray())
        c.GetPrim().RemoveProperty("primvars:part")
        c.GetWidthsAttr().Block()
    asset = edit_asset(samples_dir, work, fn)
    proc = run(["groom", asset, "-o", work / "fur.usdc"] + LOW)
    assert_user_error(proc, "/Hand/Guides", folder=work)


@pytest.mark.parametrize("edit, fragments", [
    (lambda st: curves(st).GetCurveVertexCountsAttr().Set(Vt.IntArray([6] * 10)),
     ["/Hand/Guides", "add up to 60", "points"]),
    (lambda st: curves(st).GetCurveVertexCountsAttr().Set(Vt.IntArray([-6] + [6] * 188)),
     ["/Hand/Guides", "curve 0", "negative"]),
])
def test_guide_counts_that_do_not_add_up(work, samples_dir, edit, fragments):
    asset = edit_asset(samples_dir, work, edit)
    proc = run(["groom", asset, "-o", work / "fur.usdc"] + LOW)
    assert_user_error(proc, *fragments, folder=work)


# --------------------------------------------------------------------------------------------
# row: degenerate faces, duplicate points, non-manifold edges, inconsistent winding: proceeds


def _sloppy_mesh(stage):
    m = mesh(stage)
    counts = list(m.GetFaceVertexCountsAttr().Get())
    idx = list(m.GetFaceVertexIndicesAttr().Get())
    pts = np.array(m.GetPointsAttr().Get(), np.float32)
    # degenerate: face 0 collapsed onto one edge (zero area); face 1 with 2 corners
    a, b = idx[0], idx[1]
    idx[0:4] = [a, b, b, a]
    counts[1] = 2
    del idx[4 + 2:4 + 4]
    # inconsistent winding: face 10 reversed
    s = sum(counts[:10])
    idx[s:s + 4] = idx[s:s + 4][::-1]
    # duplicate points: two copies of point 0 appended, not used by any face
    pts = np.concatenate([pts, pts[:1], pts[:1]])
    # non-manifold edge: a third face on the edge of face 20's first two corners
    s = sum(counts[:20])
    e0, e1 = idx[s], idx[s + 1]
    pts = np.concatenate([pts, [pts[e0] + np.float32(0.001) * (pts[idx[s + 2]] - pts[e0])]])
    counts.append(3)
    idx += [e0, e1, len(pts) - 1]
    m.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(pts))
    m.GetFaceVertexCountsAttr().Set(Vt.IntArray(counts))
    m.GetFaceVertexIndicesAttr().Set(Vt.IntArray(idx))
    for name in ("primvars:st", "primvars:part", "primvars:density"):
        m.GetPrim().RemoveProperty(name)


def test_sloppy_mesh_proceeds_and_counts_are_reported(work, samples_dir):
    asset = edit_asset(samples_dir, work, _sloppy_mesh)
    out = work / "fur.usdc"
    proc = run(["groom", asset, "-o", out, "--report", work / "report.json"] + LOW)
    assert_ok(proc, out)
    skin = report_of(work)["grooms"][0]["skin"]
    assert skin["skipped_faces"] == 1
    assert skin["degenerate_triangles"] >= 2
    assert skin["duplicate_points"] == 2
    assert skin["non_manifold_edges"] >= 1  # the added face (and the collapsed face 0's edge)
    assert skin["inconsistent_winding_edges"] >= 1
    assert "duplicate" in proc.stderr and "non-manifold" in proc.stderr


def test_clean_mesh_reports_zero_counts(work, samples_dir):
    asset = copy_sample(samples_dir, work)
    proc = run(["groom", asset, "-o", work / "fur.usdc", "--report", work / "report.json"] + LOW)
    assert proc.returncode == 0, proc.stderr
    skin = report_of(work)["grooms"][0]["skin"]
    assert skin["duplicate_points"] == 0 and skin["non_manifold_edges"] == 0
    assert skin["inconsistent_winding_edges"] == 0 and skin["degenerate_triangles"] == 0


# --------------------------------------------------------------------------------------------
# row: a skin island with no guide


def test_island_without_guides_bald_by_default_or_nearest(work, samples_dir):
    asset = copy_sample(samples_dir, work, HEAD)
    out = work / "fur.usdc"
    proc = run(["groom", asset, "-o", out, "--report", work / "report.json"] + LOW)
    assert_ok(proc, out)
    assert "1 without guides: bald" in proc.stderr
    rep = report_of(work)
    assert rep["style_mesh"]["islands_without_guides"] == 1
    bald = rep["fur"]["bald_on_islands_without_guides"]
    assert bald > 0
    n_bald = rep["fur"]["count"]
    proc = run(["groom", asset, "-o", out, "--report", work / "report.json", "--islands", "nearest"] + LOW)
    assert_ok(proc, out)
    rep = report_of(work)
    assert rep["fur"]["bald_on_islands_without_guides"] == 0
    assert rep["fur"]["count"] == n_bald + bald


# --------------------------------------------------------------------------------------------
# row: time-sampled skin with no --time


def _animate(start=None):
    def fn(stage):
        m = mesh(stage)
        attr = m.GetPointsAttr()
        p = np.array(attr.Get(), np.float32)
        attr.Clear()
        for t, shift in ((3.0, 0.0), (7.0, 0.01)):
            attr.Set(Vt.Vec3fArray.FromNumpy(p + np.float32(shift)), t)
        if start is not None:
            stage.SetStartTimeCode(start)
            stage.SetEndTimeCode(10)
    return fn


def test_time_sampled_skin_says_which_time(work, samples_dir):
    asset = edit_asset(samples_dir, work, _animate())
    out = work / "fur.usdc"
    proc = run(["groom", asset, "-o", out, "--report", work / "report.json"] + LOW)
    assert_ok(proc, out)
    assert "/Hand/Skin is animated and no time was given: read at its first time sample 3" in proc.stderr
    assert report_of(work)["grooms"][0]["time"] == 3.0


def test_time_sampled_skin_uses_start_time_code(work, samples_dir):
    asset = edit_asset(samples_dir, work, _animate(start=5))
    proc = run(["groom", asset, "-o", work / "fur.usdc"] + LOW)
    assert proc.returncode == 0, proc.stderr
    assert "read at startTimeCode 5" in proc.stderr


def test_time_given_is_used_silently(work, samples_dir):
    asset = edit_asset(samples_dir, work, _animate())
    proc = run(["groom", asset, "-o", work / "fur.usdc", "--time", "7", "--report", work / "report.json"] + LOW)
    assert proc.returncode == 0, proc.stderr
    assert "animated" not in proc.stderr
    assert report_of(work)["grooms"][0]["time"] == 7.0


# --------------------------------------------------------------------------------------------
# row: prims under an unloaded payload, instance proxies


def test_payload_is_loaded(work, samples_dir):
    copy_sample(samples_dir, work)
    top = work / "top.usda"
    top.write_text('#usda 1.0\n(\n    defaultPrim = "Hand"\n)\n'
                   'def Xform "Hand" (\n    payload = @./hand.usda@</Hand>\n)\n{\n}\n')
    out = work / "fur.usdc"
    proc = run(["groom", top, "-o", out] + LOW)
    assert_ok(proc, out)
    assert Usd.Stage.Open(str(work / "fur.entry.usda")).GetPrimAtPath("/Hand/Fur")


def test_payload_that_does_not_resolve(work, samples_dir):
    top = work / "top.usda"
    top.write_text('#usda 1.0\ndef Xform "Hand" (\n    payload = @./not_here.usda@</Hand>\n)\n{\n}\n')
    proc = run(["groom", top, "-o", work / "fur.usdc"] + LOW)
    assert_user_error(proc, "payload", "not_here.usda", "does not resolve", folder=work)


def _instanced(work, samples_dir):
    copy_sample(samples_dir, work)
    top = work / "top.usda"
    top.write_text('#usda 1.0\n'
                   'def Xform "A" (\n    instanceable = true\n    references = @./hand.usda@</Hand>\n)\n{\n}\n'
                   'def Xform "B" (\n    instanceable = true\n    references = @./hand.usda@</Hand>\n)\n{\n}\n')
    return top


def test_instance_proxy_named(work, samples_dir):
    top = _instanced(work, samples_dir)
    proc = run(["groom", top, "-o", work / "fur.usdc", "--skin", "/A/Skin", "--guides", "/A/Guides"] + LOW)
    assert_user_error(proc, "/A/Skin", "instance /A", "non-instanceable", folder=work, keep=("hand.usda",))


def test_only_instances_says_what_blocked(work, samples_dir):
    top = _instanced(work, samples_dir)
    proc = run(["groom", top, "-o", work / "fur.usdc"] + LOW)
    assert_user_error(proc, "0 Mesh prims", folder=work)
    assert "instanced prim(s)" in proc.stderr and "/A" in proc.stderr


# --------------------------------------------------------------------------------------------
# row: density <= 0, fewer than 2 points per curve, unknown GOP or parameter


@pytest.mark.parametrize("flags, fragments", [
    (["--density", "0"], ["--density", "> 0", "0"]),
    (["--density", "-5"], ["--density", "> 0", "-5"]),
    (["--density", "nan"], ["--density", "nan"]),
    (["--density", "inf"], ["--density", "inf"]),
    (["--density", "lots"], ["--density", "lots"]),
    (["--cvs", "1"], ["--cvs", ">= 2", "1"]),
    (["--cvs", "0"], ["--cvs", ">= 2", "0"]),
    (["--cvs", "-3"], ["--cvs", ">= 2", "-3"]),
    (["--curve-type", "nurbs"], ["--curve-type", "nurbs", "cubic", "linear"]),
    (["--islands", "sea"], ["--islands", "sea", "bald", "nearest"]),
    (["--time", "yesterday"], ["--time", "yesterday"]),
    (["--seed", "1.5"], ["--seed", "1.5"]),
    (["--frobnicate"], ["--frobnicate"]),
])
def test_bad_flags(work, samples_dir, flags, fragments):
    asset = copy_sample(samples_dir, work)
    proc = run(["groom", asset, "-o", work / "fur.usdc"] + flags)
    assert_user_error(proc, *fragments, folder=work)


def test_huge_density_is_refused_before_running_out_of_memory(work, samples_dir):
    asset = copy_sample(samples_dir, work)
    proc = run(["groom", asset, "-o", work / "fur.usdc", "--density", "1e15"])
    assert_user_error(proc, "density", "hairs", folder=work)


def _groom_prim(body, gop=None):
    def fn(stage):
        text = ('def FertilityGroom "Groom"\n{\n    rel fertility:skin = </Hand/Skin>\n'
                '    rel fertility:guides = [</Hand/Guides>]\n    float fertility:density = 50\n'
                + body + (gop or "") + '}\n')
        layer = Sdf.Layer.CreateAnonymous(".usda")
        layer.ImportFromString('#usda 1.0\ndef Scope "Grooms"\n{\n' + text + '}\n')
        stage.GetRootLayer().TransferContent(_merged(stage.GetRootLayer(), layer))
    return fn


def _merged(base, extra):
    out = Sdf.Layer.CreateAnonymous(".usda")
    out.TransferContent(base)
    Sdf.CopySpec(extra, "/Grooms", out, "/Grooms")
    return out


@pytest.mark.parametrize("body, gop, fragments", [
    ("", '    def FertilityCurlGop "Curl"\n    {\n        float fertility:bogus = 1\n    }\n',
     ["Curl", "unknown parameter 'bogus'", "radius", "frequency"]),
    ("", '    def FertilityCurlGop "Curl"\n    {\n        float fertility:radius = -1\n    }\n',
     ["Curl", "radius", "-1"]),
    ("", '    def FertilityWidthGop "W"\n    {\n        float fertility:root = -0.5\n    }\n',
     ["Width", "root", "-0.5"]),
    ('    float fertility:density = -2\n', None, ["/Grooms/Groom", "density", "-2"]),
    ('    int fertility:pointsPerCurve = 1\n', None, ["/Grooms/Groom", "pointsPerCurve", "1", "at least 2"]),
    ('    token fertility:curveType = "nurbs"\n', None, ["nurbs", "cubic", "linear"]),
])
def test_bad_groom_prim(work, samples_dir, body, gop, fragments):
    density = "float fertility:density = -2" in body
    asset = edit_asset(samples_dir, work, _groom_prim("" if density else body, gop))
    if density:  # the prim already authors a density: change it
        stage = Usd.Stage.Open(asset)
        stage.GetPrimAtPath("/Grooms/Groom").GetAttribute("fertility:density").Set(-2.0)
        stage.GetRootLayer().Save()
    proc = run(["groom", asset, "-o", work / "fur.usdc"])
    assert_user_error(proc, *fragments, folder=work)


def test_unknown_gop_type_is_named(work, samples_dir):
    asset = edit_asset(samples_dir, work, _groom_prim(
        "", '    def FertilityBogusGop "Bogus"\n    {\n    }\n'))
    proc = run(["groom", asset, "-o", work / "fur.usdc"])
    assert_user_error(proc, "/Grooms/Groom/Bogus", "FertilityBogusGop", "FertilityCurlGop", folder=work)


# --------------------------------------------------------------------------------------------
# row: output folder missing or read-only, output path equal to the input


def test_output_folder_missing(work, samples_dir):
    asset = copy_sample(samples_dir, work)
    proc = run(["groom", asset, "-o", work / "nofolder" / "fur.usdc"] + LOW)
    assert_user_error(proc, "nofolder", "does not exist", folder=work)
    assert not (work / "nofolder").exists()


def test_output_folder_read_only(open_folder, samples_dir):
    asset = copy_sample(samples_dir, open_folder)
    ro = os.path.join(open_folder, "ro")
    os.mkdir(ro)
    os.chmod(ro, 0o555)
    proc = run(["groom", asset, "-o", os.path.join(ro, "fur.usdc")] + LOW, prefix=_as_nobody())
    assert_user_error(proc, "ro", "read-only", folder=ro)


def test_output_on_a_read_only_file_system(work, samples_dir):
    if not os.path.isdir("/proc/self"):
        pytest.skip("no /proc")
    asset = copy_sample(samples_dir, work)
    proc = run(["groom", asset, "-o", "/proc/fur.usdc"] + LOW)
    assert_user_error(proc, "/proc", "read-only")


@pytest.mark.parametrize("case", ["same", "entry", "sublayer", "symlink"])
def test_output_equal_to_the_input(work, samples_dir, case):
    asset = copy_sample(samples_dir, work)
    if case == "same":
        target, inp = asset, asset
        folder_keep = ()
    elif case == "entry":  # fur.usda's entry layer would be x.entry.usda == the input
        inp = os.path.join(work, "x.entry.usda")
        shutil.move(asset, inp)
        target = os.path.join(work, "x.usda")
        folder_keep = ("x.entry.usda",)
    elif case == "sublayer":
        inp = os.path.join(work, "top.usda")
        with open(inp, "w") as fh:
            fh.write('#usda 1.0\n(\n    subLayers = [@./hand.usda@]\n)\n')
        target = asset
        folder_keep = ()
    else:
        link = os.path.join(work, "link.usda")
        os.symlink(asset, link)
        target, inp = link, asset
        folder_keep = ()
    before = sha(inp)
    proc = run(["groom", inp, "-o", target] + LOW)
    assert_user_error(proc, "overwrite", folder=work, keep=folder_keep)
    assert sha(inp) == before
    if os.path.exists(asset):
        assert sha(asset) == sha(os.path.join(samples_dir, HAND))


@pytest.mark.parametrize("name, fragment", [("fur.abc", ".abc"), ("fur", "no extension"),
                                            ("fur.entry.usda", "entry")])
def test_output_name_refused(work, samples_dir, name, fragment):
    asset = copy_sample(samples_dir, work)
    proc = run(["groom", asset, "-o", work / name] + LOW)
    assert_user_error(proc, fragment, folder=work)


def test_output_is_a_folder(work, samples_dir):
    asset = copy_sample(samples_dir, work)
    (work / "fur.usdc").mkdir()
    proc = run(["groom", asset, "-o", work / "fur.usdc"] + LOW)
    assert_user_error(proc, "fur.usdc", "folder")


def test_report_folder_missing_leaves_no_layer(work, samples_dir):
    asset = copy_sample(samples_dir, work)
    proc = run(["groom", asset, "-o", work / "fur.usdc", "--report", work / "no" / "r.json"] + LOW)
    assert_user_error(proc, "--report", "does not exist", folder=work)


def test_error_keeps_the_previous_output(work, samples_dir):
    asset = copy_sample(samples_dir, work)
    out = work / "fur.usdc"
    proc = run(["groom", asset, "-o", out] + LOW)
    assert proc.returncode == 0, proc.stderr
    before = sha(out), sha(work / "fur.entry.usda")
    proc = run(["groom", asset, "-o", out, "--skin", "/Hand/Guides"] + LOW)
    assert_user_error(proc, "/Hand/Guides", folder=work, keep=("fur.usdc", "fur.entry.usda"))
    assert (sha(out), sha(work / "fur.entry.usda")) == before


def test_rerun_is_idempotent_and_parallel_runs_do_not_interfere(work, samples_dir):
    asset = copy_sample(samples_dir, work)
    before = sha(asset)
    procs = [subprocess.Popen([exe(), "groom", asset, "-o", str(work / f"fur{i}.usdc"), "--seed", "3", "-q"] + LOW,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for i in range(4)]
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    # each fur layer names its own parts folder: the parts are the same bytes
    digests = {sha(work / f"fur{i}.parts" / "Fur.part0000.usdc") for i in range(4)}
    assert len(digests) == 1
    first = sha(work / "fur0.usdc")
    proc = run(["groom", asset, "-o", work / "fur0.usdc", "--seed", "3", "-q"] + LOW)
    assert proc.returncode == 0 and sha(work / "fur0.parts" / "Fur.part0000.usdc") in digests
    assert sha(work / "fur0.usdc") == first
    assert sha(asset) == before
    assert [n for n in os.listdir(work) if ".tmp-" in n] == []


# --------------------------------------------------------------------------------------------
# row: an asset far larger than memory allows at once (peak RSS of a ~1M hair groom)


@pytest.mark.slow
def test_million_hairs_peak_rss(work, samples_dir):
    asset = copy_sample(samples_dir, work, HEAD)
    code = ("import resource, sys\nfrom fertility_usd.pipeline import groom\n"
            f"r = groom({asset!r}, {str(work / 'fur.usdc')!r}, density=float(sys.argv[1]), quiet=True)\n"
            "print(r['fur']['count'], resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\n")
    proc = subprocess.run([sys.executable, "-c", code, "75000"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    hairs, rss_kb = map(int, proc.stdout.split())
    print(f"\n{hairs} hairs: peak RSS {rss_kb / 1024:.0f} MiB")
    assert hairs > 900_000  # measured: 984702 hairs, 673 MiB peak RSS
    assert rss_kb < 6 * 1024 * 1024
