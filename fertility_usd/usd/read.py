"""Reading the skin mesh and the guide curves off a composed stage, as world-space numpy arrays.

Nothing here decides what is usable: the core does (NaN guides, curves with fewer than two
points, zero-length guides...). This module only refuses what cannot be read at all: a path
that is missing or of the wrong type, arrays that contradict each other (curve counts that do
not add up to the points), instance proxies (opinions written over them would be ignored).

Time: every reader takes ``time`` (``None``, a number or a ``Usd.TimeCode``). With ``None`` the
default time is used, unless the data is animated (points time-sampled, a transform in the
ancestry time-varying, or a skeleton animation posing it): then the stage's ``startTimeCode`` is used when authored, else the first
time sample. The time actually used is returned (``SkinSource.time``, ``GuideSource.time``) with
a one-line ``time_note`` the caller should print.

Matrices follow USD: row vectors, ``world = [p, 1] @ local_to_world``.

This is the no-schema path. A groom found through the fertility schema (``usd/schema.py``) gives
the skin and guide paths itself; :func:`resolve_sources` is only the fallback for plain assets.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pxr import Sdf, Usd, UsdGeom

from fertility_usd.core.curves import CurveBasis
from fertility_usd.errors import InputError
from fertility_usd.usd import skel
from fertility_usd.usd.skel import gf_matrix as _matrix, time_code as _time_code

__all__ = [
    "Candidates", "PrimvarData", "SkinSource", "GuideSource", "StageMetadata",
    "find_candidates", "read_skin", "read_guides", "resolve_sources", "stage_metadata",
    "default_time", "parent_to_world", "FUR_MARKER", "STYLE_MARKER", "PARTS_KEY",
    "is_groom_prim", "is_fur_part", "fur_groom_prims", "fur_parts",
]

#: attributes that mark prims written by fertility-usd itself (never offered as inputs)
FUR_MARKER = "primvars:fertility:guideIndices"
STYLE_MARKER = "primvars:fertility:guideIndex"
#: customData key path of a groom's prim: the number of its parts (``usd.write``)
PARTS_KEY = "fertility:parts"


def is_groom_prim(prim) -> bool:
    """The prim of a groom written in parts (an Xform whose children are its parts)."""
    return bool(prim) and prim.GetCustomDataByKey(PARTS_KEY) is not None


def is_fur_part(prim) -> bool:
    """A part of a groom (loaded or not)."""
    return bool(prim) and prim.IsA(UsdGeom.BasisCurves) and is_groom_prim(prim.GetParent())


def fur_parts(groom_prim, *, loaded_only: bool = True) -> list:
    """The BasisCurves parts of a groom prim, in name order (``Part0000``, ...); with
    ``loaded_only`` only those whose payload is loaded. A fur prim of one BasisCurves (as
    written before parts) is its own single part."""
    if groom_prim.IsA(UsdGeom.BasisCurves):
        return [groom_prim]
    kids = [c for c in groom_prim.GetAllChildren() if c.IsA(UsdGeom.BasisCurves)]
    if loaded_only:
        kids = [c for c in kids if c.IsLoaded() and c.HasAttribute(FUR_MARKER)]
    return sorted(kids, key=lambda c: c.GetName())


def fur_groom_prims(stage, *, proxies: bool = False) -> list:
    """The render fur of every groom on ``stage`` written by fertility-usd: groom prims with
    parts, and single BasisCurves fur prims; with ``proxies`` the proxy prims too."""
    out = []
    for prim in Usd.PrimRange(stage.GetPseudoRoot(), Usd.PrimAllPrimsPredicate):
        if is_groom_prim(prim):
            out.append(prim)
        elif prim.IsA(UsdGeom.BasisCurves) and prim.HasAttribute(FUR_MARKER) and not is_groom_prim(prim.GetParent()):
            if not proxies and UsdGeom.Imageable(prim).GetPurposeAttr().Get() == UsdGeom.Tokens.proxy:
                continue
            out.append(prim)
    return out

_FLOAT_SCALARS = {
    "float": 1, "GfVec2f": 2, "GfVec3f": 3,
    "double": 1, "GfVec2d": 2, "GfVec3d": 3,
    "GfHalf": 1, "pxr_half::half": 1, "GfVec2h": 2, "GfVec3h": 3,
}


# --------------------------------------------------------------------------------------------
# data classes


@dataclass(frozen=True)
class Candidates:
    """What :func:`find_candidates` found (prim paths as strings, in stage order)."""

    meshes: list[str]
    curves: list[str]
    #: instanceable prims hiding meshes / curves: instance proxies are never groomed (an
    #: ``over`` written on an instance proxy is ignored by composition)
    instanced: list[str] = field(default_factory=list)
    #: prims fertility-usd wrote itself (fur curves, style meshes): not offered as inputs
    outputs: list[str] = field(default_factory=list)

    def notes(self) -> list[str]:
        """One line per thing the caller should tell the user."""
        out = []
        if self.instanced:
            out.append(f"skipped {len(self.instanced)} instanced prim(s) holding meshes or curves "
                       f"(instance proxies cannot be groomed; make them non-instanceable): "
                       + ", ".join(self.instanced[:5]) + (" ..." if len(self.instanced) > 5 else ""))
        if self.outputs:
            out.append(f"ignored {len(self.outputs)} prim(s) written by fertility-usd: "
                       + ", ".join(self.outputs[:5]) + (" ..." if len(self.outputs) > 5 else ""))
        return out


class PrimvarData:
    """One primvar as read: ``values (n,)`` or ``(n, k)`` float64, ``indices (m,)`` int64 or None.

    ``raw`` holds the values as USD gave them (a read-only view of the Vt array: float32 for the
    usual ``texCoord2f``/``float`` primvars); ``values`` is their float64 copy, made on first use
    (exact: every float32 and half is a float64), so that the primvars nobody reads, or that a
    compiled kernel reads as float32 (``core.skin.corner_values``), cost no conversion pass.
    """

    __slots__ = ("raw", "_values", "interpolation", "indices", "type_name", "problem")

    def __init__(self, values, interpolation: str, indices, type_name: str, problem: str | None = None):
        self.raw = values
        self._values = values if isinstance(values, np.ndarray) and values.dtype == np.float64 else None
        self.interpolation = interpolation
        self.indices = indices
        self.type_name = type_name
        #: why the sizes do not fit the mesh (``None`` when they do); only the UV set is enforced
        self.problem = problem

    @property
    def values(self) -> np.ndarray:
        if self._values is None:
            self._values = np.asarray(self.raw, np.float64)
        return self._values

    def expanded(self) -> np.ndarray:
        """Values with the indices applied (one row per element of its interpolation)."""
        return self.values if self.indices is None else self.values[self.indices]


@dataclass(eq=False)
class SkinSource:
    prim_path: str
    points: np.ndarray            # (V, 3) float64, world space
    face_counts: np.ndarray       # (F,) int64
    face_indices: np.ndarray      # (sum(face_counts),) int64
    hole_indices: np.ndarray      # (K,) int64
    left_handed: bool             # authored orientation == "leftHanded"
    local_to_world: np.ndarray    # (4, 4) float64 (row vectors)
    parent_to_world: np.ndarray   # (4, 4) float64 local-to-world of the skin's parent
    time_sampled: bool            # the points have time samples
    primvars: dict[str, PrimvarData]   # name without "primvars:" -> data
    time: float | None = None     # the time code read (None: default time)
    time_note: str | None = None  # set when the data is animated and no time was given
    #: bound to a skeleton (UsdSkel): ``{"skeleton", "animation", "posed", "time_samples"}``
    #: (``posed``: read skinned; else at its bind pose), ``None`` when not
    skel: dict | None = None

    @property
    def mirrored(self) -> bool:
        """The local-to-world matrix flips handedness (negative determinant)."""
        m = self.local_to_world[:3, :3]
        return bool(np.isfinite(m).all() and np.linalg.det(m) < 0)  # a broken matrix is reported elsewhere

    @property
    def world_left_handed(self) -> bool:
        """The winding of the *world* points: pass this as ``left_handed`` to ``core.skin.triangulate``."""
        return bool(self.left_handed) != self.mirrored

    @property
    def uv_name(self) -> str | None:
        """``"st"`` when present, else the first ``texCoord2f`` primvar, else ``None``."""
        if "st" in self.primvars and _components(self.primvars["st"]) == 2:
            return "st"
        for name, pv in self.primvars.items():
            if pv.type_name.startswith("texCoord2"):
                return name
        return None

    @property
    def uv(self) -> PrimvarData | None:
        name = self.uv_name
        return None if name is None else self.primvars[name]


@dataclass(eq=False)
class GuideSource:
    prim_paths: list[str]
    points: np.ndarray            # (P, 3) float64, world space, all prims concatenated
    counts: np.ndarray            # (N,) int64 points per curve
    prim_of_curve: np.ndarray     # (N,) int64 index into prim_paths
    curve_in_prim: np.ndarray     # (N,) int64 curve number inside its prim
    types: list[str]              # per prim: "linear" | "cubic"
    bases: list[str]              # per prim: "bezier" | "bspline" | "catmullRom" (as authored/fallback)
    wraps: list[str]              # per prim: "nonperiodic" | "periodic" | "pinned"
    local_to_world: np.ndarray    # (K, 4, 4) float64, one per prim
    time_sampled: bool            # some prim's points have time samples
    time: float | None = None
    time_note: str | None = None

    @property
    def offsets(self) -> np.ndarray:
        """``(N,)`` index of each curve's first point in ``points``."""
        return np.cumsum(self.counts) - self.counts

    @property
    def count(self) -> int:
        return int(self.counts.shape[0])

    def curve_bases(self):
        """``(bases [core.curves.CurveBasis], basis_of_curve (N,) int64)``: the distinct
        type / basis / wrap of the guide prims and which one each curve has.

        Raises InputError naming the prim when a token is not one USD defines.
        """
        found, of_prim = [], []
        for path, t, b, w in zip(self.prim_paths, self.types, self.bases, self.wraps):
            basis = CurveBasis(t, b, w)
            basis.check(path)
            if basis not in found:
                found.append(basis)
            of_prim.append(found.index(basis))
        return found, np.asarray(of_prim, np.int64)[self.prim_of_curve]


@dataclass(frozen=True)
class StageMetadata:
    up_axis: str = "Y"
    meters_per_unit: float = 0.01
    default_prim: str | None = None
    time_codes_per_second: float = 24.0
    frames_per_second: float = 24.0
    start_time_code: float | None = None
    end_time_code: float | None = None
    #: the time used when none is given (``startTimeCode`` if authored, else default time)
    default_time: float | None = None


# --------------------------------------------------------------------------------------------
# helpers


def _components(pv: PrimvarData) -> int:
    return 1 if pv.raw.ndim == 1 else int(pv.raw.shape[1])


def _time_value(tc: Usd.TimeCode) -> float | None:
    return None if tc.IsDefault() else float(tc.GetValue())


def _xform_time_varying(prim) -> bool:
    p = prim
    while p and not p.IsPseudoRoot():
        xf = UsdGeom.Xformable(p)
        if xf and xf.TransformMightBeTimeVarying():
            return True
        p = p.GetParent()
    return False


def _first_sample(attrs, extra=()) -> float | None:
    firsts = [min(extra)] if len(extra) else []
    for a in attrs:
        samples = a.GetTimeSamples()
        if samples:
            firsts.append(samples[0])
    return min(firsts) if firsts else None


def _xform_attrs(prim):
    out = []
    p = prim
    while p and not p.IsPseudoRoot():
        xf = UsdGeom.Xformable(p)
        if xf:
            out.extend(op.GetAttr() for op in xf.GetOrderedXformOps())
        p = p.GetParent()
    return out


def _choose_time(stage, time, animated: bool, attrs, what: str, extra_samples=()):
    """``(Usd.TimeCode, note)``: the time to read at, and a note when it was chosen for the user.

    ``extra_samples``: time samples that are not on ``attrs`` (a skeleton's animation)."""
    if time is not None or not animated:
        return _time_code(time), None
    if stage.HasAuthoredMetadata("startTimeCode"):
        t = float(stage.GetStartTimeCode())
        return Usd.TimeCode(t), f"{what} is animated and no time was given: read at startTimeCode {t:g}"
    t = _first_sample(attrs, extra_samples)
    if t is None:
        return Usd.TimeCode.Default(), None
    return Usd.TimeCode(t), f"{what} is animated and no time was given: read at its first time sample {t:g}"


_IDENTITY = np.eye(4)


def _to_world(points: np.ndarray, m: np.ndarray) -> np.ndarray:
    """``(P, 3)`` points times the USD row-vector matrix ``m`` (4, 4)."""
    if np.array_equal(m, _IDENTITY):
        # what the product gives then, bit for bit (zeros of either sign come out +0.0, as the
        # translation's +0.0 makes them), in one pass instead of a product and a sum
        return np.add(points, 0.0)
    with np.errstate(invalid="ignore", over="ignore"):  # a broken matrix gives NaN points: reported as such
        out = points @ m[:3, :3]
        out += m[3, :3]
    return out


def _int_array(value) -> np.ndarray:
    if value is None:
        return np.zeros(0, np.int64)
    return np.asarray(value).astype(np.int64, copy=False).reshape(-1)


def _get_prim(stage, path, schema, kind: str, candidates_of_kind):
    """The prim at ``path``, checked to be a ``schema`` prim, or an InputError listing candidates."""
    try:
        sdf_path = Sdf.Path(str(path))
    except Exception:  # noqa: BLE001 - Sdf raises Tf errors of several kinds
        sdf_path = None
    if sdf_path is None or not sdf_path.IsAbsolutePath() or not sdf_path.IsPrimPath():
        raise InputError(f"{path}: not an absolute prim path; {kind} candidates: {_list(candidates_of_kind())}")
    prim = stage.GetPrimAtPath(sdf_path)
    if not prim or not prim.IsDefined():
        raise InputError(f"{path}: no such prim on the stage; {kind} candidates: {_list(candidates_of_kind())}")
    if prim.IsInstanceProxy():
        raise InputError(f"{path}: is inside the instance {_instance_root(prim)}; opinions on instance "
                         f"proxies are ignored, so it cannot be groomed (make that prim non-instanceable)")
    if not prim.IsA(schema):
        found = prim.GetTypeName() or "(no type)"
        raise InputError(f"{path}: is a {found} prim, not a {kind}; {kind} candidates: {_list(candidates_of_kind())}")
    return prim


def _instance_root(prim) -> str:
    p = prim
    while p and not p.IsInstance():
        p = p.GetParent()
    return str(p.GetPath()) if p else "?"


def _list(paths) -> str:
    if not paths:
        return "none"
    return ", ".join(paths[:10]) + (f" ... ({len(paths)} in all)" if len(paths) > 10 else "")


# --------------------------------------------------------------------------------------------
# discovery


def find_candidates(stage) -> Candidates:
    """Every Mesh and BasisCurves prim of the stage (defined, active, loaded), in stage order.

    Instance proxies are not traversed; instanceable prims that hide meshes or curves are
    listed in ``instanced`` instead. Prims written by fertility-usd go to ``outputs``.
    """
    meshes, curves, instanced, outputs = [], [], [], []
    for prim in Usd.PrimRange(stage.GetPseudoRoot(), Usd.PrimDefaultPredicate):
        if prim.IsInstance():
            proto = prim.GetPrototype()
            if proto and any(p.IsA(UsdGeom.Mesh) or p.IsA(UsdGeom.BasisCurves)
                             for p in Usd.PrimRange(proto, Usd.PrimDefaultPredicate)):
                instanced.append(str(prim.GetPath()))
            continue
        if prim.IsA(UsdGeom.Mesh):
            (outputs if prim.HasAttribute(STYLE_MARKER) else meshes).append(str(prim.GetPath()))
        elif prim.IsA(UsdGeom.BasisCurves):
            ours = prim.HasAttribute(FUR_MARKER) or is_fur_part(prim)  # an unloaded part has no primvars
            (outputs if ours else curves).append(str(prim.GetPath()))
    return Candidates(meshes=meshes, curves=curves, instanced=instanced, outputs=outputs)


def resolve_sources(stage, skin=None, guides=None) -> tuple[str, list[str]]:
    """``(skin_path, guide_paths)`` from flags, or guessed when the stage leaves no doubt.

    This is the no-schema fallback: a groom described with the fertility schema is resolved by
    ``usd/schema.py`` before this is called. A flag given is used as is (``read_skin`` /
    ``read_guides`` check it); a flag left out is taken from the stage when exactly one prim of
    that kind exists, else an :class:`InputError` lists the candidates.
    """
    cand = None
    if skin is None or not guides:
        cand = find_candidates(stage)
    if skin is None:
        if len(cand.meshes) != 1:
            raise InputError(f"{_root(stage)}: found {len(cand.meshes)} Mesh prims, cannot guess the skin; "
                             f"pass the skin path (candidates: {_list(cand.meshes)})")
        skin = cand.meshes[0]
    if isinstance(guides, (str, Sdf.Path)):
        guides = [guides]
    if not guides:
        if len(cand.curves) != 1:
            raise InputError(f"{_root(stage)}: found {len(cand.curves)} BasisCurves prims, cannot guess the "
                             f"guides; pass the guide path(s) (candidates: {_list(cand.curves)})")
        guides = [cand.curves[0]]
    return str(skin), [str(g) for g in guides]


def _root(stage) -> str:
    root = stage.GetRootLayer()
    return root.realPath or root.identifier


# --------------------------------------------------------------------------------------------
# metadata and time


def default_time(stage) -> float | None:
    """``startTimeCode`` when the stage authors it, else ``None`` (USD's default time)."""
    if stage.HasAuthoredMetadata("startTimeCode"):
        return float(stage.GetStartTimeCode())
    return None


def stage_metadata(stage) -> StageMetadata:
    """The stage metadata a groom layer copies (effective values, fallbacks included)."""
    dp = stage.GetRootLayer().defaultPrim
    return StageMetadata(
        up_axis=str(UsdGeom.GetStageUpAxis(stage)),
        meters_per_unit=float(UsdGeom.GetStageMetersPerUnit(stage)),
        default_prim=str(dp) if dp else None,
        time_codes_per_second=float(stage.GetTimeCodesPerSecond()),
        frames_per_second=float(stage.GetFramesPerSecond()),
        start_time_code=float(stage.GetStartTimeCode()) if stage.HasAuthoredMetadata("startTimeCode") else None,
        end_time_code=float(stage.GetEndTimeCode()) if stage.HasAuthoredMetadata("endTimeCode") else None,
        default_time=default_time(stage),
    )


def parent_to_world(stage, path, time=None) -> np.ndarray:
    """``(4, 4)`` local-to-world of the parent of ``path`` (identity at the root)."""
    prim = stage.GetPrimAtPath(str(path))
    parent = prim.GetParent() if prim else None
    if not parent or parent.IsPseudoRoot():
        return np.eye(4)
    return _matrix(UsdGeom.XformCache(_time_code(time)).GetLocalToWorldTransform(parent))


# --------------------------------------------------------------------------------------------
# skin


def read_skin(stage, path, time=None, *, rest_primvar=False, bind_pose=None) -> SkinSource:
    """Read the Mesh at ``path``: world points, topology, orientation, float primvars.

    A mesh bound to a skeleton (UsdSkel) is read *skinned* at ``time`` (``usd/skel.py``: blend
    shapes, then the skinning, into the mesh's space), and its skeleton's animation counts as
    animation when no time is given.

    ``rest_primvar``: when the mesh carries ``primvars:rest`` or ``primvars:pref`` (skin-local
    rest positions, one per point), read those as the points (a binding made at rest);
    ``time_note`` says so. ``bind_pose`` (default: ``rest_primvar``): a skinned mesh without a
    rest primvar is read at its bind pose (its own points, unskinned) instead of skinned.

    Raises
    ------
    InputError
        Missing path, instance proxy, not a Mesh (naming the type found and the Mesh
        candidates), no points, or a UV primvar whose size does not fit the mesh.
    """
    prim = _get_prim(stage, path, UsdGeom.Mesh, "Mesh", lambda: find_candidates(stage).meshes)
    name = str(prim.GetPath())
    mesh = UsdGeom.Mesh(prim)
    points_attr = mesh.GetPointsAttr()
    skinned = skel.skinned_prim(stage, name, "skin")
    bind_pose = rest_primvar if bind_pose is None else bind_pose
    posed = skinned is not None and not bind_pose
    time_sampled = (points_attr.GetNumTimeSamples() > 0 or points_attr.ValueMightBeTimeVarying()
                    or (posed and skinned.animated))
    animated = time_sampled or _xform_time_varying(prim)
    tc, note = _choose_time(stage, time, animated, [points_attr] + _xform_attrs(prim), name,
                            skinned.time_samples() if posed else ())

    raw = points_attr.Get(tc)
    if raw is None:
        raise InputError(f"{name}: the mesh has no points value"
                         + (f" at time {_time_value(tc):g}" if not tc.IsDefault() else " at the default time"))
    cache = UsdGeom.XformCache(tc)
    if posed:
        local = skinned.points_local(tc, xform_cache=cache)
    else:
        local = np.asarray(raw, dtype=np.float64).reshape(-1, 3)
    l2w = _matrix(cache.GetLocalToWorldTransform(prim))
    parent = prim.GetParent()
    p2w = np.eye(4) if parent.IsPseudoRoot() else _matrix(cache.GetLocalToWorldTransform(parent))
    points = _to_world(local, l2w)
    if rest_primvar:
        from fertility_usd.usd.clips import rest_primvar_points  # local: clips imports this module's peers

        found = rest_primvar_points(stage, name, None if tc.IsDefault() else _time_value(tc))
        if found is not None:
            points, which = found
            note = f"{name}: bound at the rest positions of primvars:{which}" + (f" ({note})" if note else "")
    if skinned is not None and bind_pose and not (rest_primvar and found is not None):
        note = (f"{name}: bound at the bind pose of the skeleton {skinned.skeleton_path} (its own points, "
                f"unskinned)" + (f"; {note}" if note else ""))

    face_counts = _int_array(mesh.GetFaceVertexCountsAttr().Get(tc))
    face_indices = _int_array(mesh.GetFaceVertexIndicesAttr().Get(tc))
    hole_indices = _int_array(mesh.GetHoleIndicesAttr().Get(tc))
    left_handed = mesh.GetOrientationAttr().Get(tc) == UsdGeom.Tokens.leftHanded

    sizes = {
        UsdGeom.Tokens.constant: 1,
        UsdGeom.Tokens.uniform: int(face_counts.size),
        UsdGeom.Tokens.vertex: int(local.shape[0]),
        UsdGeom.Tokens.varying: int(local.shape[0]),
        UsdGeom.Tokens.faceVarying: int(face_indices.size),
    }
    primvars: dict[str, PrimvarData] = {}
    for pv in UsdGeom.PrimvarsAPI(prim).FindPrimvarsWithInheritance():
        type_name = pv.GetTypeName()
        k = _FLOAT_SCALARS.get(type_name.scalarType.type.typeName)
        if k is None:
            continue
        value = pv.Get(tc)
        if value is None:
            continue
        values = np.asarray(value)  # a view of the Vt array (converted by PrimvarData.values)
        if values.dtype.kind != "f":
            values = np.asarray(value, dtype=np.float64)
        values = values.reshape(-1) if k == 1 else values.reshape(-1, k)
        indices = _int_array(pv.GetIndices(tc)) if pv.IsIndexed() else None
        interp = str(pv.GetInterpolation())
        pname = str(pv.GetPrimvarName())
        primvars[pname] = PrimvarData(values=values, interpolation=interp, indices=indices,
                                      type_name=str(type_name),
                                      problem=_primvar_problem(values, indices, interp, sizes))
    source = SkinSource(prim_path=name, points=points, face_counts=face_counts, face_indices=face_indices,
                        hole_indices=hole_indices, left_handed=bool(left_handed), local_to_world=l2w,
                        parent_to_world=p2w, time_sampled=bool(time_sampled), primvars=primvars,
                        time=_time_value(tc), time_note=note)
    if skinned is not None:
        samples = skinned.time_samples()
        source.skel = {"skeleton": skinned.skeleton_path, "animation": skinned.animation_path, "posed": bool(posed),
                       "time_samples": [samples[0], samples[-1]] if samples else []}
    uv = source.uv_name
    topology_ok = ((face_counts >= 3).any() and (face_counts >= 0).all()
                   and int(face_counts.sum()) == face_indices.size)
    if uv is not None and source.primvars[uv].problem and topology_ok:  # else the topology error comes first
        raise InputError(f"{name}: primvars:{uv} {source.primvars[uv].problem}")
    return source


def _primvar_problem(values, indices, interp, sizes) -> str | None:
    expected = sizes.get(interp)
    if expected is None:
        return f"has an unknown interpolation {interp!r}"
    n = values.shape[0] if indices is None else indices.shape[0]
    if indices is not None and indices.size:
        bad = (indices < 0) | (indices >= values.shape[0])
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            return (f"index {i} is {int(indices[i])}, but there are {values.shape[0]} values")
    if interp == UsdGeom.Tokens.constant:
        return None if n >= 1 else "is constant but has no value"
    if n != expected:
        what = "indices" if indices is not None else "values"
        return f"has {n} {what} for {interp} interpolation, expected {expected}"
    return None


# --------------------------------------------------------------------------------------------
# guides


def read_guides(stage, paths, time=None, *, bind_pose=False) -> GuideSource:
    """Read the guide curves of every BasisCurves prim in ``paths`` (numbered in that order).

    Guide prims bound to a skeleton are read skinned at ``time`` (they deform with it), or at
    their bind pose (their own points) with ``bind_pose``.

    Raises
    ------
    InputError
        A path missing / not BasisCurves / given twice, negative counts, or curve vertex
        counts that do not add up to the number of points of a prim.
    """
    if isinstance(paths, (str, Sdf.Path)):
        paths = [paths]
    paths = [str(p) for p in paths]
    if not paths:
        raise InputError(f"{_root(stage)}: no guide prim given")
    seen = set()
    prims = []
    for p in paths:
        prim = _get_prim(stage, p, UsdGeom.BasisCurves, "BasisCurves", lambda: find_candidates(stage).curves)
        key = str(prim.GetPath())
        if key in seen:
            raise InputError(f"{key}: guide prim given twice")
        seen.add(key)
        prims.append(prim)

    attrs = [UsdGeom.BasisCurves(p).GetPointsAttr() for p in prims]
    skinned = [None if bind_pose else skel.skinned_prim(stage, p.GetPath(), "guide prim") for p in prims]
    time_sampled = any(a.GetNumTimeSamples() > 0 or a.ValueMightBeTimeVarying() for a in attrs)
    skel_samples = [t for sp in skinned if sp is not None for t in sp.time_samples()]
    animated = time_sampled or any(_xform_time_varying(p) for p in prims) or any(
        sp is not None and sp.animated for sp in skinned)
    xattrs = [x for p in prims for x in _xform_attrs(p)]
    what = paths[0] if len(paths) == 1 else f"{len(paths)} guide prims"
    tc, note = _choose_time(stage, time, animated, attrs + xattrs, what, skel_samples)
    cache = UsdGeom.XformCache(tc)

    all_points, all_counts, matrices, types, bases, wraps = [], [], [], [], [], []
    for prim, points_attr, sp in zip(prims, attrs, skinned):
        name = str(prim.GetPath())
        curves = UsdGeom.BasisCurves(prim)
        raw = points_attr.Get(tc)
        if sp is not None and raw is not None and len(raw):
            local = sp.points_local(tc, xform_cache=cache)
        else:
            local = np.zeros((0, 3)) if raw is None else np.asarray(raw, dtype=np.float64).reshape(-1, 3)
        counts = _int_array(curves.GetCurveVertexCountsAttr().Get(tc))
        if (counts < 0).any():
            c = int(np.flatnonzero(counts < 0)[0])
            raise InputError(f"{name}: curve {c} has a negative vertex count ({int(counts[c])})")
        total = int(counts.sum())
        if total != local.shape[0]:
            raise InputError(f"{name}: curveVertexCounts add up to {total} but the prim has "
                             f"{local.shape[0]} points")
        m = _matrix(cache.GetLocalToWorldTransform(prim))
        all_points.append(_to_world(local, m))
        all_counts.append(counts)
        matrices.append(m)
        types.append(str(curves.GetTypeAttr().Get(tc)))
        bases.append(str(curves.GetBasisAttr().Get(tc)))
        wraps.append(str(curves.GetWrapAttr().Get(tc)))

    n_per_prim = np.array([c.size for c in all_counts], dtype=np.int64)
    prim_of_curve = np.repeat(np.arange(len(prims), dtype=np.int64), n_per_prim)
    first = np.repeat(np.cumsum(n_per_prim) - n_per_prim, n_per_prim)
    curve_in_prim = np.arange(prim_of_curve.size, dtype=np.int64) - first
    return GuideSource(
        prim_paths=[str(p.GetPath()) for p in prims],
        points=np.concatenate(all_points, axis=0) if all_points else np.zeros((0, 3)),
        counts=np.concatenate(all_counts).astype(np.int64, copy=False),
        prim_of_curve=prim_of_curve, curve_in_prim=curve_in_prim,
        types=types, bases=bases, wraps=wraps, local_to_world=np.stack(matrices),
        time_sampled=bool(time_sampled), time=_time_value(tc), time_note=note)
