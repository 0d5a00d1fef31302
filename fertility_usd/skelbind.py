"""``--skel-bind``: the fur written once at rest, bound to the skin's skeleton, for the renderer to skin.

Instead of a per-frame cache, every fur prim of a groom layer (every prim carrying
``primvars:fertility:surfaceFace``: the fur, its proxy, and parts where a groom has several)
and the style mesh (each vertex with the influences of its guide root's spot on the skin)
get the skin's skeleton binding (``usd.skel.bind_curve_prim``): each hair takes the joint
influences of its root, interpolated over the root's triangle from the corners' influences,
the same for every point of the hair, so UsdSkel moves each hair with (a blend of) the joints
that move its root. The fur prims live under the skin's parent, so under the ``SkelRoot``.

Skinning is not linear across a triangle (the skin between two corners is skinned point by
point; a root with blended influences is skinned with the blended matrix), so a bound root
drifts off the skinned skin by a small amount where joint weights change fast across a
triangle: measured on the sample (``docs/skel.md``).
"""

from __future__ import annotations

import numpy as np

from fertility_usd.errors import InputError


def write_bound_layer(stage, source_layer, target, *, time=None) -> dict:
    """Copy the groom layer ``source_layer`` to ``target`` with every fur prim bound to its skin's
    skeleton. ``time``: the time the groom read the skin's transforms at. Returns
    ``{fur prim path: skeleton path}``.

    Raises ``InputError`` when a skin is not bound to a skeleton.
    """
    from pxr import Sdf

    from fertility_usd import animate
    from fertility_usd.core.closest import closest_points_on_mesh
    from fertility_usd.core.skin import triangulate
    from fertility_usd.usd import clips, read, skel

    layer = clips.open_layer(source_layer)
    grooms = dict(clips.layer_info(layer).get("grooms") or {})
    skins = {str(v["skinPath"]) for v in grooms.values()}
    prims = []
    layer.Traverse(layer.pseudoRoot.path, lambda p: prims.append(p) if p.IsPrimPath() else None)
    specs = [layer.GetPrimAtPath(p) for p in sorted(prims, key=str)]
    fur_specs = [s for s in specs if s and "primvars:fertility:surfaceFace" in s.attributes]
    style_specs = [s for s in specs if s and read.STYLE_MARKER in s.attributes and "points" in s.attributes]

    def skin_of(path: str) -> str:
        owners = [f for f in grooms if path == f or path.startswith(f)]  # <groom>, <groom>Proxy, <groom>StyleMesh
        if owners:
            return str(grooms[max(owners, key=len)]["skinPath"])
        if len(skins) == 1:
            return next(iter(skins))
        raise InputError(f"{source_layer}: cannot tell which skin the fur prim {path} grows on")

    prepared = {}
    bound = {}
    jobs = []

    def prepare(skin_path):
        if skin_path not in prepared:
            sp = skel.skinned_prim(stage, skin_path, "skin")
            if sp is None:
                raise InputError(f"{skin_path}: --skel-bind needs a skin bound to a skeleton (UsdSkel: "
                                 f"skel:skeleton and primvars:skel:jointIndices/jointWeights); this mesh has none")
            src = read.read_skin(stage, skin_path, time, bind_pose=True)
            tri_skin = triangulate(src.points, src.face_counts, src.face_indices, src.hole_indices,
                                   left_handed=src.world_left_handed, name=src.prim_path)
            vi, vw = sp.influences(time)
            geom = skel.curves_geom_bind(sp, src.parent_to_world, src.local_to_world)
            prepared[skin_path] = (sp, tri_skin, vi, vw, geom, src.parent_to_world)
        return prepared[skin_path]

    for spec in fur_specs:
        path = str(spec.path)
        sp, tri_skin, vi, vw, geom, _ = prepare(skin_of(path))

        def get(name, dtype):
            return np.asarray(spec.attributes[name].default, dtype)

        counts = get("curveVertexCounts", np.int64)
        face = get("primvars:fertility:surfaceFace", np.int64)
        fan = get("primvars:fertility:surfaceTriangle", np.int64)
        uv = get("primvars:fertility:surfaceBary", np.float64).reshape(-1, 2)
        if counts.size and (counts != counts[0]).any():
            raise InputError(f"{path}: fur hairs of different point counts cannot be bound per hair")
        tri = animate.triangles_of(tri_skin, face, fan)
        bary = animate.face_uv_to_bary(uv, tri_skin.left_handed)
        ri, rw = skel.root_influences(vi, vw, tri_skin.triangles[tri], bary)
        jobs.append((spec, sp, ri, rw, int(counts[0]) if counts.size else 0, geom))
        bound[path] = sp.skeleton_path
    if not jobs:
        raise InputError(f"{source_layer}: no fur prim to bind")
    for spec in style_specs:  # the style mesh (guide purpose): its points at the guide roots, on the skin
        path = str(spec.path)
        sp, tri_skin, vi, vw, geom, p2w = prepare(skin_of(path))
        local = np.asarray(spec.attributes["points"].default, np.float64).reshape(-1, 3)
        world = local @ p2w[:3, :3] + p2w[3, :3]
        tri, bary, _ = closest_points_on_mesh(tri_skin.points, tri_skin.triangles, world)
        ri, rw = skel.root_influences(vi, vw, tri_skin.triangles[tri], bary)
        jobs.append((spec, sp, ri, rw, 1, geom))
        bound[path] = sp.skeleton_path
    with Sdf.ChangeBlock():
        for spec, sp, ri, rw, c, geom in jobs:
            skel.bind_curve_prim(spec, sp, ri, rw, c, geom)
        data = dict(layer.customLayerData or {})
        fert = dict(data.get("fertility", {}))
        fert["skelBind"] = {p: s for p, s in sorted(bound.items())}
        data["fertility"] = fert
        layer.customLayerData = data
    clips.export_atomically(layer, target)
    return bound
