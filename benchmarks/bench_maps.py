"""Painted maps: lookup speed, the cost of maps in a whole groom, memory of UDIM sets.

Run: ``python benchmarks/bench_maps.py [--hairs 1000000] [--size 4096] [--repeat 2] [--work DIR]``

1. ``Texture.sample`` of 1M roots from one 4k map (8-bit and float), roots in random order and in
   the order a groom gives them (sorted by triangle, so neighbouring roots read neighbouring texels).
2. The whole ``fertility-usd groom`` process, 1M hairs on a ~1M-triangle sphere with UVs, chain
   MeshStyle + Clump + Length + Width: plain, and with density, Clump amount and Length scale
   connected to three 4k maps; runs alternate (plain, painted, plain, ...) so both see the same
   machine load; the ratio is the figure.
3. Ten 4k UDIM tiles (8-bit) of which the roots touch two: tiles read, texel bytes held, and the
   growth of the process's peak memory while sampling.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from common import cube_sphere, fibonacci_sphere  # noqa: E402


def _maps(work, size):
    from fertility_usd.maps.texture import write_image

    c = (np.arange(size, dtype=np.float32) + 0.5) / size
    S, T = np.meshgrid(c, 1.0 - c)
    paths = {}
    specs = {"density": (0.75 + 0.25 * np.sin(6.283 * 3 * S) * np.cos(6.283 * 2 * T), "uint8", "png"),
             "length": (0.6 + 0.8 * T, "half", "exr"),
             "clump": (0.2 + 0.6 * (np.sin(6.283 * 16 * S) > 0), "uint8", "png")}
    for name, (img, kind, ext) in specs.items():
        p = os.path.join(work, f"{name}_{size}.{ext}")
        if not os.path.exists(p):
            write_image(p, img.astype(np.float32), kind)
        paths[name] = p
    return paths


def bench_sampling(work, size, n):
    from fertility_usd.maps.texture import Texture, TextureSpec, write_image

    rng = np.random.default_rng(1)
    st = rng.random((n, 2))
    ordered = st[np.lexsort((st[:, 0], np.floor(st[:, 1] * 1024)))]
    rows = []
    for kind, ext in (("uint8", "png"), ("float", "exr")):
        p = os.path.join(work, f"sample_{size}_{kind}.{ext}")
        if not os.path.exists(p):
            write_image(p, rng.random((size, size)).astype(np.float32), kind)
        tex = Texture(TextureSpec(param="bench", shader="/B", file=p, path=p, wrap_s="repeat", wrap_t="clamp"))
        t = time.perf_counter()
        tex.sample(st[:1])
        read = time.perf_counter() - t
        for order, pts in (("random", st), ("groom order", ordered)):
            best = min(_timed(tex.sample, pts) for _ in range(5))
            rows.append((kind, order, read, best))
    print(f"\n1. lookups: {n} roots from one {size}x{size} map (best of 5; reading the file once: 'read s')")
    print(f"{'texels':>7s} {'roots':>12s} {'read s':>7s} {'sample s':>9s}")
    for kind, order, read, best in rows:
        print(f"{kind:>7s} {order:>12s} {read:7.3f} {best:9.4f}")


def _timed(fn, *a):
    t = time.perf_counter()
    fn(*a)
    return time.perf_counter() - t


def _base_asset(path, n, guides, cvs):
    import fertility_usd  # noqa: F401
    from pxr import Sdf, Usd, UsdGeom, Vt

    P, T = cube_sphere(n)
    roots = fibonacci_sphere(guides)
    normal = roots / np.linalg.norm(roots, axis=1, keepdims=True)
    t = np.linspace(0, 1, cvs)[None, :, None]
    curves = roots[:, None, :] + 0.15 * normal[:, None, :] * t
    d = P / np.linalg.norm(P, axis=1, keepdims=True)
    # a latitude-longitude st per point; the seam's triangles stretch over the map, which only
    # makes the lookups less coherent than a real layout
    st = np.stack([np.arctan2(d[:, 2], d[:, 0]) / (2 * np.pi) + 0.5, np.arccos(np.clip(d[:, 1], -1, 1)) / np.pi], 1)
    stage = Usd.Stage.CreateNew(path)
    UsdGeom.SetStageUpAxis(stage, "Y")
    root = UsdGeom.Xform.Define(stage, "/Sphere")
    stage.SetDefaultPrim(root.GetPrim())
    mesh = UsdGeom.Mesh.Define(stage, "/Sphere/Skin")
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(P.astype(np.float32)))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(T), 3, np.int32)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(T.ravel().astype(np.int32)))
    mesh.CreateSubdivisionSchemeAttr("none")
    UsdGeom.PrimvarsAPI(mesh).CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray, "vertex").Set(
        Vt.Vec2fArray.FromNumpy(st.astype(np.float32)))
    gc = UsdGeom.BasisCurves.Define(stage, "/Sphere/Guides")
    gc.CreateTypeAttr("linear")
    gc.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(curves.reshape(-1, 3).astype(np.float32)))
    gc.CreateCurveVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(guides, cvs, np.int32)))
    stage.GetRootLayer().Save()


def _groom_layer(path, base, density, maps):
    from pxr import Gf, Sdf, Usd, UsdShade

    stage = Usd.Stage.CreateNew(path)
    stage.GetRootLayer().subLayerPaths = [base]
    g = stage.DefinePrim("/Grooms/Fur", "FertilityGroom")
    g.CreateRelationship("fertility:skin").SetTargets([Sdf.Path("/Sphere/Skin")])
    g.CreateRelationship("fertility:guides").SetTargets([Sdf.Path("/Sphere/Guides")])
    g.CreateAttribute("fertility:density", Sdf.ValueTypeNames.Float).Set(density)
    gops = {}
    for t in ("MeshStyle", "Clump", "Length", "Width"):
        gops[t] = stage.DefinePrim(f"/Grooms/Fur/{t}", f"Fertility{t}Gop")
    gops["Clump"].CreateAttribute("fertility:amount", Sdf.ValueTypeNames.Float).Set(0.5)
    gops["Length"].CreateAttribute("fertility:scale", Sdf.ValueTypeNames.Float).Set(1.0)
    if maps:
        for name, owner, param, scale in (("density", g, "density", density / 0.75),
                                          ("length", gops["Length"], "scale", 1.0),
                                          ("clump", gops["Clump"], "amount", 1.0)):
            sh = UsdShade.Shader.Define(stage, f"/Grooms/Maps/{name}")
            sh.CreateIdAttr("UsdUVTexture")
            sh.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(maps[name])
            sh.CreateInput("scale", Sdf.ValueTypeNames.Float4).Set(Gf.Vec4f(scale, scale, scale, 1))
            sh.CreateInput("wrapS", Sdf.ValueTypeNames.Token).Set("repeat")
            sh.CreateInput("wrapT", Sdf.ValueTypeNames.Token).Set("clamp")
            out = sh.CreateOutput("r", Sdf.ValueTypeNames.Float)
            owner.GetAttribute(f"fertility:{param}").SetConnections([out.GetAttr().GetPath()])
    stage.GetRootLayer().Save()


def bench_groom(work, size, hairs, repeat, n=289, guides=5000, cvs=6):
    base = os.path.join(work, f"maps_sphere_{n}_{guides}_{cvs}.usdc")
    if not os.path.exists(base):
        _base_asset(base, n, guides, cvs)
    density = hairs / (4 * np.pi)
    plain = os.path.join(work, "plain.usda")
    painted = os.path.join(work, "painted.usda")
    _groom_layer(plain, base, density, None)
    _groom_layer(painted, base, density, _maps(work, size))
    exe = shutil.which("fertility-usd")
    rows = []
    for k in range(repeat):
        for name, asset in (("plain", plain), ("painted", painted)):
            report = os.path.join(work, f"report_{name}.json")
            t = time.perf_counter()
            proc = subprocess.run([exe, "groom", asset, "-o", os.path.join(work, f"fur_{name}.usdc"), "--report",
                                   report, "-q"], capture_output=True, text=True)
            wall = time.perf_counter() - t
            if proc.returncode:
                sys.exit(proc.stderr)
            rows.append((k, name, wall, json.load(open(report))))
    print(f"\n2. whole groom process, {12 * n * n} triangles, {guides} guides, MeshStyle + Clump + Length + Width; "
          f"painted: density, Clump amount, Length scale from three {size}x{size} maps")
    print(f"{'run':>4s} {'groom':>8s} {'hairs':>8s} {'wall s':>7s}   stage timings inside the process (s)")
    for k, name, wall, rep in rows:
        tm = rep["timings"]
        stages = "  ".join(f"{key}={tm[key]:.2f}" for key in ("read", "style_mesh", "roots", "weights", "gops",
                                                              "write", "total"))
        print(f"{k:4d} {name:>8s} {rep['fur']['count']:8d} {wall:7.2f}   {stages}")
    for k in range(repeat):
        a = [w for kk, nm, w, _ in rows if kk == k and nm == "plain"][0]
        b = [w for kk, nm, w, _ in rows if kk == k and nm == "painted"][0]
        ta = [r["timings"]["total"] for kk, nm, _, r in rows if kk == k and nm == "plain"][0]
        tb = [r["timings"]["total"] for kk, nm, _, r in rows if kk == k and nm == "painted"][0]
        print(f"run {k}: painted / plain = {b / a:.3f} (wall), {tb / ta:.3f} (in-process total)")
    best = {name: (min(w for _, nm, w, _ in rows if nm == name),
                   min(r["timings"]["total"] for _, nm, _, r in rows if nm == name),
                   min(r["timings"]["roots"] for _, nm, _, r in rows if nm == name)) for name in ("plain", "painted")}
    print(f"best of {repeat}: painted / plain = {best['painted'][0] / best['plain'][0]:.3f} (wall), "
          f"{best['painted'][1] / best['plain'][1]:.3f} (in-process total); roots stage {best['plain'][2]:.2f} -> "
          f"{best['painted'][2]:.2f} s")


def bench_udim_memory(work, size, n):
    """Writes the tiles, then measures in a fresh process (its peak memory is the figure)."""
    from fertility_usd.maps.texture import write_image

    folder = os.path.join(work, f"udim_{size}")
    os.makedirs(folder, exist_ok=True)
    rng = np.random.default_rng(2)
    for k in range(10):
        p = os.path.join(folder, f"tile.{1001 + k}.png")
        if not os.path.exists(p):
            write_image(p, rng.random((size, size)).astype(np.float32), "uint8")
    print(f"\n3. UDIM: ten {size}x{size} 8-bit tiles, {n} roots; each line a fresh process")
    for spread in (2, 10):
        proc = subprocess.run([sys.executable, __file__, "--udim-child", str(spread), "--work", work, "--size",
                               str(size), "--hairs", str(n)], capture_output=True, text=True)
        print(proc.stdout, end="")
        if proc.returncode:
            sys.exit(proc.stderr)


def _udim_child(work, size, n, spread):
    from fertility_usd.maps.texture import Texture, TextureSpec

    folder = os.path.join(work, f"udim_{size}")
    tiles = [(1001 + k, os.path.join(folder, f"tile.{1001 + k}.png")) for k in range(10)]
    rng = np.random.default_rng(2)
    st = rng.random((n, 2))
    st[:, 0] *= spread                                       # tiles 1001 .. 1000 + spread
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    tex = Texture(TextureSpec(param="bench", shader="/B", file="tile.<UDIM>.png", path=os.path.join(folder, "tile.<UDIM>.png"),
                              tiles=tuple(tiles)))
    t = time.perf_counter()
    tex.sample(st)
    took = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    all_tiles = 10 * size * size
    print(f"roots on {spread:2d} tiles: tiles read {len(tex.tiles_read):2d}; texels held {tex.nbytes / 2**20:4.0f} MiB "
          f"(all ten: {all_tiles / 2**20:.0f} MiB); peak memory grew {(after - before) / 1024:4.0f} MiB; "
          f"read + sample {took:.2f} s")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--hairs", type=int, default=1_000_000)
    ap.add_argument("--size", type=int, default=4096)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--work", default="/tmp/fertility-bench-maps")
    ap.add_argument("--skip-groom", action="store_true")
    ap.add_argument("--udim-child", type=int, default=0, help=argparse.SUPPRESS)
    args = ap.parse_args()
    os.makedirs(args.work, exist_ok=True)
    import fertility_usd  # noqa: F401
    from fertility_usd.cli import tune_memory

    tune_memory()  # as the command line does: first touches of fresh arrays stay cheap
    if args.udim_child:
        return _udim_child(args.work, args.size, args.hairs, args.udim_child)

    bench_udim_memory(args.work, args.size, args.hairs)   # first: a fresh process's peak memory
    bench_sampling(args.work, args.size, args.hairs)
    if not args.skip_groom:
        bench_groom(args.work, args.size, args.hairs, args.repeat)
    print(f"\nmachine: {os.cpu_count()} cores, shared with other work while measured: compare within a run")


if __name__ == "__main__":
    main()
