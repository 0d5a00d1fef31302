#!/usr/bin/env python3
"""Build the skinned sample: a tail skinned to a 3-bone armature, exported by Blender's own USD exporter.

    python samples/build_skinned_sample.py              # rewrites samples/tail_skinned*.usda
    python samples/build_skinned_sample.py --out DIR    # or into DIR

Two files:

``tail_skinned.usda``
    Written by Blender 4.5 (the ``bpy`` wheel, run in a subprocess: ``bpy`` ships its own USD,
    which must not meet usd-core's ``pxr`` in one process) with ``export_armatures=True`` and
    ``export_animation=True``: a ``SkelRoot`` holding the ``Skeleton`` (bind and rest transforms),
    its ``SkelAnimation`` (frames 1-24: the tail curls up and sways) and the tail ``Mesh`` with
    ``primvars:skel:jointIndices`` / ``jointWeights`` (Blender's automatic weights).
``tail_groomed.usda``
    Sublayers the Blender file and adds ``Guides`` (BasisCurves placed on the tail at its bind
    pose by :mod:`fertility_usd.shapes`, the way ``build_samples.py`` places them) under the
    ``SkelRoot``, bound to the same skeleton: each guide takes its root's joint influences
    (interpolated from its triangle's corners), so the guides bend with the tail wherever USD
    skins them.

``bpy`` is not a runtime dependency: only this script needs it (the ``interop`` extra:
``pip install '.[interop]'``, bpy 4.5 on CPython 3.11).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import textwrap
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

#: the Blender side, run as ``python -c`` in a process that never imports pxr
BLENDER_SCRIPT = textwrap.dedent(r'''
    import math, sys
    import bpy

    out = sys.argv[1]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 24
    scene.render.fps = 24

    # the tail: a capped tube 3 units long along +Y, 16 around, 25 rings, tapering a little
    around, rings = 16, 25
    verts, faces = [], []
    for r in range(rings):
        y = 3.0 * r / (rings - 1)
        radius = 0.25 * (1.0 - 0.4 * y / 3.0)
        for k in range(around):
            a = 2.0 * math.pi * k / around
            verts.append((radius * math.cos(a), y, radius * math.sin(a)))
    for r in range(rings - 1):
        for k in range(around):
            k1 = (k + 1) % around
            faces.append((r * around + k, r * around + k1, (r + 1) * around + k1, (r + 1) * around + k))
    faces.append(tuple(range(around))[::-1])
    faces.append(tuple((rings - 1) * around + k for k in range(around)))
    me = bpy.data.meshes.new("Tail")
    me.from_pydata(verts, [], faces)
    me.validate()
    me.update()
    tail = bpy.data.objects.new("Tail", me)
    scene.collection.objects.link(tail)
    bpy.context.view_layer.objects.active = tail
    tail.select_set(True)
    bpy.ops.object.shade_smooth()

    # three bones along the tail
    bpy.ops.object.armature_add(enter_editmode=True, location=(0.0, 0.0, 0.0))
    arm = bpy.context.active_object
    arm.name = "Armature"
    arm.data.name = "Armature"
    eb = arm.data.edit_bones
    b0 = eb[0]
    b0.name = "Root"
    b0.head, b0.tail = (0.0, 0.0, 0.0), (0.0, 1.0, 0.0)
    b1 = eb.new("Mid")
    b1.head, b1.tail, b1.parent, b1.use_connect = (0.0, 1.0, 0.0), (0.0, 2.0, 0.0), b0, True
    b2 = eb.new("Tip")
    b2.head, b2.tail, b2.parent, b2.use_connect = (0.0, 2.0, 0.0), (0.0, 3.0, 0.0), b1, True
    bpy.ops.object.mode_set(mode='OBJECT')

    bpy.ops.object.select_all(action='DESELECT')
    tail.select_set(True)
    arm.select_set(True)
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.parent_set(type='ARMATURE')
    # painted weights (as an artist would): each bone owns its third of the tail, blended over
    # 0.6 units around each joint, up to two influences per vertex
    groups = {name: tail.vertex_groups.new(name=name) for name in ("Root", "Mid", "Tip")}
    for v in tail.data.vertices:
        y = v.co.y
        t1 = min(max((y - 0.7) / 0.6, 0.0), 1.0)   # Root -> Mid around y = 1
        t2 = min(max((y - 1.7) / 0.6, 0.0), 1.0)   # Mid -> Tip around y = 2
        w = {"Root": 1.0 - t1, "Mid": t1 * (1.0 - t2), "Tip": t2}
        for name, value in w.items():
            if value > 0.0:
                groups[name].add([v.index], value, 'REPLACE')

    # the animation: the tail curls (about Z) and sways (about X), key every 6 frames
    bpy.ops.object.mode_set(mode='POSE')
    for frame in (1, 7, 13, 19, 24):
        s = (frame - 1) / 23.0
        for name, k in (("Root", 0.5), ("Mid", 1.0), ("Tip", 1.4)):
            pb = arm.pose.bones[name]
            pb.rotation_mode = 'XYZ'
            pb.rotation_euler = (0.35 * k * math.sin(2 * math.pi * s), 0.0, 0.55 * k * s)
            pb.keyframe_insert("rotation_euler", frame=frame)
    bpy.ops.object.mode_set(mode='OBJECT')
    scene.frame_set(1)

    bpy.ops.wm.usd_export(filepath=out, export_armatures=True, export_animation=True,
                          export_materials=False, export_textures=False, export_uvmaps=False,
                          export_normals=False, selected_objects_only=False,
                          generate_preview_surface=False)
''')


def export_blender(path: Path) -> None:
    """Run the Blender side in a subprocess (``bpy`` and ``pxr`` never share a process)."""
    env = dict(os.environ)
    r = subprocess.run([sys.executable, "-c", BLENDER_SCRIPT, str(path)], env=env,
                       capture_output=True, text=True, timeout=600)
    if r.returncode != 0 or not path.exists():
        sys.exit(f"build_skinned_sample: Blender export failed:\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}")


def add_guides(blender_file: Path, out: Path, *, spacing=0.17, n_points=6, length=0.35, seed=5) -> None:
    """``out``: sublayers ``blender_file`` and adds skeleton-bound guides under its SkelRoot."""
    import numpy as np
    from pxr import Sdf, Usd, UsdGeom, UsdSkel, Vt

    import fertility_usd  # noqa: F401  (registers the groom schema)
    from fertility_usd import shapes
    from fertility_usd.core.closest import closest_points_on_mesh
    from fertility_usd.core.skin import triangulate
    from fertility_usd.usd import read, skel

    layer = Sdf.Layer.CreateAnonymous(".usda")
    layer.subLayerPaths = [str(blender_file)]  # made relative below, once nothing resolves it
    stage = Usd.Stage.Open(layer)
    mesh_prim = next(p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh))
    root = UsdSkel.Root.Find(mesh_prim)
    src = read.read_skin(stage, mesh_prim.GetPath(), None, bind_pose=True)
    # guides on the sides of the tail only (the caps are covered from the sides)
    mask = src.face_counts == 4
    roots, normals = shapes.place_guides(src.points, src.face_counts, src.face_indices, spacing, seed,
                                         face_mask=mask)
    curves = shapes.grow_guides(roots, normals, n_points, length, (0.0, 1.0, 0.0), seed + 1)
    tri_skin = triangulate(src.points, src.face_counts, src.face_indices, left_handed=src.world_left_handed)
    tri, bary, _ = closest_points_on_mesh(tri_skin.points, tri_skin.triangles, roots)

    guides_path = root.GetPath().AppendChild("Guides")
    g = UsdGeom.BasisCurves.Define(stage, guides_path)
    to_world = np.array(UsdGeom.XformCache(Usd.TimeCode.Default()).GetLocalToWorldTransform(root.GetPrim()),
                        np.float64).reshape(4, 4)
    inv = np.linalg.inv(to_world)
    flat = curves.reshape(-1, 3) @ inv[:3, :3] + inv[3, :3]
    pts = Vt.Vec3fArray.FromNumpy(np.round(flat, 6).astype(np.float32))
    w = Vt.FloatArray.FromNumpy(np.tile(np.round(np.linspace(0.012, 0.002, n_points), 6).astype(np.float32),
                                        len(curves)))
    g.CreatePointsAttr(pts)
    g.CreateCurveVertexCountsAttr(Vt.IntArray([n_points] * len(curves)))
    g.CreateTypeAttr(UsdGeom.Tokens.cubic)
    g.CreateBasisAttr(UsdGeom.Tokens.bspline)
    g.CreateWrapAttr(UsdGeom.Tokens.pinned)
    g.CreateWidthsAttr(w)
    g.SetWidthsInterpolation(UsdGeom.Tokens.vertex)
    g.CreateExtentAttr(UsdGeom.Curves.ComputeExtent(pts, w))
    # bound to the tail's skeleton: every guide point takes its root's influences
    sp = skel.skinned_prim(stage, mesh_prim.GetPath())
    vi, vw = sp.influences()
    ri, rw = skel.root_influences(vi, vw, tri_skin.triangles[tri], bary)
    geom = skel.curves_geom_bind(sp, to_world, src.local_to_world)
    with Sdf.ChangeBlock():
        skel.bind_curve_prim(layer.GetPrimAtPath(guides_path), sp, ri, np.round(rw, 6), n_points, geom)
    # stage metadata is read from the root layer only: repeat Blender's
    blender = Sdf.Layer.FindOrOpen(str(blender_file))
    for key in ("upAxis", "metersPerUnit", "startTimeCode", "endTimeCode", "timeCodesPerSecond",
                "framesPerSecond"):
        if blender.pseudoRoot.HasInfo(key):
            layer.pseudoRoot.SetInfo(key, blender.pseudoRoot.GetInfo(key))
    layer.defaultPrim = blender.defaultPrim
    del stage  # a stage open over the layer would try to resolve the relative sublayer below
    layer.subLayerPaths = ["./" + blender_file.name]
    layer.documentation = ("The Blender-exported skinned tail with guides bound to its skeleton. "
                           "Built by samples/build_skinned_sample.py.")
    tmp_path = out.with_name(out.name + ".tmp")
    layer.Export(str(tmp_path))
    tmp_path.replace(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(HERE), help="folder to write into (default: samples/)")
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    blender_file = out / "tail_skinned.usda"
    tmp = out / "tail_skinned.tmp.usda"
    export_blender(tmp)
    tmp.replace(blender_file)
    add_guides(blender_file, out / "tail_groomed.usda")
    print(f"wrote {blender_file} and {out / 'tail_groomed.usda'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
