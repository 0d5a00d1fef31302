"""GroomSession: after any sequence of edits the fur is, bit for bit, what a fresh groom writes."""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import session_stage as ss
from fertility_usd.errors import InputError
from fertility_usd.pipeline import groom
from fertility_usd.session import GroomSession


def _points_attr(stage):
    from pxr import UsdGeom

    return UsdGeom.BasisCurves(stage.GetPrimAtPath("/Ball/Guides")).GetPointsAttr()


def _same_as_fresh(session, folder, tag):
    """The session's layer bytes against a fresh groom of the session's (edited) stage."""
    a, b = os.path.join(folder, "s" + tag), os.path.join(folder, "g" + tag)
    os.makedirs(a, exist_ok=True)
    os.makedirs(b, exist_ok=True)
    session.write(os.path.join(a, "fur.usdc"))
    groom(session.stage, os.path.join(b, "fur.usdc"), quiet=True)
    return _same_files(a, b)


def _files(folder):
    """Every file under ``folder`` (the fur layer, its entry layer, its part layers): path -> bytes."""
    out = {}
    for root, _, names in os.walk(folder):
        for n in names:
            p = os.path.join(root, n)
            with open(p, "rb") as f:
                out[os.path.relpath(p, folder)] = f.read()
    return out


def _same_files(a, b):
    fa, fb = _files(a), _files(b)
    assert any(k.endswith(".part0000.usdc") for k in fa), sorted(fa)  # the hairs are in the part layers
    return fa == fb


@pytest.fixture(scope="module")
def asset(tmp_path_factory):
    folder = tmp_path_factory.mktemp("session")
    path, curves = ss.build(str(folder), n=8, guides=30, density=900.0, points=6)
    return path, curves


def _tangent_step(curves, g, size, rng):
    n = curves[g, 0] / np.linalg.norm(curves[g, 0])
    d = np.cross(n, rng.normal(size=3))
    return size * d / np.linalg.norm(d)


EDITS = st.lists(st.tuples(st.sampled_from(["shape", "root", "add", "delete", "param", "shape+param"]),
                           st.integers(0, 2**31 - 1)), min_size=1, max_size=4)

PARAMS = [("Clump", "amount", 0.0, 1.0), ("Clump", "profile", 0.5, 3.0), ("Clump", "density", 5.0, 80.0),
          ("Curl", "radius", 0.0, 0.02), ("Frizz", "amount", 0.0, 0.2), ("Length", "scale", 0.5, 1.5),
          ("Width", "root", 0.001, 0.004)]


def _edit(stage, curves, kind, seed):
    rng = np.random.default_rng(seed)
    c = curves.copy()
    if kind in ("shape", "shape+param"):
        for g in rng.choice(len(c), size=min(len(c), int(rng.integers(1, 4))), replace=False):
            c[g, 1:] += rng.normal(scale=0.02, size=c[g, 1:].shape)
    if kind == "root":
        g = int(rng.integers(len(c)))
        c[g] += _tangent_step(c, g, rng.uniform(0.02, 0.3), rng)
    if kind == "add":
        p = rng.normal(size=3)
        p /= np.linalg.norm(p)
        at = int(rng.integers(len(c) + 1))
        c = np.insert(c, at, ss.guide_curves(p[None], c.shape[1])[0], axis=0)
    if kind == "delete" and len(c) > 8:
        c = np.delete(c, int(rng.integers(len(c))), axis=0)
    if kind in ("param", "shape+param"):
        op, name, lo, hi = PARAMS[int(rng.integers(len(PARAMS)))]
        stage.GetPrimAtPath(f"/Ball/Groom/{op}").GetAttribute(f"fertility:{name}").Set(float(rng.uniform(lo, hi)))
    if c.shape != curves.shape or not np.array_equal(c, curves):
        ss.set_guides(stage, "/Ball/Guides", c)
    return c


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(edits=EDITS)
def test_random_edit_sequences_equal_fresh_grooms(asset, tmp_path_factory, edits):
    from fertility_usd.core import style_mesh

    path, curves = asset
    folder = str(tmp_path_factory.mktemp("edits"))
    share = style_mesh.LOCAL_SHARE
    style_mesh.LOCAL_SHARE = 1.0  # a small skin: let the straightening and cells run locally too
    session = GroomSession(path)
    try:
        for k, (kind, seed) in enumerate(edits):
            curves = _edit(session.stage, curves, kind, seed)
            session.update()
            assert _same_as_fresh(session, folder, str(k)), (kind, seed)
            _index_is_fresh(session)
    finally:
        style_mesh.LOCAL_SHARE = share
        session.close()


def _index_is_fresh(session):
    """The guide -> hairs index the session keeps holds what a fresh one holds (as sets per guide)."""
    g = session._grooms[0]
    order, start = g.guide_order.copy(), g.guide_start.copy()
    session._index_guides(g)
    assert np.array_equal(start, g.guide_start)
    for k in range(start.size - 1):
        assert np.array_equal(np.sort(order[start[k]:start[k + 1]]), np.sort(g.guide_order[start[k]:start[k + 1]]))


def test_shape_edit_recomputes_only_the_hairs_of_those_guides(asset, tmp_path):
    path, curves = asset
    session = GroomSession(path)
    H = session.fur().count
    c = curves.copy()
    c[4, 2:] += 0.03
    ss.set_guides(session.stage, "/Ball/Guides", c)
    report = session.update()
    b = session.binding()
    named = np.any(b.guide_indices == 4, axis=1).sum()
    # core.curves.resample sums arc lengths over all guides at once, so a later guide's shape
    # may change in its last bits too: those guides' hairs are grown again, as a fresh groom has them
    (line,) = report["changes"]
    assert line.endswith("guide shape(s) changed") and int(line.split()[1]) <= 5
    assert named <= report["hairs"] < H
    assert session.update()["hairs"] == 0  # nothing pending
    assert _same_as_fresh(session, str(tmp_path), "x")


def test_a_parameter_edit_reruns_from_after_mesh_style(asset, tmp_path):
    path, _ = asset
    session = GroomSession(path)
    session.stage.GetPrimAtPath("/Ball/Groom/Frizz").GetAttribute("fertility:amount").Set(0.15)
    report = session.update()
    assert any("the points after MeshStyle kept" in line for line in report["changes"])
    assert _same_as_fresh(session, str(tmp_path), "p")


def test_a_broken_edit_raises_and_keeps_the_last_fur(asset, tmp_path):
    from pxr import Vt

    path, curves = asset
    session = GroomSession(path)
    before = session.fur().points.copy()
    _points_attr(session.stage).Set(Vt.Vec3fArray.FromNumpy(curves.reshape(-1, 3)[:-1].astype(np.float32)))
    with pytest.raises(InputError, match="curveVertexCounts"):
        session.update()
    assert np.array_equal(session.fur().points, before)
    c = curves.copy()
    c[2, 3:] += 0.05
    ss.set_guides(session.stage, "/Ball/Guides", c)   # fixed: the next update follows
    assert session.update()["hairs"] > 0
    assert _same_as_fresh(session, str(tmp_path), "b")


def test_cubic_fur_and_a_second_groom_follow_too(tmp_path):
    """A cubic groom (written in the default curve form) and flag overrides, through a few edits."""
    path, curves = ss.build(str(tmp_path), n=8, guides=25, density=700.0, points=5, curve_type="cubic")
    session = GroomSession(path, seed=11, cvs=7)
    c = curves.copy()
    c[3, 2:] += 0.02
    ss.set_guides(session.stage, "/Ball/Guides", c)
    session.update()
    c[6] += np.array([0.02, -0.01, 0.0])
    ss.set_guides(session.stage, "/Ball/Guides", c)
    session.update()
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    session.write(str(a / "fur.usdc"))
    groom(session.stage, str(b / "fur.usdc"), seed=11, cvs=7, quiet=True)
    assert _same_files(str(a), str(b))


def test_writes_between_edits_leave_the_cubic_fur_as_it_was(tmp_path):
    """A write makes the layer's curve form inside the fur's own points buffer (no copy of every
    point), then the fur again: the session's points keep their bytes across a write, edits and
    writes after it still equal fresh grooms, and a fur handed out before a rebind stays readable."""
    from fertility_usd.usd import write

    path, curves = ss.build(str(tmp_path), n=8, guides=25, density=700.0, points=5, curve_type="cubic")
    session = GroomSession(path)
    g = session._grooms[0]
    assert g.points_buffer is not None and write.is_front_of(g.points_buffer, session.fur().points)
    before = session.fur().points.copy()
    assert _same_as_fresh(session, str(tmp_path), "w1")
    assert session.fur().points.tobytes() == before.tobytes()
    c = curves.copy()
    c[3, 2:] += 0.02  # shapes: some hairs grown again in place
    ss.set_guides(session.stage, "/Ball/Guides", c)
    session.update()
    assert _same_as_fresh(session, str(tmp_path), "w2")
    c[6] += np.array([0.02, -0.01, 0.0])  # a root: the style mesh made again
    ss.set_guides(session.stage, "/Ball/Guides", c)
    session.update()
    assert _same_as_fresh(session, str(tmp_path), "w3")
    held = session.fur()
    kept = held.points.copy()
    attr = session.stage.GetPrimAtPath("/Ball/Groom").GetAttribute("fertility:density")
    attr.Set(float(attr.Get()) * 1.3)  # other hairs: bound and grown again, into a new buffer
    session.update()
    assert session._grooms[0].points_buffer is not g.points_buffer or session._grooms[0] is not g
    import gc

    del g
    gc.collect()
    assert held.points.tobytes() == kept.tobytes()
    assert _same_as_fresh(session, str(tmp_path), "w4")


def test_cubic_guides_moving_a_second_control_point_moves_the_root(tmp_path):
    """A B-spline guide starts between its first control points: editing the second one is a
    root edit, which the session must see as one (as a fresh groom does)."""
    path, curves = ss.build(str(tmp_path), n=8, guides=25, density=700.0, points=6, guide_basis="bspline")
    session = GroomSession(path)
    c = curves.copy()
    c[4, 1] += np.array([0.03, 0.02, 0.0])
    ss.set_guides(session.stage, "/Ball/Guides", c, "bspline")
    report = session.update()
    assert any("guide roots changed" in line for line in report["changes"])
    assert _same_as_fresh(session, str(tmp_path), "c1")
    c[9, 3:] += 0.02  # later points only: a shape edit
    ss.set_guides(session.stage, "/Ball/Guides", c, "bspline")
    assert any("shape" in line for line in session.update()["changes"])
    assert _same_as_fresh(session, str(tmp_path), "c2")


def test_samples_with_two_grooms_and_painted_maps(samples_dir, tmp_path):
    """The bundled grooms (body fur and undercoat on one skin; a groom painted with maps) follow a
    shape edit and a root move of their guides, byte for byte."""
    from pxr import UsdGeom, Vt

    for name in ("creature_groomed.usda", "creature_painted.usda"):
        session = GroomSession(str(samples_dir / name))
        curves = UsdGeom.BasisCurves(session.stage.GetPrimAtPath(session.requests[0].guides[0]))
        pts = np.asarray(curves.GetPointsAttr().Get(), np.float64)
        counts = np.asarray(curves.GetCurveVertexCountsAttr().Get())
        off = np.cumsum(counts) - counts
        for g in (3, 17):
            pts[off[g] + 2:off[g] + counts[g]] += 0.01
        curves.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(pts.astype(np.float32)))
        session.update()
        assert _same_as_fresh(session, str(tmp_path), name + "1")
        pts[off[5]:off[5] + counts[5]] += np.array([0.005, 0.0, 0.003])
        curves.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(pts.astype(np.float32)))
        assert any("guide roots changed" in line for line in session.update()["changes"])
        assert _same_as_fresh(session, str(tmp_path), name + "2")


def test_a_groom_in_several_parts_is_refused(asset, tmp_path):
    """A session follows grooms of one part: more hairs than one part holds is a usage error
    naming the groom and its parts, at the binding and at an update that makes the groom grow
    past one part (the session keeps its last good fur, still a fresh groom's)."""
    from fertility_usd.errors import UsageError

    path, curves = asset
    with pytest.raises(UsageError, match=r"groom 'Fur': \d+ hairs make \d+ parts of at most 100; .*one part only"):
        GroomSession(path, hairs_per_part=100)
    session = GroomSession(path, hairs_per_part=20000)
    try:
        H = session.fur().count
        assert 0 < H <= 20000
        attr = session.stage.GetPrimAtPath("/Ball/Groom").GetAttribute("fertility:density")
        attr.Set(float(attr.Get()) * 40000.0 / H)  # about 40000 hairs: two parts
        with pytest.raises(UsageError, match=r"groom 'Fur': \d+ hairs make 2 parts of at most 20000"):
            session.update()
        assert session.fur().count == H
        attr.Set(900.0)
        session.update()
        assert _same_as_fresh_parts(session, str(tmp_path), 20000)
    finally:
        session.close()


def _same_as_fresh_parts(session, folder, hairs_per_part):
    a, b = os.path.join(folder, "sp"), os.path.join(folder, "gp")
    os.makedirs(a)
    os.makedirs(b)
    session.write(os.path.join(a, "fur.usdc"))
    groom(session.stage, os.path.join(b, "fur.usdc"), quiet=True, hairs_per_part=hairs_per_part)
    return _same_files(a, b)


def test_a_map_saved_again_is_followed_byte_for_byte(samples_dir, tmp_path):
    """Repainting a map's file (no stage edit at all): a GOP parameter's map reruns the chain
    with the map read again, a density map rebinds; the fur equals a fresh groom each time."""
    import shutil

    from fertility_usd.maps.texture import write_image

    folder = tmp_path / "asset"
    shutil.copytree(samples_dir, folder, ignore=shutil.ignore_patterns("*.py", "suzanne*", "tail*", "hand*"))
    session = GroomSession(str(folder / "creature_painted.usda"))
    files = session.texture_files()
    for name in ("clump.png", "density.1001.png", "length.1002.exr"):
        assert str((folder / "maps" / name).resolve()) in files, files
    assert session.update()["changes"] == []
    rng = np.random.default_rng(5)
    before = session.fur().points.copy()
    for name, size, kind, expect in (("clump.png", 64, "uint8", "map(s) saved again"),
                                     ("length.1002.exr", 128, "half", "map(s) saved again"),
                                     ("density.1001.png", 256, "uint8", "density map saved again: full rebind")):
        path = folder / "maps" / name
        write_image(str(path), rng.random((size, size)).astype(np.float32), kind)
        session.textures_changed([path])
        report = session.update()
        assert any(expect in line for line in report["changes"]), report["changes"]
        assert report["hairs"] > 0
        assert _same_as_fresh(session, str(tmp_path), name)
        assert session.update()["changes"] == []          # followed once
    assert not np.array_equal(before, session.fur().points)
