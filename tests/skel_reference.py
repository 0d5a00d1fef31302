"""UsdSkel's own answer, for checking fur on skinned skins: ``UsdSkel.BakeSkinning`` on a copy.

Used by tests/test_skel.py and benchmarks/skel_accuracy.py (which prints the acceptance figures).
"""

from __future__ import annotations

import numpy as np
from pxr import Gf, Usd, UsdGeom, UsdSkel

from fertility_usd import animate
from fertility_usd.core.skin import triangulate, vertex_normals
from fertility_usd.usd.fur_curves import read_fur_curves


def baked_stage(path, first, last):
    """A copy of the stage at ``path`` with every SkelRoot baked (``UsdSkel.BakeSkinning`` into the
    session layer: the file is untouched). Baked points are in each prim's own space."""
    stage = Usd.Stage.Open(str(path))
    stage.SetEditTarget(stage.GetSessionLayer())
    for prim in stage.Traverse():
        if prim.IsA(UsdSkel.Root):
            assert UsdSkel.BakeSkinning(UsdSkel.Root(prim), Gf.Interval(first, last))
    return stage


def world_points(stage, path, t):
    prim = stage.GetPrimAtPath(str(path))
    local = np.asarray(UsdGeom.PointBased(prim).GetPointsAttr().Get(Usd.TimeCode(t)), np.float64)
    m = np.array(UsdGeom.XformCache(Usd.TimeCode(t)).GetLocalToWorldTransform(prim)).reshape(4, 4)
    return local @ m[:3, :3] + m[3, :3]


def skin_at(stage, path, t):
    """The triangulated skin (world points) at ``t``."""
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath(str(path)))
    return triangulate(world_points(stage, path, t), np.asarray(mesh.GetFaceVertexCountsAttr().Get()),
                       np.asarray(mesh.GetFaceVertexIndicesAttr().Get()))


def fur_world(stage, fur_path, t):
    """``(H, C, 3)`` hair points in world space at ``t`` (either curve form; phantom points dropped)."""
    prim = stage.GetPrimAtPath(str(fur_path))
    tc = Usd.TimeCode(t) if not isinstance(t, Usd.TimeCode) else t
    pts = np.asarray(read_fur_curves(prim, tc).points, np.float64)
    m = np.array(UsdGeom.XformCache(tc).GetLocalToWorldTransform(prim)).reshape(4, 4)
    return pts @ m[:3, :3] + m[3, :3]


def fur_binding(stage, fur_path, skin):
    """``(tri (H,), bary (H, 3))`` of the fur prim as stored."""
    prim = stage.GetPrimAtPath(str(fur_path))
    face = np.asarray(prim.GetAttribute("primvars:fertility:surfaceFace").Get(), np.int64)
    fan = np.asarray(prim.GetAttribute("primvars:fertility:surfaceTriangle").Get(), np.int64)
    uv = np.asarray(prim.GetAttribute("primvars:fertility:surfaceBary").Get(), np.float64)
    tri = animate.triangles_of(skin, face, fan)
    return tri, animate.face_uv_to_bary(uv, skin.left_handed)


def measure(fur_stage, baked, skin_path, fur_path, frames, rest_time=None):
    """Per frame: the largest root distance to the hair's spot on the baked skin, as a share of
    the character's size (rest bounding-box diagonal), and the largest change of the first
    segment's angle to the smooth normal (degrees) from its rest angle.

    ``fur_stage``: a stage giving the fur at each frame (time samples, clips, or baked from a
    skel-bound layer); ``baked``: :func:`baked_stage` of the input; the rest pose is the skin's
    bind pose (its own points) unless ``rest_time``.
    """
    if rest_time is None:
        mesh = UsdGeom.Mesh(baked.GetPrimAtPath(skin_path))
        # the bind pose: the authored points (below the session layer's baked samples)
        layer_stack = [layer for layer in baked.GetLayerStack() if layer != baked.GetSessionLayer()]
        rest_local = None
        for layer in layer_stack:
            spec = layer.GetAttributeAtPath(f"{skin_path}.points")
            if spec is not None and spec.default is not None:
                rest_local = np.asarray(spec.default, np.float64)
                break
        m = np.array(UsdGeom.XformCache(Usd.TimeCode.Default()).GetLocalToWorldTransform(
            mesh.GetPrim())).reshape(4, 4)
        rest_pts = rest_local @ m[:3, :3] + m[3, :3]
        rest_skin = triangulate(rest_pts, np.asarray(mesh.GetFaceVertexCountsAttr().Get()),
                                np.asarray(mesh.GetFaceVertexIndicesAttr().Get()))
    else:
        rest_skin = skin_at(baked, skin_path, rest_time)
    size = float(np.linalg.norm(rest_skin.points.max(0) - rest_skin.points.min(0)))
    tri, bary = fur_binding(fur_stage, fur_path, rest_skin)
    rest_fur = fur_world(fur_stage, fur_path, Usd.TimeCode.Default())
    rest_angle = animate.segment_normal_angles(rest_fur, _normals_at(rest_skin, tri, bary))
    rows = []
    for f in frames:
        skin = skin_at(baked, skin_path, f)
        fur = fur_world(fur_stage, fur_path, f)
        corners = skin.triangles[tri]
        spot = np.einsum("hk,hkj->hj", bary, skin.points[corners])
        d = np.linalg.norm(fur[:, 0] - spot, axis=1)
        angle = animate.segment_normal_angles(fur, _normals_at(skin, tri, bary))
        rows.append((f, float(d.max() / size), float(np.abs(angle - rest_angle).max()), float(size)))
    return rows


def _normals_at(skin, tri, bary):
    n = vertex_normals(skin.points, skin.triangles)
    v = np.einsum("hk,hkj->hj", bary, n[skin.triangles[tri]])
    return v / np.linalg.norm(v, axis=1, keepdims=True)
