"""Headless preview pictures of a groom, made by ray casting (``embreex``) and numpy.

    from fertility_usd import preview
    scene = preview.scene_from_asset("samples/hand.usda")              # grooms in memory
    scene = preview.scene_from_layer("samples/hand.usda", "fur.usdc")  # or a fur / entry layer
    pic = preview.render(scene, preview.Camera.framing(scene, "front", 800, 600))
    preview.write_png("hand.png", pic.rgb)

What the picture shows
----------------------
- the skin, ray cast, Lambert shaded from its geometric normal (a head light plus a key light
  from above), tinted with the colour of its guide cell (``usd.write.guide_colors``: the same
  colours usdview shows on the style mesh); islands without guides are grey;
- the style mesh edges in dark grey, depth tested with a small bias (edges on the far side are
  hidden, edges across air show);
- the fur as depth-tested lines: each segment of each hair's control polygon is projected and
  sampled once per pixel it crosses, each sample is tested against the ray-cast depth buffer,
  and the samples that pass are averaged per pixel (many hairs in a pixel blend, so a dense
  groom reads as a coat rather than noise). Hair colour goes from a dark root to a tip in its
  guide's colour. Hairs that show cross-talk (``core.crosstalk``) are drawn red;
- the guides as white lines on top (depth tested): the curves their prims' type / basis / wrap
  define (``core.curves``), not their control points.

The camera is a pinhole looking at the object along a named view (``front``, ``side``,
``top``, ``back``, relative to the stage's up axis) or a direction ``x,y,z`` (from the object
towards the camera, world space), framed so the skin and fur fill 90% of the picture.

Pictures are written as 8-bit RGB PNG with ``zlib`` + ``struct`` (tEXt chunks carry the
numbers); captions use a built-in 5x7 bitmap font.
"""

from __future__ import annotations

import os
import struct
import zlib
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from fertility_usd import sketch
from fertility_usd.errors import InputError, UsageError
from fertility_usd.sketch import triangle_edges

__all__ = ["Scene", "Camera", "Picture", "scene_from_asset", "scene_from_layer", "render", "compare_legacy",
           "write_png", "read_png", "draw_text", "preview_file", "VIEWS"]

VIEWS = ("front", "side", "top", "back")
#: hairs groomed in memory when no fur layer is given (spread over the skin area)
PREVIEW_HAIRS = 30000
#: line samples the fur may take before hairs are thinned (level of detail, see _fur_layers)
FUR_SAMPLE_BUDGET = 16_000_000

SKIN_TINT = 0.55          # share of the cell colour in the skin colour (rest: light grey)
BACKGROUND = (0.16, 0.17, 0.19)
STYLE_EDGE_RGB = (0.08, 0.08, 0.10)
GUIDE_RGB = (1.0, 1.0, 1.0)
CROSSTALK_RGB = (1.0, 0.08, 0.05)
ROOT_RGB = np.array([0.10, 0.07, 0.05], np.float32)


# --------------------------------------------------------------------------------------------
# the scene


@dataclass(eq=False)
class Scene:
    """World-space arrays of what a picture shows."""

    skin_points: np.ndarray            # (V, 3)
    skin_triangles: np.ndarray         # (T, 3) int
    vertex_cell: np.ndarray            # (V,) guide number per skin point, -1 none
    style_points: np.ndarray           # (G, 3) guide roots (NaN rows: dropped)
    style_edges: np.ndarray            # (E, 2) rows of style_points
    fur_points: np.ndarray             # (H, C, 3) control points
    fur_guide: np.ndarray              # (H,) the guide with the largest weight (colour)
    guide_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))   # (P, 3)
    guide_counts: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    fur_flag: np.ndarray | None = None  # (H,) bool: hairs with cross-talk (drawn red)
    links: np.ndarray | None = None     # (K, 2, 3) root -> far guide root of flagged hairs
    up_axis: str = "Y"
    label: str = ""
    numbers: dict = field(default_factory=dict)   # for captions and the PNG's tEXt chunks


def _dominant(gi, gw) -> np.ndarray:
    gi = np.asarray(gi).reshape(-1, 3)
    gw = np.asarray(gw).reshape(-1, 3)
    return gi[np.arange(gi.shape[0]), np.argmax(gw, axis=1)] if gi.shape[0] else np.zeros(0, np.int64)


def _up_axis(stage) -> str:
    from pxr import UsdGeom

    return str(UsdGeom.GetStageUpAxis(stage))


def scene_from_binding(binding, fur, *, up_axis="Y", crosstalk_samples=0, label="") -> Scene:
    """A scene from ``pipeline.bind_groom`` + ``pipeline.grow_fur`` (optionally with cross-talk)."""
    from fertility_usd.core.crosstalk import cross_talk

    skin, style = binding.skin, binding.style
    flag, links, numbers = None, None, {}
    if crosstalk_samples:
        ct = cross_talk(skin, style, fur.root_tri, fur.root_bary, fur.guide_indices, fur.guide_weights,
                        max_samples=int(crosstalk_samples), seed=binding.request.seed)
        flag = np.zeros(fur.count, bool)
        flag[ct.offending_rows] = True
        numbers = {"crosstalk_share": ct.share, "crosstalk_offenders": ct.offenders, "crosstalk_checked": ct.checked,
                   "crosstalk_multiple": ct.multiple}
        rows = ct.offending_rows
        if rows.size:
            # link each flagged hair to its weighted guide farthest in a straight line
            g = fur.guide_indices[rows]
            d = np.linalg.norm(style.roots[g] - fur.root_position[rows, None, :], axis=2)
            d = np.where(fur.guide_weights[rows] > 1e-3, np.nan_to_num(d, nan=-1), -1)
            far = g[np.arange(rows.size), np.argmax(d, axis=1)]
            links = np.stack([fur.root_position[rows], style.roots[far]], axis=1)
    gs = _drawn_guides(binding.guide_src)
    return Scene(skin_points=skin.points, skin_triangles=skin.triangles, vertex_cell=style.vertex_cell,
                 style_points=style.roots, style_edges=style.edges, fur_points=fur.points,
                 fur_guide=_dominant(fur.guide_indices, fur.guide_weights), guide_points=gs.points,
                 guide_counts=gs.counts, fur_flag=flag, links=links, up_axis=up_axis, label=label,
                 numbers={"hairs": int(fur.count), "method": style.method, **numbers})


def _drawn_guides(gs):
    """The guides as the curves their prims define (cubic ones sampled along the curve)."""
    from fertility_usd.core.curves import CurveSet, drawn_polylines

    bases, basis_of_curve = gs.curve_bases()
    return drawn_polylines(CurveSet(gs.points, gs.counts), bases, basis_of_curve)


def _open(path):
    from fertility_usd.usd import stage as stage_mod

    return stage_mod.open_stage(path)[0]


def groom_in_memory(stage, *, hairs=PREVIEW_HAIRS, density=None, method=None, groom=None, log=None,
                    max_memory=None, pixels=0, what="preview"):
    """``[(binding, fur)]`` for the grooms of ``stage`` at a modest density (about ``hairs`` hairs
    each), planned first against the budget (``sketch.groom_in_memory``)."""
    return sketch.groom_in_memory(stage, hairs=hairs, density=density, method=method, groom=groom, log=log,
                                  max_memory=max_memory, pixels=pixels, what=what)


def scene_from_asset(asset, *, hairs=PREVIEW_HAIRS, density=None, method=None, crosstalk_samples=0, groom=None,
                     log=None, max_memory=None, pixels=0) -> Scene:
    """Groom ``asset`` (path or stage) in memory and return the scene of its first (or named) groom."""
    stage = asset if not isinstance(asset, (str, os.PathLike)) else _open(asset)
    binding, fur = groom_in_memory(stage, hairs=hairs, density=density, method=method, groom=groom, log=log,
                                   max_memory=max_memory, pixels=pixels)[0]
    return scene_from_binding(binding, fur, up_axis=_up_axis(stage), crosstalk_samples=crosstalk_samples,
                              label=binding.style.method)


def scene_from_layer(asset, layer, *, groom=None) -> Scene:
    """The scene of a fur layer we wrote, composed over ``asset`` (or an entry layer alone)."""
    from fertility_usd import inspection

    stage = inspection.compose(layer, asset)
    furs = inspection.fur_prims(stage)
    if groom is not None:
        furs = [f for f in furs if f.GetName() == groom]
    if not furs:
        raise InputError(f"{layer}: no fur prim written by fertility-usd" + (f" named {groom!r}" if groom else ""))
    data = inspection.read_fur(furs[0])
    skin_path = data["skin_path"]
    from fertility_usd.core.skin import triangulate
    from fertility_usd.usd import read

    if not skin_path:
        raise InputError(f"{layer}: cannot tell which skin the fur {furs[0].GetPath()} grows on")
    src = read.read_skin(stage, skin_path)
    skin = triangulate(src.points, src.face_counts, src.face_indices, src.hole_indices, name=src.prim_path)
    cell = inspection.skin_cell(stage, skin_path, furs[0].GetName(), skin.n_points)
    style_pts, style_tris = inspection.read_style_mesh(stage, data["style_path"])
    cand = read.find_candidates(stage)
    gpts, gcounts = np.zeros((0, 3)), np.zeros(0, np.int64)
    if cand.curves:
        try:
            gs = _drawn_guides(read.read_guides(stage, cand.curves))
            gpts, gcounts = gs.points, gs.counts
        except InputError:
            pass
    return Scene(skin_points=skin.points, skin_triangles=skin.triangles, vertex_cell=cell,
                 style_points=style_pts, style_edges=triangle_edges(style_tris), fur_points=data["points"],
                 fur_guide=_dominant(data["guide_indices"], data["guide_weights"]), guide_points=gpts,
                 guide_counts=gcounts, up_axis=_up_axis(stage), label=str(furs[0].GetPath()),
                 numbers={"hairs": int(data["points"].shape[0])})


# --------------------------------------------------------------------------------------------
# the camera


def _view_direction(view, up_axis):
    """Unit vector from the object towards the camera, and the camera's up vector."""
    up = np.array([0.0, 0.0, 1.0]) if up_axis == "Z" else np.array([0.0, 1.0, 0.0])
    front = np.array([0.0, -1.0, 0.0]) if up_axis == "Z" else np.array([0.0, 0.0, 1.0])
    side = np.array([1.0, 0.0, 0.0])
    if isinstance(view, str) and view in VIEWS:
        d = {"front": front, "back": -front, "side": side, "top": up}[view]
    else:
        if isinstance(view, str):
            try:
                d = np.array([float(x) for x in view.split(",")])
            except ValueError:
                d = np.zeros(0)
        else:
            d = np.asarray(view, np.float64).reshape(-1)
        if d.shape != (3,) or not np.isfinite(d).all() or np.linalg.norm(d) == 0:
            raise UsageError(f"view must be one of {', '.join(VIEWS)} or a direction x,y,z; got {view!r}")
    d = d / np.linalg.norm(d)
    cam_up = up if abs(float(d @ up)) < 0.99 else -front
    return d, cam_up


@dataclass
class Camera:
    eye: np.ndarray        # (3,)
    forward: np.ndarray    # (3,) unit, into the picture
    right: np.ndarray      # (3,) unit
    up: np.ndarray         # (3,) unit
    focal: float           # pixels
    cx: float
    cy: float
    width: int
    height: int

    @classmethod
    def framing(cls, scene: Scene, view="front", width=800, height=600, *, fill=0.9) -> "Camera":
        """Look along ``view`` and fit the skin and fur into ``fill`` of the picture."""
        width, height = int(width), int(height)
        if not (8 <= width <= 16384 and 8 <= height <= 16384):
            raise UsageError(f"picture size must be between 8 and 16384 pixels a side; got {width} x {height}")
        d, up = _view_direction(view, scene.up_axis)
        pts = np.asarray(scene.skin_points, np.float64)
        fur = np.asarray(scene.fur_points).reshape(-1, 3)
        if fur.shape[0]:
            step = max(1, fur.shape[0] // 200000)
            pts = np.concatenate([pts, fur[::step].astype(np.float64)])
        pts = pts[np.isfinite(pts).all(axis=1)]
        if pts.shape[0] == 0:
            raise InputError("nothing to show: the skin has no finite points")
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        center = (lo + hi) / 2
        radius = max(float(np.linalg.norm(hi - lo)) / 2, 1e-9)
        forward = -d
        right = np.cross(forward, up)
        right /= np.linalg.norm(right)
        cam_up = np.cross(right, forward)
        eye = center + d * radius * 3.0
        rel = pts - eye
        z = rel @ forward
        x = (rel @ right) / z
        y = (rel @ cam_up) / z
        fx = fill * width / max(float(x.max() - x.min()), 1e-12)
        fy = fill * height / max(float(y.max() - y.min()), 1e-12)
        f = min(fx, fy)
        cx = width / 2 - f * (x.max() + x.min()) / 2
        cy = height / 2 + f * (y.max() + y.min()) / 2
        return cls(eye=eye, forward=forward, right=right, up=cam_up, focal=float(f), cx=float(cx), cy=float(cy),
                   width=width, height=height)

    def rays(self):
        """``(W*H, 3)`` float32 origins and unit directions through the pixel centres (row-major)."""
        j = (np.arange(self.width, dtype=np.float64) + 0.5 - self.cx) / self.focal
        i = (self.cy - (np.arange(self.height, dtype=np.float64) + 0.5)) / self.focal
        d = (self.forward[None, None, :] + j[None, :, None] * self.right[None, None, :]
             + i[:, None, None] * self.up[None, None, :]).reshape(-1, 3)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        o = np.broadcast_to(self.eye.astype(np.float32), d.shape)
        return np.ascontiguousarray(o), d.astype(np.float32)

    def project(self, p):
        """``(N, 3)`` -> pixel x, pixel y, distance from the eye (NaN behind the camera)."""
        p = np.asarray(p, np.float32)
        rel = p - self.eye.astype(np.float32)
        m = np.stack([self.right, self.up, self.forward], axis=1).astype(np.float32)
        c = rel @ m
        z = c[:, 2]
        bad = z <= 1e-9
        z = np.where(bad, np.nan, z)
        px = self.cx + self.focal * c[:, 0] / z
        py = self.cy - self.focal * c[:, 1] / z
        dist = np.sqrt(np.einsum("ij,ij->i", c, c))
        return px, py, np.where(bad, np.nan, dist)


# --------------------------------------------------------------------------------------------
# rendering


@dataclass(eq=False)
class Picture:
    rgb: np.ndarray          # (H, W, 3) uint8
    hit: np.ndarray          # (H, W) bool: the skin is seen there
    cell: np.ndarray         # (H, W) int guide cell seen (-2 background, -1 no guide)
    fur: np.ndarray          # (H, W) float32 fur samples that passed the depth test (weighted)
    depth: np.ndarray        # (H, W) float32 distance to the skin (inf: background)
    timings: dict = field(default_factory=dict)
    fur_stride: int = 1      # level of detail: every fur_stride-th hair was drawn (weight fur_stride)


def _raycast(scene: Scene, cam: Camera):
    from embreex import rtcore_scene as rtc
    from embreex.mesh_construction import TriangleMesh

    pts = np.ascontiguousarray(scene.skin_points, np.float32)
    tris = np.ascontiguousarray(scene.skin_triangles, np.int32)
    es = rtc.EmbreeScene()
    TriangleMesh(es, pts, tris)
    o, d = cam.rays()
    res = es.run(o, d, output=1)
    return res, d


def _segments_raster(a, b, ta, tb, cam: Camera, zbuf, bias, max_len=4096, proj=None):
    """Samples of segments ``a -> b`` (``(S, 3)``) that pass the depth test.

    ``proj``: the already projected ``(ax, ay, ad, bx, by, bd)``. Returns ``(pixel index,
    segment row, t along the hair)`` of the visible samples.
    """
    W, H = cam.width, cam.height
    if proj is None:
        ax, ay, ad = cam.project(a)
        bx, by, bd = cam.project(b)
    else:
        ax, ay, ad, bx, by, bd = proj
    ok = np.isfinite(ax) & np.isfinite(bx) & np.isfinite(ay) & np.isfinite(by)
    ok &= ~(((ax < 0) & (bx < 0)) | ((ay < 0) & (by < 0)) | ((ax >= W) & (bx >= W)) | ((ay >= H) & (by >= H)))
    rows = np.flatnonzero(ok)
    if rows.size == 0:
        return np.zeros(0, np.int64), rows, np.zeros(0, np.float32)
    ax, ay, ad, bx, by, bd = ax[rows], ay[rows], ad[rows], bx[rows], by[rows], bd[rows]
    dx, dy, dd = bx - ax, by - ay, bd - ad
    n = np.ceil(np.maximum(np.abs(dx), np.abs(dy))).astype(np.int64)
    np.clip(n, 1, max_len, out=n)
    first = np.cumsum(n) - n
    t = np.arange(int(n.sum()), dtype=np.float32)
    t -= np.repeat(first.astype(np.float32), n)
    t += 0.5
    t /= np.repeat(n.astype(np.float32), n)
    x = np.repeat(ax, n) + t * np.repeat(dx, n)
    y = np.repeat(ay, n) + t * np.repeat(dy, n)
    inside = (x >= 0) & (y >= 0) & (x < W) & (y < H)
    xi = x.astype(np.int32)
    yi = y.astype(np.int32)
    pix = yi * np.int32(W) + xi
    pix[~inside] = 0
    dist = np.repeat(ad, n) + t * np.repeat(dd, n)
    vis = inside & (dist <= zbuf[pix] + bias)
    seg = np.repeat(np.arange(rows.size, dtype=np.int32), n)[vis]
    tv = t[vis]
    along = ta[rows][seg] + tv * (tb - ta)[rows][seg]
    return pix[vis], rows[seg], along


def _fur_layers(scene: Scene, cam: Camera, zbuf, bias, colors, threads=2, chunk_hairs=None,
                max_samples=FUR_SAMPLE_BUDGET):
    """Per-pixel sample count and colour sums of the fur (normal hairs, and flagged ones).

    Level of detail: when drawing every hair would take more than ``max_samples`` line samples
    (a pixel then holds dozens of hairs and its colour no longer changes), every k-th hair is
    drawn with weight k (hairs flagged for cross-talk are always drawn).
    """
    pts = np.asarray(scene.fur_points)
    Hh, C = pts.shape[:2]
    npx = cam.width * cam.height
    if Hh == 0 or C < 2:
        return np.zeros(npx), np.zeros((npx, 3)), np.zeros(npx), 1
    flag = scene.fur_flag if scene.fur_flag is not None else np.zeros(Hh, bool)
    hair_rgb = colors[np.clip(scene.fur_guide, 0, None)].astype(np.float32)
    hair_rgb[np.asarray(scene.fur_guide) < 0] = 0.6
    tip_rgb = np.minimum(hair_rgb * 1.15 + 0.08, 1.0)
    stride = 1
    if max_samples and Hh > 1000:
        probe = np.arange(0, Hh, max(1, Hh // 2000))
        px, py, _ = cam.project(np.asarray(pts[probe], np.float32).reshape(-1, 3))
        px, py = px.reshape(probe.size, C), py.reshape(probe.size, C)
        per_hair = np.nansum(np.maximum(np.abs(np.diff(px, axis=1)), np.abs(np.diff(py, axis=1))) + 1, axis=1)
        expected = float(np.nanmean(per_hair)) * Hh
        stride = max(1, int(np.ceil(expected / max_samples)))
    keep = np.flatnonzero((np.arange(Hh) % stride == 0) | flag) if stride > 1 else np.arange(Hh)
    weight = np.where(flag[keep], 1.0, float(stride)).astype(np.float32)
    chunk = chunk_hairs or max(1, 300000 // (C - 1))
    ta = (np.arange(C - 1, dtype=np.float32) / (C - 1))
    tb = (np.arange(1, C, dtype=np.float32) / (C - 1))

    def work(start):
        sel = keep[start:start + chunk]
        h = sel.size
        p = np.asarray(pts[sel], np.float32)
        px, py, pd = cam.project(p.reshape(-1, 3))
        px, py, pd = px.reshape(h, C), py.reshape(h, C), pd.reshape(h, C)
        proj = tuple(np.ascontiguousarray(v).reshape(-1) for v in
                     (px[:, :-1], py[:, :-1], pd[:, :-1], px[:, 1:], py[:, 1:], pd[:, 1:]))
        pix, row, along = _segments_raster(None, None, np.tile(ta, h), np.tile(tb, h), cam, zbuf, bias, proj=proj)
        local = row // (C - 1)
        hair = sel[local]
        f = flag[hair]
        w = (0.25 + 0.75 * along)[:, None]
        rgb = ROOT_RGB[None, :] * (1 - w) + tip_rgb[hair] * w
        wt = weight[start + local]
        nf = ~f
        pn, wn = pix[nf], wt[nf]
        cnt = np.bincount(pn, weights=wn, minlength=npx)
        sums = np.stack([np.bincount(pn, weights=rgb[nf, c] * wn, minlength=npx) for c in range(3)], axis=1)
        red = np.bincount(pix[f], minlength=npx).astype(np.float64)
        return cnt, sums, red

    cnt = np.zeros(npx)
    sums = np.zeros((npx, 3))
    red = np.zeros(npx)
    with ThreadPoolExecutor(max_workers=max(1, threads)) as ex:
        for c_, s_, r_ in ex.map(work, range(0, keep.size, chunk)):
            cnt += c_
            sums += s_
            red += r_
    return cnt, sums, red, stride


def _lines(p0, p1, cam, zbuf, bias):
    """Pixels of the visible samples of segments ``p0 -> p1``."""
    n = np.asarray(p0).shape[0]
    if n == 0:
        return np.zeros(0, np.int64)
    z = np.zeros(n, np.float32)
    pix, _, _ = _segments_raster(np.asarray(p0, np.float32), np.asarray(p1, np.float32), z, z, cam, zbuf, bias)
    return pix


def _thicken(pix, W, H):
    x, y = pix % W, pix // W
    out = [pix]
    for dx, dy in ((1, 0), (0, 1), (1, 1)):
        xx, yy = np.minimum(x + dx, W - 1), np.minimum(y + dy, H - 1)
        out.append(yy * W + xx)
    return np.concatenate(out)


def render(scene: Scene, cam: Camera, *, style_edges=True, guides=True, fur=True, threads=2,
           fur_samples=FUR_SAMPLE_BUDGET) -> Picture:
    """Ray cast the skin and draw the style mesh, fur and guides over it (see the module docstring)."""
    import time as _time

    from fertility_usd.usd.write import guide_colors

    clock = _time.perf_counter
    timings = {}
    t = clock()
    W, H = cam.width, cam.height
    res, dirs = _raycast(scene, cam)
    prim = res["primID"]
    hit = prim >= 0
    timings["raycast"] = clock() - t

    t = clock()
    npx = W * H
    zbuf = np.where(hit, res["tfar"], np.inf).astype(np.float32)
    rgb = np.empty((npx, 3), np.float32)
    rgb[:] = BACKGROUND
    cell_img = np.full(npx, -2, np.int64)
    ncell = int(max(np.max(scene.vertex_cell, initial=-1), np.max(scene.fur_guide, initial=-1)) + 1)
    colors = guide_colors(np.arange(max(ncell, 1)))
    if hit.any():
        rows = np.flatnonzero(hit)
        tri = np.asarray(scene.skin_triangles)[prim[rows]]
        u, v = res["u"][rows], res["v"][rows]
        bary = np.stack([1 - u - v, u, v], axis=1)
        corner = tri[np.arange(rows.size), np.argmax(bary, axis=1)]
        cells = np.asarray(scene.vertex_cell)[corner]
        cell_img[rows] = cells
        ng = res["Ng"][rows].astype(np.float32)
        ng /= np.maximum(np.linalg.norm(ng, axis=1, keepdims=True), 1e-30)
        d = dirs[rows]
        facing = np.sign(-(ng * d).sum(axis=1, keepdims=True))
        ng = ng * np.where(facing == 0, 1, facing)  # two-sided: face the camera
        key = (0.35 * cam.right + 0.75 * cam.up - 0.55 * cam.forward).astype(np.float32)
        key /= np.linalg.norm(key)
        shade = 0.18 + 0.47 * np.clip(-(ng * d).sum(axis=1), 0, 1) + 0.40 * np.clip(ng @ key, 0, 1)
        base = np.where(cells[:, None] >= 0, colors[np.clip(cells, 0, None)], 0.45)
        skin_rgb = SKIN_TINT * base + (1 - SKIN_TINT) * 0.85
        rgb[rows] = np.clip(skin_rgb * shade[:, None], 0, 1)
    timings["shade"] = clock() - t

    size = float(np.linalg.norm(np.ptp(np.asarray(scene.skin_points), axis=0)))
    bias = np.float32(0.004 * size)

    t = clock()
    if style_edges and len(scene.style_edges):
        sp = np.asarray(scene.style_points, np.float64)
        e = np.asarray(scene.style_edges)
        ok = np.isfinite(sp[e]).all(axis=(1, 2))
        pix = _lines(sp[e[ok, 0]], sp[e[ok, 1]], cam, zbuf, np.float32(0.02 * size))
        rgb[pix] = rgb[pix] * 0.25 + np.asarray(STYLE_EDGE_RGB, np.float32) * 0.75
    timings["style_edges"] = clock() - t

    t = clock()
    fur_cnt = np.zeros(npx)
    stride = 1
    if fur:
        fur_cnt, sums, red, stride = _fur_layers(scene, cam, zbuf, bias, colors, threads=threads,
                                                                 max_samples=fur_samples)
        has = fur_cnt > 0
        mean = sums[has] / fur_cnt[has, None]
        alpha = (1 - np.exp(-0.6 * fur_cnt[has]))[:, None]
        rgb[has] = rgb[has] * (1 - alpha) + mean * alpha
        if red.any():
            r = red > 0
            a = (1 - np.exp(-1.5 * red[r]))[:, None]
            rgb[r] = rgb[r] * (1 - a) + np.asarray(CROSSTALK_RGB, np.float32) * a
            fur_cnt = fur_cnt + red
    timings["fur"] = clock() - t

    t = clock()
    if scene.links is not None and len(scene.links):
        pix = _lines(scene.links[:, 0], scene.links[:, 1], cam, zbuf, np.float32(0.02 * size))
        rgb[pix] = rgb[pix] * 0.4 + np.asarray(CROSSTALK_RGB, np.float32) * 0.6
    if guides and len(scene.guide_counts):
        gp = np.asarray(scene.guide_points, np.float64)
        counts = np.asarray(scene.guide_counts)
        ends = np.cumsum(counts)
        starts = ends - counts
        seg_a = np.concatenate([np.arange(s, e - 1) for s, e in zip(starts, ends)]) if counts.size else []
        seg_a = np.asarray(seg_a, np.int64)
        ok = np.isfinite(gp[seg_a]).all(axis=1) & np.isfinite(gp[seg_a + 1]).all(axis=1)
        pix = _lines(gp[seg_a[ok]], gp[seg_a[ok] + 1], cam, zbuf, bias * 2)
        pix = _thicken(pix, W, H) if max(W, H) >= 1600 else pix
        rgb[pix] = rgb[pix] * 0.35 + np.asarray(GUIDE_RGB, np.float32) * 0.65
    timings["guides"] = clock() - t

    img = (np.clip(rgb, 0, 1) * 255 + 0.5).astype(np.uint8).reshape(H, W, 3)
    return Picture(rgb=img, hit=hit.reshape(H, W), cell=cell_img.reshape(H, W), fur=fur_cnt.reshape(H, W).astype(np.float32),
                   depth=zbuf.reshape(H, W), timings=timings, fur_stride=stride)


# --------------------------------------------------------------------------------------------
# captions: a 5x7 bitmap font (columns, bit 0 = top row)

_FONT = {
    "0": (0x3E, 0x51, 0x49, 0x45, 0x3E), "1": (0x00, 0x42, 0x7F, 0x40, 0x00), "2": (0x42, 0x61, 0x51, 0x49, 0x46),
    "3": (0x21, 0x41, 0x45, 0x4B, 0x31), "4": (0x18, 0x14, 0x12, 0x7F, 0x10), "5": (0x27, 0x45, 0x45, 0x45, 0x39),
    "6": (0x3C, 0x4A, 0x49, 0x49, 0x30), "7": (0x01, 0x71, 0x09, 0x05, 0x03), "8": (0x36, 0x49, 0x49, 0x49, 0x36),
    "9": (0x06, 0x49, 0x49, 0x29, 0x1E), "A": (0x7E, 0x11, 0x11, 0x11, 0x7E), "B": (0x7F, 0x49, 0x49, 0x49, 0x36),
    "C": (0x3E, 0x41, 0x41, 0x41, 0x22), "D": (0x7F, 0x41, 0x41, 0x22, 0x1C), "E": (0x7F, 0x49, 0x49, 0x49, 0x41),
    "F": (0x7F, 0x09, 0x09, 0x09, 0x01), "G": (0x3E, 0x41, 0x49, 0x49, 0x7A), "H": (0x7F, 0x08, 0x08, 0x08, 0x7F),
    "I": (0x00, 0x41, 0x7F, 0x41, 0x00), "J": (0x20, 0x40, 0x41, 0x3F, 0x01), "K": (0x7F, 0x08, 0x14, 0x22, 0x41),
    "L": (0x7F, 0x40, 0x40, 0x40, 0x40), "M": (0x7F, 0x02, 0x0C, 0x02, 0x7F), "N": (0x7F, 0x04, 0x08, 0x10, 0x7F),
    "O": (0x3E, 0x41, 0x41, 0x41, 0x3E), "P": (0x7F, 0x09, 0x09, 0x09, 0x06), "Q": (0x3E, 0x41, 0x51, 0x21, 0x5E),
    "R": (0x7F, 0x09, 0x19, 0x29, 0x46), "S": (0x46, 0x49, 0x49, 0x49, 0x31), "T": (0x01, 0x01, 0x7F, 0x01, 0x01),
    "U": (0x3F, 0x40, 0x40, 0x40, 0x3F), "V": (0x1F, 0x20, 0x40, 0x20, 0x1F), "W": (0x3F, 0x40, 0x38, 0x40, 0x3F),
    "X": (0x63, 0x14, 0x08, 0x14, 0x63), "Y": (0x07, 0x08, 0x70, 0x08, 0x07), "Z": (0x61, 0x51, 0x49, 0x45, 0x43),
    " ": (0, 0, 0, 0, 0), ".": (0x00, 0x60, 0x60, 0x00, 0x00), ",": (0x00, 0x50, 0x30, 0x00, 0x00),
    ":": (0x00, 0x36, 0x36, 0x00, 0x00), "%": (0x23, 0x13, 0x08, 0x64, 0x62), "(": (0x00, 0x1C, 0x22, 0x41, 0x00),
    ")": (0x00, 0x41, 0x22, 0x1C, 0x00), "-": (0x08, 0x08, 0x08, 0x08, 0x08), "=": (0x14, 0x14, 0x14, 0x14, 0x14),
    "/": (0x20, 0x10, 0x08, 0x04, 0x02), "+": (0x08, 0x08, 0x3E, 0x08, 0x08), "_": (0x40, 0x40, 0x40, 0x40, 0x40),
    "x": (0x22, 0x14, 0x08, 0x14, 0x22), "'": (0x00, 0x05, 0x03, 0x00, 0x00),
}


def text_size(text, scale=2):
    return (6 * len(text) - 1) * scale, 7 * scale


def draw_text(img, text, x, y, *, scale=2, rgb=(255, 255, 255)):
    """Draw ``text`` (upper case, digits, a little punctuation) into ``img`` (H, W, 3) uint8 at (x, y)."""
    H, W = img.shape[:2]
    for n, ch in enumerate(str(text)):
        cols = _FONT.get(ch) or _FONT.get(ch.upper()) or _FONT["-"]
        for cx, bits in enumerate(cols):
            for ry in range(7):
                if bits >> ry & 1:
                    x0 = x + (n * 6 + cx) * scale
                    y0 = y + ry * scale
                    if 0 <= x0 < W and 0 <= y0 < H:
                        img[y0:min(H, y0 + scale), x0:min(W, x0 + scale)] = rgb
    return img


def caption(img, lines, *, scale=2, pad=6) -> np.ndarray:
    """``img`` with a strip of text lines below it."""
    H, W = img.shape[:2]
    lh = 7 * scale + 4
    strip = np.empty((pad * 2 + lh * len(lines), W, 3), np.uint8)
    strip[:] = (24, 24, 28)
    for i, line in enumerate(lines):
        draw_text(strip, line, pad, pad + i * lh, scale=scale)
    return np.concatenate([img, strip], axis=0)


# --------------------------------------------------------------------------------------------
# PNG


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def png_bytes(rgb, text: dict | None = None, level=6) -> bytes:
    a = np.ascontiguousarray(rgb, np.uint8)
    if a.ndim != 3 or a.shape[2] != 3:
        raise ValueError(f"an RGB picture must be (H, W, 3); got {a.shape}")
    H, W = a.shape[:2]
    raw = np.zeros((H, 1 + 3 * W), np.uint8)   # filter byte 0 (none) per row
    raw[:, 1:] = a.reshape(H, -1)
    out = [b"\x89PNG\r\n\x1a\n", _chunk(b"IHDR", struct.pack(">IIBBBBB", W, H, 8, 2, 0, 0, 0))]
    for k, v in (text or {}).items():
        out.append(_chunk(b"tEXt", str(k).encode("latin-1", "replace")[:79] + b"\0"
                          + str(v).encode("latin-1", "replace")))
    out.append(_chunk(b"IDAT", zlib.compress(raw.tobytes(), level)))
    out.append(_chunk(b"IEND", b""))
    return b"".join(out)


def write_png(path, rgb, text: dict | None = None) -> str:
    """Write ``rgb`` (H, W, 3) uint8 as a PNG (atomically: a temporary file, then a rename)."""
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        from fertility_usd.errors import OutputError

        raise OutputError(f"{path}: the output folder {folder} does not exist")
    data = png_bytes(rgb, text)
    tmp = os.path.join(folder, f".{os.path.basename(path)}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return os.path.abspath(path)


def read_png(path):
    """``(rgb (H, W, 3) uint8, text dict)`` of a PNG this module wrote (8-bit RGB, filter 0)."""
    data = open(path, "rb").read()
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError(f"{path}: not a PNG")
    pos, idat, text = 8, [], {}
    W = H = 0
    while pos < len(data):
        n = struct.unpack(">I", data[pos:pos + 4])[0]
        kind, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + n]
        pos += 12 + n
        if kind == b"IHDR":
            W, H = struct.unpack(">II", body[:8])
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"tEXt":
            k, v = body.split(b"\0", 1)
            text[k.decode("latin-1")] = v.decode("latin-1")
    raw = np.frombuffer(zlib.decompress(b"".join(idat)), np.uint8).reshape(H, 1 + 3 * W)
    return raw[:, 1:].reshape(H, W, 3).copy(), text


# --------------------------------------------------------------------------------------------
# the command's jobs


def _share_text(numbers):
    if "crosstalk_share" not in numbers:
        return "cross-talk: not checked"
    return (f"cross-talk {100 * numbers['crosstalk_share']:.1f}% "
            f"({numbers['crosstalk_offenders']}/{numbers['crosstalk_checked']} hairs)")


def compare_legacy(asset, *, view="front", width=640, height=560, hairs=PREVIEW_HAIRS, density=None,
                   crosstalk_samples=2000, groom=None, log=None, max_memory=None):
    """Legacy point-cloud style mesh (left) and the geodesic one (right) on the same asset.

    Returns ``(rgb, numbers)``: the side-by-side picture with captions, and per method the
    cross-talk share, offenders, hairs checked, style triangles and edges.
    """
    stage = asset if not isinstance(asset, (str, os.PathLike)) else _open(asset)
    up = _up_axis(stage)
    panels, numbers, scenes = [], {}, []
    for method in ("legacy", "geodesic"):
        binding, fur = groom_in_memory(stage, hairs=hairs, density=density, method=method, groom=groom, log=log,
                                       max_memory=max_memory, pixels=2 * width * height)[0]
        sc = scene_from_binding(binding, fur, up_axis=up, crosstalk_samples=crosstalk_samples or fur.count,
                                label=method)
        sc.numbers.update(triangles=int(binding.style.triangles.shape[0]), edges=int(binding.style.edges.shape[0]))
        scenes.append(sc)
    cam = Camera.framing(scenes[0], view, width, height)
    for sc in scenes:
        pic = render(sc, cam)
        n = sc.numbers
        title = "OLD: POINT-CLOUD STYLE MESH" if sc.label == "legacy" else "NEW: GEODESIC STYLE MESH"
        lines = [title, _share_text(n), f"{n['triangles']} style triangles, {n['hairs']} hairs"]
        panels.append(caption(pic.rgb, lines))
        numbers[sc.label] = {k: n[k] for k in ("crosstalk_share", "crosstalk_offenders", "crosstalk_checked",
                                               "triangles", "edges", "hairs")}
    gap = np.full((panels[0].shape[0], 4, 3), 60, np.uint8)
    return np.concatenate([panels[0], gap, panels[1]], axis=1), numbers


def preview_file(asset, output, *, fur_layer=None, view="front", size=(800, 600), compare=False, hairs=PREVIEW_HAIRS,
                 density=None, crosstalk_samples=0, groom=None, log=None, max_memory=None) -> dict:
    """What ``fertility-usd preview`` does; returns the numbers it printed and stored in the PNG.

    ``max_memory``: the budget of a groom made in memory (see ``pipeline.groom``).
    """
    import time as _time

    t0 = _time.perf_counter()
    out = os.fspath(output)
    if not out.lower().endswith(".png"):
        raise UsageError(f"{out}: the picture must end in .png")
    if not os.path.isdir(os.path.dirname(os.path.abspath(out))):
        from fertility_usd.errors import OutputError

        raise OutputError(f"{out}: the output folder {os.path.dirname(os.path.abspath(out))} does not exist")
    W, H = (int(size[0]), int(size[1]))
    if compare:
        if fur_layer is not None:
            raise UsageError("--compare-legacy grooms the asset twice in memory; leave out the fur layer")
        rgb, numbers = compare_legacy(asset, view=view, width=W, height=H, hairs=hairs, density=density,
                                      crosstalk_samples=crosstalk_samples, groom=groom, log=log,
                                      max_memory=max_memory)
        text = {"Software": "fertility-usd preview --compare-legacy"}
        for m, n in numbers.items():
            for k, v in n.items():
                text[f"fertility:{m}:{k}"] = v
        result = {"output": write_png(out, rgb, text), "compare": numbers}
    else:
        if fur_layer is not None:
            scene = scene_from_layer(asset, fur_layer, groom=groom)
        else:
            scene = scene_from_asset(asset, hairs=hairs, density=density, crosstalk_samples=crosstalk_samples,
                                     groom=groom, log=log, max_memory=max_memory, pixels=W * H)
        cam = Camera.framing(scene, view, W, H)
        pic = render(scene, cam)
        text = {"Software": "fertility-usd preview", **{f"fertility:{k}": v for k, v in scene.numbers.items()}}
        rgb = pic.rgb
        if "crosstalk_share" in scene.numbers:
            rgb = caption(rgb, [_share_text(scene.numbers)])
        result = {"output": write_png(out, rgb, text), "hairs": scene.numbers.get("hairs", 0),
                  "skin_share": float(pic.hit.mean()), "fur_pixels": int((pic.fur > 0).sum()),
                  "timings": {k: round(v, 4) for k, v in pic.timings.items()}}
        if "crosstalk_share" in scene.numbers:
            result["crosstalk"] = {k: scene.numbers[k] for k in ("crosstalk_share", "crosstalk_offenders",
                                                                  "crosstalk_checked")}
    result["seconds"] = round(_time.perf_counter() - t0, 3)
    return result
