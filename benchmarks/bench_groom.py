"""The whole ``fertility-usd groom`` process on a large asset: wall time, peak memory, stage timings.

Run: ``python benchmarks/bench_groom.py [--n 289] [--guides 5000] [--hairs 1000000] [--cvs 6]
[--curve-form explicit pinned]`` (forms alternated within each repeat)

Builds (once, cached in ``--work``) a ``.usdc`` asset: a ~1M-triangle closed skin (n=289) and
5000 guides of 6 points, then runs the installed command as a separate process, the way a
pipeline would, from reading the input to the written layer. For scale (shared/notes/facts.md,
same kind of 2-core machine): Blender 4.5's Interpolate Curves evaluates 1M hairs x 6 points
from 5000 guides on a 1M-triangle skin in ~1.6 s; a whole Blender process that imports the USD
and evaluates once takes ~6 s and 1.5 GiB.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from common import cube_sphere, fibonacci_sphere  # noqa: E402


def build_asset(path, n, guides, cvs):
    import fertility_usd  # noqa: F401
    from pxr import Usd, UsdGeom, Vt

    P, T = cube_sphere(n)
    roots = fibonacci_sphere(guides) * 1.0
    normal = roots / np.linalg.norm(roots, axis=1, keepdims=True)
    lean = np.cross(normal, [0.0, 0.0, 1.0])
    lean /= np.maximum(np.linalg.norm(lean, axis=1, keepdims=True), 1e-9)
    t = np.linspace(0, 1, cvs)[None, :, None]
    curves = roots[:, None, :] + 0.15 * (normal[:, None, :] * np.sin(t * 1.2) + lean[:, None, :] * (1 - np.cos(t * 1.2)))
    stage = Usd.Stage.CreateNew(path)
    UsdGeom.SetStageUpAxis(stage, "Y")
    UsdGeom.SetStageMetersPerUnit(stage, 0.01)
    root = UsdGeom.Xform.Define(stage, "/Sphere")
    stage.SetDefaultPrim(root.GetPrim())
    mesh = UsdGeom.Mesh.Define(stage, "/Sphere/Skin")
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(P.astype(np.float32)))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(T), 3, np.int32)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(T.ravel().astype(np.int32)))
    mesh.CreateSubdivisionSchemeAttr("none")
    mesh.CreateExtentAttr(Vt.Vec3fArray.FromNumpy(np.array([P.min(0), P.max(0)], np.float32)))
    gc = UsdGeom.BasisCurves.Define(stage, "/Sphere/Guides")
    gc.CreateTypeAttr("linear")
    gc.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(curves.reshape(-1, 3).astype(np.float32)))
    gc.CreateCurveVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(guides, cvs, np.int32)))
    gc.CreateWidthsAttr(Vt.FloatArray([0.002]))
    gc.SetWidthsInterpolation("constant")
    stage.GetRootLayer().Save()
    return 4 * np.pi  # skin area (unit sphere)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=289)
    ap.add_argument("--guides", type=int, default=5000)
    ap.add_argument("--hairs", type=int, default=1_000_000)
    ap.add_argument("--cvs", type=int, default=6)
    ap.add_argument("--work", default="/tmp/fertility-bench")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--curve-form", nargs="+", default=["explicit"], choices=("explicit", "pinned"),
                    help="the forms to run, alternated within each repeat (side by side on a shared machine)")
    args = ap.parse_args()
    os.makedirs(args.work, exist_ok=True)
    asset = os.path.join(args.work, f"sphere_{args.n}_{args.guides}_{args.cvs}.usdc")
    area = 4 * np.pi
    if not os.path.exists(asset):
        t = time.perf_counter()
        area = build_asset(asset, args.n, args.guides, args.cvs)
        print(f"built {asset} in {time.perf_counter() - t:.1f} s")
    exe = shutil.which("fertility-usd")
    if exe is None:
        sys.exit("fertility-usd is not installed (pip install .)")
    density = args.hairs / area
    rows = []
    for k, form in [(k, f) for k in range(args.repeat) for f in args.curve_form]:
        out = os.path.join(args.work, f"fur_{k}_{form}.usdc")
        report = os.path.join(args.work, f"report_{k}_{form}.json")
        t = time.perf_counter()
        log = os.path.join(args.work, f"stderr_{k}_{form}.txt")
        with open(log, "w") as err:
            proc = subprocess.Popen([exe, "groom", asset, "-o", out, "--density", f"{density:.6f}", "--report",
                                     report, "--curve-form", form, "-q"], stdout=err, stderr=err)
            _, status, usage = os.wait4(proc.pid, 0)   # this run's own peak, not the largest child so far
        wall = time.perf_counter() - t
        peak = usage.ru_maxrss
        if os.waitstatus_to_exitcode(status) != 0:
            sys.exit(open(log).read())
        rep = json.load(open(report))
        rows.append((form, wall, peak / 1024.0, os.path.getsize(out), rep))
    print(f"\nasset: {args.n}: {12 * args.n ** 2} triangles, {args.guides} guides x {args.cvs} points; "
          f"target {args.hairs} hairs")
    print(f"{'run':>4s} {'form':>8s} {'hairs':>9s} {'wall s':>7s} {'peak MiB':>9s} {'file MiB':>9s}   "
          f"stage timings inside the process (s)")
    for k, (form, wall, peak, size, rep) in enumerate(rows):
        tm = rep["timings"]
        stages = "  ".join(f"{key}={tm[key]:.2f}" for key in ("read", "style_mesh", "roots", "weights", "gops",
                                                              "write", "total"))
        print(f"{k:4d} {form:>8s} {rep['fur']['count']:9d} {wall:7.2f} {peak:9.0f} {size / 2**20:9.0f}   {stages}")
    print("\nfor scale: a whole Blender 4.5 process (USD import + Interpolate Curves) ~6 s, 1.5 GiB; "
          "target: half its time")
    print("note: peak MiB is each run's own ru_maxrss; the machine may be shared: compare forms within one run")


if __name__ == "__main__":
    main()
