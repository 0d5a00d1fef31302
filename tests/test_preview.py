"""Preview pictures: content checks on rendered samples, PNG round trip, font, camera, CLI."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from fertility_usd import preview
from fertility_usd.errors import UsageError
from fertility_usd.usd.write import guide_colors


@pytest.fixture(scope="module")
def hand_scene(samples_dir):
    return preview.scene_from_asset(samples_dir / "hand.usda", hairs=4000)


@pytest.fixture(scope="module")
def hand_picture(hand_scene):
    cam = preview.Camera.framing(hand_scene, "top", 320, 280)
    return preview.render(hand_scene, cam), cam


def test_object_covers_expected_share(hand_picture):
    pic, cam = hand_picture
    share = pic.hit.mean()
    assert 0.12 < share < 0.6, share          # framed: the hand fills the picture, not all of it
    ys, xs = np.nonzero(pic.hit | (pic.fur > 0))
    # framing: the object's box fills ~90% of one side and is centred
    assert max((xs.max() - xs.min()) / cam.width, (ys.max() - ys.min()) / cam.height) > 0.8
    assert abs((xs.max() + xs.min()) / 2 - cam.width / 2) < 0.08 * cam.width


def test_cell_colours_present(hand_scene, hand_picture):
    pic, _ = hand_picture
    cells = np.unique(pic.cell[pic.hit])
    cells = cells[cells >= 0]
    assert cells.size > 40                     # many guide cells are seen (188 guides, half visible)
    # a skin pixel far from fur and edges carries its cell's hue: tint of the guide colour
    plain = pic.hit & (pic.fur == 0)
    ys, xs = np.nonzero(plain)
    assert ys.size > 100
    rgb = pic.rgb[ys, xs].astype(float)
    base = guide_colors(pic.cell[ys, xs])
    want = preview.SKIN_TINT * base + (1 - preview.SKIN_TINT) * 0.85
    # shading scales the colour: the direction of rgb matches the tinted cell colour
    cos = (rgb * want).sum(1) / (np.linalg.norm(rgb, axis=1) * np.linalg.norm(want, axis=1) + 1e-9)
    assert np.median(cos) > 0.98


def test_fur_pixels_over_skin(hand_scene, hand_picture):
    pic, cam = hand_picture
    fur = pic.fur > 0
    assert fur.sum() > 0.05 * fur.size
    # fur grows out of the skin: most fur pixels are over the skin or just beside it
    near = pic.hit.copy()
    for _ in range(60):  # dilate the silhouette by the hair length in pixels (~0.2 of 1.4 units)
        near |= np.roll(near, 1, 0) | np.roll(near, -1, 0) | np.roll(near, 1, 1) | np.roll(near, -1, 1)
    assert (fur & near).sum() / fur.sum() > 0.97
    assert (fur & pic.hit).sum() / fur.sum() > 0.35   # many hairs stand out of the silhouette
    # fur changes the picture where it is drawn
    bg = (pic.rgb == (np.array(preview.BACKGROUND) * 255 + 0.5).astype(np.uint8)).all(axis=2)
    assert not (bg & fur).any()
    # but not over the skin where the skin hides it: hairs growing away from the camera (the
    # palm's underside seen from the top) show only where they stick out past the silhouette
    p = np.asarray(hand_scene.fur_points, np.float64)
    first = p[:, 1] - p[:, 0]
    away = first @ cam.forward > 0.5 * np.linalg.norm(first, axis=1)
    assert away.sum() > 500
    far = dataclasses.replace(hand_scene, fur_points=hand_scene.fur_points[away],
                              fur_guide=hand_scene.fur_guide[away])
    pic = preview.render(far, cam, style_edges=False, guides=False)
    fur = pic.fur > 0
    assert fur.sum() > 500                               # they do peek out at the sides
    assert (fur & pic.hit).sum() < 0.02 * fur.sum()      # none over the skin in front of them


def _sheet_scene(hairs):
    """A 2 x 2 square skin in z = 0 and hand-placed straight hairs ``[(root, tip)]`` (up axis Z)."""
    pts = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], float)
    fur = np.array([np.linspace(a, b, 8) for a, b in hairs], np.float32)
    return preview.Scene(skin_points=pts, skin_triangles=np.array([[0, 1, 2], [0, 2, 3]]),
                         vertex_cell=np.zeros(4, np.int64), style_points=np.zeros((1, 3)),
                         style_edges=np.zeros((0, 2), np.int64), fur_points=fur,
                         fur_guide=np.zeros(len(hairs), np.int64), up_axis="Z")


def test_depth_test_hides_far_side(hand_scene):
    # seen from the top (+z): a hair above the sheet shows, a hair under it is hidden, and a
    # hair as deep but beside the sheet (nothing in front of it) shows
    front = ([-0.5, -0.3, 0.05], [-0.5, 0.3, 0.6])
    under = ([0.5, 0.3, -0.05], [0.5, -0.3, -0.6])
    beside = ([1.4, -0.3, -0.05], [1.4, 0.3, -0.6])
    scene = _sheet_scene([front, under, beside])
    cam = preview.Camera.framing(scene, "top", 200, 180)
    seen = []
    for hair in (front, under, beside):
        one = _sheet_scene([hair])
        pic = preview.render(one, cam, style_edges=False, guides=False)
        px, py, _ = cam.project(np.linspace(*np.asarray(hair, np.float32), 50)[5:-5])
        inside = (px >= 0) & (px < cam.width) & (py >= 0) & (py < cam.height)
        assert inside.all()
        f = pic.fur > 0
        near = f | np.roll(f, 1, 0) | np.roll(f, -1, 0) | np.roll(f, 1, 1) | np.roll(f, -1, 1)  # a pixel of slack
        seen.append(near[py.astype(int), px.astype(int)])
    assert seen[0].all() and seen[2].all()
    assert not seen[1].any()
    # on the hand too: the fur changes the picture, and a picture without fur has none
    cam = preview.Camera.framing(hand_scene, "top", 200, 180)
    pic = preview.render(hand_scene, cam)
    no_fur = preview.render(hand_scene, cam, fur=False)
    assert (pic.rgb != no_fur.rgb).any()
    assert no_fur.fur.sum() == 0


def test_compare_legacy_numbers_and_caption(samples_dir, tmp_path):
    out = tmp_path / "cmp.png"
    r = preview.preview_file(samples_dir / "hand.usda", out, compare=True, view="top", size=(240, 220),
                             hairs=3000, crosstalk_samples=800)
    legacy, new = r["compare"]["legacy"], r["compare"]["geodesic"]
    assert legacy["crosstalk_share"] > 0.3       # hairs take guides from the next finger
    assert new["crosstalk_share"] == 0.0
    rgb, text = preview.read_png(out)
    assert rgb.shape[1] == 2 * 240 + 4 and rgb.shape[0] > 220
    assert float(text["fertility:legacy:crosstalk_share"]) == pytest.approx(legacy["crosstalk_share"])
    # red (cross-talk) hairs on the left panel, none on the right
    red = (rgb[..., 0] > 200) & (rgb[..., 1] < 90) & (rgb[..., 2] < 90)
    assert red[:220, :240].sum() > 200 and red[:220, 244:].sum() < 0.02 * red[:220, :240].sum()
    # the caption strip holds white text
    assert (rgb[220:, :240] == 255).all(axis=2).sum() > 100


def test_png_round_trip(tmp_path):
    img = (np.arange(5 * 7 * 3) % 256).astype(np.uint8).reshape(5, 7, 3)
    p = preview.write_png(tmp_path / "a.png", img, {"k": "v"})
    back, text = preview.read_png(p)
    assert np.array_equal(back, img) and text == {"k": "v"}
    data = open(p, "rb").read()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"


def test_font_draws_every_glyph():
    img = np.zeros((20, 400, 3), np.uint8)
    preview.draw_text(img, "CROSS-TALK 49.4% (1655/3349)", 2, 2)
    assert (img == 255).any()
    for ch, cols in preview._FONT.items():
        assert len(cols) == 5 and all(0 <= c < 128 for c in cols), ch


def test_views_and_bad_view(hand_scene):
    for v in ("front", "side", "top", "back", "1,2,3"):
        cam = preview.Camera.framing(hand_scene, v, 64, 48)
        assert np.isclose(np.linalg.norm(cam.forward), 1)
    with pytest.raises(UsageError):
        preview.Camera.framing(hand_scene, "diagonal", 64, 48)
    with pytest.raises(UsageError):
        preview.Camera.framing(hand_scene, "0,0,0", 64, 48)
    with pytest.raises(UsageError):
        preview.Camera.framing(hand_scene, "front", 2, 48)


def test_level_of_detail_keeps_the_look(hand_scene):
    cam = preview.Camera.framing(hand_scene, "top", 160, 140)
    full = preview.render(hand_scene, cam, fur_samples=0)
    lod = preview.render(hand_scene, cam, fur_samples=20000)
    assert full.fur_stride == 1 and lod.fur_stride > 1
    a = (full.fur > 0).mean()
    b = (lod.fur > 0).mean()
    assert b > 0.5 * a
    diff = np.abs(full.rgb.astype(int) - lod.rgb.astype(int)).mean()
    assert diff < 25


def test_cli_preview_of_a_fur_layer(samples_dir, tmp_path):
    fur = tmp_path / "head.usdc"
    run = lambda *a: subprocess.run([sys.executable, "-m", "fertility_usd", *map(str, a)],  # noqa: E731
                                    capture_output=True, text=True)
    p = run("groom", samples_dir / "creature_head.usda", "-o", fur, "--density", "300", "-q")
    assert p.returncode == 0, p.stderr
    out = tmp_path / "head.png"
    p = run("preview", samples_dir / "creature_head.usda", fur, "-o", out, "--size", "200", "150", "--view", "side")
    assert p.returncode == 0, p.stderr
    assert "wrote" in p.stdout
    rgb, text = preview.read_png(out)
    assert rgb.shape == (150, 200, 3) and int(text["fertility:hairs"]) > 1000
    p = run("preview", samples_dir / "creature_head.usda", "-o", tmp_path / "x.jpg")
    assert p.returncode == 2 and p.stderr.count("\n") == 1
