"""Does the fur follow its guides' curves? And what evaluating cubic guides costs per frame.

Shape (issue 18's measure): the hand sample's guides re-authored as 7-control-point cubic curves
(``bezier`` nonperiodic, two segments bending sideways; ``bspline`` pinned and ``catmullRom``
pinned, an S-bend; the same S-bend points authored ``linear``), groomed with ``--cvs 16``. For
the hairs within 0.03 guide spacings of a guide root: the largest distance between the hair's
shape and its nearest guide's shape (offsets from the root, both curves evaluated as
UsdGeomBasisCurves defines them, read back from the layers as written, compared at equal
arc-length fractions), as a share of the guide's length; the median over those hairs.
Fur ``cubic`` is the layer as written (explicit phantom end points, the default), ``pinned`` with
``--curve-form pinned``, ``linear`` the same groom with ``--curve-type linear``
(the resampled blend itself), ``fit`` a pinned bspline whose control points are solved so that
it runs through those linear points (what writing interpolating control points would give).

Speed: 5000 guides of 7 control points evaluated and resampled to 16 points, the work every frame
of time-sampled guides repeats (``core.curves.resample_bases``), beside the linear resample.

    python benchmarks/guide_shapes.py [--density 20000] [--repeat 5]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

import fertility_usd  # noqa: F401  (registers the schema plugin before pxr.Usd is used)
from fertility_usd.core import curves as cv
from fertility_usd.usd.read import FUR_MARKER
from pxr import Sdf, Usd, UsdGeom, Vt

HAND = Path(__file__).resolve().parents[1] / "samples" / "hand.usda"
K = 201  # arc-length fractions compared


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def reauthored(guides: np.ndarray, which: str) -> np.ndarray:
    """``(G, 7, 3)`` control points of the re-authored guides (``guides (G, C, 3)`` as in the sample)."""
    root, tip = guides[:, 0], guides[:, -1]
    L = np.linalg.norm(tip - root, axis=1)[:, None, None]
    up = _unit(tip - root)
    axis = np.where(np.abs(up[:, 2:3]) < 0.9, [[0.0, 0, 1]], [[1.0, 0, 0]])
    side = _unit(np.cross(up, axis))
    if which == "bezier":  # knots at the root, half way 0.3 L aside, the tip; handles as a DCC
        a = np.array([0, .25, .25, .5, .75, .75, 1.0])  # draws them (aligned at the middle knot)
        b = np.array([0, 0, .3, .3, .3, 0, 0.0])
    else:  # an S-bend
        a = np.linspace(0, 1, 7)
        b = np.array([0, .2, .3, 0, -.3, -.2, 0.0])
    return root[:, None] + L * (a[None, :, None] * up[:, None] + b[None, :, None] * side[:, None])


def write_asset(path: Path, cvs: np.ndarray, form: cv.CurveBasis):
    layer = Sdf.Layer.CreateNew(str(path))
    layer.subLayerPaths.append(str(HAND))
    stage = Usd.Stage.Open(layer)
    g = UsdGeom.BasisCurves(stage.GetPrimAtPath("/Hand/Guides"))
    # the guides' transform is the sample's: author the points in its local space
    l2w = np.array(UsdGeom.XformCache().GetLocalToWorldTransform(g.GetPrim()), np.float64)
    flat = cvs.reshape(-1, 3)
    local = (np.c_[flat, np.ones(len(flat))] @ np.linalg.inv(l2w))[:, :3]
    g.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(local.astype(np.float32)))
    g.GetCurveVertexCountsAttr().Set(Vt.IntArray.FromNumpy(np.full(cvs.shape[0], cvs.shape[1], np.int32)))
    g.GetWidthsAttr().Set(Vt.FloatArray([0.004]))
    g.SetWidthsInterpolation(UsdGeom.Tokens.constant)
    g.GetTypeAttr().Set(form.type)
    g.GetBasisAttr().Set(form.basis)
    g.GetWrapAttr().Set(form.wrap)
    layer.Save()


def read_curves(stage, root: str, *, fur: bool):
    """World curves of every BasisCurves prim under ``root`` (fur prims only, or guides only):
    ``[(CurveSet, CurveBasis, phantoms, guide indices or None)]``.

    Fur goes through ``usd.fur_curves.read_fur_curves`` (either written form, one prim or
    parts): ``explicit`` fur is a nonperiodic bspline over the hair points with the ends
    repeated twice more, which is the pinned curve with Hydra's repeated phantoms; ``pinned``
    fur is evaluated as the spec's pinned curve (reflected phantoms)."""
    from fertility_usd.usd.fur_curves import read_fur_curves

    out = []
    cache = UsdGeom.XformCache()
    for prim in Usd.PrimRange(stage.GetPrimAtPath(root)):
        if not prim.IsA(UsdGeom.BasisCurves) or prim.HasAttribute(FUR_MARKER) != fur:
            continue
        if fur and prim.GetName().endswith("Proxy"):
            continue
        m = np.array(cache.GetLocalToWorldTransform(prim), np.float64)
        c = UsdGeom.BasisCurves(prim)
        tokens = cv.CurveBasis(str(c.GetTypeAttr().Get()), str(c.GetBasisAttr().Get()), str(c.GetWrapAttr().Get()))
        gi, phantoms = None, "reflect"
        if fur:
            fc = read_fur_curves(prim)
            p = np.asarray(fc.points, np.float64).reshape(-1, 3)
            counts = np.full(fc.hairs, fc.points_per_hair, np.int64)
            if fc.form in ("explicit", "pinned"):
                tokens = cv.CurveBasis("cubic", "bspline", "pinned")
                phantoms = "repeat" if fc.form == "explicit" else "reflect"
            gi = np.asarray(prim.GetAttribute("primvars:fertility:guideIndices").Get(), np.int64)
        else:
            p = np.asarray(c.GetPointsAttr().Get(), np.float64)
            counts = np.asarray(c.GetCurveVertexCountsAttr().Get(), np.int64)
        p = p @ m[:3, :3] + m[3, :3]
        out.append((cv.CurveSet(p, counts), tokens, phantoms, gi))
    return out


def shapes(curves: cv.CurveSet, form: cv.CurveBasis, phantoms="reflect"):
    """``(N, K, 3)`` offsets from the start at even arc-length fractions, and ``(N,)`` lengths."""
    if form.cubic:
        pts = cv.resample_cubic(curves, form, K, per_segment=64, phantoms=phantoms)
    else:
        pts = cv.resample(curves, K)
    L = np.linalg.norm(np.diff(pts, axis=1), axis=2).sum(axis=1)
    return pts - pts[:, :1], L


def interpolating(curves: cv.CurveSet):
    """Bspline control points whose pinned curve runs through every point of ``curves`` (all of
    one count n): joint i of a pinned bspline is ``(P[i-1] + 4 P[i] + P[i+1]) / 6`` inside and
    ``P[0]``, ``P[n-1]`` at the ends, with the spec's phantoms or Hydra's repeated ends alike."""
    n = int(curves.counts[0])
    A = np.zeros((n, n))
    A[0, 0] = A[-1, -1] = 1.0
    for i in range(1, n - 1):  # n x n, once
        A[i, i - 1:i + 2] = [1 / 6, 4 / 6, 1 / 6]
    q = curves.points.reshape(-1, n, 3)
    p = np.einsum("ij,hjk->hik", np.linalg.inv(A), q)
    return cv.CurveSet(p.reshape(-1, 3), curves.counts), cv.CurveBasis("cubic", "bspline", "pinned"), "repeat"


def measure(work: Path, name: str, form: cv.CurveBasis, cvs: np.ndarray, density: float, curve_type: str):
    from fertility_usd.pipeline import groom

    asset = work / f"{name}.usda"
    write_asset(asset, cvs, form)
    out = work / f"{name}_{curve_type}_fur.usdc"
    fit = curve_type == "fit"
    groom(str(asset), str(out), cvs=16, density=density, curve_type="cubic" if curve_type == "pinned" else
          "linear" if fit else curve_type, curve_form="pinned" if curve_type == "pinned" else None,
          quiet=True, validate=False)
    stage = Usd.Stage.Open(str(work / f"{name}_{curve_type}_fur.entry.usda"))
    (gcurves, gform, _, _), = read_curves(stage, "/Hand/Guides", fur=False)
    gshape, glen = shapes(gcurves, gform)
    groots = cv.start_points(gcurves, gform)
    spacing = float(np.median(cKDTree(groots).query(groots, k=2)[0][:, 1]))
    worst = []
    n_hairs = 0
    for fcurves, fform, phantoms, gi in read_curves(stage, "/Hand", fur=True):
        if fit:
            fcurves, fform, phantoms = interpolating(fcurves)
        n_hairs += fcurves.n_curves
        fstart = cv.start_points(fcurves, fform, phantoms)
        d, near = cKDTree(groots).query(fstart)
        sel = np.flatnonzero((d < 0.03 * spacing) & (near == gi[:, 0]))
        if not sel.size:
            continue
        fshape, _ = shapes(cv.subset(fcurves, sel), fform, phantoms)
        g = near[sel]
        worst.append(np.linalg.norm(fshape - gshape[g], axis=2).max(axis=1) / glen[g])
    worst = np.concatenate(worst) if worst else np.zeros(0)
    return worst, n_hairs, spacing, gcurves, gform


def phantom_gap(curves: cv.CurveSet, form: cv.CurveBasis) -> float:
    """Median over guides of the largest distance between the spec's pinned evaluation (reflected
    phantom points) and Hydra's (repeated end points), as a share of the length."""
    a, L = shapes(curves, form, "reflect")
    b, _ = shapes(curves, form, "repeat")
    return float(np.median(np.linalg.norm(a - b, axis=2).max(axis=1) / L))


def bench_eval(n_guides: int, repeat: int):
    rng = np.random.default_rng(0)
    base = rng.normal(size=(n_guides, 1, 3)) * 10
    cvs = base + np.cumsum(rng.normal(size=(n_guides, 7, 3)) * 0.1 + [0, 0, 1], axis=1)
    curves = cv.CurveSet(cvs.reshape(-1, 3), np.full(n_guides, 7))
    rows = []
    forms = [cv.CurveBasis("linear"), cv.CurveBasis("cubic", "bezier", "nonperiodic"),
             cv.CurveBasis("cubic", "bspline", "pinned"), cv.CurveBasis("cubic", "catmullRom", "pinned")]
    times = {f: [] for f in forms}
    for _ in range(repeat):  # alternate, so a busy spell of the machine hits every form alike
        for f in forms:
            t = time.perf_counter()
            cv.resample_bases(curves, [f], np.zeros(n_guides, np.int64), 16)
            times[f].append(time.perf_counter() - t)
    lin = min(times[forms[0]])
    for f in forms:
        rows.append((f.describe(), min(times[f]), min(times[f]) / lin))
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--density", type=float, default=20000.0)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    from fertility_usd.cli import tune_memory
    tune_memory()  # as the command line does
    stage = Usd.Stage.Open(str(HAND))
    g = UsdGeom.BasisCurves(stage.GetPrimAtPath("/Hand/Guides"))
    m = np.array(UsdGeom.XformCache().GetLocalToWorldTransform(g.GetPrim()), np.float64)
    pts = np.asarray(g.GetPointsAttr().Get(), np.float64) @ m[:3, :3] + m[3, :3]
    counts = np.asarray(g.GetCurveVertexCountsAttr().Get())
    sample = pts.reshape(counts.size, counts[0], 3)

    cases = [("bezier", cv.CurveBasis("cubic", "bezier", "nonperiodic"), "bezier"),
             ("bspline", cv.CurveBasis("cubic", "bspline", "pinned"), "s"),
             ("catmullRom", cv.CurveBasis("cubic", "catmullRom", "pinned"), "s"),
             ("linear", cv.CurveBasis("linear"), "s")]
    print(f"hand sample, {counts.size} guides re-authored with 7 control points, --cvs 16, density {args.density:g}")
    print(f"{'guides':<30} {'fur':<7} {'hairs':>6} {'measured':>8} {'median':>7} {'p90':>7} {'max':>7}"
          f" {'pinned: spec vs Hydra':>22}")
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for name, form, shape in cases:
            for curve_type in ("cubic", "pinned", "linear", "fit"):
                worst, n, spacing, gcurves, gform = measure(work, name, form, reauthored(sample, shape),
                                                            args.density, curve_type)
                gap = f"{100 * phantom_gap(gcurves, gform):.2f}%" if form.wrap == "pinned" and form.cubic else "-"
                q = (lambda p: f"{100 * np.percentile(worst, p):.2f}%") if worst.size else (lambda p: "-")
                print(f"{form.describe():<30} {curve_type:<7} {n:>6} {worst.size:>8} {q(50):>7} {q(90):>7}"
                      f" {q(100):>7} {gap:>22}")
    print()
    print("5000 guides x 7 control points resampled to 16 points (one frame of time-sampled guides), "
          f"best of {args.repeat}; machine shared, ratios are the figure")
    for name, t, r in bench_eval(5000, args.repeat):
        print(f"  {name:<30} {1000 * t:8.1f} ms  {r:5.1f}x linear")
    return 0


if __name__ == "__main__":
    sys.exit(main())
