"""USD validators for curves and the fertility-usd layers, registered with ``pxr.UsdValidation``.

USD ships no validator for ``BasisCurves``; these fill the gap and check our own primvars.
Each rule is one ``UsdValidation`` prim validator named
``fertility_usd.usd.plugin_validators:<Rule>`` (keyword ``fertility``), and each reports
errors named ``<Rule>``:

===================== =============================================================================
Rule                  What is checked (on every BasisCurves prim unless said otherwise)
===================== =============================================================================
CurveCounts           ``curveVertexCounts`` present, no negative count, sum == ``len(points)``
CurveTopology         every curve's vertex count valid for type/basis/wrap; type/basis/wrap tokens
PrimvarInterpolation  every primvar has an authored interpolation
PrimvarSize           every primvar (and widths/normals) has the length its interpolation needs:
                      constant 1, uniform = curves, vertex = points, varying per USD's rules
FiniteValues          points, widths, normals (and float primvars) are finite (no NaN/inf)
PositiveWidths        widths > 0
Extent                ``extent`` authored, 2 finite corners, min <= max
GuideWeights          ``primvars:fertility:guideWeights``: uniform float3 rows >= 0 summing to 1
                      (within 1e-4)
GuideIndices          ``primvars:fertility:guideIndices``: uniform int3 in [0, guide count)
UniqueIds             ``primvars:fertility:id``: no value twice, in one prim nor across the
                      loaded parts of one groom (children of a prim with
                      ``customData fertility:parts``)
CurveForm             on curves recording ``customData fertility:curveForm`` (our fur): the data
                      holds that form (``explicit``: nonperiodic bspline, every hair's first and
                      last points and vertex widths repeated twice more; ``pinned``: wrap pinned),
                      read with ``usd.fur_curves.read_fur_curves`` as every consumer reads it
StyleMesh             on Mesh prims carrying ``primvars:fertility:guideIndex`` (our style mesh):
                      ``subdivisionScheme`` none and ``purpose`` guide
TextureReadable       on grooms and operators: every ``fertility:<param>`` connected to a
                      ``UsdUVTexture`` output can read its file (each UDIM tile) and channel
===================== =============================================================================

The guide count for GuideIndices comes from, in order: the curves prim's
``customData["fertility:guideCount"]``, the root layer's ``customLayerData["fertility:guideCount"]``,
or the length of ``primvars:fertility:guideIndex`` of the one style mesh in the stage. Without
any of them, indices are only checked to be >= 0.

Registration: ``fertility_usd/usd/plugin_validators/plugInfo.json`` declares these validators for
a python-type USD plugin, so USD's ``ValidationRegistry`` discovers them (for example in a
process that only has ``PXR_PLUGINPATH_NAME`` set) and imports
``fertility_usd.usd.plugin_validators`` to get the implementations. When the plugin was not
registered before the ``ValidationRegistry`` was first used, :func:`register_validators` registers
the same validators programmatically under the same names instead.

A prim with payloads that is not loaded (an unloaded part of a groom) is skipped by every rule.

Values are read at ``Usd.TimeCode.EarliestTime()``: the default value, or the first time sample
of an animated attribute.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
from pxr import Sdf, Usd, UsdGeom, UsdValidation

from fertility_usd.errors import InputError, ValidationError
from fertility_usd.usd.fur_curves import FORM_KEY, read_fur_curves
from fertility_usd.usd.schema import GOP_TYPES, VALIDATOR_PLUGIN_NAME, register_plugins_if_available

KEYWORD = "fertility"
WEIGHT_TOLERANCE = 1e-4
GUIDE_COUNT_KEY = "fertility:guideCount"

_ERROR = UsdValidation.ValidationErrorType.Error
_WARN = UsdValidation.ValidationErrorType.Warn
_SEVERITY = {
    UsdValidation.ValidationErrorType.Error: "error",
    UsdValidation.ValidationErrorType.Warn: "warning",
    UsdValidation.ValidationErrorType.Info: "info",
    UsdValidation.ValidationErrorType.None_: "info",
}
_VSTEP = {"bezier": 3, "bspline": 1, "catmullRom": 1}


@dataclass(frozen=True)
class Issue:
    severity: str   # "error" | "warning" | "info"
    rule: str       # our rule name (e.g. "CurveCounts") or a built-in validator's error identifier
    prim: str       # prim path ("/" for stage- or layer-level issues)
    message: str

    def __str__(self) -> str:
        return f"{self.severity}: {self.message}"


# --------------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------------

_TIME = Usd.TimeCode.EarliestTime()


def _get(attr):
    if not attr or not attr.HasAuthoredValue():
        return None
    return attr.Get(_TIME)


def _arr(value, dtype=None) -> np.ndarray:
    return np.asarray(value) if dtype is None else np.asarray(value, dtype=dtype)


def _fmt(values, limit: int = 5) -> str:
    values = list(values)
    text = ", ".join(f"{float(v):.6g}" if isinstance(v, (float, np.floating)) else str(v)
                     for v in values[:limit])
    return text + (f", ... ({len(values)} in all)" if len(values) > limit else "")


def _err(rule: str, prim, text: str, kind=_ERROR):
    site = UsdValidation.ValidationErrorSite(prim.GetStage(), prim.GetPath())
    return UsdValidation.ValidationError(rule, kind, [site], f"{prim.GetPath()}: {rule}: {text}")


@dataclass
class _Topology:
    """The counts of one BasisCurves prim needed to size primvars (None when unknown)."""

    counts: np.ndarray | None
    points: int | None
    type: str
    basis: str
    wrap: str

    @property
    def curves(self) -> int | None:
        return None if self.counts is None else int(self.counts.shape[0])

    def varying(self) -> int | None:
        """Expected varying size per UsdGeomBasisCurves' rules (None if counts are invalid)."""
        if self.counts is None or (self.counts < 0).any():
            return None
        c = self.counts.astype(np.int64)
        n = c.shape[0]
        periodic = self.wrap == "periodic"
        if self.type == "linear":
            return int(c.sum())
        vstep = _VSTEP.get(self.basis)
        if vstep is None:
            return None
        if periodic:
            segs = c // vstep
        elif self.wrap == "pinned" and self.basis in ("bspline", "catmullRom"):
            segs = c - 1
        else:
            segs = (c - 4) // vstep + 1
        return int(segs.sum()) + (0 if periodic else n)

    def expected(self, interpolation: str) -> int | None:
        if interpolation == "constant":
            return 1
        if interpolation == "uniform":
            return self.curves
        if interpolation == "vertex":
            return self.points
        if interpolation == "varying":
            return self.varying()
        return None  # faceVarying is not defined on curves: reported separately


def _topology(curves: UsdGeom.BasisCurves) -> _Topology:
    counts = _get(curves.GetCurveVertexCountsAttr())
    points = _get(curves.GetPointsAttr())
    return _Topology(
        counts=None if counts is None else _arr(counts, np.int64),
        points=None if points is None else len(points),
        type=str(curves.GetTypeAttr().Get()),
        basis=str(curves.GetBasisAttr().Get()),
        wrap=str(curves.GetWrapAttr().Get()),
    )


# --------------------------------------------------------------------------------------------
# The rules (prim task functions: (prim, timeRange) -> [UsdValidation.ValidationError])
# --------------------------------------------------------------------------------------------

def check_curve_counts(prim, time_range=None):
    rule = "CurveCounts"
    curves = UsdGeom.BasisCurves(prim)
    counts = _get(curves.GetCurveVertexCountsAttr())
    points = _get(curves.GetPointsAttr())
    if counts is None:
        return [_err(rule, prim, "curveVertexCounts is not authored")]
    if points is None:
        return [_err(rule, prim, "points is not authored")]
    c = _arr(counts, np.int64)
    out = []
    neg = np.flatnonzero(c < 0)
    if neg.size:
        out.append(_err(rule, prim, f"curveVertexCounts has negative counts at curves "
                                    f"{_fmt(neg)} (values {_fmt(c[neg])})"))
    total = int(c.sum())
    if total != len(points):
        out.append(_err(rule, prim, f"curveVertexCounts sum to {total} but points has "
                                    f"{len(points)} entries"))
    return out


def _valid_count_mask(c: np.ndarray, type_: str, basis: str, wrap: str) -> tuple[np.ndarray, str]:
    """(bool mask of valid curves, the rule in words)."""
    if type_ == "linear":
        if wrap == "periodic":
            return c >= 3, "linear periodic curves need >= 3 vertices"
        return c >= 2, f"linear {wrap} curves need >= 2 vertices"
    vstep = _VSTEP[basis]
    if wrap == "periodic":
        if basis == "bezier":
            return (c >= 3) & (c % 3 == 0), "cubic bezier periodic curves need 3k vertices (k >= 1)"
        return c >= 3, f"cubic {basis} periodic curves need >= 3 vertices"
    if wrap == "pinned" and basis in ("bspline", "catmullRom"):
        return c >= 2, f"cubic {basis} pinned curves need >= 2 vertices"
    if basis == "bezier":
        return (c >= 4) & ((c - 4) % vstep == 0), \
            f"cubic bezier {wrap} curves need 4 + 3k vertices (4, 7, 10, ...)"
    return c >= 4, f"cubic {basis} {wrap} curves need >= 4 vertices"


def check_curve_topology(prim, time_range=None):
    rule = "CurveTopology"
    curves = UsdGeom.BasisCurves(prim)
    topo = _topology(curves)
    out = []
    if topo.type not in ("linear", "cubic"):
        out.append(_err(rule, prim, f"type is {topo.type!r}; allowed: linear, cubic"))
    if topo.type == "cubic" and topo.basis not in _VSTEP:
        out.append(_err(rule, prim, f"basis is {topo.basis!r}; allowed: {', '.join(_VSTEP)}"))
    if topo.wrap not in ("nonperiodic", "periodic", "pinned"):
        out.append(_err(rule, prim, f"wrap is {topo.wrap!r}; allowed: nonperiodic, periodic, "
                                    "pinned"))
    if out or topo.counts is None or topo.counts.size == 0:
        return out
    mask, words = _valid_count_mask(topo.counts, topo.type, topo.basis, topo.wrap)
    bad = np.flatnonzero(~mask)
    if bad.size:
        out.append(_err(rule, prim, f"{bad.size} of {topo.counts.size} curves have an invalid "
                                    f"vertex count ({words}): curves {_fmt(bad)} have "
                                    f"{_fmt(topo.counts[bad])} vertices"))
    return out


def _primvar_length(pv: UsdGeom.Primvar, value) -> int | None:
    """Number of *elements* (array length / elementSize); indexed primvars count indices."""
    if pv.IsIndexed():
        idx = pv.GetIndicesAttr().Get(_TIME)
        n = 0 if idx is None else len(idx)
    elif isinstance(value, (str, bytes)) or not hasattr(value, "__len__"):
        return 1  # a scalar: one element
    else:
        n = len(value)
    size = max(1, pv.GetElementSize())
    return n // size if n % size == 0 else -1


def check_primvar_interpolation(prim, time_range=None):
    rule = "PrimvarInterpolation"
    out = []
    for pv in UsdGeom.PrimvarsAPI(prim).GetAuthoredPrimvars():
        if not pv.GetTypeName().isArray:
            continue  # one value (UsdSkel's matrix4d skel:geomBindTransform): constant by its type
        if not pv.HasAuthoredInterpolation():
            out.append(_err(rule, prim, f"primvar {pv.GetPrimvarName()} has no authored "
                                        "interpolation (the fallback 'constant' is rarely meant)"))
    return out


def check_primvar_size(prim, time_range=None):
    rule = "PrimvarSize"
    curves = UsdGeom.BasisCurves(prim)
    topo = _topology(curves)
    out = []
    items = []
    for pv in UsdGeom.PrimvarsAPI(prim).GetAuthoredPrimvars():
        if pv.GetTypeName().isArray:  # a single value (skel:geomBindTransform) has no length to check
            items.append((f"primvar {pv.GetPrimvarName()}", pv.GetInterpolation(), pv))
    for name, attr, interp in (("widths", curves.GetWidthsAttr(), curves.GetWidthsInterpolation()),
                               ("normals", curves.GetNormalsAttr(),
                                curves.GetNormalsInterpolation())):
        if attr.HasAuthoredValue():
            items.append((name, interp, attr))
    for label, interp, obj in items:
        if isinstance(obj, UsdGeom.Primvar):
            value = obj.Get(_TIME)
            if value is None:
                continue
            n = _primvar_length(obj, value)
        else:
            value = obj.Get(_TIME)
            if value is None:
                continue
            n = len(value)
        if interp == "faceVarying":
            out.append(_err(rule, prim, f"{label} has interpolation faceVarying, which curves do "
                                        "not define (use vertex or varying)"))
            continue
        want = topo.expected(interp)
        if want is None:
            continue  # unknown topology: CurveCounts/CurveTopology report it
        if n == -1:
            out.append(_err(rule, prim, f"{label}: its length is not a multiple of its "
                                        f"elementSize {obj.GetElementSize()}"))
        elif n != want:
            out.append(_err(rule, prim, f"{label} ({interp}) has {n} elements, expected {want} "
                                        f"({_size_words(interp, topo)})"))
    return out


def _size_words(interp: str, topo: _Topology) -> str:
    return {
        "constant": "one value for the prim",
        "uniform": f"one per curve, {topo.curves} curves",
        "vertex": f"one per point, {topo.points} points",
        "varying": f"per-segment rule for {topo.type} {topo.basis} {topo.wrap}",
    }.get(interp, interp)


def check_finite_values(prim, time_range=None):
    rule = "FiniteValues"
    curves = UsdGeom.BasisCurves(prim)
    out = []
    attrs = [curves.GetPointsAttr(), curves.GetWidthsAttr(), curves.GetNormalsAttr(),
             curves.GetVelocitiesAttr(), curves.GetAccelerationsAttr()]
    attrs += [pv.GetAttr() for pv in UsdGeom.PrimvarsAPI(prim).GetAuthoredPrimvars()]
    seen = set()
    for attr in attrs:
        if attr.GetName() in seen:
            continue
        seen.add(attr.GetName())
        value = _get(attr)
        if value is None or isinstance(value, (str, bytes, bool, int)):
            continue
        try:
            a = np.asarray(value)
        except (TypeError, ValueError):
            continue
        if a.dtype.kind not in "fc" or a.size == 0:
            continue  # integer, token, string... data cannot be NaN
        a = a.astype(np.float64).reshape(a.shape[0] if a.ndim else 1, -1)
        bad = np.flatnonzero(~np.isfinite(a).all(axis=1))
        if bad.size:
            out.append(_err(rule, prim, f"{attr.GetName()} has {bad.size} non-finite entries at "
                                        f"indices {_fmt(bad)} (first: {a[bad[0]].tolist()})"))
    return out


def check_positive_widths(prim, time_range=None):
    rule = "PositiveWidths"
    curves = UsdGeom.BasisCurves(prim)
    out = []
    attrs = [curves.GetWidthsAttr()]
    pv = UsdGeom.PrimvarsAPI(prim).GetPrimvar("widths")
    if pv and pv.HasAuthoredValue():
        attrs.append(pv.GetAttr())
    for attr in attrs:
        value = _get(attr)
        if value is None:
            continue
        w = np.asarray(value, dtype=np.float64).reshape(-1)
        bad = np.flatnonzero(w <= 0)  # NaN is FiniteValues' business
        if bad.size:
            out.append(_err(rule, prim, f"{attr.GetName()} has {bad.size} entries <= 0 at indices "
                                        f"{_fmt(bad)} (values {_fmt(w[bad])})"))
    return out


def check_extent(prim, time_range=None):
    rule = "Extent"
    curves = UsdGeom.BasisCurves(prim)
    value = _get(curves.GetExtentAttr())
    if value is None:
        return [_err(rule, prim, "extent is not authored (compute it with "
                                 "UsdGeom.Curves.ComputeExtent(points, widths))")]
    e = np.asarray(value, dtype=np.float64)
    if e.shape != (2, 3):
        return [_err(rule, prim, f"extent has {len(value)} corners, expected 2")]
    if not np.isfinite(e).all():
        return [_err(rule, prim, f"extent is not finite: {e.tolist()}")]
    if (e[0] > e[1]).any():
        return [_err(rule, prim, f"extent min {e[0].tolist()} exceeds max {e[1].tolist()}")]
    return []


def _our_primvar(prim, name: str, rule: str, type_names, out) -> np.ndarray | None:
    pv = UsdGeom.PrimvarsAPI(prim).GetPrimvar(name)
    if not pv or not pv.HasAuthoredValue():
        return None
    if pv.GetTypeName() not in type_names:
        out.append(_err(rule, prim, f"primvar {name} has type {pv.GetTypeName()}, expected "
                                    f"{' or '.join(str(t) for t in type_names)}"))
        return None
    if pv.GetInterpolation() != "uniform" and name != "fertility:id":
        out.append(_err(rule, prim, f"primvar {name} has interpolation {pv.GetInterpolation()}, "
                                    "expected uniform (one row per curve)"))
    value = pv.ComputeFlattened(_TIME)
    return None if value is None else np.asarray(value)


def check_guide_weights(prim, time_range=None):
    rule = "GuideWeights"
    out = []
    w = _our_primvar(prim, "fertility:guideWeights", rule,
                     (Sdf.ValueTypeNames.Float3Array, Sdf.ValueTypeNames.Double3Array), out)
    if w is None or w.size == 0:
        return out
    w = w.astype(np.float64).reshape(-1, 3)
    neg = np.flatnonzero((w < 0).any(axis=1))
    if neg.size:
        out.append(_err(rule, prim, f"{neg.size} weight rows have negative weights: curves "
                                    f"{_fmt(neg)} (first row {w[neg[0]].tolist()})"))
    s = w.sum(axis=1)
    off = np.flatnonzero(~(np.abs(s - 1.0) <= WEIGHT_TOLERANCE))
    if off.size:
        out.append(_err(rule, prim, f"{off.size} weight rows do not sum to 1 (tolerance "
                                    f"{WEIGHT_TOLERANCE:g}): curves {_fmt(off)} sum to "
                                    f"{_fmt(np.round(s[off], 6))}"))
    return out


def guide_count(prim) -> int | None:
    """Number of guides the fur on ``prim`` was grown from, if the stage records it."""
    value = prim.GetCustomDataByKey(GUIDE_COUNT_KEY)
    if value is not None:
        return int(value)
    stage = prim.GetStage()
    value = stage.GetRootLayer().customLayerData.get(GUIDE_COUNT_KEY)
    if value is not None:
        return int(value)
    lengths = []
    for p in stage.Traverse():
        if p.IsA(UsdGeom.Mesh):
            pv = UsdGeom.PrimvarsAPI(p).GetPrimvar("fertility:guideIndex")
            if pv and pv.HasAuthoredValue():
                v = pv.Get(_TIME)
                lengths.append(0 if v is None else len(v))
    return lengths[0] if len(lengths) == 1 else None


def check_guide_indices(prim, time_range=None):
    rule = "GuideIndices"
    out = []
    gi = _our_primvar(prim, "fertility:guideIndices", rule,
                      (Sdf.ValueTypeNames.Int3Array,), out)
    if gi is None or gi.size == 0:
        return out
    gi = gi.astype(np.int64).reshape(-1, 3)
    neg = np.flatnonzero((gi < 0).any(axis=1))
    if neg.size:
        out.append(_err(rule, prim, f"{neg.size} rows have negative guide indices: curves "
                                    f"{_fmt(neg)} (first row {gi[neg[0]].tolist()})"))
    g = guide_count(prim)
    if g is not None:
        high = np.flatnonzero((gi >= g).any(axis=1))
        if high.size:
            out.append(_err(rule, prim, f"{high.size} rows use guide indices >= the guide count "
                                        f"{g}: curves {_fmt(high)} (first row "
                                        f"{gi[high[0]].tolist()})"))
    return out


def check_unique_ids(prim, time_range=None):
    rule = "UniqueIds"
    out = []
    ids = _our_primvar(prim, "fertility:id", rule,
                       (Sdf.ValueTypeNames.IntArray, Sdf.ValueTypeNames.Int64Array), out)
    if ids is None or ids.size == 0:
        return out
    ids = ids.astype(np.int64).reshape(-1)
    uniq, counts = np.unique(ids, return_counts=True)
    dup = uniq[counts > 1]
    if dup.size:
        first = np.flatnonzero(ids == dup[0])
        out.append(_err(rule, prim, f"{dup.size} hair ids occur more than once: {_fmt(dup)} "
                                    f"(id {dup[0]} on curves {_fmt(first)})"))
    out += _ids_across_parts(prim, uniq)
    return out


def _ids_across_parts(prim, own_unique) -> list:
    """The parts of one groom (children of a prim with ``customData fertility:parts``) share no
    id; checked once per groom, on its first loaded part, over the loaded parts."""
    parent = prim.GetParent()
    if not parent or parent.GetCustomDataByKey("fertility:parts") is None:
        return []
    parts = [c for c in parent.GetChildren() if c.IsA(UsdGeom.BasisCurves) and c.IsLoaded()
             and c.HasAttribute("primvars:fertility:id")]
    if not parts or parts[0].GetPath() != prim.GetPath() or len(parts) < 2:
        return []
    seen = [own_unique]
    for other in parts[1:]:
        v = _get(other.GetAttribute("primvars:fertility:id"))
        if v is not None:
            seen.append(np.unique(np.asarray(v, np.int64)))
    allids = np.concatenate(seen)
    owner = np.repeat(np.arange(len(seen)), [a.size for a in seen])
    o = np.argsort(allids, kind="stable")
    same = np.flatnonzero(allids[o][1:] == allids[o][:-1])
    if not same.size:
        return []
    k = same[0]
    a, b = parts[owner[o][k]].GetName(), parts[owner[o][k + 1]].GetName()
    return [_err("UniqueIds", prim, f"{same.size} hair ids occur in more than one part of {parent.GetPath()}: "
                                    f"{_fmt(allids[o][same])} (id {allids[o][k]} in {a} and {b})")]
def check_curve_form(prim, time_range=None):
    rule = "CurveForm"
    if prim.GetCustomDataByKey(FORM_KEY) is None:
        return []  # not fur of ours, or linear fur: the points are the hair points
    try:
        read_fur_curves(prim, _TIME)
    except InputError as exc:
        return [_err(rule, prim, str(exc).split(": ", 1)[-1])]
    return []


def check_style_mesh(prim, time_range=None):
    rule = "StyleMesh"
    pv = UsdGeom.PrimvarsAPI(prim).GetPrimvar("fertility:guideIndex")
    if not pv or not pv.HasAuthoredValue():
        return []  # not our style mesh
    mesh = UsdGeom.Mesh(prim)
    out = []
    scheme = mesh.GetSubdivisionSchemeAttr().Get()
    if scheme != "none":
        out.append(_err(rule, prim, f"subdivisionScheme is {scheme!r}; a style mesh needs "
                                    "'none' (its triangles are not a limit surface)"))
    purpose = mesh.GetPurposeAttr().Get()
    if purpose != "guide":
        out.append(_err(rule, prim, f"purpose is {purpose!r}; a style mesh needs 'guide' so "
                                    "renderers skip it"))
    return out


def check_textures(prim, time_range=None):
    """Every groom or operator parameter connected to a texture can be read: the connection
    leads to a UsdUVTexture output, its file (every UDIM tile) opens and has the channel."""
    from fertility_usd.maps.texture import Texture
    from fertility_usd.usd.schema import NAMESPACE
    from fertility_usd.usd.shading import texture_spec

    rule = "TextureReadable"
    out = []
    for attr in prim.GetAttributes():
        name = attr.GetName()
        if not name.startswith(NAMESPACE) or ":" in name[len(NAMESPACE):] or not attr.HasAuthoredConnections():
            continue
        try:
            Texture(texture_spec(attr))
        except InputError as exc:
            out.append(_err(rule, prim, str(exc)))
    return out


@dataclass(frozen=True)
class Rule:
    name: str
    fn: Callable
    schema_types: tuple[str, ...]
    doc: str

    @property
    def validator_name(self) -> str:
        return f"{VALIDATOR_PLUGIN_NAME}:{self.name}"


_CURVES = ("UsdGeomBasisCurves",)
RULES: tuple[Rule, ...] = (
    Rule("CurveCounts", check_curve_counts, _CURVES,
         "curveVertexCounts are authored, not negative, and add up to the number of points."),
    Rule("CurveTopology", check_curve_topology, _CURVES,
         "Every curve's vertex count is valid for the prim's type, basis and wrap."),
    Rule("PrimvarInterpolation", check_primvar_interpolation, _CURVES,
         "Every primvar of a curves prim has an authored interpolation."),
    Rule("PrimvarSize", check_primvar_size, _CURVES,
         "Every primvar, widths and normals has the length its interpolation requires."),
    Rule("FiniteValues", check_finite_values, _CURVES,
         "points, widths, normals and float primvars hold no NaN or infinity."),
    Rule("PositiveWidths", check_positive_widths, _CURVES, "Curve widths are > 0."),
    Rule("Extent", check_extent, _CURVES, "extent is authored, finite and ordered."),
    Rule("GuideWeights", check_guide_weights, _CURVES,
         "primvars:fertility:guideWeights rows are >= 0 and sum to 1."),
    Rule("GuideIndices", check_guide_indices, _CURVES,
         "primvars:fertility:guideIndices lie in [0, guide count)."),
    Rule("UniqueIds", check_unique_ids, _CURVES, "primvars:fertility:id holds no duplicate."),
    Rule("CurveForm", check_curve_form, _CURVES,
         "Fur recording customData fertility:curveForm holds that form (explicit: phantom end points)."),
    Rule("StyleMesh", check_style_mesh, ("UsdGeomMesh",),
         "A fertility style mesh has subdivisionScheme none and purpose guide."),
    Rule("TextureReadable", check_textures, ("FertilityGroom",) + tuple(GOP_TYPES),
         "A groom parameter connected to a UsdUVTexture output can read its texture."),
)
RULE_NAMES = tuple(r.name for r in RULES)


def _safe(rule: Rule):
    """Wrap a task so a bug in a check reports an error instead of killing the validation."""
    def task(prim, time_range=None):
        try:
            if prim.HasAuthoredPayloads() and not prim.IsLoaded():
                return []  # an unloaded part of a groom: its data is not on the stage
            return rule.fn(prim, time_range)
        except Exception as exc:  # noqa: BLE001
            return [_err(rule.name, prim, f"the check could not run: {type(exc).__name__}: {exc}")]
    task.__name__ = f"fertility_{rule.name}"
    return task


# --------------------------------------------------------------------------------------------
# Registration
# --------------------------------------------------------------------------------------------

_how_registered: dict[str, str] = {}


def register_validators() -> dict[str, str]:
    """Make every rule known to ``UsdValidation.ValidationRegistry()``. Idempotent.

    Returns ``{validator name: "plugin" | "programmatic" | "already"}``: "plugin" when the
    plugin's plugInfo.json metadata was discovered (the registry then knows our doc, keywords and
    schema types from the plugin), "programmatic" when the plugin was registered too late for
    the registry and the metadata was given here.
    """
    register_plugins_if_available()
    reg = UsdValidation.ValidationRegistry()
    for rule in RULES:
        name = rule.validator_name
        if name in _how_registered:
            continue
        if reg.HasValidator(name):
            _how_registered[name] = "already"
            continue
        if reg.GetValidatorMetadata(name) is not None:
            reg.RegisterPluginPrimValidator(name, _safe(rule))
            _how_registered[name] = "plugin"
        else:
            meta = UsdValidation.ValidatorMetadata(
                name=name, keywords=[KEYWORD], doc=rule.doc, schemaTypes=list(rule.schema_types))
            reg.RegisterPrimValidator(meta, _safe(rule))
            _how_registered[name] = "programmatic"
    return dict(_how_registered)


def our_validators() -> list:
    """The ``UsdValidation.Validator`` objects of our rules."""
    register_validators()
    reg = UsdValidation.ValidationRegistry()
    return [reg.GetOrLoadValidatorByName(r.validator_name) for r in RULES]


# --------------------------------------------------------------------------------------------
# Running
# --------------------------------------------------------------------------------------------

def _rule_of(err, ours: set[str]) -> str:
    validator = err.GetValidator()
    vname = validator.GetMetadata().name if validator else ""
    if vname in ours:
        return err.GetName()
    try:
        return err.GetIdentifier()
    except Exception:  # noqa: BLE001 - identifier needs a validator
        return err.GetName() or vname


def _site_path(err) -> str:
    for site in err.GetSites():
        if site.IsPrim():
            return str(site.GetPrim().GetPath())
        if site.IsProperty():
            return str(site.GetProperty().GetPrimPath())
        spec = site.GetPrimSpec() if site.IsValidSpecInLayer() else None
        if spec:
            return str(spec.path)
    return "/"


def _to_issues(errors, ours: set[str]) -> list[Issue]:
    issues = []
    for err in errors:
        if err.HasNoError():
            continue
        issues.append(Issue(severity=_SEVERITY.get(err.GetType(), "info"), rule=_rule_of(err, ours),
                            prim=_site_path(err), message=err.GetMessage()))
    return issues


#: the rules about a layer's structure (what a writer could get wrong about USD itself), as
#: opposed to the values (finite, ranges, sums, ids) a writer checks on its arrays first
STRUCTURE_RULES = ("CurveCounts", "CurveTopology", "PrimvarInterpolation", "PrimvarSize", "Extent")
#: what the groom checks on its fur layer: the structure, the style mesh and the maps' files;
#: the proxy's values are a sample of the parts' (checked on their arrays before writing), and
#: ``fertility-usd validate`` runs every rule on the result
FUR_LAYER_RULES = STRUCTURE_RULES + ("StyleMesh", "TextureReadable")


def validate_stage(stage, include_builtin: bool = True, *, rules=None, under_overs: bool = False) -> list[Issue]:
    """Run our validators (and, with ``include_builtin``, every validator USD knows) on ``stage``.

    Issues come sorted by prim path then rule. With ``include_builtin`` the stage's composition
    errors (e.g. a missing sublayer, which USD only warns about) are reported too, as rule
    ``CompositionError``. ``rules``: only these of our rules (names, e.g. :data:`STRUCTURE_RULES`).
    ``under_overs``: also the prims below an ``over`` (a fur layer opened on its own: its prims
    sit under the input's root, which only the input defines; USD's traversal skips them).
    """
    ours = our_validators()
    if rules is not None:
        keep = {f"{VALIDATOR_PLUGIN_NAME}:{r}" for r in rules}
        ours = [v for v in ours if v.GetMetadata().name in keep]
    names = {v.GetMetadata().name for v in ours}
    validators = list(ours)
    issues: list[Issue] = []
    if include_builtin:
        for v in UsdValidation.ValidationRegistry().GetOrLoadAllValidators():
            if v.GetMetadata().name not in names:
                validators.append(v)
                names.add(v.GetMetadata().name)
        for ce in stage.GetCompositionErrors():
            issues.append(Issue("error", "CompositionError", "/",
                                f"/: CompositionError: {str(ce).strip()}"))
    context = UsdValidation.ValidationContext(validators)
    if under_overs:
        errors = context.Validate(stage, Usd.TraverseInstanceProxies(Usd.PrimAllPrimsPredicate))
    else:
        errors = context.Validate(stage)
    issues += _to_issues(errors, {r.validator_name for r in RULES})
    return sorted(issues, key=lambda i: (i.prim, i.rule, i.message))


def validate_layer_file(path: str | os.PathLike, include_builtin: bool = True, *,
                        load_payloads: bool = True, rules=None, under_overs: bool = False) -> list[Issue]:
    """Open the layer file at ``path`` as a stage and :func:`validate_stage` it.

    ``load_payloads=False``: open it without loading payloads (the parts of a groom), e.g. a
    fur layer checked before its part layers are in place. ``under_overs``: see
    :func:`validate_stage` (a fur layer on its own).
    """
    from pxr import Tf

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such layer file")
    try:
        load = Usd.Stage.LoadAll if load_payloads else Usd.Stage.LoadNone
        stage = Usd.Stage.Open(str(path), load)
    except Tf.ErrorException as exc:
        raise InputError(f"{path}: USD cannot open it: {str(exc).strip()}") from exc
    if stage is None:
        raise InputError(f"{path}: USD cannot open it")
    return validate_stage(stage, include_builtin=include_builtin, rules=rules, under_overs=under_overs)


def errors_in(issues: list[Issue]) -> list[Issue]:
    """The issues of severity ``error``."""
    return [i for i in issues if i.severity == "error"]


def raise_for_errors(issues: list[Issue], what: str = "stage") -> None:
    """Raise :class:`fertility_usd.errors.ValidationError` listing every error issue."""
    errs = errors_in(issues)
    if errs:
        lines = "\n  ".join(i.message for i in errs[:20])
        more = f"\n  ... and {len(errs) - 20} more" if len(errs) > 20 else ""
        raise ValidationError(f"{what}: {len(errs)} validation errors:\n  {lines}{more}")
