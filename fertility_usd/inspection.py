"""``fertility-usd inspect``: what an asset or a fur layer holds, and what an artist should look at.

On an **asset**: the grooms found (``FertilityGroom`` prims, or the one skin + guides the stage
leaves no doubt about), each evaluated in memory at a modest density with the pipeline's own
``bind_groom`` / ``grow_fur`` / ``groom_report`` (guides used and dropped with reasons, style
mesh counts, the cross-talk check), plus fur length/width statistics.

On a **fur layer** or an **entry layer** we wrote: per fur prim the hair count, points per
curve, length and width statistics, guide weight and index sanity, ids, the proxy, the style
mesh and the skin cells. An entry layer also gets the asset part (it composes the asset).

The JSON shape is documented in ``docs/inspect.md``.
"""

from __future__ import annotations

import os

import numpy as np

from fertility_usd.errors import FertilityError, InputError
from fertility_usd.sketch import groom_in_memory, triangle_edges

__all__ = ["inspect_path", "text_lines", "compose", "fur_prims", "read_fur", "read_style_mesh", "skin_cell"]

INSPECT_HAIRS = 20000
CROSSTALK_SAMPLES = 1000
CROSSTALK_WARN = 0.01
#: share of close root pairs with different guides above which ``inspect`` warns of seams
SEAM_WARN = 0.01
WEIGHT_TOLERANCE = 1e-4


# --------------------------------------------------------------------------------------------
# reading layers we wrote


def _layer_info(path):
    from pxr import Sdf

    try:
        layer = Sdf.Layer.FindOrOpen(os.fspath(path))
    except Exception as exc:  # noqa: BLE001 - Tf errors
        raise InputError(f"{path}: cannot open the layer ({str(exc).strip().splitlines()[-1]})") from None
    if layer is None:
        raise InputError(f"{path}: cannot open the layer")
    return layer, dict(layer.customLayerData.get("fertility", {}) or {})


def compose(layer_path, asset=None):
    """A stage with the fur layer over its asset: the entry layer as is, a fur layer over
    ``asset`` (or over the input it records, when that file exists), else the layer alone."""
    from pxr import Sdf, Usd

    from fertility_usd.usd import stage as stage_mod

    layer, info = _layer_info(layer_path)
    if "furLayer" in info or (asset is None and "input" not in info):
        return stage_mod.open_stage(os.fspath(layer_path))[0]
    if asset is None:
        asset = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(layer_path)), info["input"]))
        if not os.path.exists(asset):
            return stage_mod.open_stage(os.fspath(layer_path))[0]
    root = Sdf.Layer.CreateAnonymous("preview.usda")
    root.subLayerPaths = [os.path.abspath(os.fspath(layer_path)), os.path.abspath(os.fspath(asset))]
    src = Sdf.Layer.FindOrOpen(os.fspath(asset))
    if src is not None:
        root.pseudoRoot.SetInfo("upAxis", src.pseudoRoot.GetInfo("upAxis") or "Y")
    return Usd.Stage.Open(root)


def fur_prims(stage, *, proxies=False):
    """The fur of every groom written by fertility-usd: groom prims (their parts below them) and
    single BasisCurves fur prims; with ``proxies`` also the proxies (``usd.read.fur_groom_prims``)."""
    from fertility_usd.usd.read import fur_groom_prims

    return fur_groom_prims(stage, proxies=proxies)


def _world(prim):
    from pxr import Usd, UsdGeom

    return np.array(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(Usd.TimeCode.Default()), np.float64) \
        if prim.IsA(UsdGeom.Xformable) else np.eye(4)


def _get(prim, name, default=None):
    attr = prim.GetAttribute(name)
    v = attr.Get() if attr else None
    return default if v is None else np.asarray(v)


def _read_curves(prim) -> dict:
    """The arrays of one BasisCurves fur prim (a part, or a single-prim fur): world hair points,
    whatever the curve form (``usd.fur_curves.read_fur_curves``)."""
    from fertility_usd.usd.fur_curves import read_fur_curves

    curves = read_fur_curves(prim)
    counts, uniform = curves.counts, curves.uniform
    m = _world(prim)
    C = curves.points_per_hair
    pts = curves.points.astype(np.float64) @ m[:3, :3] + m[3, :3] if uniform else None
    w = curves.widths.astype(np.float64).reshape(-1)
    return {"counts": counts, "uniform": uniform, "C": C, "points": pts, "form": curves.form,
            "widths": w, "constant_widths": w.size == 1,
            "gi": _get(prim, "primvars:fertility:guideIndices", np.zeros((0, 3), np.int64)).reshape(-1, 3),
            "gw": _get(prim, "primvars:fertility:guideWeights", np.zeros((0, 3), np.float32)).reshape(-1, 3),
            "ids": _get(prim, "primvars:fertility:id", np.zeros(0, np.int64)),
            "type": str(_get(prim, "type", ""))}


def read_fur(prim) -> dict:
    """The arrays of one groom's fur (world points ``(H, C, 3)``; the loaded parts of a groom
    prim one after the other) and where it belongs. ``parts``: ``{"count", "loaded",
    "hairs" (per loaded part), "hairs_per_part"}`` for a groom in parts, else ``None``."""
    from pxr import UsdGeom

    from fertility_usd.usd.read import fur_parts, is_groom_prim

    grouped = is_groom_prim(prim)
    pieces = [_read_curves(p) for p in fur_parts(prim)]
    every = len(fur_parts(prim, loaded_only=False))
    counts = np.concatenate([d["counts"] for d in pieces]) if pieces else np.zeros(0, np.int64)
    H = counts.size
    C = next((d["C"] for d in pieces if d["counts"].size), 0)  # hair points, whatever the form
    uniform = H > 0 and all(d["uniform"] and (d["C"] == C or not d["counts"].size) for d in pieces)
    points = np.concatenate([d["points"] for d in pieces if d["points"] is not None]) if uniform \
        else np.zeros((0, 2, 3))
    if len(pieces) == 1 or not pieces:
        widths = pieces[0]["widths"] if pieces else np.zeros(0)
    elif all(d["constant_widths"] for d in pieces) and len({float(d["widths"][0]) for d in pieces}) == 1:
        widths = pieces[0]["widths"]
    else:  # parts may differ in interpolation: one width per hair point
        widths = np.concatenate([np.repeat(d["widths"], d["counts"].size * d["C"]) if d["constant_widths"]
                                 else d["widths"] for d in pieces])
    gi = np.concatenate([d["gi"] for d in pieces]) if pieces else np.zeros((0, 3), np.int64)
    gw = np.concatenate([d["gw"] for d in pieces]) if pieces else np.zeros((0, 3), np.float32)
    ids = np.concatenate([d["ids"] for d in pieces]) if pieces else np.zeros(0, np.int64)
    curve_type = pieces[0]["type"] if pieces else ""
    curve_form = pieces[0]["form"] if pieces else ""
    parts = None
    if grouped:
        parts = {"count": every, "loaded": len(pieces), "hairs": [int(d["counts"].size) for d in pieces],
                 "hairs_per_part": prim.GetCustomDataByKey("fertility:hairsPerPart")}
    rel = prim.GetRelationship("proxyPrim")
    proxy = [str(t) for t in rel.GetTargets()] if rel else []
    layer_info = {}
    stage = prim.GetStage()
    for layer in stage.GetLayerStack():
        g = (layer.customLayerData.get("fertility", {}) or {}).get("grooms", {})
        if str(prim.GetPath()) in g:
            layer_info = dict(g[str(prim.GetPath())])
            break
    skin = layer_info.get("skinPath") or ""
    guide_count = (prim.GetCustomDataByKey("fertility:guideCount")
                   if prim.GetCustomDataByKey("fertility:guideCount") is not None else None)
    parent = prim.GetPath().GetParentPath()
    return {"path": str(prim.GetPath()), "counts": counts, "uniform": uniform, "points": points,
            "widths": widths, "guide_indices": gi, "guide_weights": gw, "ids": ids,
            "purpose": str(UsdGeom.Imageable(prim).GetPurposeAttr().Get()),
            "curve_type": curve_type, "curve_form": curve_form, "proxy": proxy, "skin_path": skin, "parts": parts,
            "style_path": str(parent.AppendChild(prim.GetName() + "StyleMesh")), "guide_count": guide_count}


def read_style_mesh(stage, path):
    """World ``(G, 3)`` points and ``(S, 3)`` triangles of the style mesh at ``path`` (empty if none)."""
    prim = stage.GetPrimAtPath(path)
    if not prim:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64)
    pts = _get(prim, "points", np.zeros((0, 3))).astype(np.float64).reshape(-1, 3)
    m = _world(prim)
    pts = pts @ m[:3, :3] + m[3, :3]
    idx = _get(prim, "faceVertexIndices", np.zeros(0, np.int64)).astype(np.int64)
    return pts, idx.reshape(-1, 3)


def skin_cell(stage, skin_path, groom_name, n_points):
    """The ``primvars:fertility:cell`` (or ``cell:<groom>``) values of the skin, -1 if missing."""
    prim = stage.GetPrimAtPath(skin_path) if skin_path else None
    for name in ("primvars:fertility:cell", f"primvars:fertility:cell:{groom_name}"):
        if prim and prim.HasAttribute(name):
            v = _get(prim, name)
            if v is not None and v.size == n_points:
                return v.astype(np.int64)
    return np.full(n_points, -1, np.int64)


# --------------------------------------------------------------------------------------------
# statistics


def _stats(values) -> dict:
    v = np.asarray(values, np.float64).reshape(-1)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"min": None, "median": None, "mean": None, "max": None}
    return {"min": float(v.min()), "median": float(np.median(v)), "mean": float(v.mean()), "max": float(v.max())}


def hair_lengths(points) -> np.ndarray:
    """``(H,)`` control-polygon length of each hair."""
    p = np.asarray(points, np.float64)
    if p.shape[0] == 0:
        return np.zeros(0)
    return np.linalg.norm(np.diff(p, axis=1), axis=2).sum(axis=1)


def fur_statistics(points, widths, guide_indices, guide_weights, guide_count=None, ids=None) -> dict:
    """Counts, length/width statistics and guide weight sanity of one set of hairs."""
    pts = np.asarray(points)
    gi = np.asarray(guide_indices).reshape(-1, 3)
    gw = np.asarray(guide_weights, np.float64).reshape(-1, 3)
    lengths = hair_lengths(pts)
    finite = np.isfinite(gw).all(axis=1)
    sums = np.where(finite, gw.sum(axis=1), np.nan)
    out = {"hairs": int(pts.shape[0]), "points_per_curve": int(pts.shape[1]) if pts.ndim == 3 else 0,
           "length": _stats(lengths), "width": _stats(widths),
           "zero_length_hairs": int((lengths <= 1e-12).sum()),
           "weights": {"rows": int(gw.shape[0]), "non_finite": int((~finite).sum()),
                       "negative": int((gw < 0).any(axis=1).sum()),
                       "not_summing_to_1": int((np.abs(sums - 1) > WEIGHT_TOLERANCE).sum()),
                       "guides_used": int(np.unique(gi[gi >= 0]).size) if gi.size else 0},
           "indices": {"guide_count": None if guide_count is None else int(guide_count),
                       "negative": int((gi < 0).any(axis=1).sum()) if gi.size else 0,
                       "out_of_range": int((gi >= guide_count).any(axis=1).sum())
                       if guide_count is not None and gi.size else 0}}
    if ids is not None:
        ids = np.asarray(ids).reshape(-1)
        out["ids"] = {"count": int(ids.size), "duplicates": int(ids.size - np.unique(ids).size)}
    return out


# --------------------------------------------------------------------------------------------
# problems


def _problem(problems, severity, where, message):
    problems.append({"severity": severity, "where": where, "message": message})


def _groom_problems(rep, problems):
    name = rep["name"]
    g, s, f = rep["guides"], rep["style_mesh"], rep["fur"]
    if g["dropped"]:
        first = g["dropped"][0]
        _problem(problems, "warning", name, f"{len(g['dropped'])} of {g['count']} guides dropped "
                 f"(first: guide {first['index']} on {first.get('prim', '?')} curve {first.get('curve', '?')}: "
                 f"{first['reason']})")
    if s["guides_without_triangles"]:
        _problem(problems, "info", name, f"{s['guides_without_triangles']} guides have no style triangle "
                 "(their hairs use edges or the lone guide)")
    if s.get("guides_alone_on_island"):
        _problem(problems, "info", name, f"{len(s['guides_alone_on_island'])} islands hold a single guide "
                 "(every hair there copies it)")
    if s["islands_without_guides"]:
        _problem(problems, "warning", name, f"{len(s['islands_without_guides'])} skin islands have no guide and "
                 "stay bald (add guides there, or groom with --islands nearest)")
    ct = s.get("cross_talk")
    if ct and ct["share"] > CROSSTALK_WARN:
        _problem(problems, "error", name, f"cross-talk: {100 * ct['share']:.1f}% of {ct['checked']} hairs take a "
                 f"guide far away over the skin (method {s['method']}; the geodesic style mesh avoids this)")
    se = s.get("seams")
    if se and se["share"] > SEAM_WARN:
        _problem(problems, "warning", name, f"seams: {100 * se['share']:.1f}% of {se['pairs']} close root pairs take "
                 f"guides differing by more than {se['threshold']:g} (L1): a parting nobody groomed")
    sk = rep["skin"]
    if sk.get("skipped_faces"):
        _problem(problems, "warning", sk["path"], f"{sk['skipped_faces']} faces skipped (holes or < 3 corners)")
    if sk.get("degenerate_triangles"):
        _problem(problems, "warning", sk["path"], f"{sk['degenerate_triangles']} degenerate (zero area) triangles")
    if f["count"] == 0:
        _problem(problems, "error", name, "the groom grows no hair")


def _fur_problems(fs, problems):
    where = fs["path"]
    w, ix = fs["weights"], fs["indices"]
    pt = fs.get("parts")
    if pt and pt["loaded"] < pt["count"]:
        _problem(problems, "info", where, f"{pt['count'] - pt['loaded']} of {pt['count']} parts not loaded "
                 "(their payloads): the figures are the loaded parts'")
        if not pt["loaded"]:
            return
    if not fs["uniform_counts"]:
        _problem(problems, "error", where, "hairs do not all have the same point count")
    if w["non_finite"] or w["negative"] or w["not_summing_to_1"]:
        _problem(problems, "error", where, f"guide weights: {w['not_summing_to_1']} rows do not sum to 1, "
                 f"{w['negative']} negative, {w['non_finite']} not finite")
    if ix["out_of_range"] or ix["negative"]:
        _problem(problems, "error", where, f"guide indices: {ix['out_of_range']} hairs use a guide >= "
                 f"{ix['guide_count']}, {ix['negative']} a negative one")
    if fs.get("ids", {}).get("duplicates"):
        _problem(problems, "error", where, f"{fs['ids']['duplicates']} hair ids used twice")
    if fs["zero_length_hairs"]:
        _problem(problems, "warning", where, f"{fs['zero_length_hairs']} hairs have zero length")
    if fs["width"]["min"] is not None and fs["width"]["min"] <= 0:
        _problem(problems, "warning", where, "some widths are zero (invisible hairs)")
    ln = fs["length"]
    if ln["median"] and ln["max"] > 20 * ln["median"]:
        _problem(problems, "warning", where, f"longest hair {ln['max']:.4g} is over 20x the median {ln['median']:.4g}")
    if not fs["proxy"]:
        _problem(problems, "info", where, "no proxy fur (usdview draws every hair)")
    if fs["skin_cell"] and fs["skin_cell"]["without_guide"]:
        _problem(problems, "info", where, f"{fs['skin_cell']['without_guide']} skin points are on islands without "
                 "guides (bald)")
    if fs["hairs"] == 0:
        _problem(problems, "error", where, "no hair")


# --------------------------------------------------------------------------------------------
# the job


def _inspect_grooms(stage, hairs, crosstalk_samples, log):
    from fertility_usd import pipeline

    out = []
    reqs = {r.name: r.density for r in pipeline._requests(stage, None, None, {})}
    for binding, fur in groom_in_memory(stage, hairs=hairs, log=log):
        rep = pipeline.groom_report(binding, fur, crosstalk_samples=crosstalk_samples, seams=True)
        full = reqs.get(rep["name"], binding.request.density)
        rep["fur"]["evaluated_density"] = binding.request.density
        rep["fur"]["density"] = full
        rep["fur"]["expected_count"] = int(round(fur.count * full / max(binding.request.density, 1e-30)))
        if binding.request.density_map is not None:  # painted: the map gives the density
            scale = binding.request.density_scale
            rep["fur"]["density"] = "painted"
            rep["fur"]["evaluated_density"] = f"painted x {scale:.3g}"
            rep["fur"]["expected_count"] = int(round(fur.count / max(scale, 1e-30)))
        if binding.maps is not None:
            for m, f in zip(rep.get("maps", []), binding.maps.fields()):
                m["range"] = list(f.texture.value_range())
        st = fur_statistics(fur.points, fur.widths, fur.guide_indices, fur.guide_weights,
                            guide_count=int(binding.guide_counts.size), ids=fur.ids)
        rep["fur"]["length"], rep["fur"]["width"] = st["length"], st["width"]
        out.append(rep)
    return out


def inspect_path(path, *, hairs=INSPECT_HAIRS, crosstalk_samples=CROSSTALK_SAMPLES, log=None) -> dict:
    """Inspect an asset, a fur layer or an entry layer; returns the documented JSON dict.

    Raises :class:`FertilityError` when the path cannot be inspected at all (missing file,
    broken USD, no groom can be found).
    """
    from fertility_usd import __version__
    from fertility_usd.usd import read
    from fertility_usd.usd import stage as stage_mod

    path = os.fspath(path)
    if not os.path.exists(path):
        raise InputError(f"{path}: no such file")
    stage = stage_mod.open_stage(path)[0]   # a broken file: InputError with USD's reason
    layer, info = _layer_info(path)
    if info and "furLayer" not in info:
        stage = compose(path)
    furs = fur_prims(stage)
    kind = "asset" if not furs and not info else "entry_layer" if "furLayer" in info else "fur_layer" \
        if info else "asset"
    result = {"tool": "fertility-usd", "version": __version__, "path": os.path.abspath(path), "kind": kind,
              "up_axis": str(stage.GetMetadata("upAxis")), "candidates": None, "grooms": [], "fur": [],
              "problems": [], "ok": True, "error": None}
    problems = result["problems"]
    cand = read.find_candidates(stage)
    result["candidates"] = {"meshes": cand.meshes, "curves": cand.curves, "instanced": cand.instanced,
                            "outputs": cand.outputs}
    if cand.instanced:
        _problem(problems, "warning", "/", cand.notes()[0])
    if kind in ("asset", "entry_layer") and (cand.meshes or kind == "asset"):
        result["grooms"] = _inspect_grooms(stage, hairs, crosstalk_samples, log)
        for rep in result["grooms"]:
            _groom_problems(rep, problems)
    for prim in furs:
        try:
            d = read_fur(prim)
        except InputError as exc:  # a recorded curve form its data contradicts
            _problem(problems, "error", str(prim.GetPath()), str(exc))
            continue
        fs = {"path": d["path"], "skin": d["skin_path"], "purpose": d["purpose"], "curve_type": d["curve_type"],
              "curve_form": d["curve_form"],
              "uniform_counts": bool(d["uniform"]), "proxy": None, "style_mesh": None, "skin_cell": None,
              "parts": d["parts"]}
        fs.update(fur_statistics(d["points"], d["widths"], d["guide_indices"], d["guide_weights"],
                                 d["guide_count"], d["ids"]))
        if not d["uniform"]:
            fs["hairs"] = int(d["counts"].size)
        if d["proxy"]:
            pp = stage.GetPrimAtPath(d["proxy"][0])
            n = _get(pp, "curveVertexCounts", np.zeros(0)) if pp else np.zeros(0)
            fs["proxy"] = {"path": d["proxy"][0], "hairs": int(n.size),
                           "purpose": str(pp.GetAttribute("purpose").Get()) if pp else None}
        sp, stris = read_style_mesh(stage, d["style_path"])
        if sp.shape[0]:
            fs["style_mesh"] = {"path": d["style_path"], "points": int(sp.shape[0]), "triangles": int(stris.shape[0]),
                                "edges": int(triangle_edges(stris).shape[0])}
        sk = stage.GetPrimAtPath(d["skin_path"]) if d["skin_path"] else None
        if sk:
            cell = skin_cell(stage, d["skin_path"], prim.GetName(), len(_get(sk, "points", np.zeros((0, 3)))))
            fs["skin_cell"] = {"points": int(cell.size), "without_guide": int((cell < 0).sum()),
                               "cells": int(np.unique(cell[cell >= 0]).size)}
        result["fur"].append(fs)
        _fur_problems(fs, problems)
    if kind == "fur_layer" and not furs:
        _problem(problems, "error", path, "the layer holds no fur prim")
    order = {"error": 0, "warning": 1, "info": 2}
    problems.sort(key=lambda p: order[p["severity"]])
    result["ok"] = not any(p["severity"] == "error" for p in problems)
    return result


def error_result(path, exc: FertilityError) -> dict:
    """The JSON printed for a path that cannot be inspected (exit code 2)."""
    from fertility_usd import __version__

    msg = " ".join(str(exc).split("\n"))
    return {"tool": "fertility-usd", "version": __version__, "path": os.path.abspath(os.fspath(path)),
            "kind": None, "up_axis": None, "candidates": None, "grooms": [], "fur": [], "ok": False, "error": msg,
            "problems": [{"severity": "error", "where": os.fspath(path), "message": msg}]}


def _fmt(x):
    return "-" if x is None else f"{x:.4g}"


def text_lines(r: dict) -> list[str]:
    """A few readable lines of an :func:`inspect_path` result."""
    lines = [f"{r['path']}: {r['kind'].replace('_', ' ')} (upAxis {r['up_axis']})"]
    c = r["candidates"] or {}
    if r["kind"] != "fur_layer":
        lines.append(f"  candidates: {len(c.get('meshes', []))} mesh(es), {len(c.get('curves', []))} guide prim(s)"
                     + (f", {len(c['outputs'])} prim(s) we wrote" if c.get("outputs") else ""))
    for g in r["grooms"]:
        gd, s, f = g["guides"], g["style_mesh"], g["fur"]
        lines.append(f"  groom {g['name']} ({g['source']}): skin {g['skin']['path']}, guides {', '.join(g['guide_prims'])}")
        sk = g["skin"].get("skel")
        if sk:
            span = sk["time_samples"]
            lines.append(f"    skin bound to the skeleton {sk['skeleton']}"
                         + (f", animation {sk['animation']}" if sk["animation"] else ", no animation (rest pose)")
                         + (f" ({span[0]:g}-{span[1]:g})" if span else "")
                         + ("; read skinned" if sk["posed"] else "; read at its bind pose"))
        lines.append(f"    guides: {gd['used']}/{gd['count']} used, {len(gd['dropped'])} dropped"
                     + "".join(f"; {d['index']}: {d['reason']}" for d in gd["dropped"][:3])
                     + (" ..." if len(gd["dropped"]) > 3 else ""))
        lines.append(f"    style mesh ({s['method']}): {s['triangles']} triangles, {s['edges']} edges, "
                     f"{s['components']} components, {s['guides_without_triangles']} guides without triangles, "
                     f"{len(s['islands_without_guides'])} islands without guides")
        if "cross_talk" in s:
            ct = s["cross_talk"]
            lines.append(f"    cross-talk: {100 * ct['share']:.1f}% ({ct['offenders']}/{ct['checked']} hairs checked)")
        if "seams" in s:
            se = s["seams"]
            lines.append(f"    seams: {100 * se['share']:.1f}% ({se['seams']}/{se['pairs']} close root pairs)")
        for m in g.get("maps", []):
            lines.append(f"    map {m['parameter']}: {m['file']} ({m['output']} of {m['channels']} channels, "
                         f"{m['size'][0]}x{m['size'][1]} {m['type']}"
                         + (f", tiles {', '.join(map(str, m['tiles']))}" if m["tiles"] else "")
                         + f"), values {_fmt(m['range'][0])}..{_fmt(m['range'][1])}"
                         + (f"; missing tiles {m['missing_tiles']}" if m.get("missing_tiles") else ""))
        density = f["density"] if isinstance(f["density"], str) else f"{f['density']:g}"
        lines.append(f"    fur: ~{f['expected_count']} hairs at density {density} "
                     f"(checked {f['count']}), length {_fmt(f['length']['median'])} median "
                     f"[{_fmt(f['length']['min'])}..{_fmt(f['length']['max'])}], width {_fmt(f['width']['median'])}")
    for fs in r["fur"]:
        w = fs["weights"]
        form = f", {fs['curve_form']}" if fs["curve_type"] == "cubic" else ""
        lines.append(f"  fur {fs['path']} ({fs['purpose']}, {fs['curve_type']}{form}): {fs['hairs']} hairs x "
                     f"{fs['points_per_curve']} points on {fs['skin'] or '?'}"
                     + (f"; proxy {fs['proxy']['path']} {fs['proxy']['hairs']} hairs" if fs["proxy"] else ""))
        if fs.get("parts"):
            pt = fs["parts"]
            sizes = pt["hairs"]
            lines.append(f"    parts: {pt['count']} ({pt['loaded']} loaded), at most {pt['hairs_per_part']} hairs each"
                         + (f"; {min(sizes)}..{max(sizes)} hairs per loaded part" if sizes else ""))
        lines.append(f"    length median {_fmt(fs['length']['median'])} [{_fmt(fs['length']['min'])}.."
                     f"{_fmt(fs['length']['max'])}], width median {_fmt(fs['width']['median'])} "
                     f"[{_fmt(fs['width']['min'])}..{_fmt(fs['width']['max'])}]")
        lines.append(f"    weights: {w['rows'] - w['not_summing_to_1'] - w['negative']}/{w['rows']} rows sane, "
                     f"{w['guides_used']} guides used"
                     + (f" of {fs['indices']['guide_count']}" if fs["indices"]["guide_count"] is not None else "")
                     + (f"; style mesh {fs['style_mesh']['triangles']} triangles" if fs["style_mesh"] else ""))
    if r["problems"]:
        lines.append("problems worth a look:")
        lines += [f"  {p['severity']}: {p['where']}: {p['message']}" for p in r["problems"]]
    else:
        lines.append("no problems found")
    return lines
