"""``--skel-bind``: the fur written once at rest, bound to the skin's skeleton, for the renderer to skin.

Instead of a per-frame cache, every fur prim of a groom (every prim carrying
``primvars:fertility:surfaceFace``: the fur, its proxy, and the part prims when a groom is
written in parts, in the fur layer or in the part layers its prims load as payloads) and the
style mesh (each vertex with the influences of its guide root's spot on the skin) get the skin's
skeleton binding (``usd.skel.bind_curve_prim``): each hair takes the joint influences of its
root, interpolated over the root's triangle from the corners' influences, the same for every
point of the hair, so UsdSkel moves each hair with (a blend of) the joints that move its root.
The fur prims live under the skin's parent, so under the ``SkelRoot``.

``rel skel:skeleton`` of a prim that comes from a payload is authored on the prim holding the
payload, in the fur layer: a relationship inside a payload cannot target a prim outside it.

Skinning is not linear across a triangle (the skin between two corners is skinned point by
point; a root with blended influences is skinned with the blended matrix), so a bound root
drifts off the skinned skin by a small amount where joint weights change fast across a
triangle: measured on the sample (``docs/skel.md``).
"""

from __future__ import annotations

import os

import numpy as np

from fertility_usd.errors import InputError

SURFACE_FACE = "primvars:fertility:surfaceFace"


def check_skins(stage, skin_paths) -> None:
    """Refuse, before anything is written, a skin that is not bound to a skeleton."""
    from fertility_usd.usd import skel

    for path in sorted(set(map(str, skin_paths))):
        if skel.skinned_prim(stage, path, "skin") is None:
            raise InputError(f"{path}: --skel-bind needs a skin bound to a skeleton (UsdSkel: skel:skeleton and "
                             f"primvars:skel:jointIndices/jointWeights); this mesh has none")


def _payload_layers(fur_layer_path, layer, spec):
    """``[(part layer, part prim spec)]`` of the payloads the prim ``spec`` of ``layer`` holds."""
    from fertility_usd.usd import clips

    out = []
    payloads = spec.payloadList
    for p in list(payloads.explicitItems) + list(payloads.prependedItems) + list(payloads.appendedItems):
        if not p.assetPath:
            continue
        path = p.assetPath if os.path.isabs(p.assetPath) else os.path.join(
            os.path.dirname(os.path.abspath(fur_layer_path)), p.assetPath)
        part = clips.open_layer(os.path.normpath(path))
        target = p.primPath if not p.primPath.isEmpty else (
            part.GetPrimAtPath("/" + part.defaultPrim).path if part.defaultPrim else None)
        pspec = part.GetPrimAtPath(target) if target is not None else None
        if pspec is not None:
            out.append((os.path.normpath(path), part, pspec))
    return out


def bind_groom_layers(stage, fur_layer_path, *, time=None) -> dict:
    """Bind, in place, every fur prim and style mesh of the groom written at ``fur_layer_path``
    (and of the part layers it loads) to its skin's skeleton. ``time``: the time the groom read
    the skin's transforms at. Each layer is replaced atomically, the part layers first, the fur
    layer last. Returns ``{prim path: skeleton path}``.

    Raises ``InputError`` when a skin is not bound to a skeleton.
    """
    from pxr import Sdf

    from fertility_usd import animate
    from fertility_usd.core.closest import closest_points_on_mesh
    from fertility_usd.core.skin import triangulate
    from fertility_usd.usd import clips, read, skel

    layer = clips.open_layer(fur_layer_path)
    grooms = dict(clips.layer_info(layer).get("grooms") or {})
    skins = {str(v["skinPath"]) for v in grooms.values()}
    paths = []
    layer.Traverse(layer.pseudoRoot.path, lambda p: paths.append(p) if p.IsPrimPath() else None)
    specs = [layer.GetPrimAtPath(p) for p in sorted(paths, key=str)]
    specs = [s for s in specs if s]

    def skin_of(path: str) -> str:
        owners = [f for f in grooms if path == f or path.startswith(f)]  # <groom>, its parts, Proxy, StyleMesh
        if owners:
            return str(grooms[max(owners, key=len)]["skinPath"])
        if len(skins) == 1:
            return next(iter(skins))
        raise InputError(f"{fur_layer_path}: cannot tell which skin the fur prim {path} grows on")

    prepared = {}

    def prepare(skin_path):
        if skin_path not in prepared:
            sp = skel.skinned_prim(stage, skin_path, "skin")
            if sp is None:
                check_skins(stage, [skin_path])
            src = read.read_skin(stage, skin_path, time, bind_pose=True)
            tri_skin = triangulate(src.points, src.face_counts, src.face_indices, src.hole_indices,
                                   left_handed=src.world_left_handed, name=src.prim_path)
            vi, vw = sp.influences(time)
            geom = skel.curves_geom_bind(sp, src.parent_to_world, src.local_to_world)
            prepared[skin_path] = (sp, tri_skin, vi, vw, geom, src.parent_to_world)
        return prepared[skin_path]

    # (layer file, layer, spec to bind, spec of the fur layer holding the rel, composed path)
    targets = []
    for spec in specs:
        if SURFACE_FACE in spec.attributes or (read.STYLE_MARKER in spec.attributes and "points" in spec.attributes):
            targets.append((None, layer, spec, spec, str(spec.path)))
        for part_path, part, pspec in _payload_layers(fur_layer_path, layer, spec):
            if SURFACE_FACE in pspec.attributes:
                targets.append((part_path, part, pspec, spec, str(spec.path)))
    if not any(SURFACE_FACE in t[2].attributes for t in targets):
        raise InputError(f"{fur_layer_path}: no fur prim to bind")

    jobs, bound = [], {}
    for file, lay, spec, holder, path in targets:
        sp, tri_skin, vi, vw, geom, p2w = prepare(skin_of(path))
        if SURFACE_FACE in spec.attributes:
            def get(name, dtype):
                return np.asarray(spec.attributes[name].default, dtype)

            counts = get("curveVertexCounts", np.int64)
            if counts.size and (counts != counts[0]).any():
                raise InputError(f"{path}: fur hairs of different point counts cannot be bound per hair")
            tri = animate.triangles_of(tri_skin, get(SURFACE_FACE, np.int64),
                                       get("primvars:fertility:surfaceTriangle", np.int64))
            bary = animate.face_uv_to_bary(get("primvars:fertility:surfaceBary", np.float64).reshape(-1, 2),
                                           tri_skin.left_handed)
            c = int(counts[0]) if counts.size else 0
        else:  # the style mesh: its points are the guide roots, on the skin
            local = np.asarray(spec.attributes["points"].default, np.float64).reshape(-1, 3)
            tri, bary, _ = closest_points_on_mesh(tri_skin.points, tri_skin.triangles,
                                                  local @ p2w[:3, :3] + p2w[3, :3])
            c = 1
        ri, rw = skel.root_influences(vi, vw, tri_skin.triangles[tri], bary)
        jobs.append((file, lay, spec, holder, sp, ri, rw, c, geom))
        bound[path] = sp.skeleton_path

    changed = {}
    with Sdf.ChangeBlock():
        for file, lay, spec, holder, sp, ri, rw, c, geom in jobs:
            skel.bind_curve_prim(spec, sp, ri, rw, c, geom, skeleton_rel=holder is spec)
            if holder is not spec:  # a relationship inside a payload cannot reach the skeleton
                skel.author_skeleton_rel(holder, sp)
            if file is not None:
                changed[file] = lay
    for file, lay in sorted(changed.items()):
        clips.export_atomically(lay, file)
    with Sdf.ChangeBlock():
        data = dict(layer.customLayerData or {})
        fert = dict(data.get("fertility", {}))
        fert["skelBind"] = {p: s for p, s in sorted(bound.items())}
        data["fertility"] = fert
        layer.customLayerData = data
    clips.export_atomically(layer, fur_layer_path)
    return bound
