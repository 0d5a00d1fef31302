"""The whole ``fertility-usd groom`` process against Blender's whole process, side by side in one run.

Run: ``python benchmarks/bench_groom.py [--assets sphere blender] [--guides 5000] [--hairs 1000000]
[--cvs 6] [--repeat 3] [--curve-form explicit pinned] [--blender-python PYTHON]``

Two assets of ~1M triangles with 5000 guides of 6 points, built once and cached in ``--work``:

- ``sphere``: a jittered cube sphere written by our code (triangles, no primvars);
- ``blender``: a UV sphere made and exported by Blender 4.5 itself (the ``bpy`` wheel, in a
  subprocess: quads, faceVarying ``normals`` and ``primvars:st``, ``upAxis = "Z"``), our guides
  added beside it.

Each repeat runs, one after the other, the installed ``fertility-usd groom`` (1M hairs) and a
whole Blender process (``benchmarks/blender_interpolate.py``: bpy imports the same USD, builds
Interpolate Curves with the same guides and hair count, evaluates once), each from process
start to exit, with its own peak memory (``wait4``); with several ``--curve-form`` values our
side runs once per form in each repeat (forms alternated). The ratio of the walls in one repeat
is what counts on a shared machine. Without a Python that has bpy, only our side runs. The
installed package is byte-compiled first, as an install does (Blender's wheel comes compiled).

Our side writes its fur layer where no earlier run left one (the outputs of an earlier
invocation are removed before each timed run, outside the timing), as Blender's side, which
writes nothing, starts from nothing: replacing an older output adds the filesystem's freeing of
it to the run (~0.1 s for a 153 MB part on ext4 here). ``--over-existing`` keeps them, to time
a re-groom over its last output.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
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


#: the Blender side of the Blender-style asset: run as ``python -c BLENDER_SPHERE OUT SEGMENTS RINGS``
BLENDER_SPHERE = """
import sys, bpy
out, segments, rings = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.mesh.primitive_uv_sphere_add(segments=segments, ring_count=rings, radius=1.0)
bpy.context.active_object.name = "Skin"
bpy.ops.object.shade_smooth()
bpy.ops.wm.usd_export(filepath=out, selected_objects_only=False, export_normals=True, export_uvmaps=True,
                      export_materials=False)
"""


def build_blender_asset(path, python, guides, cvs, segments=1000, rings=500):
    """A UV sphere (``segments x rings``: ~1M triangles) exported by Blender, our guides added."""
    from pxr import Sdf, Usd, UsdGeom, Vt

    with tempfile.TemporaryDirectory() as tmp:
        skin = os.path.join(tmp, "sphere.usdc")
        proc = subprocess.run([python, "-c", BLENDER_SPHERE, skin, str(segments), str(rings)],
                              capture_output=True, text=True)
        if proc.returncode != 0:
            sys.exit(f"Blender export failed: {proc.stderr[-2000:]}")
        layer = Sdf.Layer.FindOrOpen(skin)
        stage = Usd.Stage.Open(layer)
        mesh = next(p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh))
        roots = fibonacci_sphere(guides)
        normal = roots / np.linalg.norm(roots, axis=1, keepdims=True)
        lean = np.cross(normal, [0.0, 0.0, 1.0])
        lean /= np.maximum(np.linalg.norm(lean, axis=1, keepdims=True), 1e-9)
        t = np.linspace(0, 1, cvs)[None, :, None]
        curves = roots[:, None, :] + 0.15 * (normal[:, None, :] * np.sin(t * 1.2)
                                             + lean[:, None, :] * (1 - np.cos(t * 1.2)))
        gc = UsdGeom.BasisCurves.Define(stage, mesh.GetParent().GetPath().AppendChild("Guides"))
        gc.CreateTypeAttr("linear")
        gc.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(curves.reshape(-1, 3).astype(np.float32)))
        gc.CreateCurveVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(guides, cvs, np.int32)))
        gc.CreateWidthsAttr(Vt.FloatArray([0.002]))
        gc.SetWidthsInterpolation("constant")
        layer.Export(path)


def skin_area(path):
    import fertility_usd  # noqa: F401
    from pxr import Usd, UsdGeom

    from fertility_usd.core.skin import triangulate

    stage = Usd.Stage.Open(path)
    m = UsdGeom.Mesh(next(p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)))
    skin = triangulate(np.asarray(m.GetPointsAttr().Get(), np.float64), np.asarray(m.GetFaceVertexCountsAttr().Get()),
                       np.asarray(m.GetFaceVertexIndicesAttr().Get()))
    return float(skin.triangle_areas().sum()), skin.n_triangles


def run_process(cmd, work, tag):
    """Run ``cmd`` to its exit: ``(wall s, peak MiB of that process alone, returncode, stdout, stderr)``."""
    out_path, err_path = os.path.join(work, f"{tag}.out"), os.path.join(work, f"{tag}.err")
    with open(out_path, "w") as out, open(err_path, "w") as err:
        t = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=out, stderr=err)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t
    proc.returncode = os.waitstatus_to_exitcode(status)
    return wall, usage.ru_maxrss / 1024.0, proc.returncode, open(out_path).read(), open(err_path).read()


def compile_package():
    """Byte-compile the installed package, as ``pip install .`` does (bpy's wheel comes compiled):
    an editable install under ``PYTHONDONTWRITEBYTECODE`` would otherwise compile every module
    at every start (~0.08 s of each run)."""
    import compileall
    import importlib.util

    spec = importlib.util.find_spec("fertility_usd")
    if spec is not None and spec.submodule_search_locations:
        for folder in spec.submodule_search_locations:
            compileall.compile_dir(folder, quiet=1)


def remove_outputs(out):
    """The fur layer ``out``, its entry layer and its parts folder, as an earlier run left them."""
    stem = out[:-len(".usdc")]
    for path in (out, stem + ".entry.usda"):
        if os.path.exists(path):
            os.unlink(path)
    shutil.rmtree(stem + ".parts", ignore_errors=True)
    os.sync()  # the freed blocks settle before the timed run, not inside it


def find_blender_python(given):
    """A Python that can import bpy: ``given``, else this one, else none."""
    for py in ([given] if given else []) + [sys.executable]:
        if py and subprocess.run([py, "-c", "import bpy"], capture_output=True).returncode == 0:
            return py
    return None


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--assets", nargs="+", default=["sphere", "blender"], choices=("sphere", "blender"))
    ap.add_argument("--n", type=int, default=289, help="cube sphere resolution (12 n^2 triangles)")
    ap.add_argument("--guides", type=int, default=5000)
    ap.add_argument("--hairs", type=int, default=1_000_000)
    ap.add_argument("--cvs", type=int, default=6)
    ap.add_argument("--work", default=os.path.join(tempfile.gettempdir(), "fertility-bench"))
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--blender-python", help="a Python with the bpy wheel (default: this one, if it has bpy)")
    ap.add_argument("--no-blender", action="store_true", help="only our side")
    ap.add_argument("--over-existing", action="store_true",
                    help="groom over the outputs an earlier invocation left (timing the replace of an older layer)")
    ap.add_argument("--curve-form", nargs="+", default=["explicit"], choices=("explicit", "pinned"),
                    help="our curve forms to run, alternated within each repeat")
    args = ap.parse_args()
    os.makedirs(args.work, exist_ok=True)
    exe = shutil.which("fertility-usd")
    if exe is None:
        sys.exit("fertility-usd is not installed (pip install .)")
    compile_package()
    bpy_python = None if args.no_blender else find_blender_python(args.blender_python)
    if bpy_python is None and not args.no_blender:
        print("no Python with bpy found: Blender's side is skipped (--blender-python PYTHON)")
    blender_script = os.path.join(os.path.dirname(os.path.abspath(__file__)), "blender_interpolate.py")
    assets = {}
    for name in args.assets:
        if name == "sphere":
            path = os.path.join(args.work, f"sphere_{args.n}_{args.guides}_{args.cvs}.usdc")
            if not os.path.exists(path):
                build_asset(path, args.n, args.guides, args.cvs)
        else:
            path = os.path.join(args.work, f"blender_uvsphere_{args.guides}_{args.cvs}.usdc")
            if not os.path.exists(path):
                py = bpy_python or find_blender_python(args.blender_python)
                if py is None:
                    print("the Blender-style asset needs bpy to be made once: skipped")
                    continue
                t = time.perf_counter()
                build_blender_asset(path, py, args.guides, args.cvs)
                print(f"built {path} in {time.perf_counter() - t:.1f} s")
        assets[name] = (path, *skin_area(path))
    rows = []
    for name, (path, area, n_tri) in assets.items():
        density = args.hairs / area
        for k in range(args.repeat):
            blender = None
            if bpy_python:
                bwall, bpeak, brc, bout, berr = run_process([bpy_python, blender_script, path, str(args.hairs)],
                                                            args.work, "blender")
                if brc != 0:
                    sys.exit(f"Blender side failed: {berr[-2000:]}")
                blender = (bwall, bpeak, json.loads(next(x for x in bout.splitlines() if x.startswith("{"))))
            for form in args.curve_form:
                out = os.path.join(args.work, f"fur_{name}_{k}_{form}.usdc")
                report = os.path.join(args.work, f"report_{name}_{k}_{form}.json")
                if not args.over_existing:
                    remove_outputs(out)
                wall, peak, rc, _, err = run_process([exe, "groom", path, "-o", out, "--density", f"{density:.6f}",
                                                      "--report", report, "--curve-form", form, "-q"],
                                                     args.work, "ours")
                if rc != 0:
                    sys.exit(err)
                rep = json.load(open(report))
                parts = out[:-len(".usdc")] + ".parts"  # the part layers hold the hairs
                size = os.path.getsize(out) + (sum(os.path.getsize(os.path.join(parts, f)) for f in os.listdir(parts))
                                               if os.path.isdir(parts) else 0)
                rows.append({"asset": name, "run": k, "form": form, "triangles": n_tri, "file": size,
                             "ours": (wall, peak, rep), "blender": blender})
    print(f"\n{args.guides} guides x {args.cvs} points, target {args.hairs} hairs; machine: {os.cpu_count()} cores "
          "(shared: read the ratios, not the absolute times)")
    print(f"{'asset':8s} {'run':>3s} {'form':>8s} {'tris':>8s} {'hairs':>8s} {'wall s':>7s} {'MiB':>6s} "
          f"{'file MiB':>8s} {'outside':>7s} | "
          f"{'Blender':>7s} {'MiB':>6s} {'curves':>8s} | {'ratio':>5s}   our stages (s) / Blender's phases (s)")
    for r in rows:
        wall, peak, rep = r["ours"]
        tm = rep["timings"]
        stages = " ".join(f"{key}={tm[key]:.2f}" for key in ("read", "style_mesh", "roots", "weights", "gops",
                                                            "write", "total"))
        line = (f"{r['asset']:8s} {r['run']:3d} {r['form']:>8s} {r['triangles']:8d} {rep['fur']['count']:8d} "
                f"{wall:7.2f} {peak:6.0f} {r['file'] / 2**20:8.0f} {wall - tm['total']:7.2f} | ")
        if r["blender"]:
            bwall, bpeak, b = r["blender"]
            phases = " ".join(f"{key}={b[key]:.2f}" for key in ("import_bpy", "usd_import", "evaluate"))
            line += f"{bwall:7.2f} {bpeak:6.0f} {b['curves']:8d} | {wall / bwall:5.2f}   {stages} / {phases}"
        else:
            line += f"{'-':>7s} {'-':>6s} {'-':>8s} | {'-':>5s}   {stages}"
        print(line)
    if any(r["blender"] for r in rows):
        for name in assets:
            for form in args.curve_form:
                mine = [r for r in rows if r["asset"] == name and r["form"] == form and r["blender"]]
                ratios = [r["ours"][0] / r["blender"][0] for r in mine]
                print(f"{name} {form}: wall ratio ours/Blender best {min(ratios):.2f}, median "
                      f"{float(np.median(ratios)):.2f} (target <= 0.5); peak ours {max(r['ours'][1] for r in mine):.0f}"
                      f" MiB vs Blender {min(r['blender'][1] for r in mine):.0f} MiB")
    print("outside: the wall outside the report's timed stages (start-up, imports, exit)")
    print("our outputs: " + ("groomed over an earlier invocation's (the replace timed)" if args.over_existing
                             else "written where no earlier run left one (--over-existing: over them)"))


if __name__ == "__main__":
    main()
