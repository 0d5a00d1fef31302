"""Run by tests/test_blender_interop.py in a process of its own (bpy ships its own USD: this
process imports bpy and never pxr).

    python blender_curves.py OUT.npz NAME=LAYER.usda [NAME=LAYER.usda ...]

For every layer: a new empty scene, Blender's own USD importer (``bpy.ops.wm.usd_import``,
default options: render purpose only), then, on every curves object, a geometry-nodes Resample
Curve in Evaluated mode, so the points read back are the curve as Blender draws (and Cycles
renders) it. Writes, per layer and object ``K = NAME/OBJECT``: ``K/position`` (P, 3) float32 in the
object's space, ``K/radius`` (P,), ``K/offsets`` and ``K/counts`` (N,) of the evaluated curves,
``K/control_counts`` (N,) of the imported control points; ``NAME/objects`` lists the objects.
"""

import sys

import bpy
import numpy as np


def _evaluator():
    ng = bpy.data.node_groups.new("FertilityEvaluated", "GeometryNodeTree")
    ng.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    ng.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    gin, gout = ng.nodes.new("NodeGroupInput"), ng.nodes.new("NodeGroupOutput")
    resample = ng.nodes.new("GeometryNodeResampleCurve")
    resample.mode = "EVALUATED"
    ng.links.new(gin.outputs[0], resample.inputs["Curve"])
    ng.links.new(resample.outputs[0], gout.inputs[0])
    return ng


def _array(collection, attr, n, width, dtype):
    out = np.empty(n * width, dtype)
    collection.foreach_get(attr, out)
    return out.reshape(n, width) if width > 1 else out


def main(out_path, cases):
    arrays = {}
    for case in cases:
        name, layer = case.split("=", 1)
        bpy.ops.wm.read_factory_settings(use_empty=True)
        result = bpy.ops.wm.usd_import(filepath=layer)
        if "FINISHED" not in result:
            raise SystemExit(f"{layer}: the USD import did not finish ({result})")
        ng = _evaluator()
        objects = sorted(o.name for o in bpy.data.objects if o.type == "CURVES")
        for obj_name in objects:
            obj = bpy.data.objects[obj_name]
            controls = obj.data
            control_counts = _array(controls.curves, "points_length", len(controls.curves), 1, np.int32)
            obj.modifiers.new("evaluated", "NODES").node_group = ng
            ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).data
            n = len(ev.points)
            key = f"{name}/{obj_name}"
            arrays[key + "/position"] = _array(ev.attributes["position"].data, "vector", n, 3, np.float32)
            arrays[key + "/radius"] = _array(ev.attributes["radius"].data, "value", n, 1, np.float32)
            arrays[key + "/offsets"] = _array(ev.curves, "first_point_index", len(ev.curves), 1, np.int32)
            arrays[key + "/counts"] = _array(ev.curves, "points_length", len(ev.curves), 1, np.int32)
            arrays[key + "/control_counts"] = control_counts
        arrays[name + "/objects"] = np.array(objects, dtype=str)
    np.savez(out_path, **arrays)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2:])
