"""Run by tests/test_skel.py in a process of its own (bpy ships its own USD: no pxr here).

    python blender_skinned.py LAYER.usda FRAME [FRAME ...]

Imports the layer with Blender's own USD importer (skeletons on) and prints, per frame, one JSON
line: every object's type, its modifiers, and the evaluated world position of its first point
(the first control point of a curves object, the first vertex of a mesh).
"""

import json
import sys

import bpy


def main(path, frames):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.wm.usd_import(filepath=path, import_skeletons=True)
    scene = bpy.context.scene
    for f in frames:
        scene.frame_set(f)
        dg = bpy.context.evaluated_depsgraph_get()
        out = {"frame": f, "objects": {}}
        for ob in bpy.data.objects:
            ev = ob.evaluated_get(dg)
            first = None
            if ob.type == "CURVES" and len(ev.data.points):
                first = ev.matrix_world @ ev.data.points[0].position
            elif ob.type == "MESH" and len(ev.data.vertices):
                first = ev.matrix_world @ ev.data.vertices[len(ev.data.vertices) - 1].co
            out["objects"][ob.name] = {"type": ob.type, "modifiers": [m.type for m in ob.modifiers],
                                       "first": None if first is None else [float(c) for c in first]}
        print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main(sys.argv[1], [int(f) for f in sys.argv[2:]])
