"""Frame ranges, chunks, assemble and dask: the same bytes and points however the frames are run."""

from __future__ import annotations

import os

import numpy as np
import pytest

import fertility_usd  # noqa: F401
from fertility_usd import farm
from fertility_usd.cli import main
from fertility_usd.errors import UsageError

pxr = pytest.importorskip("pxr")
from pxr import Usd, UsdGeom  # noqa: E402

FRAMES = "1001-1012"
DENSITY = 1200.0


def test_parse_frames():
    assert farm.parse_frames("1001-1005") == [1001, 1002, 1003, 1004, 1005]
    assert farm.parse_frames("1001-1010:3") == [1001, 1004, 1007, 1010]
    assert farm.parse_frames("5,1-2") == [1, 2, 5]
    assert farm.parse_frames("7") == [7]
    for bad in ("", "a-b", "10-1", "1-5:0"):
        with pytest.raises(UsageError):
            farm.parse_frames(bad)


def test_parse_chunk_and_slices():
    assert farm.parse_chunk("2/5", {}) == (2, 5)
    assert farm.parse_chunk("3", {"JOB_COMPLETION_INDEX": "1"}) == (1, 3)
    assert farm.parse_chunk("3", {"AWS_BATCH_JOB_ARRAY_INDEX": "2"}) == (2, 3)
    for bad, env in (("3", {}), ("3/3", {}), ("x/2", {}), ("0/0", {})):
        with pytest.raises(UsageError):
            farm.parse_chunk(bad, env)
    frames = list(range(1001, 1011))
    parts = [farm.chunk_frames(frames, i, 3) for i in range(3)]
    assert sum(parts, []) == frames and all(parts)
    assert farm.chunk_frames([1], 1, 3) == [] or farm.chunk_frames([1], 2, 3) == [1]


def _points(cache, frame, fur="/Hand/Fur/Part0000"):
    stage = Usd.Stage.Open(str(cache))
    pts = np.asarray(UsdGeom.BasisCurves(stage.GetPrimAtPath(fur)).GetPointsAttr().Get(frame))
    assert pts.ndim == 2 and pts.shape[0] > 0
    return pts


def _points_by_id(cache, frame, groom="/Hand/Fur"):
    """Every part's points at ``frame``, hair by hair in id order: ``(ids, (H, C, 3))``."""
    stage = Usd.Stage.Open(str(cache))
    ids, pts = [], []
    for part in stage.GetPrimAtPath(groom).GetAllChildren():
        c = UsdGeom.BasisCurves(part)
        n = len(c.GetCurveVertexCountsAttr().Get())
        ids.append(np.asarray(part.GetAttribute("primvars:fertility:id").Get()))
        pts.append(np.asarray(c.GetPointsAttr().Get(frame)).reshape(n, -1, 3))
    ids, pts = np.concatenate(ids), np.concatenate(pts)
    o = np.argsort(ids)
    return ids[o], pts[o]


@pytest.fixture(scope="module")
def serial(samples_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    farm.run_shot(str(samples_dir / "hand_closing.usda"), str(out / "cache.usda"), frames=FRAMES,
                  per_frame_layers=str(out / "frames"), density=DENSITY, quiet=True)
    return out


def _frame_bytes(folder):
    return {name: (folder / name).read_bytes() for name in sorted(os.listdir(folder)) if name.startswith("frame.")}


def test_three_chunks_and_assemble_match_the_serial_run(samples_dir, serial, tmp_path, monkeypatch):
    src = str(samples_dir / "hand_closing.usda")
    folder = tmp_path / "frames"
    cache = tmp_path / "cache.usda"
    for i in (2, 0):  # out of order, and one from the scheduler's environment below
        assert main(["groom", src, "-o", str(cache), "--frames", FRAMES, "--density", str(DENSITY),
                     "--per-frame-layers", str(folder), "--chunk", f"{i}/3", "-q"]) == 0
    # not every frame yet: assemble names the missing ones, exit 2
    assert not cache.exists()
    assert main(["assemble", str(folder), "-o", str(cache), "-q"]) == 2
    monkeypatch.setenv("JOB_COMPLETION_INDEX", "1")
    assert main(["groom", src, "-o", str(cache), "--frames", FRAMES, "--density", str(DENSITY),
                 "--per-frame-layers", str(folder), "--chunk", "3", "-q"]) == 0
    assert main(["assemble", str(folder), "-o", str(cache), "-q"]) == 0
    # frame by frame the same points as the serial run, bitwise; the frame layers are the same bytes
    for f in farm.parse_frames(FRAMES):
        assert np.array_equal(_points(cache, f), _points(serial / "cache.usda", f)), f
    assert _frame_bytes(folder) == _frame_bytes(serial / "frames")
    assert (folder / "bind.usdc").read_bytes() == (serial / "frames" / "bind.usdc").read_bytes()
    # a retried chunk writes the same bytes
    before = _frame_bytes(folder)
    monkeypatch.setenv("JOB_COMPLETION_INDEX", "0")
    assert main(["groom", src, "-o", str(cache), "--frames", FRAMES, "--density", str(DENSITY),
                 "--per-frame-layers", str(folder), "--chunk", "3", "-q"]) == 0
    assert _frame_bytes(folder) == before
    assert not [n for n in os.listdir(folder) if n.startswith(".")]  # no temporary left behind


def test_assemble_names_the_missing_frame(serial, tmp_path, capsys):
    import shutil
    folder = tmp_path / "frames"
    shutil.copytree(serial / "frames", folder)
    (folder / "frame.1007.usdc").unlink()
    assert main(["assemble", str(folder), "-o", str(tmp_path / "cache.usda")]) == 2
    err = capsys.readouterr().err
    assert "1007" in err and "1006" not in err and err.count("\n") == 1
    assert not (tmp_path / "cache.usda").exists()


def test_value_clip_cache_opens_with_plain_usd(serial):
    cache = serial / "cache.usda"
    stage = Usd.Stage.Open(str(cache))
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (1001.0, 1012.0)
    prim = stage.GetPrimAtPath("/Hand/Fur/Part0000")  # the clips are on every part
    assert Usd.ClipsAPI(prim).GetClipAssetPaths()
    attr = UsdGeom.BasisCurves(prim).GetPointsAttr()
    from pxr import Sdf
    previous = None
    for f in farm.parse_frames(FRAMES):
        layer = Sdf.Layer.OpenAsAnonymous(str(serial / "frames" / f"frame.{f}.usdc"))
        want = np.asarray(layer.QueryTimeSample("/Hand/Fur/Part0000.points", float(f)))
        got = np.asarray(attr.Get(f))
        assert np.array_equal(got, want), f
        if previous is not None:
            assert not np.array_equal(got, previous)
        previous = got
        ext = np.asarray(UsdGeom.BasisCurves(prim).GetExtentAttr().Get(f))
        assert (ext[0] <= got.min(axis=0)).all() and (ext[1] >= got.max(axis=0)).all()
    # lazily: a fresh process opening the cache and reading one frame does not open every clip
    import subprocess
    import sys
    code = ("import sys; from pxr import Usd, UsdGeom; s = Usd.Stage.Open(sys.argv[1]); "
            "UsdGeom.BasisCurves(s.GetPrimAtPath('/Hand/Fur/Part0000')).GetPointsAttr().Get(1005); "
            "print(sum('frame.' in l.identifier for l in s.GetUsedLayers()))")
    opened = int(subprocess.run([sys.executable, "-c", code, str(cache)], capture_output=True, text=True,
                                check=True).stdout.split()[-1])
    assert opened < 12


def test_time_samples_mode_gives_the_same_points(samples_dir, serial, tmp_path):
    out = tmp_path / "fur.usdc"
    assert main(["groom", str(samples_dir / "hand_closing.usda"), "-o", str(out), "--frames", FRAMES,
                 "--density", str(DENSITY), "-q"]) == 0
    entry = tmp_path / "fur.entry.usda"
    assert entry.exists()
    for f in (1001, 1006, 1012):
        assert np.array_equal(_points(entry, f), _points(serial / "cache.usda", f))


def test_a_folder_bound_for_other_settings_is_refused(samples_dir, serial, tmp_path, capsys):
    import shutil
    folder = tmp_path / "frames"
    shutil.copytree(serial / "frames", folder)
    rc = main(["groom", str(samples_dir / "hand_closing.usda"), "-o", str(tmp_path / "c.usda"), "--frames", FRAMES,
               "--density", "999", "--per-frame-layers", str(folder), "--chunk", "0/3"])
    assert rc == 2 and "other settings" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [
    ["--frames", "1001-1003", "--chunk", "0/2"],           # chunks need per-frame layers
    ["--chunk", "0/2"],                                     # farm flags need --frames
    ["--frames", "1001-1003", "--per-frame-layers", "F", "--chunk", "5/2"],
    ["--frames", "3-1"],
])
def test_usage_errors(samples_dir, tmp_path, argv, capsys):
    argv = [a.replace("F", str(tmp_path / "f")) if a == "F" else a for a in argv]
    rc = main(["groom", str(samples_dir / "hand_closing.usda"), "-o", str(tmp_path / "c.usda"), "-q", *argv])
    assert rc == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_dask_local_cluster_matches_the_serial_run(samples_dir, serial, tmp_path):
    pytest.importorskip("dask.distributed")
    cache = tmp_path / "cache.usda"
    farm.run_shot(str(samples_dir / "hand_closing.usda"), str(cache), frames=FRAMES,
                  per_frame_layers=str(tmp_path / "frames"), density=DENSITY, quiet=True, workers=2)
    for f in farm.parse_frames(FRAMES):
        assert np.array_equal(_points(cache, f), _points(serial / "cache.usda", f)), f
    assert _frame_bytes(tmp_path / "frames") == _frame_bytes(serial / "frames")


def test_parts_in_a_shot_give_the_same_hairs(samples_dir, serial, tmp_path):
    """The closing hand bound in parts of 500 hairs: per-frame layers, clips on every part, and
    hair by hair the serial run's fur at every frame (ids unique across parts)."""
    out = tmp_path / "cache.usda"
    frames = "1001-1004"
    farm.run_shot(str(samples_dir / "hand_closing.usda"), str(out), frames=frames,
                  per_frame_layers=str(tmp_path / "frames"), density=DENSITY, quiet=True, hairs_per_part=500)
    assert len(os.listdir(tmp_path / "frames" / "bind.parts")) > 3
    for f in farm.parse_frames(frames):
        ids, pts = _points_by_id(out, f)
        ref_ids, ref = _points_by_id(serial / "cache.usda", f)
        assert np.unique(ids).size == ids.size
        assert np.array_equal(ids, ref_ids) and np.array_equal(pts, ref), f
        n = pts.shape[1] * 3  # the proxy: the same hairs, in part order
        stages = [Usd.Stage.Open(str(c)) for c in (out, serial / "cache.usda")]
        a, b = (np.asarray(UsdGeom.BasisCurves(st.GetPrimAtPath("/Hand/FurProxy")).GetPointsAttr().Get(f))
                .reshape(-1, n) for st in stages)
        assert a.shape[0] > 10 and np.array_equal(a[np.lexsort(a.T[::-1])], b[np.lexsort(b.T[::-1])])


@pytest.mark.parametrize("per_frame", [True, False], ids=["per_frame_layers", "time_samples"])
def test_frames_keep_the_rest_layers_curve_form(samples_dir, tmp_path, per_frame):
    """Per-frame layers (and time samples) are written in the binding's curve form: each frame's
    points fit the rest layer's counts, and both forms give the same hair points every frame."""
    from fertility_usd.usd import validators
    from fertility_usd.usd.fur_curves import read_fur_curves

    frames = [1001, 1004]
    hairs = {}
    for form in ("explicit", "pinned"):
        out = tmp_path / form
        out.mkdir()
        kw = {"per_frame_layers": str(out / "frames")} if per_frame else {}
        farm.run_shot(str(samples_dir / "hand_closing.usda"), str(out / ("cache.usda" if per_frame else "fur.usdc")),
                      frames="1001-1004:3", density=400.0, quiet=True, curve_form=form, **kw)
        stage = Usd.Stage.Open(str(out / ("cache.usda" if per_frame else "fur.entry.usda")))
        for path in ("/Hand/Fur/Part0000", "/Hand/FurProxy"):
            prim = stage.GetPrimAtPath(path)
            counts = np.asarray(UsdGeom.BasisCurves(prim).GetCurveVertexCountsAttr().Get())
            for f in frames:
                raw = UsdGeom.BasisCurves(prim).GetPointsAttr().Get(f)
                assert len(raw) == counts.sum(), (form, path, f)
                curves = read_fur_curves(prim, Usd.TimeCode(f))
                assert curves.form == form and curves.recorded == form
                hairs[form, path, f] = curves.points
        assert validators.errors_in(validators.validate_stage(stage)) == []
    for key in [k for k in hairs if k[0] == "explicit"]:
        assert np.array_equal(hairs[key], hairs[("pinned",) + key[1:]]), key
    assert not np.array_equal(hairs["explicit", "/Hand/Fur/Part0000", 1001], hairs["explicit", "/Hand/Fur/Part0000", 1004])
