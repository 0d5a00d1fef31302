"""The main job: a USD asset in, a fur layer out. ``groom()`` is the one call a pipeline makes.

    from fertility_usd.pipeline import groom
    report = groom("asset.usda", "fur.usdc", density=2000, seed=7)

Steps (each timed in the report): read the skin and guides (``usd.read``), build the style mesh
(``core.style_mesh``), scatter the roots (``core.sampling``), compute the weights
(``core.weights``), run the GOP chain (``gops``), write the layers (``usd.write``).

Which grooms run: every ``FertilityGroom`` prim of the stage (``usd.schema``); with none, one
groom named ``Fur`` on the skin and guides given by ``skin=``/``guides=`` or, when the stage
holds exactly one mesh and one curves prim, those. Arguments override a groom's own values.
"""

from __future__ import annotations

import json
import os
import re
import sys
import time as _time
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor, wait
from dataclasses import dataclass, field, replace

import numpy as np

from fertility_usd import __version__
from fertility_usd import plan as plan_mod
from fertility_usd.core import native
from fertility_usd.core import curves as curves_mod
from fertility_usd.core import parts as parts_mod
from fertility_usd.core import sampling
from fertility_usd.core.skin import corner_values, interpolate_corners, triangle_bary_to_face_uv, triangulate
from fertility_usd.core.threads import leaving_a_core, run_blocks
from fertility_usd.core.topology import topology_counts, topology_note
from fertility_usd.errors import InputError, UsageError
from fertility_usd.gops import registry
from fertility_usd.gops.context import GroomContext
from fertility_usd.gops.fur import Fur
from fertility_usd.gops.mesh_style import GuideShapes
from fertility_usd.progress import Logger, step_timings

#: width of hairs when the groom has no Width operator, as a fraction of the guide spacing
DEFAULT_WIDTH_OF_SPACING = 0.02


@dataclass
class GroomRequest:
    """What one groom evaluates: the schema's ``GroomSpec`` fields, after overrides."""

    name: str
    skin: str
    guides: list
    density: float = 1000.0
    seed: int = 0
    points_per_curve: int = 0
    curve_type: str = "cubic"
    curve_form: str = "explicit"
    density_primvar: str = ""
    density_map: object = None                    # maps.texture.TextureSpec (fertility:density connected)
    density_scale: float = 1.0                    # multiplies a painted density (previews thin it)
    islands: str = "bald"
    method: str = "geodesic"
    gops: list = field(default_factory=list)      # [(gop name, params dict)]
    source: str = "flags"                         # "schema" (a FertilityGroom prim) or "flags"


def check_overrides(*, density=None, cvs=None, hairs_per_part=None) -> None:
    """Check the override values that need no asset (``--density``, ``--cvs``,
    ``--hairs-per-part``); UsageError."""
    if hairs_per_part is not None and int(hairs_per_part) < 1:
        raise UsageError(f"--hairs-per-part must be >= 1 hair; got {hairs_per_part}")
    if cvs is not None and int(cvs) < 2:
        raise UsageError(f"--cvs must be >= 2 points per curve; got {cvs}")
    if cvs is not None and int(cvs) > parts_mod.MAX_POINTS_PER_HAIR:
        raise UsageError(f"--cvs {int(cvs)} is over the {parts_mod.MAX_POINTS_PER_HAIR} points a hair may have "
                         f"(a part of fur holds at most {parts_mod.DEFAULT_POINTS_PER_PART} points and at least "
                         f"{parts_mod.MIN_HAIRS_PER_PART} hairs); give fewer points per curve")
    if density is not None and not (np.isfinite(float(density)) and float(density) > 0):
        raise UsageError(f"--density must be > 0 hairs per unit area; got {density}")


def _check_choice(name, value, valid):
    if value not in valid:
        raise UsageError(f"{name} must be one of {', '.join(valid)}; got {value!r}")


def _snake(name: str) -> str:
    return re.sub(r"(?<!^)(?=[A-Z])", "_", name).lower()


def _requests(stage, skin, guides, overrides) -> list[GroomRequest]:
    from fertility_usd.usd import read, schema

    specs = schema.read_grooms(stage)
    reqs = []
    if specs:
        for s in specs:
            # the schema spells parameters in camelCase (USD style), operators in snake_case
            gops = [(g.gop_name, {_snake(k): v for k, v in g.params.items()}) for g in s.gops if g.active]
            method = "geodesic"
            for name, params in gops:
                if name == "MeshStyle":
                    method = params.pop("method", "geodesic") or "geodesic"
                    params.pop("tolerance", None)
            name = s.output_name or s.name
            parent = (skin or s.skin).rsplit("/", 1)[0]
            if name == s.name and f"{parent}/{name}" == s.path:  # the groom sits beside its skin
                name = f"{s.name}Fur"
            reqs.append(GroomRequest(name=name, skin=skin or s.skin,
                                     guides=list(guides) if guides else list(s.guides), density=s.density,
                                     seed=s.seed, points_per_curve=s.points_per_curve, curve_type=s.curve_type,
                                     curve_form=s.curve_form, density_primvar=s.density_primvar,
                                     density_map=s.density_map, islands=s.islands_without_guides,
                                     method=method, gops=gops, source="schema"))
    else:
        skin_path, guide_paths = read.resolve_sources(stage, skin, guides)
        reqs.append(GroomRequest(name="Fur", skin=skin_path, guides=list(guide_paths),
                                 gops=[("MeshStyle", {})]))
    out = []
    for r in reqs:
        if overrides.get("density") is not None and r.density_map is not None:
            r = replace(r, density_map=None)  # the flag is a constant density: it overrides the map too
        r = replace(r, **{k: v for k, v in overrides.items() if v is not None})
        if not any(name == "MeshStyle" for name, _ in r.gops):
            r.gops.insert(0, ("MeshStyle", {}))  # a groom always starts from its guides
        out.append(r)
    return out


def _validate_request(r: GroomRequest):
    if not (np.isfinite(r.density) and r.density > 0):
        raise UsageError(f"groom {r.name!r}: density must be > 0 hairs per unit area; got {r.density!r}")
    if r.points_per_curve == 1 or r.points_per_curve < 0:
        raise UsageError(f"groom {r.name!r}: points per curve must be >= 2 (or 0: the guides' count); "
                         f"got {r.points_per_curve}")
    if r.points_per_curve > parts_mod.MAX_POINTS_PER_HAIR:
        raise UsageError(f"groom {r.name!r}: points per curve {r.points_per_curve} is over the "
                         f"{parts_mod.MAX_POINTS_PER_HAIR} points a hair may have (see --cvs)")
    _check_choice("curve type", r.curve_type, ("cubic", "linear"))
    _check_choice("curve form", r.curve_form, ("explicit", "pinned"))
    _check_choice("islands without guides", r.islands, ("bald", "nearest"))
    _check_choice("style mesh method", r.method, ("geodesic", "legacy"))
    for name, params in r.gops:
        registry.bind_params(name, params)  # unknown operator / parameter / range -> UsageError


def _raw(pv):
    """A primvar's values as read, not converted (``usd.read.PrimvarData.raw``)."""
    return getattr(pv, "raw", pv.values)


def _skin_primvar_corners(skin, src, name, components):
    pv = src.primvars.get(name)
    if pv is None:
        have = ", ".join(sorted(src.primvars)) or "(none)"
        raise InputError(f"{src.prim_path}: no primvar {name!r}; the skin has: {have}")
    if getattr(pv, "problem", None):
        raise InputError(f"{src.prim_path}: primvar {name!r}: {pv.problem}")
    # the values as read (float32 mostly): corner_values converts them, or its kernel reads them
    raw = _raw(pv)
    values = np.asarray(raw).reshape(len(raw), -1) if np.ndim(raw) else raw
    if components == 1:
        values = values[:, 0]
    else:
        values = values[:, :components]
    return corner_values(skin, values, pv.interpolation, pv.indices)


class _CornerPrimvars(Mapping):
    """The skin's scalar primvars at triangle corners, ``(T, 3)`` each, converted on first use.

    GOPs and density maps name only a few of a skin's primvars; converting every one up front
    cost a (T, 3) array per primvar per groom.
    """

    def __init__(self, skin, src):
        self._skin, self._src, self._done = skin, src, {}
        self._names = sorted(name for name, pv in src.primvars.items()
                             if np.ndim(_raw(pv)) == 1 or (np.ndim(_raw(pv)) == 2 and np.shape(_raw(pv))[1] == 1))

    def __getitem__(self, name):
        if name not in self._done:
            if name not in self._names:
                raise KeyError(name)
            self._done[name] = _skin_primvar_corners(self._skin, self._src, name, 1)
        return self._done[name]

    def __iter__(self):
        return iter(self._names)

    def __len__(self):
        return len(self._names)


def _uv_name(src):
    if "st" in src.primvars:
        return "st"
    for name, pv in sorted(src.primvars.items()):
        if str(pv.type_name).startswith("texCoord2"):
            return name
    return None


def request_maps(req: GroomRequest) -> list:
    """Every ``TextureSpec`` a request samples (density first, then operator parameters)."""
    from fertility_usd.gops.registry import MapRef, _primvar_ref

    specs = [req.density_map] if req.density_map is not None else []
    for _, params in req.gops:
        for v in params.values():
            ref = _primvar_ref(v)
            if isinstance(ref, MapRef) and ref.spec not in specs:
                specs.append(ref.spec)
    return specs


def _skin_maps(skin, src, textures):
    """The painted maps over this skin (``maps.field.SkinMaps``), its UV primvars converted to
    triangle corners by the same code as every other primvar."""
    from fertility_usd.maps.field import SkinMaps

    def corners(name):
        pv = src.primvars.get(name)
        if pv is None or np.ndim(_raw(pv)) != 2 or np.shape(_raw(pv))[1] < 2:
            raise KeyError(name)
        return _skin_primvar_corners(skin, src, name, 2)

    uv_names = sorted(n for n, p in src.primvars.items() if np.ndim(_raw(p)) == 2 and np.shape(_raw(p))[1] == 2)
    return SkinMaps(src.prim_path, corners, uv_names, textures)


def _shared_skin_maps(skin, src, textures, shared):
    """The run's one ``SkinMaps`` of this skin (its UV corners converted once, whether the plan
    or the binding asks first); a new one without ``shared``."""
    if shared is None:
        return _skin_maps(skin, src, textures)
    entries = shared.setdefault("skin_maps", [])
    for s_src, s_skin, maps in entries:
        if s_src is src and s_skin is skin:
            return maps
    maps = _skin_maps(skin, src, textures)
    entries.append((src, skin, maps))
    return maps


def open_skin_maps(req: GroomRequest, skin, src):
    """The request's maps over ``skin`` read anew (a cache of their own): what a session takes
    when a map's file was saved again."""
    return _open_skin_maps(req, skin, src, None)


def _open_skin_maps(req: GroomRequest, skin, src, shared):
    """The request's maps over ``skin``, every file, channel and UV checked and the tiles under
    the skin read (run beside the style mesh: OpenImageIO decodes without the GIL)."""
    specs = request_maps(req)
    if not specs:
        return None
    from fertility_usd.maps.texture import TextureCache

    textures = shared.setdefault("textures", TextureCache()) if shared is not None else TextureCache()
    maps = _shared_skin_maps(skin, src, textures, shared)
    for spec in specs:
        maps.field(spec)
    for spec in specs:
        maps.field(spec).prefetch()
    return maps


@dataclass(eq=False)
class _Beside:
    """What :func:`bind_setup` makes beside the style mesh (none of it depends on the guides)."""

    maps: object = None
    counts: np.ndarray = None      # (T,) hairs per triangle, before bald islands are taken out
    plan: object = None            # the part plan of ``counts`` (valid when no island is bald)
    first_roots: object = None     # part 0's roots under ``plan`` (a groom of one part)
    first_normals: np.ndarray = None  # (H, 3) the skin's smooth normals at ``first_roots``
    painted: object = None         # a painted density's roots (without a density primvar)
    points_buffer: tuple = None    # ``usd.write.layer_points_buffer`` for ``first_roots`` (when asked)


def _plan_parts(skin, counts, hairs_per_part):
    """``core.parts.plan_parts`` of a skin's hair counts. A triangle's first corner stands for
    it (a third of a centroid's gathers: the parts' runs are the same blocks of skin), gathered
    only for a groom of several parts."""
    return parts_mod.plan_parts(lambda: skin.points[skin.triangles[:, 0]], counts, hairs_per_part)


def _beside_style(req: GroomRequest, skin, src, shared, hairs_per_part, C, layer_buffer=False) -> _Beside:
    """The maps, a painted density's roots, and for a plain density the hair counts, the part
    plan and a one-part groom's roots and their smooth normals, on another thread while the style mesh's colouring
    runs (its Dijkstra holds one core and no GIL; :func:`build_groom_style` starts this then, or at once when
    painted maps must be decoded); the skin's face normals are cached for the growth. Anything that
    fails here is left to the step after the style mesh, which makes it again and raises in
    its usual place. ``layer_buffer``: also the layer's points buffer for those roots
    (``usd.write.layer_points_buffer``, ``C`` points a hair), whose zero-fill holds the GIL for
    ~0.05 s on 1M hairs: here it costs the search nothing, after the weights it was the main
    thread's."""
    out = _Beside(maps=_open_skin_maps(req, skin, src, shared))
    if req.density_map is not None and not req.density_primvar:
        try:  # the scatter needs the density map alone, not the guides
            out.painted = _painted_roots(skin, req, out.maps.field(req.density_map), None)
        except Exception:  # noqa: BLE001 - made again (and raised) after the style mesh
            out.painted = None
        return out
    if req.density_map is not None or req.density_primvar:
        return out
    try:
        counts = sampling.triangle_counts(skin, req.density, req.seed, None)
        sampling.check_id_range(skin, counts, req.density)
        n = parts_mod.default_hairs_per_part(C) if hairs_per_part is None else int(hairs_per_part)
        if n <= 0:
            n = max(int(counts.sum()), 1)
        plan = _plan_parts(skin, counts, n)
        first = normals = None
        if plan.n_parts == 1:
            tri, j = parts_mod.part_hairs(plan, 0)
            first = sampling.roots_at(skin, req.seed, tri, j)
            normals = skin.smooth_normals_at(first.tri, first.bary)
        skin.face_normals()
        if layer_buffer and first is not None and first.count:
            from fertility_usd.usd import write

            out.points_buffer = write.layer_points_buffer(first.count, C, req.curve_type, req.curve_form)
    except Exception:  # noqa: BLE001 - made again (and raised) after the style mesh
        return out
    out.counts, out.plan, out.first_roots, out.first_normals = counts, plan, first, normals
    return out


@dataclass(eq=False)
class Binding:
    """Everything a groom computes once, at the pose it was read at (the rest pose).

    Later frames reuse it: roots stay on the same triangles with the same barycentrics and the
    same guides and weights; only positions, normals and guide shapes change.
    """

    request: GroomRequest
    src: object                 # usd.read.SkinSource
    guide_src: object           # usd.read.GuideSource
    skin: object                # core.skin.Skin at rest
    style: object               # core.style_mesh.StyleMesh
    roots: sampling.Roots       # fur roots (bald islands already removed)
    guide_indices: np.ndarray   # (H, 3)
    guide_weights: np.ndarray   # (H, 3)
    guide_counts: np.ndarray    # (G,) points per guide as read
    points_per_curve: int
    dropped: list
    bald: int
    primvars: dict              # skin primvars at triangle corners, name -> (T, 3)
    notes: list
    timings: dict
    root_points: np.ndarray = None  # (H, 3) the roots on the rest skin (the weights evaluate them)
    guide_bases: list = None        # [core.curves.CurveBasis] of the guide prims (None: all linear)
    guide_basis_of_curve: np.ndarray = None  # (G,) index into guide_bases
    maps: object = None             # maps.field.SkinMaps: the painted maps over this skin (None: none used)
    #: ``(roots, (H, 3) normals)``: the rest skin's smooth normals at those very roots, made
    #: already (beside the style mesh); used only while ``roots`` is that object
    root_normals: tuple = None


def guide_shapes(binding: Binding, skin, guide_points, previous: GuideShapes | None = None) -> GuideShapes:
    """Guide offsets resampled to the fur's point count, and the skin normal at each root.

    Each guide is the curve its prim's type / basis / wrap define (``core.curves``), resampled by
    arc length: the same evaluation at bind time and for every frame of time-sampled guides.
    ``previous``: the shapes before an edit of the guides (linear ones): the leading guides whose
    points, and every point before them, are the same bits keep their rows (the resample sums
    arc lengths over all the guides in order, so a guide's values depend on those before it).
    """
    style = binding.style
    counts = binding.guide_counts
    n_guides = counts.size
    C = binding.points_per_curve
    shapes = np.zeros((n_guides, C, 3))
    ok_rows = np.flatnonzero(style.used)
    safe = np.where(np.isfinite(guide_points), guide_points, 0.0)
    bases = binding.guide_bases
    source = None
    if bases is None or not any(f.cubic for f in bases):
        point_used = np.repeat(style.used, counts)  # linear guides: the same call, the same bytes
        flat, flat_counts = safe[point_used], counts[ok_rows]
        source = (flat, flat_counts, ok_rows)
        keep = _same_leading_guides(previous, flat, flat_counts, C)
        if keep:  # the kept rows' offsets are put in below
            shapes[ok_rows[keep:]] = curves_mod.resample(curves_mod.CurveSet(flat, flat_counts), C,
                                                         rows=np.arange(keep, ok_rows.size))
        else:
            shapes[ok_rows] = curves_mod.resample(curves_mod.CurveSet(flat, flat_counts), C)
    else:
        shapes[ok_rows] = curves_mod.resample_bases(curves_mod.CurveSet(safe, counts), bases,
                                                    binding.guide_basis_of_curve, C, rows=ok_rows)
    normals = np.zeros((n_guides, 3))
    normals[ok_rows] = skin.smooth_normals_at(style.root_tri[ok_rows], style.root_bary[ok_rows])
    offsets = shapes - shapes[:, :1, :]
    if source is not None and keep:
        offsets[ok_rows[:keep]] = previous.offsets[previous.source[2][:keep]]
    return GuideShapes(offsets=offsets, normals=normals, source=source)


def _same_leading_guides(previous, flat, counts, C) -> int:
    """How many leading rows of a linear guide resample may be taken from ``previous``: the
    guides before the first point or count that differs (bitwise)."""
    if previous is None or previous.source is None or previous.offsets.shape[1:] != (C, 3):
        return 0
    pf, pc, _ = previous.source
    m = min(pf.shape[0], flat.shape[0])
    differ = np.flatnonzero(np.any(pf[:m].view(np.uint64) != flat[:m].view(np.uint64), axis=1))
    first_point = int(differ[0]) if differ.size else m
    k = min(pc.size, counts.size)
    same_count = np.flatnonzero(pc[:k] != counts[:k])
    q = int(same_count[0]) if same_count.size else k
    ends = np.cumsum(counts[:q])
    return int(np.searchsorted(ends, first_point, side="right"))


def _usable_guides(curves, bases, basis_of_curve):
    """``(usable (G,), reasons)``: ``core.curves.validate_guides`` plus USD's vertex-count rules
    for cubic guides (a bezier guide of 5 points is no curve); one reason per guide."""
    usable, reasons = curves_mod.validate_guides(curves)
    flagged = {i for i, _ in reasons}
    for f, basis in enumerate(bases):
        if not basis.cubic:
            continue
        rows = np.flatnonzero(basis_of_curve == f)
        ok, why = curves_mod.cubic_count_problems(curves.counts[rows], basis)
        usable[rows[~ok]] = False
        reasons += [(int(rows[i]), r) for i, r in why if int(rows[i]) not in flagged]
    reasons.sort(key=lambda r: r[0])
    return usable, reasons


def guide_starts(curves, bases, basis_of_curve) -> np.ndarray:
    """``(G, 3)`` where each guide's curve starts: its root (NaN for a guide without points)."""
    roots = np.full((curves.n_curves, 3), np.nan)
    has_points = curves.counts > 0
    roots[has_points] = curves.points[curves.offsets[has_points]]
    for f, basis in enumerate(bases):
        rows = np.flatnonzero(basis_of_curve == f)
        if basis.cubic and rows.size:
            roots[rows] = curves_mod.start_points(curves_mod.subset(curves, rows), basis)
    return roots


def read_sources(stage, req: GroomRequest, *, time=None, rest_primvar=False, log=None, bind_pose=None):
    """Read one groom's skin and guides: ``(SkinSource, GuideSource, Skin, CurveSet, notes)``
    (``bind_pose``: as :func:`bind_setup` takes it)."""
    from fertility_usd.usd import read

    log = log or (lambda m: None)
    bind_pose = rest_primvar if bind_pose is None else bool(bind_pose)
    src = read.read_skin(stage, req.skin, time, rest_primvar=rest_primvar, bind_pose=bind_pose)
    gsrc = read.read_guides(stage, req.guides, time, bind_pose=bind_pose)
    notes = [n for n in (src.time_note, gsrc.time_note) if n]
    for n in notes:
        log(n)
    skin = triangulate(src.points, src.face_counts, src.face_indices, src.hole_indices,
                       left_handed=src.world_left_handed, name=src.prim_path)
    return src, gsrc, skin, curves_mod.CurveSet(gsrc.points, gsrc.counts), notes


def build_groom_style(skin, guide_curves, method, bases, basis_of_curve, *, log=None, previous=None, guide_map=None,
                      topology=True, beside=None, beside_early=True):
    """The style mesh of ``guide_curves`` on ``skin``: ``(StyleMesh, usable (G,), curve_reasons, beside)``.

    ``bases``, ``basis_of_curve``: ``GuideSource.curve_bases()``. ``previous``, ``guide_map``:
    see :func:`core.style_mesh.build_style_mesh` (the same result, coloured locally).
    ``topology=False`` skips the skin's topology note (already logged). ``beside``: a function
    run on another thread meanwhile; its finished Future is returned (None without one).
    ``beside_early=False``: the topology note then ``beside`` run one after the other on one
    thread, from the moment the skin's edge graph started by
    :func:`core.style_mesh.start_skin_graph` is done (they would slow it), else from the
    colouring on (the colouring holds one core and no GIL). True: at once (a painted map's
    texture decode is long: it should start first).
    """
    log = log or (lambda m: None)
    usable, curve_reasons = _usable_guides(guide_curves, bases, basis_of_curve)
    roots = guide_starts(guide_curves, bases, basis_of_curve)
    roots[~usable] = np.nan
    # degenerate / duplicate / non-manifold / inconsistent-winding counts (sorts, which
    # release the GIL) beside the style mesh, whose Dijkstra holds it: ~0.1 s on 1M triangles.
    # The counts and the style mesh's own edge graph sort the same half-edges: once, shared
    if (topology and method == "geodesic" and "_edge_graph" not in skin.__dict__ and "topology" not in skin._cache
            and "_graph_started" not in skin.__dict__):  # start_skin_graph announced it already
        from fertility_usd.core.graph import share_half_edges

        share_half_edges(skin)
    from fertility_usd.core.style_mesh import build_style_mesh, started_skin_graph  # scipy: once the plan fits

    graph_future = started_skin_graph(skin) if method == "geodesic" and not beside_early else None
    started = {}
    with ThreadPoolExecutor(max_workers=2 if beside_early else 1) as pool:
        def start(after=None):
            if not started:
                # one core is the colouring's (or the snap's): the work beside it leaves that
                # core alone (its blocks on every core would take the other's time slices)
                started["counting"] = pool.submit(_after, after, topology_note, skin) if topology else None
                started["other"] = pool.submit(_after, after, beside) if beside is not None else None

        if beside_early:
            start()
        elif graph_future is not None:
            # the graph's thread ends while this one still snaps the roots: its core is free
            # from then on, not from the colouring on (1M triangles: ~0.1 s sooner)
            start(after=graph_future)
        try:
            style = build_style_mesh(skin, roots, method=method, previous=previous, guide_map=guide_map,
                                     before_colour=start)
            start()  # a build that ended before its colouring
        finally:
            counting, other = started.get("counting"), started.get("other")
            note = counting.result() if counting is not None else None
            if other is not None:
                other.exception()  # wait; its error, if any, is the caller's to raise
    if note:  # proceed, and say so
        log(note)
    return style, usable, curve_reasons, other


def _after(future, fn, *args):
    """``fn(*args)`` on one worker (:func:`core.threads.leaving_a_core`) once ``future`` (if
    any) is done, whatever its outcome: its failure is its waiter's to raise."""
    if future is not None:
        wait([future])
    return leaving_a_core(fn, *args)


def dropped_guides(req: GroomRequest, gsrc, style, curve_reasons) -> list:
    """The report's ``dropped`` entries; InputError when no guide at all is usable."""
    dropped = [{"index": i, "reason": reason} for i, reason in curve_reasons]
    curve_bad = {i for i, _ in curve_reasons}
    dropped += [{"index": d.index, "reason": f"{d.reason}: {d.detail}"} for d in style.dropped
                if d.index not in curve_bad]
    dropped.sort(key=lambda d: d["index"])
    for d in dropped:
        d["prim"] = gsrc.prim_paths[int(gsrc.prim_of_curve[d["index"]])]
        d["curve"] = int(gsrc.curve_in_prim[d["index"]])
    if not style.used.any():
        first = dropped[0] if dropped else {"index": "-", "reason": "no guides"}
        raise InputError(f"groom {req.name!r}: no usable guide among {style.used.size} on {', '.join(req.guides)} "
                         f"(guide {first['index']}: {first['reason']})")
    return dropped


def bind_weights(style, skin, roots_s: sampling.Roots, islands: str):
    """Weights of every root: ``(roots kept, guide_indices, guide_weights, root_points, bald count)``.

    Roots on an island without guides are taken out (``islands="bald"``).
    """
    from fertility_usd.core.weights import interpolation_weights  # scipy: imported once the plan fits

    root_points = np.empty((roots_s.count, 3))
    gi, gw = interpolation_weights(style, skin, roots_s.tri, roots_s.bary, islands=islands,
                                   points_out=root_points)
    keep = gi[:, 0] >= 0
    bald = int((~keep).sum())
    if bald:
        roots_s = sampling.Roots(roots_s.ids[keep], roots_s.tri[keep], roots_s.bary[keep])
        gi, gw, root_points = gi[keep], gw[keep], root_points[keep]
    return roots_s, gi, gw, root_points, bald


def fur_points_per_curve(req: GroomRequest, guide_counts, style) -> int:
    """Points per hair: the request's, or the most points of any used guide (at least 2)."""
    C = int(req.points_per_curve) or int(np.max(guide_counts[style.used]))
    return max(C, 2)


def _density_map(req: GroomRequest, skin, src, primvars):
    """``(T, 3)`` corner values of the groom's ``densityPrimvar`` (None without one)."""
    if not req.density_primvar:
        return None
    name = req.density_primvar  # a missing or non-scalar one gets its InputError from the reader
    return primvars[name] if name in primvars else _skin_primvar_corners(skin, src, name, 1)


def bald_triangles(skin, style, req: GroomRequest):
    """``(T,)`` bool: triangles none of whose corners is in a guide's cell, on an island without
    guides (their hairs would find no guide: the weights' own test), so never given hairs under
    ``islands == "bald"``; None when there are none (or the method keeps them)."""
    no_cell = np.asarray(style.vertex_cell) < 0
    if req.islands != "bald" or req.method == "legacy" or not no_cell.any():
        return None
    tris = skin.triangles
    bald_tri = no_cell[tris[:, 0]] & no_cell[tris[:, 1]] & no_cell[tris[:, 2]]
    return bald_tri if bald_tri.any() else None


@dataclass(eq=False)
class GroomSources:
    """What a groom reads before any work: the skin (triangulated) and the guides."""

    src: object                 # usd.read.SkinSource
    gsrc: object                # usd.read.GuideSource
    skin: object                # core.skin.Skin
    guide_curves: object        # core.curves.CurveSet
    notes: list
    bases: list                 # the guides' curve bases (GuideSource.curve_bases)
    basis_of_curve: np.ndarray  # (G,) index into bases
    usable: np.ndarray          # (G,) bool: guides that pass the curve checks
    curve_reasons: list


def read_groom_sources(stage, req: GroomRequest, *, time=None, log=None, rest_primvar=False,
                       shared=None, bind_pose=None, start_graph=False) -> GroomSources:
    """Read and triangulate one groom's skin and read its guides, cached in ``shared`` (the
    plan reads first, the binding reuses it). ``bind_pose``: see :func:`bind_setup`.
    ``start_graph``: start the skin's edge graph for a geodesic style mesh at once, on another
    thread (:func:`core.style_mesh.start_skin_graph`), for a caller that builds one next."""
    bind_pose = rest_primvar if bind_pose is None else bool(bind_pose)
    key = ("read", req.skin, tuple(req.guides), time, rest_primvar, bind_pose)
    if shared is not None and key in shared:
        return shared[key]
    src, gsrc, skin, guide_curves, notes = read_sources(stage, req, time=time, rest_primvar=rest_primvar, log=log,
                                                        bind_pose=bind_pose)
    if start_graph and req.method == "geodesic":
        # it depends on the triangles alone and takes ~0.2 s on a 1M-triangle skin: begun here it
        # runs while the guides are checked and the run planned, and the style mesh finds it made
        from fertility_usd.core.style_mesh import start_skin_graph

        start_skin_graph(skin, share_with_topology=True)
    bases, basis_of_curve = gsrc.curve_bases()
    usable, curve_reasons = _usable_guides(guide_curves, bases, basis_of_curve)
    out = GroomSources(src, gsrc, skin, guide_curves, notes, bases, basis_of_curve, usable, curve_reasons)
    if shared is not None:
        shared[key] = out
    return out


def plan_request(req: GroomRequest, sources: GroomSources, *, threads=None, skin_shared=False, shared=None,
                 hairs_per_part=None) -> plan_mod.GroomPlan:
    """The memory estimate of one groom from its read sources (no hair is placed).

    A painted density is planned at its map's bound (the most hairs per unit area it gives):
    an upper bound, high for a mostly dark map. The per-hair terms count one part
    (``hairs_per_part`` as :func:`bind_setup` takes it: its default for the points per hair).
    """
    from fertility_usd.core.threads import worker_count

    skin, src = sources.skin, sources.src
    area = skin.triangle_areas()
    total = float(area.sum())
    map_mean = 1.0
    if req.density_primvar:
        tm = sampling._triangle_map(skin, _skin_primvar_corners(skin, src, req.density_primvar, 1))
        map_mean = float((area * tm).sum() / total) if total > 0 else 0.0
    density = req.density
    if getattr(req, "density_map", None) is not None:
        from fertility_usd.maps.texture import TextureCache

        textures = shared.setdefault("textures", TextureCache()) if shared is not None else TextureCache()
        if req.density_map.udim:   # the tiles under the skin: its UVs (converted once for the run)
            bound = _shared_skin_maps(skin, src, textures, shared).field(req.density_map).bound()
        else:                      # no UV needed: the texture's own bound (see Texture.bound)
            bound = textures.get(req.density_map).bound()
        density = req.density_scale * bound
    hairs = plan_mod.expected_hairs(total, density, map_mean)
    counts = sources.guide_curves.counts[sources.usable]
    C = int(req.points_per_curve) or (int(counts.max()) if counts.size else 2)
    C = max(C, 2)
    if C > parts_mod.MAX_POINTS_PER_HAIR:  # the guides' own count (the request's is checked already)
        g = int(np.flatnonzero(sources.usable)[int(np.argmax(counts))])
        raise UsageError(f"groom {req.name!r}: guide {g} of {', '.join(req.guides)} has {C} points, over the "
                         f"{parts_mod.MAX_POINTS_PER_HAIR} points a hair may have; give the fur fewer points "
                         f"per curve (--cvs, or fertility:pointsPerCurve on the groom)")
    phantoms = curves_mod.BSPLINE_PHANTOMS if req.curve_type == "cubic" and req.curve_form == "explicit" else 0
    part = parts_mod.default_hairs_per_part(C) if hairs_per_part is None else int(hairs_per_part)
    return plan_mod.plan_groom(req.name, hairs=hairs, points_per_curve=C, triangles=skin.n_triangles,
                               gops=req.gops, area=total, threads=threads or worker_count(),
                               skin_shared=skin_shared, layer_points=C + 2 * phantoms,
                               part_hairs=part if part > 0 else None)


def plan_run(stage, requests, *, time=None, log=None, rest_primvar=False, shared=None, max_memory=None,
             what="groom", hairs_per_part=None, bind_pose=None, start_graphs=False) -> plan_mod.RunPlan:
    """The memory plan of grooming ``requests`` (part by part, one part's hairs alive at a time).

    Reads every groom's skin and guides (into ``shared``, for the binding to reuse); places no
    hair. ``max_memory``: see :func:`groom`. ``start_graphs``: a caller about to build the
    style meshes starts each skin's edge graph as soon as it is read (see
    :func:`read_groom_sources`); it is the skin's size, not the groom's, that it allocates.
    """
    seen = set()  # grooms on one skin and guides build one style mesh
    plans = []
    for r in requests:
        sources = read_groom_sources(stage, r, time=time, log=log, rest_primvar=rest_primvar, shared=shared,
                                     bind_pose=bind_pose, start_graph=start_graphs)
        key = (r.skin, tuple(r.guides), r.method)
        plans.append(plan_request(r, sources, skin_shared=key in seen, shared=shared, hairs_per_part=hairs_per_part))
        seen.add(key)
    return plan_mod.RunPlan(plans, held_bytes=plan_mod.current_rss(), budget=plan_mod.memory_budget(max_memory),
                            what=what)


@dataclass(eq=False)
class GroomSetup:
    """A groom bound except for its hairs: read, style mesh, hair counts and the part plan.

    Per-hair data (roots, weights) is made part by part (:func:`bind_part`), so a groom of any
    size holds one part's hairs at a time. ``counts (T,)``: hairs of every triangle (zero on
    triangles of islands without guides when ``islands == "bald"``: ``bald_triangles_hairs``
    hairs left out); ``plan``: ``core.parts.PartPlan``.
    """

    request: GroomRequest
    src: object
    guide_src: object
    skin: object
    style: object
    guide_counts: np.ndarray
    points_per_curve: int
    dropped: list
    primvars: dict
    notes: list
    timings: dict
    counts: np.ndarray
    plan: object
    bald_planned: int = 0
    guide_bases: list = None        # as Binding's
    guide_basis_of_curve: np.ndarray = None
    maps: object = None             # as Binding's
    painted: object = None          # under a painted density: every root, by (triangle, j)
    painted_start: np.ndarray = None  # (T + 1,) first row of each triangle in ``painted``
    counts_all: np.ndarray = None   # one part only: ``counts`` and ``painted`` with the bald
    painted_all: object = None      # triangles' hairs kept (:func:`sampled_roots`)
    first_roots: object = None      # part 0's roots, made beside the style mesh (taken once)
    first_normals: np.ndarray = None  # and the skin's smooth normals at them
    points_buffer: tuple = None     # and the layer's points buffer for them (taken once; see _beside_style)

    @property
    def n_parts(self) -> int:
        return self.plan.n_parts


def bind_setup(stage, req: GroomRequest, *, time=None, log=None, rest_primvar=False, shared=None,
               hairs_per_part=None, bind_pose=None, layer_buffer=False) -> GroomSetup:
    """Read one groom, build its style mesh, count its hairs and plan its parts.

    ``rest_primvar``: bind on the skin's ``primvars:rest`` / ``primvars:pref`` when it has one.
    ``bind_pose`` (default: ``rest_primvar``): a skin and guides bound to a skeleton are read at
    their bind pose (unskinned) rather than skinned at ``time``.
    ``shared``: a dict kept across the grooms of one run; grooms on the same skin and guides
    (body fur and undercoat, say) then read them and build the style mesh once.
    ``hairs_per_part``: at most this many hairs per part (default:
    ``core.parts.default_hairs_per_part``; ``0``: one part).
    """
    log = log or (lambda m: None)
    timings = step_timings(log)  # a Logger hears of each finished step
    clock = _time.perf_counter
    bind_pose = rest_primvar if bind_pose is None else bool(bind_pose)
    key = (req.skin, tuple(req.guides), req.method, time, rest_primvar, bind_pose)
    t = clock()
    opening = None
    if shared is not None and key in shared:
        src, gsrc, skin, guide_curves, usable, curve_reasons, style, notes, bases, basis_of_curve = shared[key]
        timings["read"] = clock() - t
        timings["style_mesh"] = 0.0
    else:
        # the plan read the skin and guides already (read_groom_sources keeps them in shared)
        was_read = shared is not None and ("read", req.skin, tuple(req.guides), time, rest_primvar, bind_pose) in shared
        so = read_groom_sources(stage, req, time=time, log=log, rest_primvar=rest_primvar, shared=shared,
                                bind_pose=bind_pose)
        src, gsrc, skin, guide_curves, notes = so.src, so.gsrc, so.skin, so.guide_curves, so.notes
        bases, basis_of_curve = so.bases, so.basis_of_curve
        timings["read"] = 0.0 if was_read else clock() - t
        t = clock()
        # the maps' textures are read beside the style mesh (OpenImageIO decodes without the GIL),
        # and the hair counts and part plan made there
        usable_counts = guide_curves.counts[so.usable]
        C_guess = max(int(req.points_per_curve) or (int(usable_counts.max()) if usable_counts.size else 2), 2)
        style, usable, curve_reasons, opening = build_groom_style(
            skin, guide_curves, req.method, bases, basis_of_curve, log=log,
            beside=lambda: _beside_style(req, skin, src, shared, hairs_per_part, C_guess, layer_buffer),
            beside_early=bool(request_maps(req)))
        if shared is not None:
            shared[key] = (src, gsrc, skin, guide_curves, usable, curve_reasons, style, notes, bases, basis_of_curve)
    dropped = dropped_guides(req, gsrc, style, curve_reasons)
    if "style_mesh" not in timings:
        timings["style_mesh"] = clock() - t

    t = clock()
    primvars = _CornerPrimvars(skin, src)
    pre = opening.result() if opening is not None else _Beside(maps=_open_skin_maps(req, skin, src, shared))
    maps = pre.maps
    density_map = _density_map(req, skin, src, primvars)
    painted = None
    if pre.counts is not None:
        counts = pre.counts
    elif req.density_map is not None:
        # a painted density: the field sets each triangle's count from its candidates, so the
        # groom's roots are made at once (40 bytes a hair), in (triangle, sample index) order:
        # the parts take their runs of them (a part's (t, rank) is one row)
        painted = pre.painted if pre.painted is not None and density_map is None else \
            _painted_roots(skin, req, maps.field(req.density_map), density_map)
        counts = np.bincount(painted.tri, minlength=skin.n_triangles).astype(np.int64)
    else:
        counts = sampling.triangle_counts(skin, req.density, req.seed, density_map)
        sampling.check_id_range(skin, counts, req.density)
    if maps is not None:
        maps.forget_roots()
    counts_all, painted_all = counts, painted
    bald_planned = 0
    bald_tri = bald_triangles(skin, style, req)
    if bald_tri is not None:
        # hairs on an island without guides would find no guide, so they are never made
        bald_planned = int(counts[bald_tri].sum())
        counts = np.where(bald_tri, 0, counts)
        if painted is not None:
            keep = ~bald_tri[painted.tri]
            painted = sampling.Roots(painted.ids[keep], painted.tri[keep], painted.bary[keep])
    painted_start = None
    if painted is not None:
        painted_start = np.zeros(skin.n_triangles + 1, np.int64)
        np.cumsum(counts, out=painted_start[1:])
    C = max(int(req.points_per_curve) or int(np.max(guide_curves.counts[style.used])), 2)
    n = parts_mod.default_hairs_per_part(C) if hairs_per_part is None else int(hairs_per_part)
    if n <= 0:
        n = max(int(counts.sum()), 1)
    first_roots = first_normals = points_buffer = None
    if pre.plan is not None and bald_tri is None and pre.plan.hairs_per_part == n:
        # made beside the style mesh, for these counts
        plan, first_roots, first_normals = pre.plan, pre.first_roots, pre.first_normals
        points_buffer = pre.points_buffer
    else:
        plan = _plan_parts(skin, counts, n)
    if plan.n_parts > 1:  # kept for a groom of one part only (a GroomSession's edits)
        counts_all = painted_all = None
    timings["roots"] = clock() - t
    return GroomSetup(request=req, src=src, guide_src=gsrc, skin=skin, style=style, guide_counts=guide_curves.counts,
                      points_per_curve=C, dropped=dropped, primvars=primvars, notes=notes, timings=timings,
                      counts=counts, plan=plan, bald_planned=bald_planned, guide_bases=bases,
                      guide_basis_of_curve=basis_of_curve, maps=maps, painted=painted, painted_start=painted_start,
                      counts_all=counts_all, painted_all=painted_all, first_roots=first_roots,
                      first_normals=first_normals, points_buffer=points_buffer)


def part_roots(setup: GroomSetup, p: int) -> sampling.Roots:
    """The roots of part ``p`` in the part's order (the painted ones under a painted density)."""
    if p == 0 and setup.first_roots is not None:
        roots, setup.first_roots = setup.first_roots, None   # one holder: freed with the part
        return roots
    tri, j = parts_mod.part_hairs(setup.plan, p)
    if setup.painted is not None:  # (triangle, rank among its hairs): one row of the painted roots
        rows = setup.painted_start[tri] + j
        return sampling.Roots(setup.painted.ids[rows], setup.painted.tri[rows], setup.painted.bary[rows])
    return sampling.roots_at(setup.skin, setup.request.seed, tri, j)


def sampled_roots(setup: GroomSetup) -> sampling.Roots:
    """Every root of a groom of one part in its order, bald islands' included: what the part's
    roots are under any style mesh of the same skin (the bald triangles depend on the guides)."""
    if setup.counts_all is None:
        raise ValueError("sampled_roots: the groom is in several parts")
    if setup.painted_all is not None:
        return setup.painted_all
    counts = setup.counts_all
    tri = np.repeat(np.arange(counts.size, dtype=np.int64), counts)
    start = np.zeros(counts.size + 1, np.int64)
    np.cumsum(counts, out=start[1:])
    j = np.arange(int(start[-1]), dtype=np.int64) - start[tri]
    return sampling.roots_at(setup.skin, setup.request.seed, tri, j)


def bind_part(setup: GroomSetup, p: int, *, timings: dict | None = None) -> Binding:
    """Roots and weights of part ``p`` of ``setup``: a :class:`Binding` of that part's hairs."""
    clock = _time.perf_counter
    t = clock()
    req, skin, style = setup.request, setup.skin, setup.style
    normals = None
    if p == 0 and setup.first_roots is not None:
        normals, setup.first_normals = setup.first_normals, None
    roots_s = part_roots(setup, p)
    t_roots = clock() - t
    t = clock()
    roots_s, gi, gw, root_points, bald = bind_weights(style, skin, roots_s, req.islands)
    if bald:  # roots taken out: the normals made for every root no longer line up
        normals = None
    t_weights = clock() - t
    if timings is not None:
        timings["roots"] = timings.get("roots", 0.0) + t_roots
        timings["weights"] = timings.get("weights", 0.0) + t_weights
    return Binding(request=req, src=setup.src, guide_src=setup.guide_src, skin=skin, style=style, roots=roots_s,
                   guide_indices=gi, guide_weights=gw, root_points=root_points, guide_counts=setup.guide_counts,
                   points_per_curve=setup.points_per_curve, dropped=setup.dropped, bald=bald,
                   primvars=setup.primvars, notes=setup.notes, timings=dict(setup.timings, roots=t_roots, weights=t_weights),
                   guide_bases=setup.guide_bases, guide_basis_of_curve=setup.guide_basis_of_curve, maps=setup.maps,
                   root_normals=None if normals is None else (roots_s, normals))


def _painted_roots(skin, req: GroomRequest, mf, density_map):
    """Roots under a painted density (``fertility:density`` connected): the map's value is the
    density, in hairs per unit area; a ``densityPrimvar`` (``(T, 3)`` corner values, checked as
    without a map) multiplies it, interpolated at each point."""
    if density_map is None:
        return sampling.sample_roots_field(skin, req.density_scale, req.seed, mf.at, mf.bound(), order="triangle")
    corners = np.asarray(density_map, np.float64)
    sampling._triangle_map(skin, corners)  # finite, >= 0, the right shape

    def field(tri, bary):
        return mf.at(tri, bary) * np.einsum("qk,qk->q", corners[tri], bary)

    return sampling.sample_roots_field(skin, req.density_scale, req.seed, field,
                                       mf.bound() * float(corners.max(initial=0.0)), order="triangle")


def bind_groom(stage, req: GroomRequest, *, time=None, log=None, rest_primvar=False, shared=None,
               bind_pose=None) -> Binding:
    """Read one groom and bind all its hairs at once: style mesh, roots, weights.

    The hairs come in part order (``core.parts``) as one part. ``rest_primvar`` and ``shared``
    as in :func:`bind_setup`. A groom of many millions of hairs is better bound part by part
    (:func:`bind_setup` + :func:`bind_part`).
    """
    setup = bind_setup(stage, req, time=time, log=log, rest_primvar=rest_primvar, shared=shared, hairs_per_part=0,
                       bind_pose=bind_pose)
    binding = bind_part(setup, 0)
    binding.timings["roots"] += setup.timings["roots"]
    binding.bald += setup.bald_planned
    return binding


def default_width(style) -> float:
    """Width of hairs when the groom has no Width operator (a share of the median guide spacing)."""
    return DEFAULT_WIDTH_OF_SPACING * float(np.nanmedian(style.spacing))


def grow_start(binding: Binding, *, skin=None, guide_points=None, ctx=None, points_out=None):
    """The fur and context the GOP chain starts from: ``(Fur with roots only, GroomContext)``.

    See :func:`grow_fur` for ``skin``, ``guide_points``, ``ctx`` and ``points_out``.
    """
    skin = binding.skin if skin is None else skin
    if ctx is None:
        ctx = groom_context(binding, skin=skin, guide_points=guide_points)
    r = binding.roots
    same_pose = skin is binding.skin and binding.root_points is not None
    pos = binding.root_points if same_pose else skin.evaluate(r.tri, r.bary)
    made = binding.root_normals
    if same_pose and made is not None and made[0] is r:
        nrm = made[1]
    else:
        nrm = skin.smooth_normals_at(r.tri, r.bary)
    width = default_width(binding.style)
    H = r.count
    C = binding.points_per_curve
    fur = Fur(ids=r.ids, root_tri=r.tri, root_bary=r.bary, root_position=pos, root_normal=nrm,
              points=np.empty((H, C, 3), np.float32) if points_out is None else points_out,
              widths=np.full((H, 1), width, np.float32),
              guide_indices=binding.guide_indices,
              guide_weights=binding.guide_weights)
    return fur, ctx


def groom_context(binding, *, skin=None, guide_points=None, previous_guides=None) -> GroomContext:
    """The context a groom's GOP chain runs in (a :class:`Binding` or a :class:`GroomSetup`):
    one for all the parts of a groom, so what operators cache per skin is made once.
    ``previous_guides``: :func:`guide_shapes`' ``previous`` (an interactive edit)."""
    req = binding.request
    skin = binding.skin if skin is None else skin
    guide_points = binding.guide_src.points if guide_points is None else guide_points
    # the style mesh's graph serves geodesic GOPs too (same topology at every pose: edge
    # lengths at rest, which is what hair membership should follow)
    ctx = GroomContext(skin=skin, seed=req.seed, primvars=binding.primvars, style=binding.style,
                       graph=binding.style.skin_graph, in_place=True, maps=binding.maps)
    ctx.guides = guide_shapes(binding, skin, guide_points, previous_guides)
    return ctx


grow_context = groom_context


def finish_widths(fur: Fur) -> Fur:
    """Widths per point when the chain left one per hair."""
    if fur.widths.shape[1] != fur.points.shape[1]:
        fur = replace(fur, widths=np.repeat(fur.widths[:, :1].astype(np.float32), fur.points.shape[1], axis=1))
    return fur


def grow_fur(binding: Binding, *, skin=None, guide_points=None, op_timings: list | None = None,
             ctx: GroomContext | None = None, steps=None, points_out=None) -> Fur:
    """Run the groom's GOP chain on the bound roots.

    ``skin`` (a ``core.skin.Skin`` with the same topology, e.g. a deformed pose) and
    ``guide_points`` (``(P, 3)`` world, same counts, e.g. simulated guides) default to the
    binding's own. Roots keep their triangles, barycentrics, guides and weights.
    ``op_timings``: a list that receives ``(stage, seconds)`` for the set-up and each operator.
    ``ctx``: a context from :func:`groom_context` for the same skin and guides (shared by the
    parts of a groom); ``steps``: the operators to run (default: the groom's chain).
    ``points_out``: ``(H, C, 3)`` float32, C-contiguous, the array the fur's points start in
    (the operators write in place there when the context says so; see ``write_groom``).
    """
    clock = _time.perf_counter
    t = clock()
    fur, ctx = grow_start(binding, skin=skin, guide_points=guide_points, ctx=ctx, points_out=points_out)
    if op_timings is not None:
        op_timings.append(("set-up", clock() - t))
    fur = registry.run_chain(fur, ctx, binding.request.gops if steps is None else steps, timings=op_timings)
    if binding.maps is not None:
        binding.maps.forget_roots()
    return finish_widths(fur)


def _clump_plans(setup: GroomSetup, ctx: GroomContext, skin) -> dict:
    """The whole-groom data of every Clump step, for a groom grown in several parts.

    One pass over every part's roots (no weights: islands without guides have no hairs planned)
    finds each clump's centre hair (``gops.clump.CentreSearch``: the same min over ``(d2, id)``
    as one whole groom); the centre hairs are then bound and grown on their own through the
    steps before the Clump, so every part pulls towards the very points the whole groom would.
    """
    from fertility_usd.gops import clump as clump_mod

    steps = setup.request.gops
    where = [i for i, (name, _) in enumerate(steps) if name == "Clump"]
    if not where or setup.n_parts <= 1:
        return {}
    searches = {}
    for i in where:
        density = registry.bind_params("Clump", steps[i][1])["density"]
        label, cpos = clump_mod.clump_field(ctx, density)
        searches[i] = (density, label, cpos, clump_mod.CentreSearch(cpos.shape[0]))
    for p in range(setup.n_parts):
        r = part_roots(setup, p)
        pos = skin.evaluate(r.tri, r.bary)
        for density, label, cpos, search in searches.values():
            hc, d2 = clump_mod.hair_clumps(skin, label, cpos, r.tri, r.bary, pos)
            search.add(hc, d2, r.ids, r.tri, r.bary)
    plans = {}
    ctx.plans = plans
    for i in where:  # in chain order: a later Clump's centre hairs go through the earlier ones
        density, _, cpos, search = searches[i]
        used = search.used()
        remap = np.full(cpos.shape[0], -1, np.int64)
        remap[used] = np.arange(used.size)
        roots = sampling.Roots(search.ids[used], search.tri[used], search.bary[used])
        points = np.zeros((used.size, setup.points_per_curve, 3), np.float32)
        if used.size:
            centre = _bind_roots(setup, roots)
            saved = ctx.step
            points = grow_fur(centre, skin=skin, ctx=ctx, steps=steps[:i]).points
            ctx.step = saved
        plans[i] = clump_mod.ClumpPlan(density=density, remap=remap, centre_points=np.ascontiguousarray(points))
    return plans


def _bind_roots(setup: GroomSetup, roots) -> Binding:
    """A :class:`Binding` of the given roots (their weights computed; none removed)."""
    root_points = np.empty((roots.count, 3))
    from fertility_usd.core.weights import interpolation_weights

    gi, gw = interpolation_weights(setup.style, setup.skin, roots.tri, roots.bary, islands=setup.request.islands,
                                   points_out=root_points)
    return Binding(request=setup.request, src=setup.src, guide_src=setup.guide_src, skin=setup.skin,
                   style=setup.style, roots=roots, guide_indices=gi, guide_weights=gw, root_points=root_points,
                   guide_counts=setup.guide_counts, points_per_curve=setup.points_per_curve,
                   dropped=setup.dropped, bald=0, primvars=setup.primvars, notes=setup.notes, timings={},
                   guide_bases=setup.guide_bases, guide_basis_of_curve=setup.guide_basis_of_curve, maps=setup.maps)


def growth_context(setup: GroomSetup, *, skin=None, guide_points=None) -> GroomContext:
    """The one context every part of ``setup`` grows in, with the whole-groom plans of the steps
    that need them (:func:`_clump_plans`)."""
    skin = setup.skin if skin is None else skin
    ctx = groom_context(setup, skin=skin, guide_points=guide_points)
    ctx.plans = _clump_plans(setup, ctx, skin)
    return ctx


def grow_parts(setup: GroomSetup, *, skin=None, guide_points=None, bindings=None, timings: dict | None = None):
    """Bind and grow a groom part by part: yields ``(p, Binding, Fur)`` for every part in order.

    Only one part's hairs are alive at a time (when the caller drops them). ``bindings``: the
    parts' bindings made before (a shot re-blends guides every frame with them); ``timings``
    receives ``roots``, ``weights`` and ``gops`` seconds (summed over the parts).
    Hair by hair the fur is the one a single part gives (``_clump_plans``).
    """
    clock = _time.perf_counter
    timings = {} if timings is None else timings
    t = clock()
    skin = setup.skin if skin is None else skin
    ctx = growth_context(setup, skin=skin, guide_points=guide_points)
    timings["gops"] = timings.get("gops", 0.0) + clock() - t
    for p in range(setup.n_parts):
        binding = bindings[p] if bindings is not None else bind_part(setup, p, timings=timings)
        t = clock()
        fur = grow_fur(binding, skin=skin, ctx=ctx)
        timings["gops"] = timings.get("gops", 0.0) + clock() - t
        yield p, binding, fur
        del binding, fur  # before the next part is made: one part alive at a time


def _root_uvs(binding, log):
    """``(T, 3, 2)`` skin UVs at triangle corners, or ``None`` (no UVs, or unusable: logged)."""
    src, skin = binding.src, binding.skin
    uv_name = _uv_name(src)
    if uv_name is None:
        return None
    try:
        if binding.maps is not None:
            return binding.maps.uv_corners(uv_name)
        return _skin_primvar_corners(skin, src, uv_name, 2)
    except InputError as exc:
        log(f"UVs not carried to the fur: {exc}")
        return None


native.declare("fu_root_content", native.c_int64, native.c_int64, native.c_int64, native.c_void_p, native.c_void_p,
               native.c_int64, native.c_void_p, native.c_void_p, native.c_int64, native.c_void_p, native.c_void_p,
               native.c_void_p, native.c_void_p, native.c_void_p)

#: hairs per block of the compiled per-root arrays
_ROOT_BLOCK = 1 << 17


def _native_root_arrays(skin, tri, bary, corners):
    """``(surface_face, surface_triangle, surface_bary, st)`` of :func:`layer_content` in one
    compiled pass over the hairs (numpy's ``tri_face[tri]``, ``tri_fan[tri]``,
    ``triangle_bary_to_face_uv`` and ``interpolate_corners``, the same bits), in blocks over the
    workers; None where it does not apply (the numpy lines then run, and raise what they raise)."""
    lib = native.library()
    if lib is None:
        return None
    tri, bary = np.asarray(tri), np.asarray(bary)
    if (tri.dtype != np.int64 or tri.ndim != 1 or bary.dtype != np.float64 or bary.shape != (tri.shape[0], 3)
            or skin.tri_face.dtype != np.int64 or skin.tri_fan.dtype != np.int32):
        return None
    T = skin.n_triangles
    if corners is not None:
        corners = np.asarray(corners)
        if corners.dtype != np.float64 or corners.shape != (T, 3, 2):
            return None
        corners = np.ascontiguousarray(corners)
    tri, bary = np.ascontiguousarray(tri), np.ascontiguousarray(bary)
    tri_face, tri_fan = np.ascontiguousarray(skin.tri_face), np.ascontiguousarray(skin.tri_fan)
    h = tri.shape[0]
    sf, stri = np.empty(h, np.int64), np.empty(h, np.int32)
    sb = np.empty((h, 2), np.float64)
    st = None if corners is None else np.empty((h, 2), np.float64)
    args = (tri.ctypes.data, bary.ctypes.data, T, tri_face.ctypes.data, tri_fan.ctypes.data, int(bool(skin.left_handed)),
            None if corners is None else corners.ctypes.data, sf.ctypes.data, stri.ctypes.data, sb.ctypes.data,
            None if st is None else st.ctypes.data)
    failed = []

    def block(s):
        failed.append(lib.fu_root_content(s, min(s + _ROOT_BLOCK, h), *args))

    run_blocks(block, range(0, h, _ROOT_BLOCK))
    return None if any(failed) else (sf, stri, sb, st)


def layer_content(binding: Binding, fur: Fur, *, log=None, uv_corners=False):
    """The arrays ``usd.write`` puts on the layer for this groom (or part).

    ``uv_corners``: the skin UVs at triangle corners from :func:`_root_uvs` (``None``: no UVs),
    made once for all the parts of a groom; by default computed here.
    """
    from fertility_usd.usd.write import GroomLayerContent

    log = log or (lambda m: None)
    src, skin, style, req = binding.src, binding.skin, binding.style, binding.request
    corners = _root_uvs(binding, log) if uv_corners is False else uv_corners
    roots = _native_root_arrays(skin, fur.root_tri, fur.root_bary, corners)
    if roots is None:
        st = None if corners is None else interpolate_corners(corners, fur.root_tri, fur.root_bary)
        roots = (skin.tri_face[fur.root_tri], skin.tri_fan[fur.root_tri],
                 triangle_bary_to_face_uv(skin, fur.root_tri, fur.root_bary), st)
    surface_face, surface_triangle, surface_bary, st = roots
    n_guides = binding.guide_counts.size
    return GroomLayerContent(
        name=req.name, skin_path=src.prim_path, points=fur.points, widths=fur.widths,
        guide_indices=fur.guide_indices, guide_weights=fur.guide_weights,
        surface_face=surface_face, surface_triangle=surface_triangle,
        surface_bary=surface_bary, ids=fur.ids,
        style_points=style.roots, style_triangles=style.triangles, style_guide_index=np.arange(n_guides),
        skin_cell=style.vertex_cell, curve_type=req.curve_type, curve_form=req.curve_form, st=st, skin_local_to_world=src.local_to_world,
        parent_to_world=src.parent_to_world, guide_count=n_guides, guide_paths=tuple(binding.guide_src.prim_paths))


def _empty_fur(setup) -> Fur:
    """No hairs, ``setup.points_per_curve`` points each (a GroomSetup or a Binding)."""
    C = setup.points_per_curve
    z = np.zeros(0, np.int64)
    return Fur(ids=z, root_tri=z, root_bary=np.zeros((0, 3)), root_position=np.zeros((0, 3)),
               root_normal=np.zeros((0, 3)), points=np.zeros((0, C, 3), np.float32),
               widths=np.zeros((0, C), np.float32), guide_indices=np.zeros((0, 3), np.int64),
               guide_weights=np.zeros((0, 3)))


def groom_report(binding: Binding, fur: Fur, *, crosstalk_samples=0, seams=False, hairs=None, bald=None,
                 parts=None) -> dict:
    """The per-groom part of the report (see the README for its fields); ``seams``: also the seam
    check (:func:`core.seams.seam_share`) over the fur's roots.

    A groom written in parts passes its totals: ``hairs``, ``bald``, ``parts`` (``{"count",
    "hairs_per_part"}``); ``fur`` then holds the hairs the cross-talk (and seam) checks sample.
    """
    req, skin, style, src = binding.request, binding.skin, binding.style, binding.src
    summary = style.summary()
    report = {
        "name": req.name, "source": req.source, "guide_prims": list(binding.guide_src.prim_paths),
        "time": src.time, "notes": binding.notes,
        "guides": {"count": int(binding.guide_counts.size), "used": int(style.used.sum()),
                   "dropped": binding.dropped},
        "style_mesh": {"method": summary["method"], "triangles": summary["triangles"], "edges": summary["edges"],
                       "loose_edges": summary["loose_edges"], "components": summary["components"],
                       "guides_without_triangles": summary["guides_without_triangles"],
                       "guides_alone_on_island": summary.get("guides_alone_on_island", []),
                       "islands_without_guides": summary["islands_without_guides"]},
        "skin": {"path": src.prim_path, "points": skin.n_points, "faces": skin.n_faces,
                 "triangles": skin.n_triangles, "skipped_faces": int(skin.skipped_faces.size),
                 **topology_counts(skin), "skel": src.skel},
        "fur": {"count": fur.count if hairs is None else int(hairs), "points_per_curve": int(fur.points.shape[1]),
                "curve_type": req.curve_type,
                "curve_form": req.curve_form if req.curve_type == "cubic" else None,
                "bald_on_islands_without_guides": binding.bald if bald is None else int(bald),
                "density": req.density, "seed": req.seed,
                "gops": [name for name, _ in req.gops]},
    }
    if parts is not None:
        report["fur"]["parts"] = dict(parts)
    if binding.maps is not None:
        report["maps"] = binding.maps.report(fur)
    if crosstalk_samples:
        # the style mesh's graph: original points first, so the skin's corner indices hold
        from fertility_usd.core.crosstalk import cross_talk

        ct = cross_talk(skin, style, fur.root_tri, fur.root_bary, fur.guide_indices, fur.guide_weights,
                        csr=style.skin_graph,
                        max_samples=crosstalk_samples, seed=req.seed)
        report["style_mesh"]["cross_talk"] = ct.as_dict()
    if seams:
        from fertility_usd.core.seams import seam_share

        report["style_mesh"]["seams"] = seam_share(skin, fur.root_tri, fur.root_bary, fur.guide_indices,
                                                   fur.guide_weights, guides=int(style.used.sum()),
                                                   csr=style.skin_graph, seed=req.seed).as_dict()
    return report


def evaluate_groom(stage, req: GroomRequest, *, time=None, log=None, crosstalk_samples=0, rest_primvar=False,
                   shared=None):
    """Bind and grow one groom at once; returns ``(GroomLayerContent, report dict, timings)``."""
    binding = bind_groom(stage, req, time=time, log=log, rest_primvar=rest_primvar, shared=shared)
    t = _time.perf_counter()
    fur = grow_fur(binding)
    timings = dict(binding.timings, gops=_time.perf_counter() - t)
    report = groom_report(binding, fur, crosstalk_samples=crosstalk_samples)
    for m in report.get("maps", ()):
        for tile, count in m.get("missing_tiles", {}).items():
            (log or (lambda _: None))(f"groom {req.name!r}: {m['parameter']}: UDIM tile {tile} of {m['file']} does not "
                                      f"exist; {count} roots on it took the fallback")
        if m.get("outside_udim_range"):
            (log or (lambda _: None))(f"groom {req.name!r}: {m['parameter']}: {m['outside_udim_range']} roots have UVs "
                                      f"outside the UDIM tiles 1001-1100 of {m['file']}; they took the fallback")
    return layer_content(binding, fur, log=log), report, timings


def _layer_points_buffer(writer, h: int, c: int, req: GroomRequest, made=None):
    """``usd.write.layer_points_buffer`` for a part written by ``writer`` (a FurWriter: one
    that makes the layer's curve form from it), else None. ``made``: one made earlier
    (:func:`_beside_style`), taken when it fits ``h`` hairs of ``c`` points."""
    from fertility_usd.usd import write

    if not isinstance(writer, write.FurWriter) or h == 0:
        return None
    if made is not None and made[1].shape == (h, c, 3):
        return made
    return write.layer_points_buffer(h, c, req.curve_type, req.curve_form)


def write_groom(writer, setup: GroomSetup, *, log=None, crosstalk_samples=0, cells_shared=False):
    """Grow ``setup`` part by part into ``writer`` (a ``usd.write.FurWriter``); returns
    ``(report dict, timings)``. One part's hairs are alive at a time."""
    log = log or (lambda m: None)
    clock = _time.perf_counter
    timings = {"roots": 0.0, "weights": 0.0, "gops": 0.0, "write": 0.0}
    plan = setup.plan
    first = None
    maps_report = None
    total = bald = 0
    sample = []  # hairs for the cross-talk check: a hashed share of every part
    share = min(1.0, 4.0 * crosstalk_samples / max(plan.total, 1)) if crosstalk_samples else 0.0
    uv_corners = False
    t = clock()
    ctx = growth_context(setup)
    timings["gops"] += clock() - t
    req = setup.request
    for p in range(setup.n_parts):
        binding = bind_part(setup, p, timings=timings)
        t = clock()
        # the hairs grow in the front of the layer's own points buffer: the writer makes the
        # curve form inside it (one array of the layer's size, not two, and a copy less). A
        # one-part groom's was made beside the style mesh; another's zero-fill is timed here
        made, setup.points_buffer = (setup.points_buffer, None) if p == 0 else (None, None)
        buffer = _layer_points_buffer(writer, binding.roots.count, setup.points_per_curve, req, made)
        del made
        timings["write"] += clock() - t
        t = clock()
        fur = grow_fur(binding, ctx=ctx, points_out=None if buffer is None else buffer[1])
        timings["gops"] += clock() - t
        t = clock()
        if first is None:
            uv_corners = _root_uvs(binding, log)
            maps_report = binding.maps.report(fur) if binding.maps is not None else None
            writer.begin_groom(layer_content(binding, _empty_fur(setup), uv_corners=None),
                               share=parts_mod.proxy_share(plan.total), cells_shared=cells_shared)
            first = replace(binding, roots=None, guide_indices=None, guide_weights=None, root_points=None,
                            root_normals=None)
        total += fur.count
        bald += binding.bald
        if share:
            rows = np.flatnonzero(sampling.hash_uniform(sampling.key_of("fertility.crosstalk"), fur.ids) < share)
            sample.append(fur.subset(rows))
        # the content is handed over: binding and fur dropped first, the writer frees the
        # arrays once it has its Vt copies (one part's hairs, once, at the peak)
        handover = [layer_content(binding, fur, log=log, uv_corners=uv_corners)]
        if buffer is not None and fur.points is buffer[1]:  # the chain kept the points where they grew
            handover[0].points_buffer = buffer[0]
        del binding, fur, buffer
        writer.add_part(handover, hairs_per_part=plan.hairs_per_part)
        if p + 1 < setup.n_parts:
            plan_mod.release_free_memory()
        timings["write"] += clock() - t
    fur_s = _empty_fur(setup)
    if sample:
        fs = sample
        fur_s = replace(fs[0], **{k: np.concatenate([getattr(f, k) for f in fs])
                                  for k in ("ids", "root_tri", "root_bary", "root_position", "root_normal",
                                            "points", "widths", "guide_indices", "guide_weights")}, extra={})
    report = groom_report(first, fur_s, crosstalk_samples=crosstalk_samples, hairs=total,
                          bald=bald + setup.bald_planned,
                          parts={"count": plan.n_parts, "hairs_per_part": plan.hairs_per_part})
    if maps_report is not None:  # the maps as the first part's roots read them
        report["maps"] = maps_report
        for m in maps_report:
            for tile, count in m.get("missing_tiles", {}).items():
                log(f"groom {setup.request.name!r}: {m['parameter']}: UDIM tile {tile} of {m['file']} does not "
                    f"exist; {count} roots on it took the fallback")
            if m.get("outside_udim_range"):
                log(f"groom {setup.request.name!r}: {m['parameter']}: {m['outside_udim_range']} roots have UVs "
                    f"outside the UDIM tiles 1001-1100 of {m['file']}; they took the fallback")
    timings["roots"] += setup.timings.get("roots", 0.0)
    timings["read"] = setup.timings.get("read", 0.0)
    timings["style_mesh"] = setup.timings.get("style_mesh", 0.0)
    return report, timings


def groom(input, output, *, skin=None, guides=None, density=None, seed=None, cvs=None, time=None,
          curve_type=None, curve_form=None, islands=None, method=None, report=None, log_stream=sys.stderr,
          quiet=False, crosstalk_samples=0, validate=True, log=None, rest_primvar=False, hairs_per_part=None,
          parts_folder=None, bind_pose=None, skel_bind=False, max_memory=None, max_output=None,
          dry_run=False) -> dict:
    """Groom ``input`` (a path or an open ``Usd.Stage``) and write the fur layer ``output``.

    ``bind_pose`` (default: ``rest_primvar``): a skin bound to a skeleton is groomed at its bind
    pose (unskinned) rather than skinned at ``time``. ``skel_bind``: groom at the bind pose and
    bind every fur prim (and part) to the skin's skeleton, for the renderer to skin
    (``fertility_usd.skelbind``); a skin that is not skinned is refused before anything is written.

    ``rest_primvar``: bind on the skin's ``primvars:rest`` / ``primvars:pref`` when present
    (the shot path does: the binding is made at rest, frames are evaluated from it).

    Parameters
    ----------
    input : str | os.PathLike | Usd.Stage
    output : str | os.PathLike, a ``.usdc`` or ``.usda`` path; an ``<stem>.entry.usda`` beside it
        sublayers the fur over the input.
    skin, guides : prim paths (a Mesh; one or more BasisCurves), overriding the grooms' own.
    density, seed, cvs, curve_type, curve_form, islands, method : override every groom's values
        (hairs per unit area; random seed; points per curve; "cubic"/"linear"; how cubic curves
        are written, "explicit" (phantom end points, the default) or "pinned" (``wrap = pinned``),
        see ``usd.fur_curves``; "bald"/"nearest"; "geodesic"/"legacy").
    time : the time code to read (default: the stage's default time).
    report : optional path of a JSON report.
    hairs_per_part : at most this many hairs per part (default ``core.parts.default_hairs_per_part``):
        every groom is bound, grown and written part by part.
    parts_folder : the folder of the part layers (default ``<stem>.parts`` beside ``output``;
        a shot's binding is groomed into a temporary file whose parts go where they stay).
    log : a ``progress.Logger`` (default: one on ``log_stream``, quiet when ``quiet``): log lines
        and step progress (a bar on a terminal, timestamped lines otherwise, or JSON lines).
    max_memory : bytes (or a size string, ``"8GiB"``) the run may use; default: the container's
        limit or the memory available, less a margin (``plan.memory_budget``). The run is
        planned once the skins and guides are read and refused (``MemoryBudgetError``) when its
        estimated peak (one part's hairs at a time) is over it, before any hair is placed.
    max_output : bytes (or a size string) the fur layers may take on disk; default: the free
        space of the output's folder less a margin (``plan.output_budget``). A groom whose
        estimated layers are larger is refused (``OutputError``) before any work.
    dry_run : plan only: return ``{"plan": ...}`` without placing a hair or writing anything.

    Returns
    -------
    dict, the report (also written to ``report`` when given).

    Raises
    ------
    FertilityError
        Every problem with the input, the request or the output location.
    """
    from fertility_usd.usd import read, stage as stage_mod, write

    log = log if log is not None else Logger(log_stream, quiet=quiet)
    clock = _time.perf_counter
    t0 = clock()
    input_path = None if not isinstance(input, (str, os.PathLike)) else os.fspath(input)
    check_overrides(density=density, cvs=cvs, hairs_per_part=hairs_per_part)
    if report and not os.path.isdir(os.path.dirname(os.path.abspath(os.fspath(report)))):  # before any work
        raise UsageError(f"--report: folder {os.path.dirname(os.path.abspath(os.fspath(report)))} does not exist")
    if input_path is not None:
        write.check_output_path(output, input_path)
    t = clock()
    st, opened_path = stage_mod.open_stage(input)
    input_path = input_path or opened_path
    if input_path is not None:
        write.check_output_path(output, input_path, stage=st)
    overrides = groom_overrides(density=density, seed=seed, cvs=cvs, curve_type=curve_type, curve_form=curve_form,
                                islands=islands, method=method)
    for note in read.find_candidates(st).notes():
        log(note)
    requests = groom_requests(st, skin, guides, overrides)
    shared = {}  # grooms on one skin and guides share the read and the style mesh
    _open_maps(requests, shared, log)
    t_open = clock() - t

    # the plan, before any large allocation: read every groom's skin and guides, estimate, check
    t = clock()
    with plan_mod.memory_errors("reading the skins and guides"):
        run_plan = plan_run(st, requests, time=time, log=log, rest_primvar=rest_primvar, shared=shared,
                            max_memory=max_memory, hairs_per_part=hairs_per_part,
                            bind_pose=True if skel_bind else bind_pose, start_graphs=not dry_run)
    run_plan.output_budget = plan_mod.output_budget(max_output, os.path.dirname(os.path.abspath(os.fspath(output))))
    t_open += clock() - t
    if run_plan.fits:
        log(run_plan.summary())
    if dry_run:
        result = {"tool": "fertility-usd", "version": __version__, "input": input_path, "outputs": [],
                  "plan": run_plan.as_dict(), "dry_run": True}
        if report:
            _write_json_atomically(report, result)
        return result
    run_plan.check()
    log.begin(5 * len(requests) + 1, "groom")

    reports = []
    totals = {"read": t_open, "style_mesh": 0.0, "roots": 0.0, "weights": 0.0, "gops": 0.0, "write": 0.0}
    if skel_bind:
        from fertility_usd import skelbind

        skelbind.check_skins(st, [r.skin for r in requests])
        bind_pose = True
    writer = fur_writer(output, input_path, st, requests, overrides, skin=skin, guides=guides, time=time,
                        hairs_per_part=hairs_per_part, validate=validate, parts_folder=parts_folder,
                        skel_bind=skel_bind)
    skins = {}
    for r in requests:
        skins[r.skin] = skins.get(r.skin, 0) + 1
    try:
        for r in requests:
            log(f"groom {r.name!r}: skin {r.skin}, guides {', '.join(r.guides)}")
            with plan_mod.memory_errors(f"grooming {r.name!r} part by part", run_plan):
                setup = bind_setup(st, r, time=time, log=log, rest_primvar=rest_primvar, shared=shared,
                                   hairs_per_part=hairs_per_part, bind_pose=bind_pose, layer_buffer=True)
                if setup.n_parts > 1:
                    log(f"groom {r.name!r}: {setup.plan.total} hairs in {setup.n_parts} parts of at most "
                        f"{setup.plan.hairs_per_part}")
                rep, tm = write_groom(writer, setup, log=log, crosstalk_samples=crosstalk_samples,
                                      cells_shared=skins[r.skin] > 1)
            del setup
            log.step_done("weights", tm["weights"])
            log.step_done("gops", tm["gops"])
            for k, v in tm.items():
                totals[k] += v
            reports.append(rep)
        t = clock()
        # every groom's hairs are written: the skins, style meshes and maps go now (the writer
        # gives the free heap back to the OS while the disk takes the last layers: see fur_writer)
        shared.clear()
        with plan_mod.memory_errors("writing the fur layer", run_plan):
            written = writer.finish()
    except BaseException:
        writer.abort()
        raise
    if skel_bind:  # in place, each layer replaced atomically (the part layers are named after the output)
        for path, skeleton in skelbind.bind_groom_layers(st, written[0], time=time).items():
            log(f"{path}: bound to the skeleton {skeleton} (the renderer skins it)")
    totals["write"] += clock() - t
    totals["total"] = clock() - t0
    log.step_done("write", totals["write"])
    log.end()

    result = _combine(reports, totals, input_path, written)
    result["plan"] = run_plan.as_dict()
    for line in _summary_lines(result):
        log(line)
    if report:
        _write_json_atomically(report, result)
    return result


def groom_overrides(*, density=None, seed=None, cvs=None, curve_type=None, curve_form=None, islands=None,
                    method=None) -> dict:
    """The flags' values as :class:`GroomRequest` fields (None: the groom's own value)."""
    return {"density": None if density is None else float(density), "seed": None if seed is None else int(seed),
            "points_per_curve": None if cvs is None else int(cvs), "curve_type": curve_type,
            "curve_form": curve_form, "islands": islands, "method": method}


def groom_requests(stage, skin, guides, overrides) -> list[GroomRequest]:
    """The grooms of ``stage`` after ``overrides`` (:func:`groom_overrides`), checked (UsageError)."""
    requests = _requests(stage, skin, guides, overrides)
    for r in requests:
        _validate_request(r)
    return requests


def fur_writer(output, input_path, stage, requests, overrides, *, skin=None, guides=None, time=None,
               hairs_per_part=None, validate=True, parts_folder=None, skel_bind=False):
    """The ``usd.write.FurWriter`` of a run over ``requests`` (its provenance from the flags'
    values: ``overrides`` from :func:`groom_overrides`, ``skin``, ``guides``, ``time``,
    ``hairs_per_part``)."""
    from fertility_usd.usd import read, write

    metadata = read.stage_metadata(stage)
    # normalised types, so a call from Python and one from the command line give the same bytes
    provenance = {"parameters": {"skin": skin, "guides": list(guides) if guides else None,
                                 "density": overrides["density"], "seed": overrides["seed"],
                                 "cvs": overrides["points_per_curve"], "time": None if time is None else float(time),
                                 "curveType": overrides["curve_type"], "curveForm": overrides["curve_form"],
                                 "islands": overrides["islands"], "method": overrides["method"],
                                 "hairsPerPart": None if hairs_per_part is None else int(hairs_per_part)},
                  "grooms": [r.name for r in requests]}
    if skel_bind:
        provenance["parameters"]["skelBind"] = True
    validator = _output_validator() if validate else None
    # the heap's free pages go back to the OS while the parts' fsyncs run (~0.4-0.6 GB after a
    # 1M-hair groom, in 0.02-0.08 s): left for the exit, the kernel freed them after the layers
    # were in place, ~0.08 s that the caller waited for
    return write.FurWriter(output, input_path, metadata, provenance, input_stage=stage, validate=validator,
                           validate_part=_output_validator(part=True) if validate else None,
                           parts_folder=parts_folder, while_flushing=plan_mod.release_free_memory)


def write_grown(writer, binding: Binding, fur: Fur, *, total: int, hairs_per_part: int, cells_shared=False,
                log=None, points_buffer=None) -> None:
    """Write a groom of one part already grown (``binding``, ``fur``) into ``writer`` as
    :func:`write_groom` writes it: ``total`` the hairs its plan counted (the proxy's share
    follows it), ``hairs_per_part`` the plan's. ``points_buffer``: the
    ``usd.write.layer_points_buffer`` whose front ``fur.points`` is; the writer makes the
    layer's curve form inside it and then the front again (the fur unchanged, no copy)."""
    log = log or (lambda m: None)
    uv_corners = _root_uvs(binding, log)
    writer.begin_groom(layer_content(binding, _empty_fur(binding), uv_corners=None), share=parts_mod.proxy_share(total),
                       cells_shared=cells_shared)
    content = layer_content(binding, fur, log=log, uv_corners=uv_corners)
    if points_buffer is not None:
        content.points_buffer, content.keep_front = points_buffer, True
    writer.add_part([content], hairs_per_part=hairs_per_part)


def _open_maps(requests, shared, log):
    """Open every texture's header(s) before any work: a missing or unreadable file, or a channel
    the image lacks, is an input error now, not after the style mesh."""
    specs = [(r, spec) for r in requests for spec in request_maps(r)]
    if not specs:
        return
    from fertility_usd.maps.texture import TextureCache

    textures = shared.setdefault("textures", TextureCache())
    for r, spec in specs:
        textures.get(spec)
        if spec.udim:
            log(f"groom {r.name!r}: {spec.param}: UDIM set {spec.file}, tiles "
                f"{', '.join(str(n) for n, _ in spec.tiles)}")


def _output_validator(*, part=False):
    """Our validators, run on a written layer before it replaces anything.

    ``part``: a part layer, checked for its structure only (:data:`usd.validators.STRUCTURE_RULES`:
    counts, topology, primvar sizes and interpolations, extent); its values (finite, int32,
    shapes, guide range) were checked on the arrays before writing, and ``fertility-usd
    validate`` runs every rule on the result. The fur layer: its structure, style mesh and
    maps (:data:`usd.validators.FUR_LAYER_RULES`; its proxy's values are the parts').
    """
    def check(layer_path):
        # imported at the first check: it runs while the part's fsync does, where its import
        # (pxr.UsdValidation, ~0.01 s) costs nothing, not before the first hair
        from fertility_usd.usd import validators

        rules = validators.STRUCTURE_RULES if part else validators.FUR_LAYER_RULES
        # a fur layer is checked before its part layers are in place: parts are checked on their own
        # under_overs: the fur layer's own prims sit under the input's root, an over here
        issues = validators.validate_layer_file(layer_path, include_builtin=False, load_payloads=False, rules=rules,
                                                under_overs=True)
        validators.raise_for_errors(issues, f"the {'part' if part else 'fur'} layer written for "
                                            f"{os.path.basename(layer_path)}")

    return check


def _combine(reports, totals, input_path, written):
    dropped = []
    for rep in reports:
        for d in rep["guides"]["dropped"]:
            dropped.append({**d, "groom": rep["name"]})
    first = reports[0]
    return {
        "tool": "fertility-usd", "version": __version__, "kernels": native.status(), "input": input_path,
        "outputs": written,
        "timings": {k: round(float(v), 4) for k, v in totals.items()},
        "guides": {"count": sum(r["guides"]["count"] for r in reports),
                   "used": sum(r["guides"]["used"] for r in reports), "dropped": dropped},
        "style_mesh": {k: sum(r["style_mesh"][k] for r in reports)
                       for k in ("triangles", "edges", "loose_edges", "components", "guides_without_triangles")}
        | {"islands_without_guides": sum(len(r["style_mesh"]["islands_without_guides"]) for r in reports)},
        "fur": {"count": sum(r["fur"]["count"] for r in reports), "points_per_curve": first["fur"]["points_per_curve"],
                "bald_on_islands_without_guides": sum(r["fur"]["bald_on_islands_without_guides"] for r in reports)},
        "grooms": reports,
    }


def _summary_lines(result):
    t = result["timings"]
    lines = []
    for rep in result["grooms"]:
        g, s, f = rep["guides"], rep["style_mesh"], rep["fur"]
        lines.append(f"{rep['name']}: {f['count']} hairs x {f['points_per_curve']} points on {rep['skin']['path']}; "
                     f"guides {g['used']}/{g['count']} used, {len(g['dropped'])} dropped")
        lines.append(f"{rep['name']}: style mesh {s['triangles']} triangles, {s['edges']} edges, "
                     f"{s['components']} islands ({len(s['islands_without_guides'])} "
                     f"without guides: bald)")
        for d in g["dropped"][:5]:
            lines.append(f"{rep['name']}: dropped guide {d['index']} ({d['prim']} curve {d['curve']}): {d['reason']}")
        if len(g["dropped"]) > 5:
            lines.append(f"{rep['name']}: ... and {len(g['dropped']) - 5} more dropped guides (see --report)")
    lines.append("timings: " + ", ".join(f"{k} {v:.3f}s" for k, v in t.items()))
    lines.append("wrote " + ", ".join(result["outputs"]))
    return lines


def _write_json_atomically(path, data):
    from fertility_usd.usd.write import remove_stale_temps, temp_path

    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise UsageError(f"--report: folder {folder} does not exist")
    remove_stale_temps(path)  # left by a run killed outright while writing this report
    tmp = temp_path(path)
    try:
        with open(tmp, "w") as fh:
            json.dump(data, fh, indent=2, sort_keys=True, default=_json_default)
            fh.write("\n")
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)
