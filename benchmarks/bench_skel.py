#!/usr/bin/env python3
"""A frame of a skinned character: the skin posed by UsdSkel, then 1M hairs x 16 points put on it.

    python benchmarks/bench_skel.py                    # n=289: ~500k points, ~1M triangles, 1M hairs
    python benchmarks/bench_skel.py --n 128 --hairs 200000 --frames 3

Synthetic (``benchmarks/common.py``): a cube sphere skin, stretched along y into a body, bound
to a chain of 8 joints (4 influences per point, smooth weights along y) with a ``SkelAnimation``
bending the chain; an in-memory stage, so nothing is read from disk per frame. Per frame:

- ``pose``: ``usd.clips.SkinPoser`` (what the shot code calls): the skinning transforms, UsdSkel's
  ``ComputeSkinnedPoints`` (its loops run on every core), into the skin's and then world space;
- ``authored``: reading the same skin's authored points and transforming them (what an
  unskinned, time-sampled skin costs), side by side for the ratio;
- ``hairs``: ``animate.FrameEvaluator.evaluate`` of the bound hairs on the posed skin.

Each figure is the best of ``--repeat`` runs; the machine may be shared: read the ratios and
medians, not single figures.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import cube_sphere  # noqa: E402

import fertility_usd  # noqa: E402,F401
from fertility_usd import animate  # noqa: E402
from fertility_usd.cli import tune_memory  # noqa: E402
from fertility_usd.core.skin import Skin  # noqa: E402

JOINTS = 8


def build_stage(P, T, frames):
    from pxr import Gf, Usd, UsdGeom, UsdSkel, Vt

    stage = Usd.Stage.CreateInMemory()
    UsdSkel.Root.Define(stage, "/Char")
    sk = UsdSkel.Skeleton.Define(stage, "/Char/Skel")
    names, path = [], ""
    for j in range(JOINTS):
        path = f"{path}/J{j}" if path else "J0"
        names.append(path)
    sk.CreateJointsAttr(names)
    y0, step = -1.0, 2.0 / (JOINTS - 1)
    world = [Gf.Matrix4d(1).SetTranslate(Gf.Vec3d(0, y0 + j * step, 0)) for j in range(JOINTS)]
    local = [world[0]] + [Gf.Matrix4d(1).SetTranslate(Gf.Vec3d(0, step, 0))] * (JOINTS - 1)
    sk.CreateBindTransformsAttr(world)
    sk.CreateRestTransformsAttr(local)
    anim = UsdSkel.Animation.Define(stage, "/Char/Skel/Anim")
    anim.CreateJointsAttr(names)
    anim.CreateTranslationsAttr(Vt.Vec3fArray([tuple(m.ExtractTranslation()) for m in local]))
    anim.CreateScalesAttr(Vt.Vec3hArray([(1, 1, 1)] * JOINTS))
    rot = anim.CreateRotationsAttr()
    for f in frames:
        a = 0.15 * np.sin(0.3 * f)
        q = Gf.Quatf(float(np.cos(a / 2)), 0.0, 0.0, float(np.sin(a / 2)))
        rot.Set(Vt.QuatfArray([q] * JOINTS), f)
    UsdSkel.BindingAPI.Apply(sk.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPath()])

    mesh = UsdGeom.Mesh.Define(stage, "/Char/Skin")
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(P.astype(np.float32)))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(T.shape[0], 3, np.int32)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(T.reshape(-1).astype(np.int32)))
    api = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
    api.CreateSkeletonRel().SetTargets([sk.GetPath()])
    jy = y0 + np.arange(JOINTS) * step
    d = np.abs(P[:, 1:2] - jy[None, :])
    near = np.argsort(d, axis=1)[:, :4]
    w = np.exp(-(np.take_along_axis(d, near, 1) / step) ** 2)
    w /= w.sum(1, keepdims=True)
    api.CreateJointIndicesPrimvar(False, 4).Set(Vt.IntArray.FromNumpy(near.astype(np.int32).reshape(-1)))
    api.CreateJointWeightsPrimvar(False, 4).Set(Vt.FloatArray.FromNumpy(w.astype(np.float32).reshape(-1)))
    return stage


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=289, help="cube sphere resolution (12 n^2 triangles)")
    ap.add_argument("--hairs", type=int, default=1_000_000)
    ap.add_argument("--cvs", type=int, default=16)
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--repeat", type=int, default=3, help="best of this many runs per frame and step")
    a = ap.parse_args(argv)
    tune_memory()

    from pxr import Usd, UsdGeom

    from fertility_usd.usd import clips

    rng = np.random.default_rng(0)
    P, T = cube_sphere(a.n)
    P = P * (0.5, 1.0, 0.5)
    frames = list(range(1, a.frames + 1))
    stage = build_stage(P, T, frames)
    t = time.perf_counter()
    poser = clips.SkinPoser(stage, "/Char/Skin")
    t_cache = time.perf_counter() - t

    skin = Skin(points=P, triangles=T, tri_face=np.arange(T.shape[0]), tri_fan=np.zeros(T.shape[0], np.int32),
                n_faces=T.shape[0])
    H, C = a.hairs, a.cvs
    tri = np.sort(rng.integers(0, T.shape[0], H))
    bary = rng.dirichlet([1.0, 1.0, 1.0], H)
    root, F = animate.root_frames(P, T, animate.vertex_normals(P, T), tri, bary)
    s = np.linspace(0.0, 1.0, C)[None, :, None]
    hairs = root[:, None, :] + 0.05 * s * F[:, None, 2, :] + 0.02 * s**2 * F[:, None, 0, :]
    ev = animate.FrameEvaluator.from_rest(skin, tri, bary, hairs, F)
    del hairs, root

    print(f"skin: {P.shape[0]} points, {T.shape[0]} triangles, {JOINTS} joints x 4 influences; fur: {H} hairs x "
          f"{C} points; {os.cpu_count()} CPUs (FERTILITY_THREADS={os.environ.get('FERTILITY_THREADS', 'all')}, "
          f"PXR_WORK_THREAD_LIMIT={os.environ.get('PXR_WORK_THREAD_LIMIT', 'all')})")
    print(f"UsdSkel cache + checks, once per shot: {t_cache:.3f} s")
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Char/Skin"))
    print(f"{'frame':>5} {'pose s':>8} {'authored s':>10} {'ratio':>6} {'hairs s':>8} {'frame s':>8}")
    rows = []
    for f in frames:
        best = [np.inf] * 3
        for _ in range(a.repeat):  # the steps alternate, so a busy moment hits both sides alike
            t0 = time.perf_counter()
            pts, p2w = poser(f)
            t1 = time.perf_counter()
            tc = Usd.TimeCode(f)
            raw = np.asarray(mesh.GetPointsAttr().Get(tc), np.float64)
            m = np.array(UsdGeom.XformCache(tc).GetLocalToWorldTransform(mesh.GetPrim())).reshape(4, 4)
            _ = raw @ m[:3, :3] + m[3, :3]
            t2 = time.perf_counter()
            out = ev.evaluate(pts, p2w)
            t3 = time.perf_counter()
            del out
            best = [min(b, x) for b, x in zip(best, (t1 - t0, t2 - t1, t3 - t2))]
        rows.append(tuple(best))
        print(f"{f:>5} {best[0]:>8.3f} {best[1]:>10.3f} {best[0] / max(best[1], 1e-9):>6.1f} "
              f"{best[2]:>8.3f} {best[0] + best[2]:>8.3f}")
    r = np.array(rows)
    pose, auth, hair = np.median(r, axis=0)
    print(f"median: pose {pose:.3f} s (target < 0.1 s), {pose / max(auth, 1e-9):.1f}x reading authored points; "
          f"frame compute {pose + hair:.3f} s (target < 1 s), the pose {100 * pose / (pose + hair):.0f}% of it")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
