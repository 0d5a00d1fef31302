"""Parts: a groom cut into spatially coherent payloads, hair for hair the same fur.

Hand-computed plans, property tests of the plan, and end-to-end runs of the installed command
on the creature sample (its body fur has a Clump: the operator that needs neighbours).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from fertility_usd.core import parts
from installed import exe

pxr = pytest.importorskip("pxr")
from pxr import Usd, UsdGeom  # noqa: E402


# ------------------------------------------------------------------------------------ the plan

def test_plan_by_hand():
    # four triangles along x; triangle 2 has no hairs; 7 hairs, at most 3 per part -> 3 parts of 2, 2, 3
    centroids = np.array([[3.0, 0, 0], [0.0, 0, 0], [2.0, 0, 0], [1.0, 0, 0]])
    counts = np.array([2, 3, 0, 2])
    assert parts.plan_parts(centroids, counts, 7).order.tolist() == [0, 1, 3]   # one part: triangle order
    plan = parts.plan_parts(centroids, counts, 3)
    assert plan.order.tolist() == [1, 3, 0]           # Z-order along x: x = 0, 1, 3
    assert plan.starts.tolist() == [0, 3, 5, 7]
    assert plan.bounds.tolist() == [0, 2, 4, 7]
    got = [tuple(map(list, parts.part_hairs(plan, p))) for p in range(plan.n_parts)]
    assert got == [([1, 1], [0, 1]), ([1, 3], [2, 0]), ([3, 0, 0], [1, 0, 1])]


def test_empty_groom_has_one_empty_part():
    plan = parts.plan_parts(np.zeros((3, 3)), np.zeros(3, np.int64), 10)
    assert plan.n_parts == 1 and plan.total == 0
    tri, j = parts.part_hairs(plan, 0)
    assert tri.size == 0 and j.size == 0


def test_morton_keys_interleave():
    pts = np.array([[0.0, 0, 0], [1.0, 1, 1], [1.0, 0, 0], [0.0, 0, 1], [0.0, 1, 0]])
    k = parts.morton_keys(pts).tolist()
    assert k[0] == 0 and k[1] == (1 << 30) - 1            # 10 bits per axis, interleaved
    assert k[2] == 0b100 * int(parts._SPREAD[1]) * 0 + int(parts._SPREAD[1023]) << 2   # x: the highest bit
    assert k[4] == int(parts._SPREAD[1023]) << 1 and k[3] == int(parts._SPREAD[1023])
    assert int(parts._SPREAD[5]) == 0b1000001                # bits 0 and 2 -> bits 0 and 6


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 40), min_size=1, max_size=60), st.integers(1, 50), st.integers(1, 50),
       st.integers(0, 2 ** 31))
def test_any_split_holds_every_hair_once(counts, n1, n2, seed):
    counts = np.array(counts)
    centroids = np.random.default_rng(seed).random((counts.size, 3))
    seen = []
    for n in (n1, n2):
        plan = parts.plan_parts(centroids, counts, n)
        hairs = [np.stack(parts.part_hairs(plan, p), axis=1) for p in range(plan.n_parts)]
        assert all(h.shape[0] <= n for h in hairs)
        sizes = [h.shape[0] for h in hairs]
        assert max(sizes) - min(sizes) <= 1                      # equal parts, no small last one
        allh = np.concatenate(hairs)
        assert allh.shape[0] == counts.sum()
        key = allh[:, 0] * 1000 + allh[:, 1]
        assert np.unique(key).size == key.size                    # every (triangle, j) once
        assert (np.bincount(allh[:, 0], minlength=counts.size) == counts).all()
        seen.append((plan.n_parts, allh))
    (p1, a), (p2, b) = seen
    if p1 > 1 and p2 > 1:
        assert np.array_equal(a, b)                               # the same order whatever the split
    assert np.array_equal(a[np.lexsort(a.T)], b[np.lexsort(b.T)])  # the same hairs


def test_proxy_mask_by_id_only():
    ids = np.arange(100000)
    m = parts.proxy_mask(ids, 0.1)
    assert 0.09 < m.mean() < 0.11
    assert np.array_equal(parts.proxy_mask(ids[::-1], 0.1), m[::-1])
    assert parts.proxy_share(10_000_000) == pytest.approx(0.01)


# ------------------------------------------------------------------------------------ end to end

def run(args, env=None):
    proc = subprocess.run([exe()] + list(args), capture_output=True, text=True, timeout=600,
                          env=None if env is None else {**os.environ, **env})
    assert proc.returncode == 0, proc.stderr
    return proc


def hairs_by_id(entry, load=Usd.Stage.LoadAll):
    """``{groom path: (ids sorted, points in that order, parts loaded)}`` of a stage."""
    stage = Usd.Stage.Open(str(entry), load)
    out = {}
    for prim in stage.Traverse():
        if prim.IsA(UsdGeom.BasisCurves) and prim.HasAttribute("primvars:fertility:id"):
            ids = np.asarray(prim.GetAttribute("primvars:fertility:id").Get(), np.int64)
            n = np.asarray(prim.GetAttribute("curveVertexCounts").Get())
            pts = np.asarray(prim.GetAttribute("points").Get()).reshape(n.size, -1, 3)
            out.setdefault(str(prim.GetPath().GetParentPath()), []).append((ids, pts))
    res = {}
    for g, lst in out.items():
        ids = np.concatenate([a for a, _ in lst])
        pts = np.concatenate([p for _, p in lst])
        o = np.argsort(ids)
        res[g] = (ids[o], pts[o], len(lst))
    return res


@pytest.fixture(scope="module")
def grooms(tmp_path_factory, samples_dir):
    work = tmp_path_factory.mktemp("parts")
    asset = work / "creature_groomed.usda"
    for name in ("creature_groomed.usda", "creature_head.usda"):  # the groom sublayers the head
        shutil.copy(samples_dir / name, work / name)
    out = {}
    for name, n, threads in (("whole", None, "2"), ("small", "4000", "2"), ("small1", "4000", "1"),
                             ("other", "7777", "2")):
        (work / name).mkdir()
        args = ["groom", str(asset), "-o", str(work / name / "fur.usdc"), "-q"]
        if n:
            args += ["--hairs-per-part", n]
        run(args, env={"FERTILITY_THREADS": threads})
        out[name] = work / name / "fur.entry.usda"
    out["work"] = work
    return out


def test_parts_change_no_hair(grooms):
    whole, small, other = (hairs_by_id(grooms[k]) for k in ("whole", "small", "other"))
    assert set(whole) == {"/Creature/BodyFur", "/Creature/UndercoatFur"}
    for g in whole:
        ids, pts, n = whole[g]
        assert n == 1 and small[g][2] > 3 and other[g][2] > 2
        for split in (small, other):
            assert np.array_equal(split[g][0], ids)          # the same hairs, ids unique across parts
            assert np.array_equal(split[g][1], pts)          # bit for bit (Clump's centres included)


def test_same_bytes_whatever_the_threads(grooms):
    work = grooms["work"]

    def digest(name):
        files = [work / name / "fur.usdc", work / name / "fur.entry.usda"] + sorted((work / name / "fur.parts").iterdir())
        return [hashlib.sha256(f.read_bytes()).hexdigest() for f in files], [f.name for f in files]

    (a, names_a), (b, names_b) = digest("small"), digest("small1")
    assert names_a == names_b and len(names_a) > 8
    assert a == b


def test_layout_and_extents(grooms):
    stage = Usd.Stage.Open(str(grooms["small"]))
    groom = stage.GetPrimAtPath("/Creature/BodyFur")
    assert groom.IsA(UsdGeom.Xform) and groom.GetCustomDataByKey("fertility:parts") == len(groom.GetChildren())
    assert UsdGeom.Imageable(groom).ComputePurpose() == UsdGeom.Tokens.render
    boxes = []
    for part in groom.GetChildren():
        assert part.HasAuthoredPayloads() and part.IsA(UsdGeom.BasisCurves)
        curves = UsdGeom.BasisCurves(part)
        n = len(curves.GetCurveVertexCountsAttr().Get())
        assert n <= 4000 and UsdGeom.Imageable(part).ComputePurpose() == UsdGeom.Tokens.render
        pts = np.asarray(curves.GetPointsAttr().Get())
        ext = np.asarray(curves.GetExtentAttr().Get())
        assert (ext[0] <= pts.min(axis=0)).all() and (ext[1] >= pts.max(axis=0)).all()
        boxes.append(np.prod(ext[1] - ext[0]))
    whole_stage = Usd.Stage.Open(str(grooms["whole"]))
    whole = np.asarray(UsdGeom.BasisCurves(whole_stage.GetPrimAtPath("/Creature/BodyFur/Part0000")).GetExtentAttr().Get())
    assert np.mean(boxes) < 0.6 * np.prod(whole[1] - whole[0])  # spatially coherent: tighter boxes
    proxy = stage.GetPrimAtPath("/Creature/BodyFurProxy")
    assert UsdGeom.Imageable(proxy).ComputePurpose() == UsdGeom.Tokens.proxy
    files = sorted(os.listdir(grooms["work"] / "small" / "fur.parts"))
    assert files[0] == "BodyFur.part0000.usdc" and not any(f.startswith(".") for f in files)


def test_proxy_is_the_same_hairs_whatever_the_split(grooms):
    def proxy_points(entry):
        s = Usd.Stage.Open(str(entry))
        p = np.asarray(UsdGeom.BasisCurves(s.GetPrimAtPath("/Creature/BodyFurProxy")).GetPointsAttr().Get())
        n = len(UsdGeom.BasisCurves(s.GetPrimAtPath("/Creature/BodyFurProxy")).GetCurveVertexCountsAttr().Get())
        rows = p.reshape(n, -1)
        return rows[np.lexsort(rows.T[::-1])]

    a, b = proxy_points(grooms["whole"]), proxy_points(grooms["small"])
    assert a.shape[0] > 100 and np.array_equal(a, b)


def test_validate_and_builtin_validators(grooms):
    from fertility_usd.usd import validators

    proc = run(["validate", str(grooms["small"])])
    assert "0 error(s)" in proc.stdout
    issues = validators.validate_stage(Usd.Stage.Open(str(grooms["small"])), include_builtin=True)
    assert not validators.errors_in(issues), issues


def test_partial_payload_load_is_a_valid_partial_groom(grooms):
    from fertility_usd.usd import validators

    stage = Usd.Stage.Open(str(grooms["small"]), load=Usd.Stage.LoadNone)
    groom = stage.GetPrimAtPath("/Creature/BodyFur")
    names = [c.GetName() for c in groom.GetAllChildren()]  # unloaded prims are not "children" by default
    assert len(names) > 3 and not any(c.IsLoaded() for c in groom.GetAllChildren())
    assert not validators.errors_in(validators.validate_stage(stage, include_builtin=True))
    stage.Load("/Creature/BodyFur/" + names[0])
    stage.Load("/Creature/BodyFur/" + names[2])
    loaded = [c for c in groom.GetAllChildren() if c.IsLoaded()]
    assert [c.GetName() for c in loaded] == [names[0], names[2]]
    assert not validators.errors_in(validators.validate_stage(stage, include_builtin=True))
    whole = hairs_by_id(grooms["whole"])["/Creature/BodyFur"]
    ids = np.concatenate([np.asarray(c.GetAttribute("primvars:fertility:id").Get()) for c in loaded])
    pts = np.concatenate([np.asarray(c.GetAttribute("points").Get()) for c in loaded]).reshape(ids.size, -1, 3)
    rows = np.searchsorted(whole[0], ids)
    assert np.array_equal(whole[0][rows], ids) and np.array_equal(whole[1][rows], pts)
    # inspect reports the parts, loaded or not
    from fertility_usd import inspection

    d = inspection.read_fur(groom)
    assert d["parts"]["count"] == len(names) and d["parts"]["loaded"] == 2 and d["points"].shape[0] == ids.size


def test_inspect_reports_parts(grooms):
    proc = run(["inspect", str(grooms["small"])])
    assert "parts: " in proc.stdout and "at most 4000 hairs each" in proc.stdout
    import json
    data = json.loads(run(["inspect", str(grooms["small"]), "--json"]).stdout)
    fur = {f["path"]: f for f in data["fur"]}
    assert fur["/Creature/BodyFur"]["parts"]["count"] >= 4


def test_regrooming_removes_parts_it_no_longer_has(grooms, tmp_path):
    work = grooms["work"]
    asset = work / "creature_groomed.usda"
    out = tmp_path / "again.usdc"
    run(["groom", str(asset), "-o", str(out), "-q", "--hairs-per-part", "3000"])
    many = sorted(os.listdir(tmp_path / "again.parts"))
    run(["groom", str(asset), "-o", str(out), "-q"])
    assert sorted(os.listdir(tmp_path / "again.parts")) == ["BodyFur.part0000.usdc", "UndercoatFur.part0000.usdc"]
    assert len(many) > 2


def test_a_failed_write_leaves_the_previous_output(grooms, tmp_path):
    from fertility_usd.errors import FertilityError
    from fertility_usd.pipeline import groom

    asset = grooms["work"] / "creature_groomed.usda"
    out = tmp_path / "fur.usdc"
    groom(str(asset), str(out), quiet=True, hairs_per_part=6000)
    before = {p: p.read_bytes() for p in [out, tmp_path / "fur.entry.usda", *sorted((tmp_path / "fur.parts").iterdir())]}
    calls = []

    def failing(path):
        calls.append(path)
        if len(calls) == 5:
            raise FertilityError("no")

    from fertility_usd.usd import write
    from fertility_usd.usd import read
    from fertility_usd import pipeline

    st = Usd.Stage.Open(str(asset))
    setup = pipeline.bind_setup(st, pipeline._requests(st, None, None, {})[0], hairs_per_part=2000)
    writer = write.FurWriter(out, str(asset), read.stage_metadata(st), {}, input_stage=st, validate=failing)
    with pytest.raises(FertilityError):
        try:
            pipeline.write_groom(writer, setup)
            writer.finish()
        except BaseException:
            writer.abort()
            raise
    after = {p: p.read_bytes() for p in [out, tmp_path / "fur.entry.usda", *sorted((tmp_path / "fur.parts").iterdir())]}
    assert after == before
    assert not [f for f in os.listdir(tmp_path) if f.startswith(".")]


def test_bad_hairs_per_part_is_a_usage_error(grooms):
    proc = subprocess.run([exe(), "groom", str(grooms["work"] / "creature_groomed.usda"), "-o",
                           str(grooms["work"] / "x.usdc"), "--hairs-per-part", "0"], capture_output=True, text=True)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "--hairs-per-part" in proc.stderr


def test_two_clumps_after_per_hair_operators_are_the_same_in_any_split(samples_dir):
    """Curl, Clump, Frizz, Clump: a later Clump's centre hairs go through the earlier one."""
    from fertility_usd import pipeline

    stage = Usd.Stage.Open(str(samples_dir / "hand.usda"))
    req = pipeline._requests(stage, None, None, {"density": 2000.0})[0]
    req.gops = [("MeshStyle", {}), ("Curl", {"radius": 0.02, "frequency": 3.0}), ("Clump", {"density": 40.0}),
                ("Frizz", {"amount": 0.05}), ("Clump", {"density": 200.0, "amount": 0.3})]

    def grown(n):
        setup = pipeline.bind_setup(stage, req, hairs_per_part=n)
        got = [(b.roots.ids.copy(), f.points.copy(), f.extra["clump"].copy()) for _, b, f in pipeline.grow_parts(setup)]
        ids = np.concatenate([g[0] for g in got])
        o = np.argsort(ids)
        return setup.n_parts, ids[o], np.concatenate([g[1] for g in got])[o], np.concatenate([g[2] for g in got])[o]

    n1, ids1, pts1, cl1 = grown(0)
    n2, ids2, pts2, cl2 = grown(700)
    assert n1 == 1 and n2 > 3 and ids1.size > 3000
    assert np.array_equal(ids1, ids2) and np.array_equal(cl1, cl2) and (cl1 >= 0).all()
    assert np.array_equal(pts1, pts2)


def test_a_painted_density_gives_the_same_hairs_in_any_split(samples_dir):
    """creature_painted: a density map (and painted parameters) decide which candidates become
    hairs; the parts take the same hairs, hair by hair."""
    from fertility_usd import pipeline

    stage = Usd.Stage.Open(str(samples_dir / "creature_painted.usda"))
    reqs = [r for r in pipeline._requests(stage, None, None, {}) if r.density_map is not None]
    assert reqs, "the sample paints a density"
    req = reqs[0]

    def grown(n):
        setup = pipeline.bind_setup(stage, req, hairs_per_part=n)
        got = [(b.roots.ids.copy(), f.points.copy()) for _, b, f in pipeline.grow_parts(setup)]
        ids = np.concatenate([g[0] for g in got])
        o = np.argsort(ids)
        return setup.n_parts, ids[o], np.concatenate([g[1] for g in got])[o]

    n1, ids1, pts1 = grown(0)
    n2, ids2, pts2 = grown(max(ids1.size // 5, 1))
    assert n1 == 1 and n2 >= 5 and ids1.size > 1000
    assert np.array_equal(ids1, ids2) and np.array_equal(pts1, pts2)
