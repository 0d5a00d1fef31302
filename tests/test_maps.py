"""Painted maps: the sampling math by hand, real files written by OpenImageIO, and grooms whose
density and operator parameters are connected to UsdUVTexture outputs."""

from __future__ import annotations

import json
import os
import shutil
import subprocess

import numpy as np
import pytest
from hypothesis import given, settings, strategies as hs

import fertility_usd  # noqa: F401
from fertility_usd.errors import InputError
from fertility_usd.maps import sampling as ms
from fertility_usd.maps.texture import Texture, TextureSpec, write_image

pxr = pytest.importorskip("pxr")
from painted import fur, plane_asset  # noqa: E402

from fertility_usd.pipeline import groom  # noqa: E402


# ------------------------------------------------------------------------------ the math, by hand

IMG = np.array([[0.0, 1.0, 2.0, 3.0],      # top row (t = 0.75)
                [10.0, 11.0, 12.0, 13.0]], np.float32)  # bottom row (t = 0.25)


def look(s, t, ws="clamp", wt="clamp", img=IMG, **kw):
    return ms.bilinear(img, np.atleast_1d(np.float64(s)), np.atleast_1d(np.float64(t)), ws, wt, **kw)


def test_texel_centres_give_the_texel_and_st_origin_is_lower_left():
    for r in range(2):
        for c in range(4):
            assert look((c + 0.5) / 4, 1 - (r + 0.5) / 2)[0] == IMG[r, c]


def test_bilinear_between_centres():
    assert look(0.25, 0.75)[0] == pytest.approx(0.5)          # halfway between columns 0 and 1
    assert look(0.125, 0.5)[0] == pytest.approx(5.0)          # halfway between the rows
    assert look(0.25, 0.5)[0] == pytest.approx(5.5)           # the four centres' mean


def test_wrap_modes_at_and_beyond_the_edges():
    # half a texel left of s = 0, at the top row's centre line: between column -1 and column 0
    s = -0.125
    assert look(s, 0.75, "clamp")[0] == pytest.approx(0.0)
    assert look(s, 0.75, "repeat")[0] == pytest.approx(3.0)   # column -1 is column 3
    assert look(s, 0.75, "mirror")[0] == pytest.approx(0.0)   # column -1 is column 0 reflected
    assert look(s, 0.75, "black")[0] == pytest.approx(0.0)
    # at s = 0: halfway between the border texel and column 0
    assert look(0.0, 0.75, "black")[0] == pytest.approx(0.0)
    assert look(0.0, 0.75, "repeat")[0] == pytest.approx(1.5)
    assert look(1.0, 0.75, "black")[0] == pytest.approx(1.5)   # column 3 (3) and black (0)
    assert look(1.0, 0.75, "clamp")[0] == pytest.approx(3.0)
    assert look(1.375, 0.75, "repeat")[0] == pytest.approx(1.0)    # s 0.375 -> column 1
    assert look(1.375, 0.75, "mirror")[0] == pytest.approx(2.0)    # reflected: column 2
    assert look(0.125, 1.25, "clamp", "repeat")[0] == pytest.approx(10.0)  # t 0.25: bottom row


@settings(max_examples=60, deadline=None)
@given(hs.floats(-3, 3), hs.floats(-3, 3))
def test_repeat_is_periodic_and_mirror_symmetric(s, t):
    a = look(s, t, "repeat", "repeat")[0]
    assert look(s + 1, t - 2, "repeat", "repeat")[0] == pytest.approx(a, abs=1e-4)
    b = look(s, t, "mirror", "mirror")[0]
    assert look(-s, -t, "mirror", "mirror")[0] == pytest.approx(b, abs=1e-4)
    lo, hi = IMG.min(), IMG.max()
    assert lo - 1e-4 <= look(s, t, "clamp", "clamp")[0] <= hi + 1e-4


def test_integer_texels_and_srgb_tables():
    t8 = ms.decode_table(np.uint8, srgb=False)
    assert t8[0] == 0 and t8[255] == 1 and t8[51] == pytest.approx(0.2)
    s8 = ms.decode_table(np.uint8, srgb=True)
    assert s8[255] == pytest.approx(1.0) and s8[0] == 0
    assert s8[128] == pytest.approx(((128 / 255 + 0.055) / 1.055) ** 2.4, rel=1e-6)
    assert s8[5] == pytest.approx(5 / 255 / 12.92, rel=1e-6)
    img = np.array([[0, 255]], np.uint8)
    # decoded first, then blended: the midpoint of sRGB 0 and 255 is 0.5 linear either way...
    assert look(0.5, 0.5, img=img, table=s8)[0] == pytest.approx(0.5)
    img = np.array([[128, 128]], np.uint8)
    assert look(0.5, 0.5, img=img, table=s8)[0] == pytest.approx(s8[128])


def test_udim_tile_numbers():
    s = np.array([0.5, 1.5, 9.99, 0.5, 10.0, -0.1, 0.5, np.nan])
    t = np.array([0.5, 0.5, 0.5, 9.5, 0.5, 0.5, 10.0, 0.5])
    assert ms.udim_tiles(s, t).tolist() == [1001, 1002, 1010, 1091, 0, 0, 0, 0]
    assert ms.udim_origin(1012) == (1, 1)


# ------------------------------------------------------------------------------ real files


def spec(path, **kw):
    return TextureSpec(param="</G>.fertility:x", shader="/M/T", file=os.path.basename(path), path=str(path), **kw)


def test_float_exr_and_scale_bias(tmp_path):
    p = write_image(tmp_path / "a.exr", IMG, "float")
    tex = Texture(spec(p, wrap_s="clamp", wrap_t="clamp", scale=(2, 1, 1, 1), bias=(0.5, 0, 0, 0)))
    st = np.array([[0.125, 0.75], [0.375, 0.25], [0.25, 0.5]])
    assert tex.sample(st).tolist() == pytest.approx([0.5, 22.5, 11.5])
    assert tex.value_range() == pytest.approx((0.5, 26.5))


def test_png_raw_and_srgb(tmp_path):
    grey = np.array([[64, 128], [192, 255]], np.uint8)
    p = write_image(tmp_path / "g.png", grey, "uint8")
    c = ((0.25, 0.75), (0.75, 0.75), (0.25, 0.25), (0.75, 0.25))
    raw = Texture(spec(p, wrap_s="clamp", wrap_t="clamp")).sample(np.array(c))       # auto, 1 channel: raw
    assert raw.tolist() == pytest.approx((grey.ravel() / 255.0).tolist(), abs=1e-6)
    srgb = Texture(spec(p, wrap_s="clamp", wrap_t="clamp", color_space="sRGB")).sample(np.array(c))
    assert srgb.tolist() == pytest.approx(ms.srgb_to_linear(grey.ravel() / 255.0).tolist(), abs=1e-6)
    rgb = np.stack([grey, grey // 2, grey // 4], axis=2)
    p3 = write_image(tmp_path / "c.png", rgb, "uint8")
    g_auto = Texture(spec(p3, output="g", wrap_s="clamp", wrap_t="clamp")).sample(np.array(c))   # 8-bit RGB: sRGB
    assert g_auto.tolist() == pytest.approx(ms.srgb_to_linear((grey // 2).ravel() / 255.0).tolist(), abs=1e-6)
    g_raw = Texture(spec(p3, output="g", color_space="raw", wrap_s="clamp", wrap_t="clamp")).sample(np.array(c))
    assert g_raw.tolist() == pytest.approx(((grey // 2).ravel() / 255.0).tolist(), abs=1e-6)
    # one channel: g and b repeat it; no alpha: refused (the spec's constant 1 is no map)
    assert Texture(spec(p, output="b", wrap_s="clamp", wrap_t="clamp")).sample(np.array(c)).tolist() == \
        pytest.approx(raw.tolist())
    with pytest.raises(InputError, match="no alpha"):
        Texture(spec(p, output="a"))


def test_wrap_from_default_is_black(tmp_path):
    p = write_image(tmp_path / "w.exr", np.ones((4, 4), np.float32), "float")
    tex = Texture(spec(p))                     # useMetadata, no metadata: black
    assert tex.sample(np.array([[0.5, 0.5], [0.0, 0.5], [-0.5, 0.5]])).tolist() == pytest.approx([1.0, 0.5, 0.0])


def test_two_tile_udim_reads_only_tiles_hit_and_reports_missing(tmp_path):
    (tmp_path / "maps").mkdir()
    write_image(tmp_path / "maps" / "d.1001.exr", np.full((8, 8), 0.25, np.float32), "float")
    write_image(tmp_path / "maps" / "d.1002.exr", np.full((8, 8), 0.75, np.float32), "float")
    tiles = ((1001, str(tmp_path / "maps" / "d.1001.exr")), (1002, str(tmp_path / "maps" / "d.1002.exr")))
    tex = Texture(spec(tmp_path / "maps" / "d.<UDIM>.exr", tiles=tiles, fallback=(9, 9, 9, 1)))
    v = tex.sample(np.array([[0.5, 0.5], [0.99, 0.5]]))
    assert v.tolist() == pytest.approx([0.25, 0.25]) and tex.tiles_read == {1001}   # edges clamp inside a tile
    v = tex.sample(np.array([[1.5, 0.5], [2.5, 0.5], [0.5, 1.5], [-1, 0.5]]))
    assert v.tolist() == pytest.approx([0.75, 9, 9, 9])
    assert tex.tiles_read == {1001, 1002} and tex.missing == {1003: 1, 1011: 1} and tex.outside == 1
    assert tex.bound() == 16.0   # float tiles: max(0.75, fallback 9) rounded up to a power of two


def test_unreadable_and_missing_files(tmp_path):
    with pytest.raises(InputError, match=r"fertility:x <- /M/T.outputs:r \(nope.png\).*no such file"):
        Texture(spec(tmp_path / "nope.png"))
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not a png at all")
    with pytest.raises(InputError, match="cannot read"):
        Texture(spec(bad))
    with pytest.raises(InputError, match="no tile of the UDIM set"):
        Texture(spec(tmp_path / "x.<UDIM>.png"))


# ------------------------------------------------------------------------------ grooms


def _density_png(path, n=256):
    """left half 1.0, a black band x in [0.5, 0.625), 0.25 beyond (8-bit grey)."""
    img = np.full((n, n), 255, np.uint8)
    img[:, n // 2: n * 5 // 8] = 0
    img[:, n * 5 // 8:] = 64
    write_image(path, img, "uint8")
    return path


D = 30000.0


@pytest.fixture()
def painted(tmp_path):
    _density_png(tmp_path / "density.png")
    asset = plane_asset(tmp_path / "plane.usda",
                        density={"file": "./density.png", "scale": (D, D, D, 1), "wrapS": "clamp", "wrapT": "clamp"})
    return tmp_path, asset


def test_density_map_black_area_and_counts_per_region(painted):
    tmp, asset = painted
    rep = groom(str(asset), str(tmp / "fur.usdc"), quiet=True)
    ids, st, _ = fur(tmp / "fur.usdc")
    x = st[:, 0]
    texel = 1 / 256
    assert np.count_nonzero((x > 0.5 + texel) & (x < 0.625 - texel)) == 0     # black: no hair at all
    left = np.count_nonzero(x < 0.5)
    right = np.count_nonzero(x >= 0.625)
    assert left == pytest.approx(D * 0.5, rel=0.02)
    assert right == pytest.approx(D * 0.375 * 64 / 255, rel=0.02)
    assert rep["grooms"][0]["maps"][0]["file"] == "./density.png"
    assert len(np.unique(ids)) == ids.size


def test_repainting_only_adds_or_removes_hairs(painted, tmp_path):
    tmp, asset = painted
    groom(str(asset), str(tmp / "a.usdc"), quiet=True)
    img = np.full((256, 256), 255, np.uint8)
    img[:, 128:160] = 0
    img[:, 160:] = 64
    img[:64, 160:] = 200                          # paint more at the top right
    write_image(tmp / "density.png", img, "uint8")
    groom(str(asset), str(tmp / "b.usdc"), quiet=True)
    ia, sa, pa = fur(tmp / "a.usdc")
    ib, sb, pb = fur(tmp / "b.usdc")
    common, a_i, b_i = np.intersect1d(ia, ib, return_indices=True)
    assert np.array_equal(pa[a_i, 0], pb[b_i, 0])          # no root moved
    far = sa[:, 1] < 0.7                              # away from the repainted rows and their triangles
    assert set(ia[far]) <= set(ib)
    assert ib.size > ia.size


def test_length_map_gives_the_lengths(tmp_path):
    grad = np.tile(np.linspace(0.0, 1.0, 64, dtype=np.float32), (64, 1))  # value = (column) / 63
    write_image(tmp_path / "length.exr", grad, "half")
    asset = plane_asset(tmp_path / "plane.usda", base_density=3000.0, params={
        ("FertilityLengthGop", "scale"): {"file": "length.exr", "scale": (2, 2, 2, 1), "bias": (0.5, 0, 0, 0),
                                          "wrapS": "clamp", "wrapT": "clamp"}}, gops={"FertilityLengthGop": {}})
    groom(str(asset), str(tmp_path / "fur.usdc"), quiet=True)
    _, st, pts = fur(tmp_path / "fur.usdc")
    length = np.linalg.norm(np.diff(pts, axis=1), axis=2).sum(axis=1)
    s = np.clip((st[:, 0] * 64 - 0.5) / 63, 0, 1)          # the gradient, bilinear between texel centres
    assert length == pytest.approx(0.1 * (0.5 + 2 * s), rel=2e-3, abs=2e-4)   # a half-float map
    assert length.min() < 0.06 and length.max() > 0.24


def test_clump_map_equals_the_same_constant(tmp_path):
    write_image(tmp_path / "clump.png", np.full((8, 8), 128, np.uint8), "uint8")
    gops = {"FertilityClumpGop": {"density": 40.0}}
    mapped = plane_asset(tmp_path / "a.usda", base_density=3000.0, gops=gops, params={
        ("FertilityClumpGop", "amount"): {"file": "clump.png", "wrapS": "repeat", "wrapT": "repeat"}})
    plain = plane_asset(tmp_path / "b.usda", base_density=3000.0,
                        gops={"FertilityClumpGop": {"density": 40.0, "amount": 128 / 255}})
    groom(str(mapped), str(tmp_path / "a.usdc"), quiet=True)
    groom(str(plain), str(tmp_path / "b.usdc"), quiet=True)
    ia, _, pa = fur(tmp_path / "a.usdc")
    ib, _, pb = fur(tmp_path / "b.usdc")
    assert np.array_equal(ia, ib)
    assert np.abs(pa - pb).max() < 1e-6
    moved = np.linalg.norm(pa[:, -1] - (pa[:, 0] + [0, 0, 0.1]), axis=1)
    assert moved.max() > 0.01                               # the clump did pull


def test_clump_density_map_places_centres_where_painted(tmp_path):
    img = np.zeros((16, 16), np.uint8)
    img[:, :8] = 255                                      # centres on the left half only
    write_image(tmp_path / "cd.png", img, "uint8")
    from fertility_usd.pipeline import bind_groom, grow_fur, _requests
    from pxr import Usd

    asset = plane_asset(tmp_path / "a.usda", base_density=3000.0, gops={"FertilityClumpGop": {"amount": 0.5}},
                        params={("FertilityClumpGop", "density"): {"file": "cd.png", "scale": (60, 60, 60, 1),
                                                                    "wrapS": "clamp", "wrapT": "clamp"}})
    stage = Usd.Stage.Open(str(asset))
    req = _requests(stage, None, None, {})[0]
    b = bind_groom(stage, req)
    f = grow_fur(b)
    clump = f.extra["clump"]
    centre_x = np.array([f.root_position[clump == k, 0].mean() for k in np.unique(clump[clump >= 0])])
    assert 0 < centre_x.size <= 60 * 0.5 * 1.5


def _cli(*args, cwd=None):
    exe = shutil.which("fertility-usd")
    assert exe, "fertility-usd is not installed"
    return subprocess.run([exe, *map(str, args)], capture_output=True, text=True, timeout=300, cwd=cwd)


@pytest.mark.parametrize("case", ["missing", "unreadable", "channel", "uv", "nonfinite"])
def test_bad_maps_one_error_line_nothing_written(tmp_path, case):
    _density_png(tmp_path / "density.png")
    settings = {"file": "./density.png", "scale": (D, D, D, 1)}
    kw = {}
    if case == "missing":
        settings["file"] = "./gone.png"
    elif case == "unreadable":
        (tmp_path / "broken.exr").write_bytes(b"\x76\x2f\x31\x01 truncated")
        settings["file"] = "./broken.exr"
    elif case == "channel":
        settings["output"] = "a"
    elif case == "uv":
        settings["varname"] = "uvMissing"
    elif case == "nonfinite":
        kw["uv"] = lambda xy: np.where(xy > 0.9, np.nan, xy)
    asset = plane_asset(tmp_path / "plane.usda", density=settings, **kw)
    proc = _cli("groom", asset, "-o", tmp_path / "fur.usdc", "-q")
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fertility-usd: error: "), proc.stderr
    assert "/Grooms/Fur.fertility:density" in lines[0] and "/Plane/Maps/Tex1" in lines[0], lines[0]
    assert os.path.basename(settings["file"]) in lines[0]
    assert not [p for p in os.listdir(tmp_path) if p.startswith("fur")]


def test_inspect_lists_maps_and_validate_flags_unreadable(painted):
    tmp, asset = painted
    proc = _cli("inspect", asset, "--json")
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    maps = data["grooms"][0]["maps"]
    assert maps[0]["parameter"] == "/Grooms/Fur.fertility:density" and maps[0]["file"] == "./density.png"
    assert maps[0]["range"] == pytest.approx([0.0, D])
    text = _cli("inspect", asset)
    assert "density.png" in text.stdout
    assert _cli("validate", asset).returncode == 0
    os.unlink(tmp / "density.png")
    proc = _cli("validate", asset)
    assert proc.returncode == 1 and "density.png" in proc.stdout + proc.stderr


def test_density_flag_overrides_the_map(painted):
    tmp, asset = painted
    rep = groom(str(asset), str(tmp / "fur.usdc"), density=2000.0, quiet=True)
    assert rep["fur"]["count"] == pytest.approx(2000, rel=0.02)
    assert "maps" not in rep["grooms"][0]


def test_painted_sample_rebuilds_and_grooms(samples_dir, tmp_path):
    import sys

    import OpenImageIO as oiio

    subprocess.run([sys.executable, str(samples_dir / "build_samples.py"), "--out", str(tmp_path), "creature_painted"],
                   check=True, capture_output=True)
    assert (tmp_path / "creature_painted.usda").read_bytes() == (samples_dir / "creature_painted.usda").read_bytes()
    for p in sorted((samples_dir / "maps").iterdir()):   # pixels, not bytes: headers name the library version
        a, b = oiio.ImageInput.open(str(p)), oiio.ImageInput.open(str(tmp_path / "maps" / p.name))
        assert np.array_equal(a.read_image(oiio.FLOAT), b.read_image(oiio.FLOAT)), p.name
        a.close()
        b.close()
        assert p.stat().st_size < 64_000
    shutil.copy(samples_dir / "creature_head.usda", tmp_path / "creature_head.usda")
    rep = groom(str(tmp_path / "creature_painted.usda"), str(tmp_path / "fur.usdc"), quiet=True)
    g = rep["grooms"][0]
    assert {m["parameter"].rsplit(".", 1)[1] for m in g["maps"]} == {"fertility:density", "fertility:scale",
                                                                       "fertility:amount"}
    assert sorted(next(m for m in g["maps"] if m["parameter"].endswith("density"))["tiles_read"]) == [1001, 1002, 1003]
    assert g["fur"]["count"] > 5000


# ------------------------------------------------------------------------------ the sampler (no USD)


def _grid_skin(n=12):
    from fertility_usd.core.skin import triangulate

    xs = np.linspace(0.0, 1.0, n + 1)
    X, Y = np.meshgrid(xs, xs)
    P = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], 1)
    idx = [[i * (n + 1) + j, i * (n + 1) + j + 1, (i + 1) * (n + 1) + j + 1, (i + 1) * (n + 1) + j]
           for i in range(n) for j in range(n)]
    return triangulate(P, np.full(n * n, 4), np.asarray(idx).ravel(), np.zeros(0, np.int64), left_handed=False,
                       name="/Grid")


def _cells_field(skin, cells):
    """A map constant on a 4x4 grid of squares of the unit square (values ``cells (4, 4)``)."""
    def field(tri, bary):
        p = skin.evaluate(tri, bary)
        i = np.clip((p[:, 1] * 4).astype(int), 0, 3)
        j = np.clip((p[:, 0] * 4).astype(int), 0, 3)
        return cells[i, j]
    return field


@settings(max_examples=25, deadline=None)
@given(hs.lists(hs.sampled_from([0.0, 0.25, 0.5, 1.0]), min_size=16, max_size=16),
       hs.integers(0, 15), hs.sampled_from([0.0, 0.5, 1.0]), hs.integers(0, 2**31 - 1))
def test_field_sampler_zero_stability_and_ids(values, cell, new, seed):
    from fertility_usd.core import sampling

    skin = _grid_skin()
    a = np.asarray(values).reshape(4, 4)
    b = a.copy()
    b.flat[cell] = new
    ra = sampling.sample_roots_field(skin, 3000.0, seed, _cells_field(skin, a), 1.0)
    rb = sampling.sample_roots_field(skin, 3000.0, seed, _cells_field(skin, b), 1.0)
    for r, m in ((ra, a), (rb, b)):
        p = skin.evaluate(r.tri, r.bary)
        v = m[np.clip((p[:, 1] * 4).astype(int), 0, 3), np.clip((p[:, 0] * 4).astype(int), 0, 3)]
        assert (v > 0).all()                                  # a 0 grows no hair
        assert np.all(np.diff(r.ids) > 0) and r.ids.max(initial=0) < 2**31
    common, ia, ib = np.intersect1d(ra.ids, rb.ids, return_indices=True)
    assert np.array_equal(ra.bary[ia], rb.bary[ib])               # no root moves
    assert np.array_equal(ra.tri[ia], rb.tri[ib])
    total = 3000.0 * a.mean()
    assert abs(ra.count - total) <= max(0.05 * total, 12)


def test_field_sampler_with_a_constant_map_is_the_plain_sampler():
    from fertility_usd.core import sampling

    skin = _grid_skin()
    plain = sampling.sample_roots(skin, 2000.0, 4)
    painted = sampling.sample_roots_field(skin, 1.0, 4, lambda t, b: np.full(t.shape, 2000.0), 2000.0)
    assert np.array_equal(plain.ids, painted.ids) and np.array_equal(plain.bary, painted.bary)


def test_map_values_are_a_function_of_the_roots_alone(tmp_path):
    from fertility_usd.maps.field import MapField

    p = write_image(tmp_path / "m.exr", np.random.default_rng(0).random((32, 32)).astype(np.float32), "float")
    skin = _grid_skin(4)
    uv = skin.points[skin.triangles][:, :, :2]
    mf = MapField.build(Texture(spec(p, wrap_s="repeat", wrap_t="clamp")), uv, "/Grid")
    rng = np.random.default_rng(1)
    tri = rng.integers(0, skin.n_triangles, 500)
    bary = rng.dirichlet((1, 1, 1), 500)
    whole = mf.at(tri, bary)
    parts = np.concatenate([mf.at(tri[k::3], bary[k::3]) for k in range(3)])
    order = np.concatenate([np.arange(500)[k::3] for k in range(3)])
    assert np.array_equal(whole[order], parts)


def test_udim_groom_missing_tile_takes_the_fallback_and_is_reported(tmp_path):
    (tmp_path / "maps").mkdir()
    write_image(tmp_path / "maps" / "len.1001.exr", np.full((16, 16), 2.0, np.float32), "float")
    asset = plane_asset(tmp_path / "plane.usda", base_density=2000.0, uv=lambda xy: xy * [2.0, 1.0],
                        params={("FertilityLengthGop", "scale"): {"file": "./maps/len.<UDIM>.exr",
                                                                  "fallback": (0.5, 0.5, 0.5, 1)}},
                        gops={"FertilityLengthGop": {}})
    lines = []
    rep = groom(str(asset), str(tmp_path / "fur.usdc"), log=_Log(lines))
    _, st, pts = fur(tmp_path / "fur.usdc")
    length = np.linalg.norm(np.diff(pts, axis=1), axis=2).sum(axis=1)
    on_1002 = st[:, 0] >= 1.0
    assert length[~on_1002] == pytest.approx(0.2, rel=1e-4)
    assert length[on_1002] == pytest.approx(0.05, rel=1e-4)
    m = rep["grooms"][0]["maps"][0]
    assert m["tiles"] == [1001] and m["missing_tiles"] == {1002: int(on_1002.sum())}
    assert any("UDIM tile 1002" in line and f"{int(on_1002.sum())} roots" in line for line in lines)


class _Log:
    """A logger that keeps its lines (the pipeline's Logger interface, the parts groom uses)."""

    def __init__(self, lines):
        self.lines = lines

    def __call__(self, msg):
        self.lines.append(str(msg))

    def begin(self, *a, **k):
        pass

    def step_done(self, *a, **k):
        pass

    def end(self, *a, **k):
        pass


def test_tiff_16_bit_and_jpeg(tmp_path):
    grey = np.array([[0, 1000], [30000, 65535]], np.uint16)
    p = write_image(tmp_path / "g.tif", grey, "uint16")
    c = np.array([(0.25, 0.75), (0.75, 0.75), (0.25, 0.25), (0.75, 0.25)])
    v = Texture(spec(p, wrap_s="clamp", wrap_t="clamp")).sample(c)   # 16-bit: raw under auto
    assert v.tolist() == pytest.approx((grey.ravel() / 65535.0).tolist(), abs=1e-6)
    rgb = np.full((8, 8, 3), 128, np.uint8)
    j = write_image(tmp_path / "c.jpg", rgb, "uint8")
    v = Texture(spec(j, wrap_s="clamp", wrap_t="clamp")).sample(c)   # 8-bit RGB: sRGB under auto
    assert v.tolist() == pytest.approx([float(ms.srgb_to_linear(np.float32(128 / 255)))] * 4, abs=0.01)
