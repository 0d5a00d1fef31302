"""Blender's side of ``bench_groom.py``: run by a Python that has the ``bpy`` wheel (never pxr).

    python benchmarks/blender_interpolate.py ASSET HAIRS

One whole Blender process, the way an artist's would work: import the USD asset with Blender's
importer (skin Mesh and guide BasisCurves, which Blender makes a Curves object), build one
geometry-nodes tree with Blender 4.5's Interpolate Curves node (Distribute Points on Faces at
HAIRS / skin area, the points' normals as Point Up, the imported guides as Guide Curves, four
neighbours as by default), evaluate it once and read the curve count. Prints one JSON line
with the phase times and counts; the caller times the whole process from outside.
"""

import json
import sys
import time

t0 = time.perf_counter()
import bpy  # noqa: E402

t_import = time.perf_counter()


def main(asset, hairs):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.wm.usd_import(filepath=asset)
    t_read = time.perf_counter()
    objects = list(bpy.data.objects)
    mesh = next(o for o in objects if o.type == "MESH")
    guides = next(o for o in objects if o.type == "CURVES")
    tree = bpy.data.node_groups.new("Fur", "GeometryNodeTree")
    tree.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    tree.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    nodes, links = tree.nodes, tree.links
    gin, gout = nodes.new("NodeGroupInput"), nodes.new("NodeGroupOutput")
    dist = nodes.new("GeometryNodeDistributePointsOnFaces")
    info = nodes.new("GeometryNodeObjectInfo")
    info.inputs["Object"].default_value = guides
    info.transform_space = "RELATIVE"
    interp = nodes.new("GeometryNodeInterpolateCurves")
    area = sum(p.area for p in mesh.data.polygons)
    dist.inputs["Density"].default_value = hairs / area
    links.new(gin.outputs[0], dist.inputs["Mesh"])
    links.new(info.outputs["Geometry"], interp.inputs["Guide Curves"])
    links.new(dist.outputs["Points"], interp.inputs["Points"])
    links.new(dist.outputs["Normal"], interp.inputs["Point Up"])
    links.new(interp.outputs["Curves"], gout.inputs[0])
    mod = mesh.modifiers.new("fur", "NODES")
    mod.node_group = tree
    t_build = time.perf_counter()
    evaluated = mesh.evaluated_get(bpy.context.evaluated_depsgraph_get())
    geometry = evaluated.evaluated_geometry()   # kept: the curves are freed with it
    curves = geometry.curves
    n_curves, n_points = len(curves.curves), len(curves.points)
    t_eval = time.perf_counter()
    print(json.dumps({"import_bpy": t_import - t0, "usd_import": t_read - t_import, "build": t_build - t_read,
                      "evaluate": t_eval - t_build, "curves": n_curves, "points": n_points}), flush=True)


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]))
