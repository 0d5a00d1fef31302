"""Animated fur caches in USD: the stored binding, per-frame layers, time samples, value clips.

Every ``pxr`` call of the animation and farm code lives here (``fertility_usd.animate`` and
``fertility_usd.farm`` stay numpy-only).

The per-frame cache layout (one folder, ``DIR``)
================================================

``DIR/bind.usdc``
    The fur layer at the rest pose (exactly what ``fertility-usd groom`` writes, see
    ``usd.write``), plus the binding a frame needs on every fur prim, uniform primvars, one
    element per hair: ``float3[] primvars:fertility:restNormal`` and ``float3[]
    primvars:fertility:restTangent`` (the root frame at rest, world space: the smooth skin normal
    and the root triangle's first edge made orthogonal to it). With the primvars the groom writes
    anyway (``fertility:surfaceFace``, ``surfaceTriangle``, ``surfaceBary``, ``guideIndices``,
    ``guideWeights``) and the rest points, a frame is evaluated without the style mesh.
    ``customLayerData["fertility"]["shot"]`` records the rest time, the frame list and the
    settings (a folder made for other settings is refused).
``DIR/frame.<NNNN>.usdc``
    One per frame: ``over`` every fur prim with ``points`` and ``extent`` as a single time sample
    at the frame, and ``startTimeCode`` = ``endTimeCode`` = the frame. The points are in the
    binding's curve form (``usd.fur_curves``: explicit cubic fur keeps its phantom end points), so
    they fit the binding's ``curveVertexCounts`` and widths.
``DIR/manifest.usda``
    The value-clip manifest: the clipped attributes (``points``, ``extent``) declared on every fur
    prim, no values, so USD never opens the clips to find out what they hold.
``<cache>.usda`` (``fertility-usd assemble DIR -o cache.usda``, or the end of a serial run)
    ``subLayers = [bind.usdc, the input]`` and, on each fur prim, ``clips`` (``UsdClipsAPI``):
    ``assetPaths`` (the frame layers), ``primPath``, ``active`` and ``times`` (frame ``f`` ->
    clip ``i`` at time ``f``), ``manifestAssetPath``; ``startTimeCode`` / ``endTimeCode`` = the
    frame range. Clips load lazily: only the frames asked for are opened.

Writing is atomic (a uniquely named temporary file beside the target, reopened, fsynced,
``os.replace``) so a retried or concurrent chunk never leaves a half-written frame, and a
frame's bytes depend only on its content (a retried chunk writes the same bytes).
"""

from __future__ import annotations

import os
import socket
import uuid
from dataclasses import dataclass

import numpy as np
from pxr import Sdf, Usd, UsdGeom, Vt

from fertility_usd.errors import InputError, OutputError
from fertility_usd.usd.fur_curves import read_fur_curves

BIND_NAME = "bind.usdc"
MANIFEST_NAME = "manifest.usda"


def frame_name(frame: int) -> str:
    """``frame.1001.usdc`` (at least four digits, a minus sign for negative frames)."""
    return f"frame.{int(frame):04d}.usdc"


# --------------------------------------------------------------------------------------------
# reading the animated input


class SkinPoser:
    """The Mesh at ``skin_path`` posed at any time: ``poser(time) -> (points (V, 3) float64 world,
    parent_to_world (4, 4))``. A mesh bound to a skeleton is skinned (``usd.skel``; its UsdSkel
    cache is built once, here), any other takes its authored points.

    The light per-frame read (points and transforms only; the topology comes from the rest read).
    """

    def __init__(self, stage, skin_path: str):
        from fertility_usd.usd import skel

        self.prim = stage.GetPrimAtPath(str(skin_path))
        if not self.prim or not self.prim.IsA(UsdGeom.Mesh):
            raise InputError(f"{skin_path}: no Mesh at this path in the input")
        self.path = str(skin_path)
        self.skinned = skel.skinned_prim(stage, self.path, "skin")

    def __call__(self, time: float | None):
        tc = Usd.TimeCode.Default() if time is None else Usd.TimeCode(float(time))
        cache = UsdGeom.XformCache(tc)
        if self.skinned is not None:
            local = self.skinned.points_local(tc, xform_cache=cache)
        else:
            raw = UsdGeom.Mesh(self.prim).GetPointsAttr().Get(tc)
            if raw is None:
                raise InputError(f"{self.path}: the mesh has no points at time {time}")
            local = np.asarray(raw, dtype=np.float64).reshape(-1, 3)
        l2w = np.array(cache.GetLocalToWorldTransform(self.prim), dtype=np.float64).reshape(4, 4)
        parent = self.prim.GetParent()
        p2w = np.eye(4) if parent.IsPseudoRoot() else np.array(
            cache.GetLocalToWorldTransform(parent), dtype=np.float64).reshape(4, 4)
        return local @ l2w[:3, :3] + l2w[3, :3], p2w


def skin_pose(stage, skin_path: str, time: float | None):
    """``(points (V, 3) float64 world, parent_to_world (4, 4))`` of the Mesh at ``time`` (skinned when
    bound to a skeleton); :class:`SkinPoser` when posing many times."""
    return SkinPoser(stage, skin_path)(time)


def rest_primvar_points(stage, skin_path: str, time: float | None):
    """World points from the skin's ``primvars:rest`` or ``primvars:pref`` (skin-local, vertex),
    or ``None`` when it has neither. The skin's transform at ``time`` puts them in world space."""
    prim = stage.GetPrimAtPath(str(skin_path))
    if not prim:
        return None
    api = UsdGeom.PrimvarsAPI(prim)
    tc = Usd.TimeCode.Default() if time is None else Usd.TimeCode(float(time))
    for name in ("rest", "pref", "Pref"):
        pv = api.GetPrimvar(name)
        if not pv or not pv.HasValue():
            continue
        value = pv.ComputeFlattened(tc)
        if value is None:
            continue
        local = np.asarray(value, dtype=np.float64)
        if local.ndim != 2 or local.shape[1] != 3:
            raise InputError(f"{skin_path}: primvars:{name} must be a point/vector/float3 array")
        n = len(UsdGeom.Mesh(prim).GetPointsAttr().Get(tc) or [])
        if local.shape[0] != n:
            raise InputError(f"{skin_path}: primvars:{name} has {local.shape[0]} values, the mesh has {n} points")
        l2w = np.array(UsdGeom.XformCache(tc).GetLocalToWorldTransform(prim), dtype=np.float64).reshape(4, 4)
        return local @ l2w[:3, :3] + l2w[3, :3], name
    return None


def points_time_sampled(stage, paths) -> bool:
    """Any of the prims at ``paths`` has time-sampled points."""
    for p in paths:
        prim = stage.GetPrimAtPath(str(p))
        if prim and prim.IsA(UsdGeom.PointBased):
            attr = UsdGeom.PointBased(prim).GetPointsAttr()
            if attr.GetNumTimeSamples() > 1 or attr.ValueMightBeTimeVarying():
                return True
    return False


# --------------------------------------------------------------------------------------------
# the stored binding


@dataclass(eq=False)
class StoredGroom:
    """One fur prim of a binding layer (a part of a groom), as stored (float32 as written)."""

    fur_path: str
    skin_path: str
    points: np.ndarray          # (H, C, 3) float32, parent space, the rest pose (hair points)
    widths: object              # Vt.FloatArray as stored (for extents of points in the layer's form)
    surface_face: np.ndarray    # (H,) int32
    surface_triangle: np.ndarray  # (H,) int32
    surface_bary: np.ndarray    # (H, 2) float32
    ids: np.ndarray             # (H,) int32
    rest_normal: np.ndarray | None   # (H, 3) float32 world, or None before the frames are added
    rest_tangent: np.ndarray | None  # (H, 3) float32 world
    groom_path: str = ""             # the groom's prim (the parent of its parts)
    proxy_path: str | None = None    # the groom's proxy fur (animated alike), on its first part only
    proxy_rows: np.ndarray | None = None  # rows of this part's hairs the proxy holds, in proxy order
    proxy_widths: object = None
    phantoms: int = 0                # phantom points per hair end in the layer (usd.fur_curves)

    @property
    def clip_paths(self) -> list[str]:
        """The prims whose points and extent change every frame."""
        return [self.fur_path] + ([self.proxy_path] if self.proxy_path else [])


def _default(prim_spec, name):
    attr = prim_spec.attributes.get(name) if prim_spec else None
    return None if attr is None else attr.default


def open_layer(path):
    """Open a layer file outside USD's layer registry (always the bytes on disk now)."""
    try:
        layer = Sdf.Layer.OpenAsAnonymous(os.fspath(path))
    except Exception as exc:  # noqa: BLE001 - Tf.ErrorException
        raise InputError(f"{path}: not a USD layer ({str(exc).strip().splitlines()[-1]})") from None
    if layer is None:
        raise InputError(f"{path}: not a USD layer")
    return layer


def layer_info(layer) -> dict:
    """``customLayerData["fertility"]`` of a layer (``{}`` when absent)."""
    data = layer.customLayerData or {}
    return dict(data.get("fertility", {}))


def _part_sources(layer, path, fur_path):
    """``[(part path, spec in the binding layer, spec holding its data)]`` of one groom prim:
    each part's data is in its own layer (the payload); a single-prim fur is its own part."""
    spec = layer.GetPrimAtPath(fur_path)
    if spec is None:
        raise InputError(f"{path}: lists {fur_path} but has no prim there")
    if spec.typeName == "BasisCurves":
        return [(fur_path, spec, spec, layer)]
    folder = os.path.dirname(os.path.abspath(os.fspath(path)))
    out = []
    for child in sorted(spec.nameChildren, key=lambda c: c.name):
        payloads = list(child.payloadList.explicitItems) + list(child.payloadList.prependedItems)
        if not payloads:
            continue
        asset = payloads[0].assetPath
        part_file = asset if os.path.isabs(asset) else os.path.normpath(os.path.join(folder, asset))
        part_layer = open_layer(part_file)
        target = payloads[0].primPath if not payloads[0].primPath.isEmpty else \
            Sdf.Path.absoluteRootPath.AppendChild(part_layer.defaultPrim)
        data = part_layer.GetPrimAtPath(target)
        if data is None:
            raise InputError(f"{part_file}: has no prim {target} (part {child.path} of {path})")
        out.append((str(child.path), child, data, part_layer))  # the layer kept: its specs die with it
    return out


def read_binding(path) -> tuple[dict, list[StoredGroom]]:
    """The provenance dict and every fur part of the fur layer at ``path`` (parts in order).

    The proxy of a groom (``customData fertility:proxyShare``) holds the hairs
    ``core.parts.proxy_mask`` picks, part after part (the first hair when it picks none): the
    parts record which of their rows (``proxy_rows``), the first part the proxy's path.
    """
    from fertility_usd.core.parts import proxy_mask

    layer = open_layer(path)
    info = layer_info(layer)
    grooms = info.get("grooms") or {}
    if not grooms:
        raise InputError(f"{path}: not a fur layer written by fertility-usd (no customLayerData fertility:grooms)")
    out = []
    for fur_path in sorted(grooms):
        first = len(out)
        for part_path, here, spec, _keep in _part_sources(layer, path, fur_path):
            curves = read_fur_curves(spec)  # the hair points, whatever the curve form
            h = curves.hairs
            if h and not curves.uniform:
                raise InputError(f"{path}: {part_path} does not hold one point count per hair")
            arr = curves.points

            def get(name, dtype, shape, spec=spec):
                v = _default(here, name)  # the binding layer's own opinion first (rest frames)
                if v is None:
                    v = _default(spec, name)
                return None if v is None else np.asarray(v, dtype=dtype).reshape(shape)

            out.append(StoredGroom(
                fur_path=part_path, skin_path=str(grooms[fur_path]["skinPath"]), points=arr,
                widths=_default(spec, "widths"),
                surface_face=get("primvars:fertility:surfaceFace", np.int32, (h,)),
                surface_triangle=get("primvars:fertility:surfaceTriangle", np.int32, (h,)),
                surface_bary=get("primvars:fertility:surfaceBary", np.float32, (h, 2)),
                ids=get("primvars:fertility:id", np.int32, (h,)),
                rest_normal=get("primvars:fertility:restNormal", np.float32, (h, 3)),
                rest_tangent=get("primvars:fertility:restTangent", np.float32, (h, 3)), groom_path=fur_path,
                phantoms=curves.phantoms))
        proxy = layer.GetPrimAtPath(fur_path + "Proxy")
        data = ((proxy.customData or {}).get("fertility") or {}) if proxy else {}
        parts = out[first:]
        if parts and ("proxyShare" in data or "proxyStride" in data):
            if "proxyShare" in data:
                share = float(data["proxyShare"])
                for g in parts:
                    g.proxy_rows = np.flatnonzero(proxy_mask(g.ids, share))
                if not any(g.proxy_rows.size for g in parts):
                    nonempty = next((g for g in parts if g.ids.size), None)
                    if nonempty is not None:
                        nonempty.proxy_rows = np.zeros(1, np.int64)
            else:  # a layer written before parts: every stride-th hair of its one prim
                parts[0].proxy_rows = np.arange(0, parts[0].ids.size, int(data["proxyStride"]))
            parts[0].proxy_path = fur_path + "Proxy"
            parts[0].proxy_widths = _default(proxy, "widths")
    return info, out


def _vec3f(a) -> Vt.Vec3fArray:
    return Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(a, dtype=np.float32).reshape(-1, 3))


def add_binding(src_path, target, rest_frames: dict, shot_info: dict) -> None:
    """Copy the fur layer ``src_path`` to ``target`` with the rest frames and the shot record.

    ``rest_frames``: fur path -> ``(normal (H, 3), tangent (H, 3))`` world at rest.
    """
    layer = open_layer(src_path)
    T = Sdf.ValueTypeNames
    with Sdf.ChangeBlock():
        for fur_path, (normal, tangent) in sorted(rest_frames.items()):
            spec = layer.GetPrimAtPath(fur_path)
            for name, value in (("primvars:fertility:restNormal", normal),
                                ("primvars:fertility:restTangent", tangent)):
                attr = Sdf.AttributeSpec(spec, name, T.Float3Array, Sdf.VariabilityVarying)
                attr.default = _vec3f(value)
                attr.SetInfo("interpolation", UsdGeom.Tokens.uniform)
        data = dict(layer.customLayerData or {})
        fert = dict(data.get("fertility", {}))
        fert["shot"] = _plain_dict(shot_info)
        data["fertility"] = fert
        layer.customLayerData = data
    export_atomically(layer, target)


def _plain_dict(d: dict) -> dict:
    """A dict USD can store as layer metadata: number lists as Vt arrays, no ``None``."""
    out = {}
    for k, v in d.items():
        if v is None:
            continue
        if isinstance(v, dict):
            out[str(k)] = _plain_dict(v)
        elif isinstance(v, (list, tuple, np.ndarray)):
            a = np.asarray(v)
            out[str(k)] = Vt.IntArray([int(x) for x in a]) if np.issubdtype(a.dtype, np.integer) \
                else Vt.DoubleArray([float(x) for x in a])
        else:
            out[str(k)] = v
    return out


def add_time_samples(path, samples: dict, first_last, widths: dict | None = None) -> None:
    """Rewrite the fur layer ``path`` with time-sampled ``points`` and ``extent``.

    ``samples``: fur path -> list of ``(frame, points (P, 3) float32 parent space)``. The rest
    points stay as the default value (in the part layers, for a groom in parts: the samples go
    on the fur layer's part prims, over them); ``startTimeCode``/``endTimeCode`` =
    ``first_last``. ``widths``: fur path -> widths as stored (default: the prim's own).
    """
    T = Sdf.ValueTypeNames
    layer = open_layer(path)
    with Sdf.ChangeBlock():
        for fur_path, frames in sorted(samples.items()):
            spec = layer.GetPrimAtPath(fur_path)
            w = (widths or {}).get(fur_path)
            w = _default(spec, "widths") if w is None else w
            pts_attr = spec.attributes.get("points") or Sdf.AttributeSpec(spec, "points", T.Point3fArray,
                                                                          Sdf.VariabilityVarying)
            ext_attr = spec.attributes.get("extent") or Sdf.AttributeSpec(spec, "extent", T.Float3Array,
                                                                         Sdf.VariabilityVarying)
            for frame, pts in frames:
                vt = _vec3f(pts)
                layer.SetTimeSample(pts_attr.path, float(frame), vt)
                if ext_attr is not None:
                    layer.SetTimeSample(ext_attr.path, float(frame), UsdGeom.Curves.ComputeExtent(vt, w))
        layer.startTimeCode = float(first_last[0])
        layer.endTimeCode = float(first_last[1])
    export_atomically(layer, path)


def write_frame_layer(target, frame: int, furs: list, metadata: dict) -> None:
    """``target``: one frame of the cache. ``furs``: ``[(fur_path, points (P, 3) float32, widths)]``."""
    layer = Sdf.Layer.CreateAnonymous("frame.usdc")
    T = Sdf.ValueTypeNames
    prepared = []
    for fur_path, pts, widths in furs:
        vt = _vec3f(pts)
        prepared.append((fur_path, vt, UsdGeom.Curves.ComputeExtent(vt, widths)))
    with Sdf.ChangeBlock():
        root = layer.pseudoRoot
        root.SetInfo("upAxis", metadata.get("upAxis", "Y"))
        root.SetInfo("metersPerUnit", float(metadata.get("metersPerUnit", 0.01)))
        layer.timeCodesPerSecond = float(metadata.get("timeCodesPerSecond", 24.0))
        layer.framesPerSecond = float(metadata.get("framesPerSecond", 24.0))
        layer.startTimeCode = float(frame)
        layer.endTimeCode = float(frame)
        for fur_path, vt, extent in sorted(prepared, key=lambda p: p[0]):
            spec = Sdf.CreatePrimInLayer(layer, fur_path)  # over
            for name, type_name, value in (("extent", T.Float3Array, extent), ("points", T.Point3fArray, vt)):
                attr = Sdf.AttributeSpec(spec, name, type_name, Sdf.VariabilityVarying)
                layer.SetTimeSample(attr.path, float(frame), value)
    export_atomically(layer, target)


def layer_metadata(path) -> dict:
    layer = open_layer(path)
    root = layer.pseudoRoot
    return {"upAxis": str(root.GetInfo("upAxis") or "Y"), "metersPerUnit": float(root.GetInfo("metersPerUnit") or 0.01),
            "timeCodesPerSecond": float(layer.timeCodesPerSecond), "framesPerSecond": float(layer.framesPerSecond),
            "defaultPrim": str(layer.defaultPrim or "")}


def check_frame_layer(path, frame: int, fur_paths) -> str | None:
    """Why the frame layer at ``path`` is not usable (``None``: it is)."""
    if not os.path.isfile(path):
        return "missing"
    try:
        layer = open_layer(path)
    except InputError:
        return "unreadable"
    for p in fur_paths:
        spec = layer.GetPrimAtPath(p)
        attr = spec.attributes.get("points") if spec else None
        if attr is None or float(frame) not in layer.ListTimeSamplesForPath(attr.path):
            return f"no points at frame {frame} on {p}"
    return None


def write_clip_cache(target, bind_path, frames: list, frame_paths: list, fur_paths: list, input_asset) -> None:
    """The stitch layer ``target``: sublayers the binding (and the input), value clips on each fur
    prim over the frame layers, and the manifest beside the binding."""
    target = os.path.abspath(os.fspath(target))
    out_dir = os.path.dirname(target)
    bind_dir = os.path.dirname(os.path.abspath(bind_path))
    md = layer_metadata(bind_path)

    manifest = Sdf.Layer.CreateAnonymous("manifest.usda")
    T = Sdf.ValueTypeNames
    with Sdf.ChangeBlock():
        for p in sorted(fur_paths):
            spec = Sdf.CreatePrimInLayer(manifest, p)
            Sdf.AttributeSpec(spec, "extent", T.Float3Array, Sdf.VariabilityVarying)
            Sdf.AttributeSpec(spec, "points", T.Point3fArray, Sdf.VariabilityVarying)
    manifest_path = os.path.join(bind_dir, MANIFEST_NAME)
    export_atomically(manifest, manifest_path)

    layer = Sdf.Layer.CreateAnonymous("cache.usda")
    subs = [relative_asset(bind_path, out_dir)]
    if input_asset:
        subs.append(input_asset)
    _stage_metadata(layer, md)
    layer.startTimeCode = float(min(frames))
    layer.endTimeCode = float(max(frames))
    layer.customLayerData = {"fertility": _plain_dict({"bindLayer": subs[0], "frames": [int(f) for f in frames]})}
    assets = Sdf.AssetPathArray([relative_asset(p, out_dir) for p in frame_paths])
    active = Vt.Vec2dArray([(float(f), float(i)) for i, f in enumerate(frames)])
    times = Vt.Vec2dArray([(float(f), float(f)) for f in frames])
    # the clips metadata authored on Sdf prim specs (what UsdClipsAPI writes), so no stage is
    # composed over this anonymous layer: one would try, and warn, to open every clip
    manifest_asset = Sdf.AssetPath(relative_asset(manifest_path, out_dir))
    for p in sorted(fur_paths):
        spec = Sdf.CreatePrimInLayer(layer, Sdf.Path(p))
        spec.specifier = Sdf.SpecifierOver
        spec.SetInfo("clips", {"default": {"assetPaths": assets, "primPath": p, "active": active,
                                           "times": times, "manifestAssetPath": manifest_asset}})
    # sublayers only now, with no stage open: an anonymous layer cannot resolve relative paths,
    # and a stage over it would warn about every clip and sublayer
    layer.subLayerPaths = subs
    export_atomically(layer, target)


def _stage_metadata(layer, md) -> None:
    """Author the stage metadata a composed stage takes from its root layer."""
    layer.pseudoRoot.SetInfo("upAxis", md["upAxis"])
    layer.pseudoRoot.SetInfo("metersPerUnit", md["metersPerUnit"])
    if md["defaultPrim"]:
        layer.defaultPrim = md["defaultPrim"]
    layer.timeCodesPerSecond = md["timeCodesPerSecond"]
    layer.framesPerSecond = md["framesPerSecond"]


def write_entry(target, fur_path, input_path) -> None:
    """``target``: ``subLayers = [fur layer, input]`` with the fur layer's stage metadata."""
    md = layer_metadata(fur_path)
    src = open_layer(fur_path)
    folder = os.path.dirname(os.path.abspath(target))
    layer = Sdf.Layer.CreateAnonymous("entry.usda")
    _stage_metadata(layer, md)
    if src.HasStartTimeCode():
        layer.startTimeCode = src.startTimeCode
        layer.endTimeCode = src.endTimeCode
    fur_rel = relative_asset(fur_path, folder)
    layer.customLayerData = {"fertility": {"furLayer": fur_rel}}
    layer.subLayerPaths = [fur_rel, relative_asset(input_path, folder)]
    export_atomically(layer, target)


def relative_asset(target, anchor_dir) -> str:
    target = os.path.realpath(os.fspath(target))
    try:
        rel = os.path.relpath(target, os.path.realpath(anchor_dir)).replace(os.sep, "/")
    except ValueError:
        return target.replace(os.sep, "/")
    return rel if rel.startswith("../") else "./" + rel


# --------------------------------------------------------------------------------------------
# atomic export


def _unique_temp(target: str) -> str:
    folder, base = os.path.split(target)
    stem, ext = os.path.splitext(base)
    token = f"{socket.gethostname()}-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    return os.path.join(folder, f".{stem}.tmp-{token}{ext}")


def export_atomically(layer, target) -> None:
    """Export ``layer`` to a uniquely named file beside ``target``, check it loads, fsync, replace.

    Unique names (host, process, random) because farm containers often share a folder and a pid.
    """
    target = os.path.abspath(os.fspath(target))
    if not os.path.isdir(os.path.dirname(target)):
        raise OutputError(f"{target}: the folder does not exist")
    tmp = _unique_temp(target)
    try:
        try:
            ok = layer.Export(tmp)
        except Exception as exc:  # noqa: BLE001
            raise OutputError(f"{target}: could not write ({str(exc).strip().splitlines()[-1]})") from None
        if not ok or not os.path.exists(tmp):
            raise OutputError(f"{target}: could not write the layer")
        if Sdf.Layer.OpenAsAnonymous(tmp) is None:
            raise OutputError(f"{target}: the layer written does not load back")
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    existing = Sdf.Layer.Find(target)
    if existing:
        existing.Reload(True)
