#!/usr/bin/env python3
"""Build ``samples/suzanne.usdc``: Blender's monkey head exported by Blender, with 150 guides.

    python samples/build_suzanne.py [--out DIR] [--level 2] [--guides 150]

Needs the ``bpy`` wheel (Blender 4.5 as a module). bpy ships its own USD, so the export runs in a
subprocess that imports bpy and not pxr: ``primitive_monkey_add``, a Subdivision Surface
modifier applied at export (``export_subdivision="TESSELLATE"``), smooth shading, Blender's own
USD exporter with normals and UVs (faceVarying ``normals`` and ``primvars:st``, quads,
``upAxis = "Z"``, an Xform ``/root/Suzanne`` over the Mesh). Then this process adds
``/root/Suzanne/Guides``: ``guides`` roots by farthest-point sampling of the skin points
(:func:`fertility_usd.shapes.farthest_point_roots`), grown along the normals.

The monkey has what makes a seam or a cross-talk test hard: two ears (thin flaps of the head's
own sheet), two eyes that are islands of their own, and open rims where the eyes sit.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

#: the Blender side: run as ``python -c BLENDER_SCRIPT OUT LEVEL`` (no pxr in that process)
BLENDER_SCRIPT = """
import sys, bpy
out, level = sys.argv[1], int(sys.argv[2])
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.mesh.primitive_monkey_add(size=2.0)
ob = bpy.context.active_object
ob.name = "Suzanne"
mod = ob.modifiers.new("subdivision", "SUBSURF")
mod.levels = mod.render_levels = level
bpy.ops.object.shade_smooth()
bpy.ops.wm.usd_export(filepath=out, selected_objects_only=False, export_normals=True, export_uvmaps=True,
                      export_materials=False, export_subdivision="TESSELLATE")
"""


def export_monkey(path: Path, level: int = 2) -> Path:
    """Blender's monkey, subdivided ``level`` times, exported by Blender to ``path``."""
    proc = subprocess.run([sys.executable, "-c", BLENDER_SCRIPT, str(path), str(level)],
                          capture_output=True, text=True)
    if proc.returncode != 0 or not path.exists():
        raise RuntimeError(f"Blender export failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return path


def add_guides(skin_path: Path, out: Path, guides: int = 150, n_points: int = 6, length: float = 0.15,
               seed: int = 3) -> Path:
    """Copy the Blender layer to ``out`` with ``guides`` farthest-point guides beside the skin."""
    from pxr import Sdf, Usd, UsdGeom, Vt

    import fertility_usd  # noqa: F401
    from fertility_usd import shapes

    layer = Sdf.Layer.FindOrOpen(str(skin_path))
    stage = Usd.Stage.Open(layer)
    mesh = UsdGeom.Mesh(next(p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)))
    points = np.asarray(mesh.GetPointsAttr().Get(), np.float64)
    counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get(), np.int64)
    indices = np.asarray(mesh.GetFaceVertexIndicesAttr().Get(), np.int64)
    roots, normals = shapes.farthest_point_roots(points, counts, indices, guides, seed=seed)
    curves = shapes.grow_guides(roots, normals, n_points, length, lean=(0.0, 0.0, -1.0), seed=seed)
    gc = UsdGeom.BasisCurves.Define(stage, mesh.GetPrim().GetParent().GetPath().AppendChild("Guides"))
    gc.CreateTypeAttr("linear")
    gc.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(np.round(curves.reshape(-1, 3), 6).astype(np.float32)))
    gc.CreateCurveVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(guides, n_points, np.int32)))
    gc.CreateWidthsAttr(Vt.FloatArray([0.002]))
    gc.SetWidthsInterpolation("constant")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp.usdc")
    layer.Export(str(tmp))
    tmp.replace(out)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent))
    ap.add_argument("--level", type=int, default=2)
    ap.add_argument("--guides", type=int, default=150)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        skin = export_monkey(Path(tmp) / "monkey.usdc", args.level)
        out = add_guides(skin, Path(args.out) / "suzanne.usdc", args.guides)
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
