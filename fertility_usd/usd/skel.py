"""Skins and guides bound to a skeleton (UsdSkel): their points at any time, as UsdSkel defines them.

A ``Mesh`` (or ``BasisCurves``) bound to a ``Skeleton`` keeps its rest points; the pose at a
time code is computed by every renderer from the skeleton and its ``SkelAnimation``. This
module computes the same pose with usd-core's own UsdSkel API, in the order UsdSkel specifies:

1. blend shapes (``UsdSkel.BlendShapeQuery`` with the animation's blend shape weights, remapped
   to the prim's ``skel:blendShapes`` order);
2. skinning (``UsdSkel.SkinningQuery.ComputeSkinnedPoints``: ``skel:skinningMethod`` classic
   linear or dual quaternion, ``primvars:skel:geomBindTransform``, the skeleton's skinning
   transforms at that time); the result is in the skeleton's space;
3. into the prim's own space: ``skel_local_to_world @ inverse(prim_local_to_world)`` (what
   ``UsdSkel.BakeSkinning`` does), so the readers go on applying the prim's transform.

Weights are used as authored, as UsdSkel does (measured: ``UsdSkel.BakeSkinning`` and the
skinning query do not normalise them; weights summing to 2 scale the skinned points about the
skeleton's origin), so the fur follows the skin USD draws. Everything UsdSkel would silently skin wrong or leave at
rest is an :class:`~fertility_usd.errors.InputError` naming the prim and the rule: joint
influences with no skeleton (or no ``SkelRoot`` above), a ``skel:skeleton`` or
``skel:animationSource`` that targets nothing usable, animation joints the skeleton lacks,
joint indices out of range, weights of the wrong count.

:func:`root_influences` and :func:`bind_curve_prim` are the other direction: curves written at rest
*bound* to the skin's skeleton (``--skel-bind``, and the skinned sample's guides), each curve
taking the joint influences of its root, interpolated over the root's triangle.

Matrices follow USD: row vectors, ``world = [p, 1] @ local_to_world``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, Vt

from fertility_usd.errors import InputError

__all__ = ["SkinnedPrim", "skinned_prim", "is_skinned", "root_influences", "curves_geom_bind", "bind_curve_prim",
           "animation_range"]


def gf_matrix(gf) -> np.ndarray:
    """A Gf matrix as a (4, 4) float64 array (USD's row-vector convention)."""
    return np.array(gf, dtype=np.float64).reshape(4, 4)


def time_code(time) -> Usd.TimeCode:
    """``time`` (None: the default time, a number, or a Usd.TimeCode) as a Usd.TimeCode."""
    if time is None:
        return Usd.TimeCode.Default()
    if isinstance(time, Usd.TimeCode):
        return time
    return Usd.TimeCode(float(time))


def _influence_primvars(prim):
    """``(jointIndices, jointWeights)`` primvars of the prim, inherited from ancestors as UsdSkel
    allows (constant influences on a parent); a missing one is ``None``."""
    api = UsdGeom.PrimvarsAPI(prim)
    out = []
    for name in ("skel:jointIndices", "skel:jointWeights"):
        pv = api.FindPrimvarWithInheritance(name)
        out.append(pv if pv and pv.HasValue() else None)
    return tuple(out)


def is_skinned(prim) -> bool:
    """The prim has joint influences (its own or inherited) or its own ``skel:skeleton`` binding.

    A prim that only inherits a ``skel:skeleton`` from an ancestor and has no influences is not
    skinned (UsdSkel draws it as authored: a rigid prop under the character's SkelRoot)."""
    if not prim or not prim.IsA(UsdGeom.PointBased):
        return False
    if any(pv is not None for pv in _influence_primvars(prim)):
        return True
    rel = prim.GetRelationship("skel:skeleton")
    return bool(rel) and rel.HasAuthoredTargets()


def _skeleton_rel(prim):
    """``(target path, prim holding the rel)`` of the nearest authored ``skel:skeleton``, or Nones."""
    p = prim
    while p and not p.IsPseudoRoot():
        rel = p.GetRelationship("skel:skeleton")
        if rel and rel.HasAuthoredTargets():
            targets = rel.GetForwardedTargets()
            return (targets[0] if targets else Sdf.Path()), p
        p = p.GetParent()
    return None, None


# --------------------------------------------------------------------------------------------
# checks (UsdSkel's silent cases made errors)


def _check(prim, kind: str):
    """``(UsdSkel.Root, UsdSkel.Skeleton, UsdSkel.Animation | None, joint names)`` or an InputError."""
    from pxr import UsdSkel  # for a prim bound to a skeleton only: not imported by every read

    name = str(prim.GetPath())
    target, holder = _skeleton_rel(prim)
    has_influences = any(pv is not None for pv in _influence_primvars(prim))
    if target is None:
        raise InputError(f"{name}: the {kind} has joint influences (primvars:skel:jointIndices/jointWeights) but "
                         f"no skel:skeleton binding on it or an ancestor, so UsdSkel cannot pose it")
    where = "" if holder == prim else f" (inherited from {holder.GetPath()})"
    skel_prim = prim.GetStage().GetPrimAtPath(target) if not target.isEmpty else None
    if not skel_prim or not skel_prim.IsA(UsdSkel.Skeleton):
        found = "nothing" if not skel_prim else f"a {skel_prim.GetTypeName() or 'typeless'} prim"
        raise InputError(f"{name}: skel:skeleton{where} targets <{target}>, which is {found}, not a Skeleton")
    if not has_influences:
        raise InputError(f"{name}: the {kind} is bound to the skeleton {target}{where} but has no joint "
                         f"influences (primvars:skel:jointIndices/jointWeights)")
    root = UsdSkel.Root.Find(prim)
    if not root:
        raise InputError(f"{name}: the {kind} is bound to the skeleton {target} but is not under a SkelRoot; "
                         f"UsdSkel (and every renderer) leaves it at rest there")
    skel = UsdSkel.Skeleton(skel_prim)
    joints = list(skel.GetJointsAttr().Get() or [])
    if not joints:
        raise InputError(f"{target}: the Skeleton has no joints")
    anim = None
    src_rel, src_holder = None, skel_prim
    p = skel_prim
    while p and not p.IsPseudoRoot():  # skel:animationSource is inherited down to the skeleton
        rel = p.GetRelationship("skel:animationSource")
        if rel and rel.HasAuthoredTargets():
            src_rel, src_holder = rel, p
            break
        p = p.GetParent()
    if src_rel is not None:
        targets = src_rel.GetForwardedTargets()
        aprim = prim.GetStage().GetPrimAtPath(targets[0]) if targets else None
        if not aprim or not UsdSkel.IsSkelAnimationPrim(aprim):
            found = "nothing" if not aprim else f"a {aprim.GetTypeName() or 'typeless'} prim"
            what = targets[0] if targets else "(no target)"
            raise InputError(f"{src_holder.GetPath()}: skel:animationSource targets <{what}>, which is {found}, "
                             f"not a SkelAnimation")
        anim = UsdSkel.Animation(aprim)
        anim_joints = list(anim.GetJointsAttr().Get() or [])
        extra = [j for j in anim_joints if j not in set(joints)]
        if extra:
            raise InputError(f"{aprim.GetPath()}: the SkelAnimation animates {len(extra)} joint(s) the skeleton "
                             f"{target} lacks: {', '.join(map(str, extra[:5]))}" + (" ..." if len(extra) > 5 else ""))
    return root, skel, anim, joints


def _check_influences(prim, n_points: int, n_joints: int, kind: str, time) -> None:
    """Joint indices in range and weights of the right count (UsdSkel would skip the prim)."""
    name = str(prim.GetPath())
    ip, wp = _influence_primvars(prim)
    if ip is None or wp is None:
        missing = "jointIndices" if ip is None else "jointWeights"
        raise InputError(f"{name}: the {kind} is bound to a skeleton but primvars:skel:{missing} has no value")
    idx = np.asarray(ip.Get(time) or [], np.int64)
    w = np.asarray(wp.Get(time) or [], np.float64)
    k_i, k_w = ip.GetElementSize(), wp.GetElementSize()
    if k_i != k_w:
        raise InputError(f"{name}: primvars:skel:jointIndices has elementSize {k_i}, jointWeights {k_w}; "
                         f"UsdSkel needs them equal")
    if idx.size != w.size:
        raise InputError(f"{name}: primvars:skel:jointWeights has {w.size} values but jointIndices has {idx.size}; "
                         f"UsdSkel needs one weight per index")
    interp = ip.GetInterpolation()
    expected = k_i if interp == UsdGeom.Tokens.constant else n_points * k_i
    if interp not in (UsdGeom.Tokens.constant, UsdGeom.Tokens.vertex):
        raise InputError(f"{name}: primvars:skel:jointIndices has interpolation {interp!r}; UsdSkel takes "
                         f"vertex or constant")
    if idx.size != expected:
        raise InputError(f"{name}: primvars:skel:jointIndices has {idx.size} values, expected {expected} "
                         f"({'' if interp == UsdGeom.Tokens.constant else f'{n_points} points x '}elementSize {k_i})")
    bad = (idx < 0) | (idx >= n_joints)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(f"{name}: primvars:skel:jointIndices[{i}] (point {i // max(k_i, 1)}) is {int(idx[i])}, "
                         f"but the binding has {n_joints} joints (indices 0..{n_joints - 1})")
    if not np.isfinite(w).all():
        i = int(np.flatnonzero(~np.isfinite(w))[0])
        raise InputError(f"{name}: primvars:skel:jointWeights[{i}] is not finite ({w[i]})")


# --------------------------------------------------------------------------------------------
# posing


@dataclass(eq=False)
class SkinnedPrim:
    """A PointBased prim bound to a skeleton, posed at any time (see the module docstring).

    Made once (the UsdSkel cache is populated once), then :meth:`points_local` per frame.
    """

    prim: Usd.Prim
    kind: str
    skeleton_path: str
    animation_path: str | None
    joint_count: int
    _cache: object = field(repr=False, default=None)
    _skinning: object = field(repr=False, default=None)
    _skel_query: object = field(repr=False, default=None)
    _blend: object = field(repr=False, default=None)

    @property
    def path(self) -> str:
        return str(self.prim.GetPath())

    @property
    def animated(self) -> bool:
        """The pose may change with time (joint transforms or blend shape weights animated)."""
        aq = self._skel_query.GetAnimQuery()
        return bool(aq) and (aq.JointTransformsMightBeTimeVarying() or aq.BlendShapeWeightsMightBeTimeVarying())

    def time_samples(self) -> list[float]:
        """The animation's time samples (joint transforms and blend shape weights), sorted."""
        aq = self._skel_query.GetAnimQuery()
        if not aq:
            return []
        return sorted(set(aq.GetJointTransformTimeSamples()) | set(aq.GetBlendShapeWeightTimeSamples()))

    def rest_points_local(self, time=None) -> np.ndarray:
        """``(V, 3)`` float64: the prim's own points (its bind pose, unskinned)."""
        raw = UsdGeom.PointBased(self.prim).GetPointsAttr().Get(time_code(time))
        if raw is None:
            raise InputError(f"{self.path}: the {self.kind} has no points value")
        return np.asarray(raw, dtype=np.float64).reshape(-1, 3)

    def points_local(self, time=None, *, xform_cache=None) -> np.ndarray:
        """``(V, 3)`` float64 skinned points at ``time`` in the prim's own space.

        Raises ``InputError`` when UsdSkel cannot pose it (never a silent rest pose).
        """
        tc = time_code(time)
        attr = UsdGeom.PointBased(self.prim).GetPointsAttr()
        pts = attr.Get(tc)
        if pts is None:
            raise InputError(f"{self.path}: the {self.kind} has no points value")
        xf = self._skel_query.ComputeSkinningTransforms(tc)
        if xf is None or len(xf) != self.joint_count:
            raise InputError(f"{self.path}: the skeleton {self.skeleton_path} gives no skinning transforms at "
                             f"time {_label(tc)} (its bind, rest or animation transforms do not fit its "
                             f"{self.joint_count} joints)")
        if self._blend is not None:
            pts = self._apply_blend_shapes(pts, tc)
        if not self._skinning.ComputeSkinnedPoints(xf, pts, tc):
            raise InputError(f"{self.path}: UsdSkel could not skin the {self.kind} at time {_label(tc)}")
        skel_pts = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
        cache = xform_cache or UsdGeom.XformCache(tc)
        skel_l2w = gf_matrix(cache.GetLocalToWorldTransform(self._skel_query.GetPrim()))
        prim_l2w = gf_matrix(cache.GetLocalToWorldTransform(self.prim))
        m = skel_l2w @ np.linalg.inv(prim_l2w)
        if np.array_equal(m, np.eye(4)):
            return skel_pts
        return skel_pts @ m[:3, :3] + m[3, :3]

    def _apply_blend_shapes(self, pts, tc):
        bq, mapper, pindices, offsets = self._blend
        aq = self._skel_query.GetAnimQuery()
        if not aq:
            return pts
        weights = aq.ComputeBlendShapeWeights(tc)
        if weights is None or len(weights) == 0:
            return pts
        if mapper is not None and not mapper.IsNull():
            weights = mapper.Remap(weights, Vt.FloatArray(bq.GetNumBlendShapes(), 0.0))
        sub_w, shape_i, sub_i = bq.ComputeSubShapeWeights(weights)
        pts = Vt.Vec3fArray(pts)
        if not bq.ComputeDeformedPoints(sub_w, shape_i, sub_i, pindices, offsets, pts):
            raise InputError(f"{self.path}: UsdSkel could not apply the blend shapes at time {_label(tc)}")
        return pts

    def influences(self, time=None) -> tuple[np.ndarray, np.ndarray]:
        """``(indices (V, k) int64, weights (V, k) float64)``: per point, as UsdSkel reads them
        (constant influences expanded), in the prim's joint order (``skel:joints`` when authored, else the skeleton's)."""
        n = self.rest_points_local(time).shape[0]
        res = self._skinning.ComputeVaryingJointInfluences(n, time_code(time))
        if not res or res[0] is None:
            raise InputError(f"{self.path}: UsdSkel could not read the joint influences")
        idx, w = res
        k = self._skinning.GetNumInfluencesPerComponent()
        return (np.asarray(idx, np.int64).reshape(n, k), np.asarray(w, np.float64).reshape(n, k))


def _label(tc) -> str:
    return "default" if tc.IsDefault() else f"{tc.GetValue():g}"


def skinned_prim(stage, path, kind: str = "skin") -> SkinnedPrim | None:
    """The :class:`SkinnedPrim` at ``path``, ``None`` when it is not bound to a skeleton.

    Raises ``InputError`` for a binding UsdSkel would not pose (see the module docstring).
    """
    prim = stage.GetPrimAtPath(str(path))
    if not is_skinned(prim):
        return None
    from pxr import UsdSkel  # for a prim bound to a skeleton only: not imported by every read

    root, skel, anim, joints = _check(prim, kind)
    cache = UsdSkel.Cache()
    cache.Populate(root, Usd.TraverseInstanceProxies())
    sq = cache.GetSkeletonQuery(skel) if hasattr(cache, "GetSkeletonQuery") else cache.GetSkelQuery(skel)
    if not sq:
        raise InputError(f"{skel.GetPath()}: UsdSkel cannot use this skeleton (its joints, bindTransforms or "
                         f"restTransforms do not fit)")
    skinning = cache.GetSkinningQuery(prim)
    if not skinning:
        raise InputError(f"{prim.GetPath()}: UsdSkel finds no usable skinning binding for this {kind} "
                         f"(check primvars:skel:jointIndices/jointWeights and skel:skeleton)")
    order = skinning.GetJointOrder()
    n_joints = len(order) if order else len(joints)
    n_points = len(UsdGeom.PointBased(prim).GetPointsAttr().Get() or [])
    _check_influences(prim, n_points, n_joints, kind, Usd.TimeCode.Default())
    blend = None
    if skinning.HasBlendShapes():
        bq = UsdSkel.BlendShapeQuery(UsdSkel.BindingAPI(prim))
        blend = (bq, skinning.GetBlendShapeMapper(), bq.ComputeBlendShapePointIndices(),
                 bq.ComputeSubShapePointOffsets())
    return SkinnedPrim(prim=prim, kind=kind, skeleton_path=str(skel.GetPath()),
                       animation_path=str(anim.GetPath()) if anim else None, joint_count=n_joints,
                       _cache=cache, _skinning=skinning, _skel_query=sq, _blend=blend)


def animation_range(stage, paths) -> tuple[float, float] | None:
    """``(first, last)`` time sample of the animations posing the prims at ``paths`` (None: none)."""
    samples = []
    for p in paths:
        sp = skinned_prim(stage, p)
        if sp is not None:
            samples.extend(sp.time_samples())
    return (min(samples), max(samples)) if samples else None


# --------------------------------------------------------------------------------------------
# binding curves to the skin's skeleton


def root_influences(vertex_indices, vertex_weights, corners, bary):
    """Joint influences of points inside triangles, interpolated from the corners.

    Parameters
    ----------
    vertex_indices, vertex_weights : (V, k) int, float
        Per skin point (:meth:`SkinnedPrim.influences`).
    corners : (H, 3) int
        The skin points at the corners of each root's triangle.
    bary : (H, 3) float
        The root's barycentrics over those corners.

    Returns
    -------
    indices : (H, m) int32, weights : (H, m) float32
        ``w_j = sum_c bary_c * w_{c, j}`` over the corners' influences, merged per joint, heaviest
        first, zero-padded to the most joints any root has (``m <= 3 k``). Not renormalised: a
        row sums to the interpolated sums of the corners' weights (1 for normalised skins), as
        UsdSkel skins the points between them.
    """
    vi = np.asarray(vertex_indices, np.int64)
    vw = np.asarray(vertex_weights, np.float64)
    corners = np.asarray(corners, np.int64)
    bary = np.asarray(bary, np.float64)
    H, k = corners.shape[0], vi.shape[1]
    if H == 0:
        return np.zeros((0, 1), np.int32), np.zeros((0, 1), np.float32)
    J = int(vi.max()) + 1 if vi.size else 1
    joint = vi[corners].reshape(H, 3 * k)                                 # (H, 3k)
    weight = (vw[corners] * bary[:, :, None]).reshape(H, 3 * k)
    # merge equal joints of a row: sort by (row, joint), sum runs
    key = (np.arange(H, dtype=np.int64)[:, None] * J + joint).reshape(-1)
    order = np.argsort(key, kind="stable")
    key, wsum = key[order], weight.reshape(-1)[order]
    start = np.ones(key.size, bool)
    start[1:] = key[1:] != key[:-1]
    run = np.cumsum(start) - 1
    merged_w = np.bincount(run, weights=wsum)
    merged_key = key[start]
    row, jnt = merged_key // J, merged_key % J
    keep = merged_w > 0
    row, jnt, merged_w = row[keep], jnt[keep], merged_w[keep]
    # heaviest first within each row (ties: lower joint first), then pad
    order = np.lexsort((jnt, -merged_w, row))
    row, jnt, merged_w = row[order], jnt[order], merged_w[order]
    counts = np.bincount(row, minlength=H)
    m = max(int(counts.max()), 1)
    first = np.cumsum(counts) - counts
    slot = np.arange(row.size) - first[row]
    out_i = np.zeros((H, m), np.int32)
    out_w = np.zeros((H, m), np.float64)
    out_i[row, slot] = jnt
    out_w[row, slot] = merged_w
    return out_i, out_w.astype(np.float32)


def curves_geom_bind(skin: SkinnedPrim, curves_to_world, skin_local_to_world) -> np.ndarray:
    """``(4, 4)`` ``geomBindTransform`` for curves whose points (local to ``curves_to_world`` at
    rest) sit on the skin: ``curves_to_world @ inverse(skin_local_to_world) @ skin_geom_bind``, so a
    point of the curves lands, at bind time, where the skin's point under it lands."""
    g_skin = gf_matrix(skin._skinning.GetGeomBindTransform())
    return np.asarray(curves_to_world, np.float64) @ np.linalg.inv(np.asarray(skin_local_to_world)) @ g_skin


def author_skeleton_rel(spec, skin: SkinnedPrim) -> None:
    """``SkelBindingAPI`` and ``rel skel:skeleton`` to the skin's skeleton on the prim spec ``spec``."""
    listop = spec.GetInfo("apiSchemas") if spec.HasInfo("apiSchemas") else Sdf.TokenListOp()
    items = list(listop.prependedItems)
    if "SkelBindingAPI" not in items:
        listop.prependedItems = items + ["SkelBindingAPI"]
        spec.SetInfo("apiSchemas", listop)
    rel = spec.relationships.get("skel:skeleton") or Sdf.RelationshipSpec(spec, "skel:skeleton", custom=False)
    rel.targetPathList.explicitItems = [Sdf.Path(skin.skeleton_path)]


def bind_curve_prim(spec, skin: SkinnedPrim, indices, weights, points_per_curve: int, geom_bind, *,
                    skeleton_rel: bool = True) -> None:
    """Author the skin's skeleton binding on the curves (or points) prim spec ``spec`` (``Sdf``;
    call inside an ``Sdf.ChangeBlock``; ``points_per_curve = 1`` binds point by point).

    Curve ``h`` takes the influences ``(indices[h], weights[h])`` (``(H, m)``) for every one of
    its ``points_per_curve`` points: ``primvars:skel:jointIndices`` / ``jointWeights`` (vertex,
    ``elementSize = m``), ``rel skel:skeleton`` to the skin's skeleton, ``skel:joints`` and
    ``skel:skinningMethod`` as the skin has them, ``primvars:skel:geomBindTransform`` (see
    :func:`curves_geom_bind`) and the ``SkelBindingAPI`` schema. ``skeleton_rel=False``: no
    ``skel:skeleton`` here (a prim inside a payload: the prim holding the payload gets it).
    """
    from pxr import UsdSkel

    T = Sdf.ValueTypeNames
    api = UsdSkel.BindingAPI(skin.prim)
    joints_attr, method_attr = api.GetJointsAttr(), api.GetSkinningMethodAttr()
    joints = joints_attr.Get() if joints_attr and joints_attr.HasAuthoredValue() else None
    method = method_attr.Get() if method_attr and method_attr.HasAuthoredValue() else None
    indices = np.asarray(indices)
    weights = np.asarray(weights)
    m = int(indices.shape[1])
    if skeleton_rel:
        author_skeleton_rel(spec, skin)
    else:
        listop = spec.GetInfo("apiSchemas") if spec.HasInfo("apiSchemas") else Sdf.TokenListOp()
        if "SkelBindingAPI" not in list(listop.prependedItems):
            listop.prependedItems = list(listop.prependedItems) + ["SkelBindingAPI"]
            spec.SetInfo("apiSchemas", listop)
    c = int(points_per_curve)
    idx = np.repeat(indices, c, axis=0).reshape(-1).astype(np.int32)
    w = np.repeat(weights, c, axis=0).reshape(-1).astype(np.float32)

    def attr(name, type_name, value, uniform=False):
        a = spec.attributes.get(name) or Sdf.AttributeSpec(
            spec, name, type_name, Sdf.VariabilityUniform if uniform else Sdf.VariabilityVarying)
        a.default = value
        return a

    for name, type_name, value in (("primvars:skel:jointIndices", T.IntArray, Vt.IntArray.FromNumpy(idx)),
                                   ("primvars:skel:jointWeights", T.FloatArray, Vt.FloatArray.FromNumpy(w))):
        a = attr(name, type_name, value)
        a.SetInfo("interpolation", UsdGeom.Tokens.vertex)
        a.SetInfo("elementSize", m)
    attr("primvars:skel:geomBindTransform", T.Matrix4d,
         Gf.Matrix4d(*[float(x) for x in np.asarray(geom_bind, np.float64).reshape(-1)]))
    if joints is not None:
        attr("skel:joints", T.TokenArray, joints, uniform=True)
    if method is not None:
        attr("skel:skinningMethod", T.Token, method, uniform=True)
