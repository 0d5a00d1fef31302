"""``fertility-usd inspect``: the JSON shape (docs/inspect.md) on every sample, on layers, on broken input."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

TOP_KEYS = {"tool", "version", "path", "kind", "up_axis", "candidates", "grooms", "fur", "problems", "ok", "error"}
GROOM_KEYS = {"name", "source", "guide_prims", "guides", "style_mesh", "skin", "fur"}
FUR_KEYS = {"path", "skin", "purpose", "curve_type", "curve_form", "uniform_counts", "proxy", "style_mesh", "skin_cell",
            "hairs", "points_per_curve", "length", "width", "zero_length_hairs", "weights", "indices", "ids", "parts"}


def run(*args):
    return subprocess.run([sys.executable, "-m", "fertility_usd", *map(str, args)], capture_output=True, text=True)


def inspect_json(path):
    p = run("inspect", path, "--json", "--hairs", "4000", "--crosstalk", "300")
    return p, (json.loads(p.stdout) if p.stdout.strip() else None)


def check_problems(problems):
    for pr in problems:
        assert set(pr) == {"severity", "where", "message"}
        assert pr["severity"] in ("error", "warning", "info") and pr["message"]


@pytest.mark.parametrize("sample", ["hand.usda", "creature_head.usda"])
def test_inspect_json_on_samples(samples_dir, sample):
    p, r = inspect_json(samples_dir / sample)
    assert p.returncode == 0, p.stderr
    assert set(r) == TOP_KEYS and r["kind"] == "asset" and r["error"] is None
    assert r["candidates"]["meshes"] and r["candidates"]["curves"]
    assert len(r["grooms"]) >= 1
    g = r["grooms"][0]
    assert GROOM_KEYS <= set(g)
    assert g["guides"]["used"] + len(g["guides"]["dropped"]) <= g["guides"]["count"]
    for key in ("triangles", "edges", "components", "guides_without_triangles", "islands_without_guides"):
        assert key in g["style_mesh"]
    ct = g["style_mesh"]["cross_talk"]
    assert ct["checked"] > 0 and ct["share"] == 0.0
    assert g["fur"]["expected_count"] >= g["fur"]["count"] > 0
    assert 0 < g["fur"]["length"]["min"] <= g["fur"]["length"]["median"] <= g["fur"]["length"]["max"]
    check_problems(r["problems"])
    assert r["ok"]


def test_inspect_counts_match_the_pipeline(samples_dir):
    from fertility_usd import inspection

    r = inspection.inspect_path(samples_dir / "creature_head.usda", hairs=3000, crosstalk_samples=200)
    g = r["grooms"][0]
    # the head's eye island has no guide: a warning names it
    assert len(g["style_mesh"]["islands_without_guides"]) == 1
    assert any("bald" in p["message"] for p in r["problems"] if p["severity"] == "warning")
    lines = inspection.text_lines(r)
    assert any("style mesh" in ln and "triangles" in ln for ln in lines)
    assert any(ln.startswith("problems worth a look") for ln in lines)


@pytest.fixture(scope="module")
def groomed(samples_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("insp") / "hand.usdc"
    p = run("groom", samples_dir / "hand.usda", "-o", out, "-q")
    assert p.returncode == 0, p.stderr
    return out


def test_inspect_fur_layer(groomed):
    p, r = inspect_json(groomed)
    assert p.returncode == 0, p.stderr
    assert r["kind"] == "fur_layer" and len(r["fur"]) == 1
    f = r["fur"][0]
    assert FUR_KEYS <= set(f)
    assert f["purpose"] == "render" and f["hairs"] > 1000 and f["uniform_counts"]
    assert f["proxy"]["purpose"] == "proxy" and 0.07 * f["hairs"] < f["proxy"]["hairs"] < 0.13 * f["hairs"]
    assert f["parts"]["count"] == 1 and f["parts"]["loaded"] == 1 and f["parts"]["hairs"] == [f["hairs"]]
    assert f["weights"]["not_summing_to_1"] == 0 and f["weights"]["negative"] == 0
    assert f["indices"]["out_of_range"] == 0 and f["indices"]["guide_count"] == 188
    assert f["ids"]["duplicates"] == 0
    assert f["style_mesh"]["triangles"] > 0 and f["skin_cell"]["without_guide"] == 0
    assert r["ok"]


def test_inspect_entry_layer(groomed):
    entry = groomed.with_name("hand.entry.usda")
    p, r = inspect_json(entry)
    assert p.returncode == 0, p.stderr
    assert r["kind"] == "entry_layer" and len(r["fur"]) == 1 and len(r["grooms"]) == 1
    p = run("inspect", entry)
    assert p.returncode == 0 and "fur /Hand/Fur" in p.stdout and "proxy /Hand/FurProxy" in p.stdout


def test_inspect_flags_a_bad_layer(groomed, tmp_path):
    from pxr import Sdf, Vt

    import shutil

    bad = tmp_path / "bad.usda"
    Sdf.Layer.FindOrOpen(str(groomed)).Export(str(bad))  # its payloads: ./hand.parts/...
    shutil.copytree(groomed.with_name("hand.parts"), tmp_path / "hand.parts")
    layer = Sdf.Layer.FindOrOpen(str(tmp_path / "hand.parts" / "Fur.part0000.usdc"))
    attr = layer.GetAttributeAtPath("/Part0000.primvars:fertility:guideWeights")
    w = list(attr.default)
    w[0] = (0.9, 0.9, 0.9)
    attr.default = Vt.Vec3fArray(w)
    layer.Save()
    p, r = inspect_json(bad)
    assert p.returncode == 0
    assert not r["ok"] and r["fur"][0]["weights"]["not_summing_to_1"] == 1
    assert any(pr["severity"] == "error" and "guide weights" in pr["message"] for pr in r["problems"])


@pytest.mark.parametrize("case", ["missing", "garbage", "far_guides"])
def test_inspect_broken_asset(case, tmp_path, samples_dir):
    if case == "missing":
        path = tmp_path / "nope.usda"
    elif case == "garbage":
        path = tmp_path / "bad.usda"
        path.write_text("#usda 1.0\n(\n this is not usd\n")
    else:  # every guide far from the skin: no usable guide
        from pxr import Usd, UsdGeom, Vt

        path = tmp_path / "far.usda"
        st = Usd.Stage.Open(str(samples_dir / "hand.usda"))
        st.GetRootLayer().Export(str(path))
        st = Usd.Stage.Open(str(path))
        attr = UsdGeom.BasisCurves(st.GetPrimAtPath("/Hand/Guides")).GetPointsAttr()
        pts = [(x + 100.0, y, z) for x, y, z in attr.Get()]
        attr.Set(Vt.Vec3fArray(pts))
        st.Save()
    p = run("inspect", path)
    assert p.returncode == 2 and p.stdout == ""
    assert p.stderr.count("\n") == 1 and p.stderr.startswith("fertility-usd: error:") and "Traceback" not in p.stderr
    p, r = inspect_json(path)
    assert p.returncode == 2 and p.stderr.count("\n") == 1
    assert set(r) == TOP_KEYS and r["ok"] is False and r["error"]
    assert r["problems"][0]["severity"] == "error" and r["problems"][0]["message"] == r["error"]
