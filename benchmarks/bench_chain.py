"""The full GOP chain on 1M hairs of 16 points: time beyond the style mesh, and peak memory.

Run: ``python benchmarks/bench_chain.py [--n 289] [--guides 5000] [--hairs 1000000] [--points 16]``

The asset: a ~1M-triangle closed skin (n=289) and 5000 guides of 16 points in an in-memory
stage, one groom with the chain MeshStyle, Clump, Curl, Frizz, Length, Width, evaluated through
the library (``pipeline.bind_groom`` then ``pipeline.grow_fur``), as the command does.

Time "beyond the style mesh" is what the chain needs once a style mesh exists: scattering the
roots, their interpolation weights, and every operator. The style mesh is built first (timed on
its own) and shared, as grooms on one skin share it; what the weights cache on it is dropped, so
they run cold, as in a single groom.

Memory: the process's peak resident size is reset (``/proc/self/clear_refs``) after the style
mesh is built; the chain's peak is the new high-water mark minus the resident size at that
moment. It is compared with twice the output (the arrays the layer stores: float32 points and
widths and the per-curve primvars) plus the inputs (skin points and indices, guide points).
Each repeat runs in a fresh process, so heap kept from one run does not flatter the next. The
resident size counts heap the allocator keeps after frees (the command line keeps it on purpose,
see ``cli.tune_memory``), so one more run measures the bytes really in use with ``tracemalloc``
(numpy reports its buffers to it): the chain's peak above what was held before it.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
import tracemalloc

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from common import cube_sphere, fibonacci_sphere  # noqa: E402

CHAIN = [
    ("MeshStyle", {}),
    ("Clump", {"density": 400.0, "amount": 0.6, "profile": 1.5}),
    ("Curl", {"radius": 0.004, "frequency": 2.0}),
    ("Frizz", {"amount": 0.05, "fraction": 0.5, "frequency": 3.0}),
    ("Length", {"scale": 1.1, "random": 0.2}),
    ("Width", {"root": 0.002, "tip": 0.0002}),
]


def _status_kib(field):
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    return 0


def _reset_peak():
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")  # resets VmHWM to the current resident size (Linux)
        return True
    except OSError:
        return False


def build_stage(n, guides, points):
    import fertility_usd  # noqa: F401
    from pxr import Usd, UsdGeom, Vt

    P, T = cube_sphere(n)
    roots = fibonacci_sphere(guides)
    normal = roots / np.linalg.norm(roots, axis=1, keepdims=True)
    lean = np.cross(normal, [0.0, 0.0, 1.0])
    lean /= np.maximum(np.linalg.norm(lean, axis=1, keepdims=True), 1e-9)
    t = np.linspace(0, 1, points)[None, :, None]
    curves = roots[:, None, :] + 0.15 * (normal[:, None, :] * np.sin(t * 1.2) + lean[:, None, :] * (1 - np.cos(t * 1.2)))
    stage = Usd.Stage.CreateInMemory()
    mesh = UsdGeom.Mesh.Define(stage, "/Sphere/Skin")
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(P.astype(np.float32)))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(T), 3, np.int32)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(T.ravel().astype(np.int32)))
    mesh.CreateSubdivisionSchemeAttr("none")
    gc = UsdGeom.BasisCurves.Define(stage, "/Sphere/Guides")
    gc.CreateTypeAttr("linear")
    gc.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(curves.reshape(-1, 3).astype(np.float32)))
    gc.CreateCurveVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(guides, points, np.int32)))
    input_bytes = P.shape[0] * 12 + T.size * 4 + len(T) * 4 + curves.size * 4 + guides * 4
    return stage, 4 * np.pi, input_bytes


def one_run(args):
    from fertility_usd.cli import tune_memory
    from fertility_usd.pipeline import GroomRequest, bind_groom, grow_fur

    tune_memory()  # as the command line does
    if args.memory:
        tracemalloc.start()  # numpy reports its buffers to tracemalloc: bytes really in use
    stage, area, input_bytes = build_stage(args.n, args.guides, args.points)
    req = GroomRequest(name="Fur", skin="/Sphere/Skin", guides=["/Sphere/Guides"], density=args.hairs / area,
                       seed=1, points_per_curve=args.points, curve_type="linear", gops=CHAIN)
    shared = {}
    first = bind_groom(stage, req, shared=shared)
    t_style = first.timings["style_mesh"]
    # the weights cache per-point prims on the style mesh; a single groom computes them cold
    first.style.__dict__.pop("_vertex_prim", None)
    first.style.__dict__.pop("_prim_table", None)
    del first
    base_kib = _status_kib("VmRSS")
    peak_ok = _reset_peak()
    if args.memory:
        tracemalloc.reset_peak()
        traced_before = tracemalloc.get_traced_memory()[0]
    t0 = time.perf_counter()
    binding = bind_groom(stage, req, shared=shared)  # style mesh shared: roots + weights only
    ops = []
    fur = grow_fur(binding, op_timings=ops)
    total = time.perf_counter() - t0
    peak_kib = _status_kib("VmHWM")
    traced = {}
    if args.memory:
        traced = {"traced_before_mib": traced_before / 2**20,
                  "traced_peak_mib": tracemalloc.get_traced_memory()[1] / 2**20}
    H, C = fur.points.shape[:2]
    output_bytes = H * C * 3 * 4 + H * C * 4 + H * (4 + 12 + 12 + 4 + 4 + 8)
    return {"hairs": int(H), "points": int(C), "style_mesh": t_style, "roots": binding.timings["roots"],
            "weights": binding.timings["weights"], "ops": ops, "total": total,
            "base_mib": base_kib / 1024, "peak_mib": peak_kib / 1024, "peak_measured": peak_ok,
            "output_mib": output_bytes / 2**20, "input_mib": input_bytes / 2**20,
            "fur_dtype": str(fur.points.dtype), "finite": bool(np.isfinite(fur.points).all()), **traced}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=289)
    ap.add_argument("--guides", type=int, default=5000)
    ap.add_argument("--hairs", type=int, default=1_000_000)
    ap.add_argument("--points", type=int, default=16)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--one", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--memory", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        print(json.dumps(one_run(args)))
        return
    runs = []
    for _ in range(args.repeat):
        cmd = [sys.executable, __file__, "--one", "--n", str(args.n), "--guides", str(args.guides),
               "--hairs", str(args.hairs), "--points", str(args.points)]
        out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
        runs.append(json.loads(out.strip().splitlines()[-1]))
    cmd = [sys.executable, __file__, "--one", "--memory", "--n", str(args.n), "--guides", str(args.guides),
           "--hairs", str(args.hairs), "--points", str(args.points)]
    mem = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout.strip().splitlines()[-1])
    r0 = runs[0]
    print(f"{r0['hairs']} hairs x {r0['points']} points, {args.guides} guides, skin n={args.n} "
          f"(~{12 * args.n * args.n} triangles); fur points {r0['fur_dtype']}; {os.cpu_count()} cores")
    print("style mesh (not counted below): " + " / ".join(f"{r['style_mesh']:.3f}" for r in runs) + " s")
    names = ["roots", "weights"] + [name for name, _ in r0["ops"]]
    print(f"\n{'stage':<16}" + "".join(f"{'run ' + str(i + 1):>9}" for i in range(len(runs))))
    for name in names:
        vals = [r[name] if name in ("roots", "weights") else dict(r["ops"])[name] for r in runs]
        print(f"{name:<16}" + "".join(f"{v:9.3f}" for v in vals))
    print(f"{'total':<16}" + "".join(f"{r['total']:9.3f}" for r in runs) + "   (goal <= 3 s)")
    print()
    for i, r in enumerate(runs):
        allowed = 2 * r["output_mib"] + r["input_mib"]
        grew = r["peak_mib"] - r["base_mib"]
        print(f"run {i + 1}: resident before the chain {r['base_mib']:.0f} MiB, peak {r['peak_mib']:.0f} MiB "
              f"(+{grew:.0f} MiB); output {r['output_mib']:.0f} MiB, inputs {r['input_mib']:.0f} MiB, "
              f"2 x output + inputs = {allowed:.0f} MiB" + ("" if r["peak_measured"] else " (peak not resettable)"))
    allowed = 2 * mem["output_mib"] + mem["input_mib"]
    grew = mem["traced_peak_mib"] - mem["traced_before_mib"]
    print(f"bytes in use (tracemalloc, a separate run): {mem['traced_before_mib']:.0f} MiB before the chain "
          f"(skin, guides, style mesh, stage), peak {mem['traced_peak_mib']:.0f} MiB, so the chain's peak is "
          f"+{grew:.0f} MiB = {grew / mem['output_mib']:.2f} x the output ({mem['output_mib']:.0f} MiB); "
          f"2 x output + inputs = {allowed:.0f} MiB")
    held = mem["traced_before_mib"]
    print(f"  counting everything the chain reads as its input (all {held:.0f} MiB held before it): peak "
          f"{mem['traced_peak_mib']:.0f} MiB in use against 2 x output + that = "
          f"{2 * mem['output_mib'] + held:.0f} MiB")


if __name__ == "__main__":
    main()
