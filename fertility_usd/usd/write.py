"""Writing a groom: the fur layer, and the entry layer that puts it over the input.

The layer contract
==================

``write_groom_layers(output_path, input_path, metadata, grooms, provenance)`` (or, part by part,
:class:`FurWriter`) writes the fur layer, one layer per part of every groom, and the entry layer:

``<output>`` (``.usdc`` or ``.usda``): the **fur layer**. A sparse layer meant to be sublayered
over the input asset (it does not sublayer the input itself). For each groom, with
``P = <parent of the skin>`` (e.g. skin ``/Creature/Skin`` -> ``P = /Creature``):

``def Xform "<P>/<name>"`` -- the fur, in parts
    ``uniform token purpose = "render"`` (the parts inherit it), ``rel proxyPrim =
    <P>/<name>Proxy``, ``customData = {"fertility": {"parts": N, "hairsPerPart": n, "hairs": H,
    "guideCount": G}}`` (key path ``fertility:parts`` marks a groom prim). Its children
    ``def BasisCurves "Part0000"``, ``"Part0001"``, ... each carry one **payload**,
    ``@./<stem>.parts/<name>.part0000<ext>@`` (the part layer's default prim), and the part's
    ``extent`` (so an unloaded part still has bounds). Opening the entry layer loads every part;
    ``Usd.Stage.Open(..., load=Usd.Stage.LoadNone)`` and ``stage.Load(part path)`` load a few,
    which is a valid partial groom.

    Parts (``core.parts``): at most ``hairs_per_part`` hairs each (default 2**20 = 1,048,576,
    fewer for hairs of more than 16 points: at most 2**24 points, a fifth of Storm's 1 GiB
    buffer cap), all of equal size within one hair, spatially coherent (runs of one Z-order of
    the root triangles, so each part's extent is tight). A hair's id, root and points do not
    depend on the split; ids are unique across the parts of a groom.

``<stem>.parts/<name>.partNNNN<ext>`` beside the fur layer -- one layer per part
    ``defaultPrim = "PartNNNN"``, the stage metadata of the fur layer, and
    ``def BasisCurves "PartNNNN"`` with ``customData = {"fertility": {"part": NNNN,
    "guideCount": G, "curveForm": form}}`` and:

    - ``uniform token type`` = ``cubic`` | ``linear``; ``uniform token basis`` = ``bspline``;
      ``uniform token wrap``: all three always authored. Cubic fur comes in one of two forms
      (``usd.fur_curves``), recorded as ``customData fertility:curveForm`` (on every part and
      on the proxy); in both the curve starts exactly at the root on the skin and ends at the
      tip: ``explicit`` (default): ``wrap = nonperiodic``, each hair's root and tip repeated
      twice more, so ``C`` hair points are ``C + 4`` points (and vertex widths) in the layer,
      drawn right by every reader; ``pinned``: ``wrap = pinned``, ``C`` points, drawn right
      only by readers that honour ``pinned`` (docs/renderers.md). Linear fur:
      ``wrap = nonperiodic``, ``C`` points, no form recorded.
    - ``point3f[] points``: in the space of ``P`` (world points times the inverse of P's
      local-to-world), so the transforms above the skin apply to the fur as to the skin.
    - ``int[] curveVertexCounts``: the same count for every hair (``C``, or ``C + 4`` explicit).
    - ``float[] widths``: the *attribute* (never a widths primvar), ``interpolation = "vertex"``
      (one per point), or ``"constant"`` (one value) when all widths of the part are equal.
      Nothing is ever ``varying``.
    - ``float3[] extent`` (``UsdGeom.Curves.ComputeExtent``).
    - per-hair primvars, one element per curve, all ``interpolation = "uniform"``:
      ``int3[] primvars:fertility:guideIndices`` (global guide numbers: guide prims in the order
      given, then curve order), ``float3[] primvars:fertility:guideWeights`` (rows sum to 1),
      ``int[] primvars:fertility:surfaceFace`` (polygon of the skin),
      ``int[] primvars:fertility:surfaceTriangle`` (fan triangle ``j`` inside that polygon),
      ``float2[] primvars:fertility:surfaceBary`` (``(u, v)``: the root is
      ``(1-u-v)*c0 + u*c(j+1) + v*c(j+2)`` over the polygon's corners),
      ``int[] primvars:fertility:id`` (stable hair id), and ``texCoord2f[] primvars:st`` (the
      skin UV at the root) when given.

``def BasisCurves "<P>/<name>Proxy"`` -- the proxy fur, so usdview opens a heavy groom quickly
    One small prim per groom: the hairs a hash of their id picks (``core.parts.proxy_mask``;
    ``share`` = 10% of the hairs, at most ~100k hairs: ``core.parts.proxy_share``), in part
    order, so the same hairs whatever the split (the first hair when the hash picks none), with
    the same ``type``/``basis``/``wrap``, ``points``, ``curveVertexCounts``, ``widths``,
    ``extent`` and the same per-hair primvars except ``primvars:fertility:id`` (the parts are
    the prims carrying hair ids); ``uniform token purpose = "proxy"``,
    ``customData = {"fertility": {"guideCount": G, "proxyShare": share}}`` (and ``curveForm``).

``def Mesh "<P>/<name>StyleMesh"`` -- the style mesh (one vertex per usable guide)
    ``uniform token purpose = "guide"`` (hidden by default in usdview), ``uniform token
    subdivisionScheme = "none"``, ``point3f[] points`` = guide roots (space of P), triangles
    (``faceVertexCounts`` all 3), ``int[] primvars:fertility:guideIndex`` (vertex: the global
    guide number of each point), ``color3f[] primvars:displayColor`` (vertex: a distinct
    colour per guide, from the guide number alone), ``float3[] extent``; ``orientation =
    "leftHanded"`` only when P's transform mirrors.

``over "<guide prim path>"`` -- on each guide prim of the input (``guide_paths``)
    ``uniform token purpose = "guide"``: usdview shows the guides with the style mesh, when
    the guide purpose is switched on.

``over "<skin path>"`` -- on the input's skin
    ``int[] primvars:fertility:cell`` (vertex): the guide whose cell each skin point is in
    (-1: island without guides). When several grooms share one skin, each writes
    ``primvars:fertility:cell:<name>`` instead.

Ancestors are ``over`` s, so the layer carries no claim about the input's prims: opened alone it
loads, but the fur shows where it is composed over the input (open the entry layer).

Layer metadata: ``upAxis``, ``metersPerUnit``, ``defaultPrim``, ``timeCodesPerSecond``,
``framesPerSecond`` (and ``startTimeCode`` / ``endTimeCode`` when the input has them), copied
from the input (an input without ``defaultPrim`` gets the top prim above the first skin, so
the entry layer can be referenced without a prim path). ``customLayerData["fertility"]``
holds the provenance: ``toolVersion``, ``input`` (the input path relative to the layer),
``parameters`` and whatever else the caller passes (scalars as is, lists as JSON text), plus
``grooms`` (per groom prim: skin path, hair count, parts, points per hair ``C``, curve type, the
curve form of cubic fur, style points).
No timestamps, sorted keys, prims authored in path order: the same input and parameters give
the same bytes.

``<stem>.entry.usda`` beside it: the **entry layer**, the file to open in usdview or to
reference. ``subLayers = [@./<fur layer>@, @<input, relative when possible>@]`` (fur
strongest) and the same stage metadata (the root layer's metadata is the stage's). Not
written when the input has no file (an in-memory stage).

Safety: each layer is exported to a temporary file beside its target
(``.<name>.tmp-<host>-<pid><ext>``, the parts' in ``<stem>.parts/``), reopened with
``Sdf.Layer.FindOrOpen`` to check it loads, checked by ``validate`` / ``validate_part`` (the
groom command: every part layer on its own for its structure -- counts, topology, primvar sizes
and interpolations, extent -- its values having been checked on the arrays before writing; the fur
layer for its structure, style mesh and maps, without loading its payloads), fsynced (on a thread of its own while the
run goes on; every fsync is done before the first replace), and only when every layer of the run has
been written and checked moved into place with ``os.replace``: the parts, then the fur layer,
the entry layer last; then part layers an earlier run left that this run no longer has are
removed. A failed run (an exception) leaves the previous output, or none. A run killed
outright between two renames can leave new parts beside the previous fur layer (each file whole;
the next run puts it right). An existing file is never
saved over in place; temporary files are removed on any error. A run killed outright (SIGKILL,
power loss) can leave its temporary files behind, never a broken target: the next run writing the
same target removes them (:func:`remove_stale_temps`: same host and a dead pid, or older than an
hour on another host). :func:`check_output_path`
refuses a missing or read-only folder, an unknown extension, and an output equal to the input
(or to any layer the input stage uses); the CLI calls it before doing any work.
"""

from __future__ import annotations

import ctypes
import json
import os
import re
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from pxr import Sdf, Usd, UsdGeom, Vt

from fertility_usd.core import native
from fertility_usd.core.arrays import surely_finite
from fertility_usd.core.curves import pin_ends
from fertility_usd.core.parts import default_hairs_per_part, proxy_mask, proxy_share
from fertility_usd.core.threads import run_blocks
from fertility_usd.errors import OutputError
from fertility_usd.usd.fur_curves import CURVE_FORMS, DEFAULT_CURVE_FORM, phantoms_for, topology_tokens

__all__ = ["FurWriter", "GroomLayerContent", "check_output_path", "entry_path_for", "write_groom_layers",
           "guide_colors", "parts_folder_for", "part_file_name", "part_name"]

SUFFIXES = (".usdc", ".usda")
_INT32 = np.iinfo(np.int32)


@dataclass(eq=False)
class GroomLayerContent:
    """Everything one groom writes. World-space arrays; ``H`` hairs, ``C`` points per hair.

    ``parent_to_world`` (4, 4) is the local-to-world matrix (USD row-vector convention) of the
    skin's parent at the groom time (``read.SkinSource.parent_to_world``). When ``None``,
    :func:`write_groom_layers` computes it on ``input_stage`` (or the input file) at the
    metadata's default time.
    """

    name: str                       # prim name of the fur, e.g. "Fur"
    skin_path: str                  # skin prim path in the input, e.g. "/Creature/Skin"
    points: np.ndarray              # (H, C, 3) world
    widths: np.ndarray              # (H, C) or (H,)
    guide_indices: np.ndarray       # (H, 3) int
    guide_weights: np.ndarray       # (H, 3) float
    surface_face: np.ndarray        # (H,) int polygon of the skin
    surface_triangle: np.ndarray    # (H,) int fan triangle within the polygon
    surface_bary: np.ndarray        # (H, 2) float (u, v) over the fan triangle
    ids: np.ndarray                 # (H,) int, must fit int32
    style_points: np.ndarray        # (G, 3) world guide roots (non-finite rows: left out)
    style_triangles: np.ndarray     # (S, 3) rows of style_points
    style_guide_index: np.ndarray   # (G,) global guide number of each style point
    skin_cell: np.ndarray           # (V,) int cell (guide) per skin point, -1 = none
    curve_type: str = "cubic"       # "cubic" | "linear"
    curve_form: str = DEFAULT_CURVE_FORM  # cubic fur: "explicit" (phantom end points) | "pinned"
    st: np.ndarray | None = None    # (H, 2) skin UV at the roots
    style_cell_colors: np.ndarray | None = None   # (G, 3) float in [0, 1]
    skin_local_to_world: np.ndarray | None = None  # (4, 4) for the record; not needed to write
    parent_to_world: np.ndarray | None = None     # (4, 4) see above
    guide_count: int | None = None  # number of guides (global numbering); written for validators
    guide_paths: tuple = ()         # guide prims of the input: given ``guide`` purpose on the layer
    #: the ``Vt.Vec3fArray`` of :func:`layer_points_buffer` whose front ``points`` is, when it is:
    #: the writer then makes the layer's curve form inside it (no copy); its front is spent then
    points_buffer: object = None
    #: with ``points_buffer``: the writer makes its front ``points`` again once the part is
    #: exported (:func:`_unpin_in_place`), for a caller that keeps its hairs there (a session)
    keep_front: bool = False

    def rows(self, rows) -> "GroomLayerContent":
        """The same groom with only the hairs at ``rows`` (a slice or index array): one part."""
        from dataclasses import replace

        def cut(a):
            return None if a is None else np.asarray(a)[rows]

        return replace(self, points=cut(self.points), widths=cut(self.widths), guide_indices=cut(self.guide_indices),
                       guide_weights=cut(self.guide_weights), surface_face=cut(self.surface_face),
                       surface_triangle=cut(self.surface_triangle), surface_bary=cut(self.surface_bary),
                       ids=cut(self.ids), st=cut(self.st), points_buffer=None, keep_front=False)

    @property
    def fur_path(self) -> str:
        return str(Sdf.Path(self.skin_path).GetParentPath().AppendChild(self.name))

    @property
    def proxy_path(self) -> str:
        return str(Sdf.Path(self.skin_path).GetParentPath().AppendChild(self.name + "Proxy"))

    @property
    def style_path(self) -> str:
        return str(Sdf.Path(self.skin_path).GetParentPath().AppendChild(self.name + "StyleMesh"))


# --------------------------------------------------------------------------------------------
# paths


def entry_path_for(output_path) -> str:
    """``<dir>/<stem>.entry.usda`` for the fur layer ``<dir>/<stem>.<usdc|usda>``."""
    out = os.path.abspath(os.fspath(output_path))
    stem = os.path.splitext(os.path.basename(out))[0]
    return os.path.join(os.path.dirname(out), stem + ".entry.usda")


def check_output_path(output_path, input_path=None, *, stage=None) -> tuple[str, str]:
    """Refuse an output that cannot be written; return ``(fur_path, entry_path)`` (absolute).

    Raises :class:`OutputError` for: an extension other than ``.usdc`` / ``.usda``, a missing
    output folder, a read-only folder, an output that is a folder, an output (or its entry
    layer) equal to the input, or to any layer the input ``stage`` uses.
    """
    try:
        raw = os.fspath(output_path)
    except TypeError:
        raise OutputError(f"output must be a file path, found {type(output_path).__name__}") from None
    out = os.path.abspath(raw)
    ext = os.path.splitext(out)[1]
    if ext not in SUFFIXES:
        raise OutputError(f"{raw}: output must end in .usdc or .usda, found {ext or '(no extension)'!r}")
    if out.endswith(".entry.usda"):
        raise OutputError(f"{raw}: the output name must not end in .entry.usda (that name is the entry layer's)")
    folder = os.path.dirname(out)
    if not os.path.isdir(folder):
        raise OutputError(f"{raw}: the output folder {folder} does not exist")
    if os.path.isdir(out):
        raise OutputError(f"{raw}: the output is a folder")
    if not os.access(folder, os.W_OK | os.X_OK) or not _can_create_in(folder):
        raise OutputError(f"{raw}: the output folder {folder} is read-only")
    entry = entry_path_for(out)
    if os.path.isdir(entry):
        raise OutputError(f"{raw}: the entry layer path {entry} is a folder")
    used = []
    if input_path is not None:
        used.append(os.path.realpath(os.fspath(input_path)))
    if stage is not None:
        for layer in stage.GetUsedLayers():
            if layer.realPath:
                used.append(os.path.realpath(layer.realPath))
    for target in (out, entry):
        real = os.path.realpath(target)
        if real in used:
            what = "the input" if input_path is not None and real == used[0] else "a layer the input uses"
            raise OutputError(f"{raw}: writing {target} would overwrite {what} ({real})")
    return out, entry


def _can_create_in(folder: str) -> bool:
    probe = os.path.join(folder, f".fertility-probe-{os.getpid()}")
    try:
        fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        return True
    except OSError:
        return False
    os.close(fd)
    os.unlink(probe)
    return True


def _host() -> str:
    # os.uname's node name is gethostname's (the socket module costs ~3 ms to import)
    uname = getattr(os, "uname", None)
    if uname is not None:
        name = uname().nodename
    else:  # Windows
        import socket

        name = socket.gethostname()
    return re.sub(r"[^A-Za-z0-9_.]", "_", name) or "host"


def temp_path(target: str) -> str:
    """Where a file for ``target`` is written before it is moved into place (this host and pid:
    :func:`remove_stale_temps` can tell a killed writer's leftovers from a live one's)."""
    folder, base = os.path.split(target)
    stem, ext = os.path.splitext(base)
    return os.path.join(folder, f".{stem}.tmp-{_host()}-{os.getpid()}{ext}")


#: a temporary file of another host is stale after this many seconds (its pid cannot be checked)
STALE_SECONDS = 3600


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, OSError):
        return True
    return True


def remove_stale_temps(target) -> list[str]:
    """Remove the temporary files a killed run left beside ``target``; return their paths.

    Only names of :func:`temp_path`'s pattern for this very target (and the ``.XXXXXX`` file USD
    writes while exporting to it) are touched: written on this
    host by a process that no longer exists, or on another host more than :data:`STALE_SECONDS`
    ago. A live writer's file (a parallel run) is left alone.
    """
    target = os.path.abspath(os.fspath(target))
    folder, base = os.path.split(target)
    stem, ext = os.path.splitext(base)
    # ours, and USD's own temporary file beside it (TfSafeOutputFile: the extension replaced by
    # six random characters)
    pattern = re.compile(rf"^\.{re.escape(stem)}\.tmp-(?P<host>[A-Za-z0-9_.]+?)-(?P<pid>\d+)"
                         rf"(?:{re.escape(ext)}|\.[A-Za-z0-9]{{6}})$")
    removed = []
    try:
        names = os.listdir(folder)
    except OSError:
        return removed
    host, now = _host(), time.time()
    for name in names:
        m = pattern.match(name)
        if not m:
            continue
        path = os.path.join(folder, name)
        try:
            if m.group("host") == host:
                stale = not _pid_alive(int(m.group("pid")))
            else:
                stale = now - os.path.getmtime(path) > STALE_SECONDS
            if stale:
                os.unlink(path)
                removed.append(path)
        except OSError:
            continue
    return removed


def _relative_asset(target: str, anchor_dir: str) -> str:
    """``./x`` / ``../x`` relative to ``anchor_dir`` when possible, else the absolute path."""
    try:
        rel = os.path.relpath(target, anchor_dir)
    except ValueError:  # another drive
        return target.replace(os.sep, "/")
    rel = rel.replace(os.sep, "/")
    return rel if rel.startswith("../") else "./" + rel


# --------------------------------------------------------------------------------------------
# checking the arrays


def _fail(groom: str, msg: str):
    raise OutputError(f"groom {groom!r}: {msg}")


def _finite(groom, field_name, a, unit="hair"):
    if surely_finite(a):
        return
    bad = ~np.isfinite(a.reshape(a.shape[0], -1)).all(axis=1) if a.shape[0] else np.zeros(0, bool)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        _fail(groom, f"{field_name} has {int(bad.sum())} non-finite {unit}(s), first at {unit} {first}")


def _shaped(groom, field_name, value, shape, dtype):
    a = np.asarray(value)
    if a.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, a.shape)):
        want = "(" + ", ".join("?" if s is None else str(s) for s in shape) + ")"
        _fail(groom, f"{field_name} must have shape {want}, found {a.shape}")
    if dtype is np.int32:
        if a.size and not np.issubdtype(a.dtype, np.integer):
            _fail(groom, f"{field_name} must be integers, found {a.dtype}")
        if a.size and (a.min() < _INT32.min or a.max() > _INT32.max):
            i = int(np.flatnonzero((a.reshape(a.shape[0], -1) < _INT32.min).any(axis=1)
                                   | (a.reshape(a.shape[0], -1) > _INT32.max).any(axis=1))[0])
            _fail(groom, f"{field_name} does not fit int32 (row {i})")
    return a


def _check_static(g: GroomLayerContent) -> dict:
    """The groom-wide fields of ``g`` checked (name, paths, curve type, style mesh, skin cells)."""
    name = g.name
    if not Sdf.Path.IsValidIdentifier(name):
        _fail(name, "the name is not a valid USD prim name")
    try:
        skin = Sdf.Path(g.skin_path)
    except Exception:  # noqa: BLE001
        skin = None
    if skin is None or not skin.IsAbsolutePath() or not skin.IsPrimPath() or skin == Sdf.Path.absoluteRootPath:
        _fail(name, f"skin_path {g.skin_path!r} is not an absolute prim path")
    if g.curve_type not in ("cubic", "linear"):
        _fail(name, f"curve_type must be 'cubic' or 'linear', found {g.curve_type!r}")
    if g.curve_form not in CURVE_FORMS:
        _fail(name, f"curve_form must be one of {', '.join(CURVE_FORMS)}, found {g.curve_form!r}")
    sp = _shaped(name, "style_points", g.style_points, (None, 3), np.float64)
    n_style = sp.shape[0]
    tris = _shaped(name, "style_triangles", g.style_triangles, (None, 3), np.int32).reshape(-1, 3)
    if tris.size and (tris.min() < 0 or tris.max() >= n_style):
        row = int(np.flatnonzero(((tris < 0) | (tris >= n_style)).any(axis=1))[0])
        _fail(name, f"style triangle {row} uses point {tris[row].tolist()}, but there are {n_style} style points")
    sgi = _shaped(name, "style_guide_index", g.style_guide_index, (n_style,), np.int32)
    colors = None
    if g.style_cell_colors is not None:
        colors = _shaped(name, "style_cell_colors", g.style_cell_colors, (n_style, 3), np.float32)
        _finite(name, "style_cell_colors", colors, unit="point")
    cell = _shaped(name, "skin_cell", g.skin_cell, (None,), np.int32)
    for key, m in (("parent_to_world", g.parent_to_world), ("skin_local_to_world", g.skin_local_to_world)):
        if m is not None:
            m = np.asarray(m, dtype=np.float64)
            if m.shape != (4, 4) or not np.isfinite(m).all():
                _fail(name, f"{key} must be a finite (4, 4) matrix, found shape {m.shape}")
    # style points of dropped guides (NaN) are left out; a triangle must not use one
    keep = np.isfinite(sp).all(axis=1) if n_style else np.zeros(0, bool)
    if not keep.all() and tris.size and (~keep[tris]).any():
        row = int(np.flatnonzero((~keep[tris]).any(axis=1))[0])
        _fail(name, f"style triangle {row} uses a non-finite style point ({tris[row].tolist()})")
    return dict(sp=sp, tris=tris, sgi=sgi, colors=colors, cell=cell, keep=keep)


def _check_hairs(g: GroomLayerContent, *, floats_later: bool = False) -> dict:
    """The per-hair fields of ``g`` checked (shapes, finiteness, int32 ranges, guide count).

    ``floats_later``: the finiteness of points, guide weights, surface barycentrics and UVs is
    left to :func:`_check_written_floats`, run on the values as written (float32: a value that
    is not finite there is not finite here, or overflowed float32) once the export is under
    way; the integers are checked here, before they are narrowed to int32."""
    name = g.name
    pts = np.asarray(g.points)
    if pts.ndim != 3 or pts.shape[2] != 3:
        _fail(name, f"points must have shape (H, C, 3), found {pts.shape}")
    h, c = pts.shape[:2]
    if h and c < 2:
        _fail(name, f"every hair needs at least 2 points, found {c}")
    if not floats_later:
        _finite(name, "points", pts)
    widths = np.asarray(g.widths)
    if widths.dtype != np.float32:  # float32 (the fur's own) is checked and written as it is
        widths = widths.astype(np.float64)
    if widths.shape not in ((h, c), (h,)):
        _fail(name, f"widths must have shape ({h}, {c}) or ({h},), found {widths.shape}")
    _finite(name, "widths", widths)
    if widths.size and widths.min() < 0:
        _fail(name, f"widths must be >= 0, found {widths.min():g}")
    gi = _shaped(name, "guide_indices", g.guide_indices, (h, 3), np.int32)
    gw = _shaped(name, "guide_weights", g.guide_weights, (h, 3), np.float32)
    sf = _shaped(name, "surface_face", g.surface_face, (h,), np.int32)
    st_ = _shaped(name, "surface_triangle", g.surface_triangle, (h,), np.int32)
    sb = _shaped(name, "surface_bary", g.surface_bary, (h, 2), np.float32)
    ids = _shaped(name, "ids", g.ids, (h,), np.int32)
    uv = None
    if g.st is not None:
        uv = _shaped(name, "st", g.st, (h, 2), np.float32)
    if not floats_later:
        _finite(name, "guide_weights", gw)
        _finite(name, "surface_bary", sb)
        if uv is not None:
            _finite(name, "st", uv)
    if g.guide_count is not None and h and int(g.guide_count) <= int(gi.max()):
        _fail(name, f"guide_indices use guide {int(gi.max())}, but guide_count is {int(g.guide_count)}")
    return dict(points=pts, widths=widths, gi=gi, gw=gw, sf=sf, stri=st_, sb=sb, ids=ids, uv=uv)


def _check_written_floats(name: str, rows: dict) -> None:
    """:func:`_check_hairs`' finiteness checks left for later, on :func:`_written_rows` views."""
    if not rows.get("points_checked"):  # the in-place curve form's kernel looked at them already
        _finite(name, "points", rows["points"])
    _finite(name, "guide_weights", rows["gw"])
    _finite(name, "surface_bary", rows["sb"])
    if rows["uv"] is not None:
        _finite(name, "st", rows["uv"])


def _check(g: GroomLayerContent) -> dict:
    """Every field of ``g`` checked: :func:`_check_static` and :func:`_check_hairs`."""
    return dict(_check_static(g), **_check_hairs(g))


# --------------------------------------------------------------------------------------------
# colours


def guide_colors(guide_index) -> np.ndarray:
    """``(G, 3)`` float32 readable colours, distinct for neighbouring numbers, from the numbers alone.

    Hue steps by the golden ratio (neighbouring guides far apart on the wheel); saturation and
    value cycle over three levels so that hues that come close again still differ.
    """
    i = np.asarray(guide_index, dtype=np.int64).reshape(-1)
    h = np.mod(i * 0.6180339887498949, 1.0)
    s = np.array([0.70, 0.50, 0.85])[np.mod(i, 3)]
    v = np.array([0.95, 0.80, 0.65])[np.mod(i // 3, 3)]
    k = np.mod(np.array([5.0, 3.0, 1.0])[None, :] + h[:, None] * 6.0, 6.0)
    rgb = v[:, None] - v[:, None] * s[:, None] * np.clip(np.minimum(k, 4.0 - k), 0.0, 1.0)
    rgb[i < 0] = 0.3  # no guide: grey
    return rgb.astype(np.float32)


# --------------------------------------------------------------------------------------------
# authoring (Sdf, inside one ChangeBlock)


def _attr(prim_spec, name, type_name, value, *, uniform=False, interpolation=None):
    spec = Sdf.AttributeSpec(prim_spec, name, type_name,
                             Sdf.VariabilityUniform if uniform else Sdf.VariabilityVarying)
    spec.default = value
    if interpolation is not None:
        spec.SetInfo("interpolation", interpolation)
    return spec


def _parent_is_world(parent_to_world: np.ndarray) -> bool:
    """World points are the parent's as they are (:func:`_to_parent` then copies nothing)."""
    return bool(np.array_equal(np.linalg.inv(parent_to_world), np.eye(4)))


def _to_parent(points: np.ndarray, parent_to_world: np.ndarray) -> np.ndarray:
    """``(P, 3)`` float32: world points in the parent's space, in chunks (no big temporaries)."""
    points = np.asarray(points).reshape(-1, 3)
    if _parent_is_world(parent_to_world):  # the common case: float32 points as they are, no copy
        return np.ascontiguousarray(points, dtype=np.float32)
    inv = np.linalg.inv(parent_to_world)
    out = np.empty(points.shape, np.float32)
    rot, move = inv[:3, :3].copy(), inv[3, :3].copy()
    chunk = 1 << 16
    buf = np.empty((min(chunk, points.shape[0]), 3))
    for start in range(0, points.shape[0], chunk):  # chunks of 65536 points, not a per-curve loop
        stop = min(start + chunk, points.shape[0])
        b = buf[: stop - start]
        np.matmul(points[start:stop].astype(np.float64), rot, out=b)
        b += move
        out[start:stop] = b
    return out


def _vt_view(out, owned: bool = False):
    """A writable numpy view of a fresh Vt array's own buffer, or None when its layout is not
    the one relied on (C-contiguous rows of its scalar type) or it is empty.

    ``np.asarray`` of a Vt array is a read-only view of its buffer; a fresh Vt array is its
    buffer's one holder until it is returned, so filling the buffer through its address is
    filling the array (``FromNumpy`` instead copies element by element: ~4x slower, measured
    on 1M hairs' per-hair primvars).
    """
    ro = np.asarray(out)
    if ro.size == 0 or not ro.flags.c_contiguous:
        return None
    buf = (ctypes.c_char * ro.nbytes).from_address(ro.__array_interface__["data"][0])
    if owned:  # the view (through its base) keeps the Vt array alive, however long it is held
        buf.owner = out
    return np.frombuffer(buf, ro.dtype).reshape(ro.shape)


def _vt_copy(vt_type, a: np.ndarray, dtype, width: int):
    """``vt_type`` holding ``a`` as ``dtype`` rows of ``width`` (the bytes ``FromNumpy`` writes)."""
    a = np.asarray(a).reshape((-1, width) if width > 1 else -1)
    out = vt_type(a.shape[0])
    view = _vt_view(out)
    if view is None or view.dtype != np.dtype(dtype) or view.shape != a.shape:
        return vt_type.FromNumpy(np.ascontiguousarray(a, dtype=dtype))
    view[...] = a
    return out


def _vec3f(a) -> Vt.Vec3fArray:
    return _vt_copy(Vt.Vec3fArray, a, np.float32, 3)


native.declare("fu_pin_ends_f32", None, native.c_int64, native.c_int64, native.c_int64, native.c_int64,
               native.c_void_p, native.c_void_p)

#: rows per block of the compiled pinning (two blocks or more run on two threads)
PIN_BLOCK = 1 << 17


def _pin_into(out: np.ndarray, values: np.ndarray, phantoms: int, threads: int | None = None) -> None:
    """Write ``values (H, C[, w])`` into ``out (H, C + 2 * phantoms[, w])`` float32 as
    :func:`core.curves.pin_ends` makes it: each row's first and last value repeated
    ``phantoms`` more times."""
    h, c = values.shape[:2]
    lib = native.library()
    if (lib is not None and values.dtype == np.float32 and values.flags.c_contiguous and out.flags.c_contiguous
            and out.dtype == np.float32 and out.shape == (h, c + 2 * phantoms) + values.shape[2:] and h and c):
        width = int(np.prod(values.shape[2:], dtype=np.int64))
        step = (c + 2 * phantoms) * width

        def work(a):
            b = min(h, a + PIN_BLOCK)
            lib.fu_pin_ends_f32(b - a, c, width, phantoms, values.ctypes.data + a * c * width * 4,
                                out.ctypes.data + a * step * 4)

        run_blocks(work, range(0, h, PIN_BLOCK), threads)
        return
    out[:, phantoms:phantoms + c] = values
    if phantoms:
        out[:, :phantoms] = values[:, :1]
        out[:, phantoms + c:] = values[:, -1:]


def _pinned_vt(vt_type, values: np.ndarray, phantoms: int):
    """``vt_type`` (``Vt.Vec3fArray`` or ``Vt.FloatArray``) holding ``values (H, C[, 3])`` float32
    in the layer's form, each row's first and last value repeated ``phantoms`` more times
    (:func:`core.curves.pin_ends`), written straight into the new array's own buffer.

    ``FromNumpy`` copies element by element into a fresh allocation; pinning first made one
    more copy of the same size. Here the only array of that size is the Vt one, filled through
    :func:`_vt_view` (measured on 1M hairs x 10 layer points: ~0.15 s and one 120 MB buffer
    less). The bytes are pin_ends' exactly.
    """
    h, c = values.shape[:2]
    k = c + 2 * phantoms
    n = h * k
    out = vt_type(n)
    if n == 0:
        return out
    view = _vt_view(out)
    if view is None or view.dtype != np.float32 or view.shape[0] != n:  # not the layout relied on
        shape = np.asarray(out).shape
        return vt_type.FromNumpy(pin_ends(np.ascontiguousarray(values, np.float32), phantoms).reshape(shape))
    _pin_into(view.reshape((h, k) + values.shape[2:]), values, phantoms)
    del view
    return out


native.declare("fu_pin_ends_in_place_f32", native.c_int64, native.c_int64, native.c_int64, native.c_int64, native.c_int64,
               native.c_void_p)


def layer_points_buffer(h: int, c: int, curve_type: str, curve_form: str, *, owned: bool = False):
    """``(buffer, front)``: a ``Vt.Vec3fArray`` as long as the layer's points of ``h`` hairs of
    ``c`` points in the curve form of ``curve_type`` / ``curve_form``, and ``front (h, c, 3)``
    float32, a writable C-contiguous view of its first ``h * c`` points. Grow the hairs into
    ``front`` and give the buffer as :attr:`GroomLayerContent.points_buffer`: the writer makes
    the curve form in place (:func:`_pin_in_place`) instead of copying every point into a new
    Vt array (one array of the layer's size instead of two, and a copy less). ``None`` when
    the Vt array's layout is not the one relied on (see :func:`_vt_view`) or it is empty.
    ``owned``: ``front`` keeps the buffer alive (else the caller must hold the buffer as long
    as it uses ``front``: a session hands its fur, views included, to its callers)."""
    phantoms = phantoms_for(curve_type, curve_form)
    n = int(h) * (int(c) + 2 * phantoms)
    if n == 0:
        return None
    buffer = Vt.Vec3fArray(n)
    view = _vt_view(buffer, owned=owned)
    if view is None or view.dtype != np.float32 or view.shape != (n, 3):
        return None
    return buffer, view[: int(h) * int(c)].reshape(int(h), int(c), 3)


def _pin_in_place(buffer, h: int, c: int, phantoms: int, block: int = 1 << 16) -> int | None:
    """The layer's curve form made inside ``buffer``, whose front holds ``(h, c, 3)`` points:
    what :func:`_pin_into` writes from a separate array, the same bytes (without the kernels:
    numpy in blocks of ``block`` hairs, the last block first).

    Returns what the kernel saw of the points on the way: the first hair with a point that is
    not finite, -1 when every point is; None when nothing looked (no kernels, no phantoms: the
    writer's own check runs later)."""
    if phantoms == 0 or h == 0:
        return None
    view = _vt_view(buffer)
    lib = native.library()
    if lib is not None:
        return int(lib.fu_pin_ends_in_place_f32(h, c, 3, phantoms, view.ctypes.data))
    flat, k, step = view.reshape(-1), c + 2 * phantoms, max(int(block), 1)
    for a in range(((h - 1) // step) * step, -1, -step):  # the last block first (see the kernel)
        b = min(h, a + step)
        rows = flat[a * c * 3: b * c * 3].reshape(b - a, c, 3).copy()
        _pin_into(flat[a * k * 3: b * k * 3].reshape(b - a, k, 3), rows, phantoms, threads=1)
    return None


def _unpin_in_place(buffer, h: int, c: int, phantoms: int, block: int = 1 << 16) -> None:
    """Undo :func:`_pin_in_place`: the front of ``buffer`` holds the ``(h, c, 3)`` points again,
    the bytes they had before it (each row moves towards the front, the first block first:
    no row is overwritten before it has moved)."""
    if phantoms == 0 or h == 0:
        return
    flat, k, step = _vt_view(buffer).reshape(-1), c + 2 * phantoms, max(int(block), 1)
    for a in range(0, h, step):
        b = min(h, a + step)
        rows = flat[a * k * 3: b * k * 3].reshape(b - a, k, 3)[:, phantoms:phantoms + c].copy()
        flat[a * c * 3: b * c * 3].reshape(b - a, c, 3)[...] = rows


def _ints(a) -> Vt.IntArray:
    return _vt_copy(Vt.IntArray, a, np.int32, 1)


def _widths_values(w: np.ndarray, hair_c: int, phantoms: int = 0):
    """``(Vt.FloatArray, interpolation, widths)``: one value when every width is equal (``widths``
    that float), else one per point in the layer's form (``widths`` the ``(H, c)`` float32 array)."""
    if w.size and (w == w.flat[0]).all():
        return Vt.FloatArray([float(w.flat[0])]), UsdGeom.Tokens.constant, float(w.flat[0])
    full = w if w.ndim == 2 else np.repeat(w[:, None], hair_c, axis=1)
    vt = _pinned_vt(Vt.FloatArray, np.asarray(full, dtype=np.float32), phantoms)
    return vt, UsdGeom.Tokens.vertex, np.asarray(vt).reshape(full.shape[0], -1)  # (H, c) as written


def _check_transform(g, parent_to_world) -> np.ndarray:
    m = np.asarray(parent_to_world, dtype=np.float64)
    if not np.isfinite(m).all() or abs(np.linalg.det(m[:3, :3])) < 1e-300:
        _fail(g.name, "the skin's parent transform is singular; the fur cannot be put in its space")
    return m


def _fronts(buffer, points: np.ndarray, n: int) -> bool:
    """``points`` is the front of ``buffer`` (:func:`layer_points_buffer`), which holds ``n``
    points: the same address, float32, C-contiguous."""
    if buffer is None or len(buffer) != n or points.dtype != np.float32 or not points.flags.c_contiguous:
        return False
    front = np.asarray(buffer)
    return bool(front.size) and points.__array_interface__["data"][0] == front.__array_interface__["data"][0]


def is_front_of(buffer, points) -> bool:
    """``points`` is the front of ``buffer`` (:func:`layer_points_buffer`): what the writer
    makes the layer's curve form in place from. False for a ``buffer`` of None."""
    return buffer is not None and _fronts(buffer, np.asarray(points), len(buffer))


def _prepare_hairs(g: GroomLayerContent, arrays: dict, m: np.ndarray):
    """The Vt values of one part's hairs, and for the proxy their points in P's space and widths,
    both in the layer's curve form: ``(values, points (H*c, 3), widths (H, c) or a float)``."""
    h, hair_c = arrays["points"].shape[:2]
    # the one place the layer's curve form is made: every vertex array from here on (points,
    # widths, the proxy's) is in the layer's form, C + 2 * phantoms points per hair
    phantoms = phantoms_for(g.curve_type, g.curve_form)
    c = hair_c + 2 * phantoms
    if _fronts(g.points_buffer, arrays["points"], h * c) and _parent_is_world(m):
        # grown into the front of the layer's own buffer (layer_points_buffer), in world space
        # that is the parent's: the form made in place
        vt_points = g.points_buffer
        seen = _pin_in_place(vt_points, h, hair_c, phantoms)
        try:
            if seen is not None and seen >= 0:  # the check's own message (count, first hair)
                _finite(g.name, "points", np.asarray(vt_points).reshape(h, c, 3))
            return _hair_values(g, arrays, vt_points, seen == -1, hair_c, phantoms)
        except BaseException:
            if g.keep_front:  # the caller's hairs as they were
                _unpin_in_place(vt_points, h, hair_c, phantoms)
            raise
    vt_points = _pinned_vt(Vt.Vec3fArray, _to_parent(arrays["points"].reshape(-1, 3), m).reshape(h, hair_c, 3),
                           phantoms)
    return _hair_values(g, arrays, vt_points, False, hair_c, phantoms)


def _hair_values(g: GroomLayerContent, arrays: dict, vt_points, points_checked: bool, hair_c: int, phantoms: int):
    """:func:`_prepare_hairs` once the points are in the layer's form (``vt_points``)."""
    h, c = arrays["points"].shape[0], hair_c + 2 * phantoms
    local = np.asarray(vt_points)  # a view of the Vt array: the proxy's hairs are taken from it
    vt_widths, widths_interp, widths = _widths_values(arrays["widths"], hair_c, phantoms)
    extent = UsdGeom.Curves.ComputeExtent(vt_points, vt_widths) if h else None
    v = dict(
        curve_type=g.curve_type, curve_form=g.curve_form if g.curve_type == "cubic" else None, points=vt_points, widths=vt_widths, widths_interp=widths_interp,
        extent=extent, counts=_ints(np.full(h, c)),
        gi=_vt_copy(Vt.Vec3iArray, arrays["gi"], np.int32, 3),
        gw=_vec3f(arrays["gw"]),
        sf=_ints(arrays["sf"]), stri=_ints(arrays["stri"]),
        sb=_vt_copy(Vt.Vec2fArray, arrays["sb"], np.float32, 2),
        ids=_ints(arrays["ids"]),
        uv=None if arrays["uv"] is None else
        _vt_copy(Vt.Vec2fArray, arrays["uv"], np.float32, 2),
        hairs=int(h), guide_count=None if g.guide_count is None else int(g.guide_count),
        points_checked=points_checked)
    return v, local, widths


def _prepare_static(g: GroomLayerContent, arrays: dict, m: np.ndarray, cell_name: str) -> dict:
    """The Vt values of what a groom writes once: style mesh, skin cells, paths."""
    keep = arrays["keep"]
    sp, tris, sgi = arrays["sp"], arrays["tris"], arrays["sgi"]
    colors = arrays["colors"] if arrays["colors"] is not None else guide_colors(sgi)
    if not keep.all():
        renumber = np.cumsum(keep) - 1
        tris = renumber[tris]
        sp, sgi, colors = sp[keep], sgi[keep], colors[keep]
    style_local = _to_parent(sp, m)
    vt_style_points = _vec3f(style_local)
    style_extent = UsdGeom.PointBased.ComputeExtent(vt_style_points) if len(sp) else None
    return dict(
        name=g.name, fur_path=g.fur_path, style_path=g.style_path, skin_path=str(Sdf.Path(g.skin_path)),
        curve_type=g.curve_type, curve_form=g.curve_form if g.curve_type == "cubic" else None,
        style_points=vt_style_points, style_extent=style_extent,
        style_counts=_ints(np.full(tris.shape[0], 3)), style_indices=_ints(tris),
        style_gi=_ints(sgi), style_colors=_vec3f(colors),
        style_left_handed=bool(np.linalg.det(m[:3, :3]) < 0),
        cell=_ints(arrays["cell"]), cell_name=cell_name, style_points_count=int(len(sp)),
        guide_count=None if g.guide_count is None else int(g.guide_count),
        proxy_path=g.proxy_path,
        guide_paths=sorted({str(Sdf.Path(p)) for p in (g.guide_paths or ())}))


def _written_rows(hv: dict, local: np.ndarray, h: int) -> dict:
    """Numpy views of a part's per-hair Vt values, keyed as :func:`_check_hairs` keys its arrays."""
    def view(key):
        return None if hv.get(key) is None else np.asarray(hv[key])

    return dict(points=local.reshape(h, -1, 3) if h else local.reshape(0, 0, 3), ids=view("ids"), gi=view("gi"),
                gw=view("gw"), sf=view("sf"), stri=view("stri"), sb=view("sb"), uv=view("uv"),
                points_checked=bool(hv.get("points_checked")))


class _ProxyRows:
    """The proxy's hairs gathered part by part (a hash of the id picks them: ``core.parts``)."""

    def __init__(self, share: float):
        self.share = float(share)
        self.rows = []      # per part: dict of arrays
        self.first = None   # the first hair of the groom: the proxy of a groom the hash picks none of

    def add(self, arrays: dict, local: np.ndarray, widths, c: int) -> None:
        """One part's hairs: ``local (H*c, 3)`` and ``widths`` (``(H, c)`` or a float) in the
        layer's form."""
        h = arrays["points"].shape[0]
        if h == 0:
            return
        pick = np.flatnonzero(proxy_mask(arrays["ids"], self.share))
        if self.first is None:
            self.first = self._take(arrays, local, widths, c, np.zeros(1, np.int64))
        if pick.size:
            self.rows.append(self._take(arrays, local, widths, c, pick))

    @staticmethod
    def _take(arrays, local, widths, c, rows):
        if isinstance(widths, float):
            w = np.full((rows.size, c), widths, np.float32)
        else:
            w = widths[rows]
        return dict(points=local.reshape(-1, c, 3)[rows], widths=w, gi=arrays["gi"][rows], gw=arrays["gw"][rows],
                    sf=arrays["sf"][rows], stri=arrays["stri"][rows], sb=arrays["sb"][rows],
                    uv=None if arrays["uv"] is None else arrays["uv"][rows])

    def values(self, c: int) -> dict:
        parts = self.rows or ([self.first] if self.first is not None else [])
        if not parts:
            return dict(points=Vt.Vec3fArray(), widths=Vt.FloatArray(), widths_interp=UsdGeom.Tokens.constant,
                        counts=Vt.IntArray(), extent=None, gi=Vt.Vec3iArray(), gw=Vt.Vec3fArray(), sf=Vt.IntArray(),
                        stri=Vt.IntArray(), sb=Vt.Vec2fArray(), uv=None, hairs=0)

        def cat(key):
            return np.concatenate([p[key] for p in parts])

        pts = cat("points")
        vt_points = _vec3f(pts)
        vt_widths, interp, _ = _widths_values(cat("widths"), c)  # already in the layer's form
        uv = None if parts[0]["uv"] is None else cat("uv")
        return dict(
            points=vt_points, widths=vt_widths, widths_interp=interp, counts=_ints(np.full(pts.shape[0], c)),
            extent=UsdGeom.Curves.ComputeExtent(vt_points, vt_widths),
            gi=_vt_copy(Vt.Vec3iArray, cat("gi"), np.int32, 3),
            gw=_vec3f(cat("gw")), sf=_ints(cat("sf")), stri=_ints(cat("stri")),
            sb=_vt_copy(Vt.Vec2fArray, cat("sb"), np.float32, 2),
            uv=None if uv is None else _vt_copy(Vt.Vec2fArray, uv, np.float32, 2),
            hairs=int(pts.shape[0]))


def _author_curves(prim, v: dict, *, ids=True):
    """The curve attributes and per-hair primvars of a fur part or of the proxy."""
    T = Sdf.ValueTypeNames
    uni = UsdGeom.Tokens.uniform
    type_, basis, wrap = topology_tokens(v["curve_type"], v["curve_form"])
    _attr(prim, "basis", T.Token, basis, uniform=True)
    _attr(prim, "curveVertexCounts", T.IntArray, v["counts"])
    if v["extent"] is not None:
        _attr(prim, "extent", T.Float3Array, v["extent"])
    _attr(prim, "points", T.Point3fArray, v["points"])
    _attr(prim, "primvars:fertility:guideIndices", T.Int3Array, v["gi"], interpolation=uni)
    _attr(prim, "primvars:fertility:guideWeights", T.Float3Array, v["gw"], interpolation=uni)
    if ids:
        _attr(prim, "primvars:fertility:id", T.IntArray, v["ids"], interpolation=uni)
    _attr(prim, "primvars:fertility:surfaceBary", T.Float2Array, v["sb"], interpolation=uni)
    _attr(prim, "primvars:fertility:surfaceFace", T.IntArray, v["sf"], interpolation=uni)
    _attr(prim, "primvars:fertility:surfaceTriangle", T.IntArray, v["stri"], interpolation=uni)
    if v["uv"] is not None:
        _attr(prim, "primvars:st", T.TexCoord2fArray, v["uv"], interpolation=uni)
    _attr(prim, "type", T.Token, type_, uniform=True)
    _attr(prim, "widths", T.FloatArray, v["widths"], interpolation=v["widths_interp"])
    _attr(prim, "wrap", T.Token, wrap, uniform=True)


def part_name(index: int) -> str:
    """``Part0003``: the prim name of part ``index`` of a groom."""
    return f"Part{int(index):04d}"


def parts_folder_for(output_path) -> str:
    """``<dir>/<stem>.parts``: the folder of the part layers of the fur layer ``<dir>/<stem>.<ext>``."""
    out = os.path.abspath(os.fspath(output_path))
    stem = os.path.splitext(os.path.basename(out))[0]
    return os.path.join(os.path.dirname(out), stem + ".parts")


def part_file_name(groom: str, index: int, ext: str) -> str:
    """``<groom>.part0003<ext>``: the layer file of part ``index`` of ``groom``."""
    return f"{groom}.part{int(index):04d}{ext}"


def _part_layer(md: dict, ext: str, name: str, v: dict):
    """One part's layer: ``def BasisCurves "<name>"`` (the default prim) and the stage metadata."""
    layer = Sdf.Layer.CreateAnonymous("part" + ext)
    with Sdf.ChangeBlock():
        _set_stage_metadata(layer, dict(md, default_prim=None, start_time_code=None, end_time_code=None))
        layer.defaultPrim = name
        prim = Sdf.CreatePrimInLayer(layer, "/" + name)
        prim.specifier = Sdf.SpecifierDef
        prim.typeName = "BasisCurves"
        prim.customData = _fur_custom_data(v, part=int(v["index"]))
        _author_curves(prim, v)
    return layer


def _author_groom(layer, v: dict):
    """One groom on the fur layer: the Xform of its parts (payloads), proxy, style mesh, overs."""
    T = Sdf.ValueTypeNames
    fur = Sdf.CreatePrimInLayer(layer, v["fur_path"])
    fur.specifier = Sdf.SpecifierDef
    fur.typeName = "Xform"
    data = {"parts": len(v["parts"]), "hairsPerPart": int(v["hairs_per_part"]), "hairs": int(v["hairs"])}
    if v["guide_count"] is not None:
        data["guideCount"] = int(v["guide_count"])
    fur.customData = {"fertility": data}
    _attr(fur, "purpose", T.Token, UsdGeom.Tokens.render, uniform=True)
    fur_rel = Sdf.RelationshipSpec(fur, "proxyPrim", custom=False, variability=Sdf.VariabilityUniform)
    fur_rel.targetPathList.explicitItems = [Sdf.Path(v["proxy_path"])]
    for part in v["parts"]:
        spec = Sdf.PrimSpec(fur, part["name"], Sdf.SpecifierDef, "BasisCurves")
        spec.payloadList.explicitItems = [Sdf.Payload(part["asset"])]
        if part["extent"] is not None:  # bounds of an unloaded part
            _attr(spec, "extent", T.Float3Array, part["extent"])
    _author_proxy(layer, v)

    style = Sdf.CreatePrimInLayer(layer, v["style_path"])
    style.specifier = Sdf.SpecifierDef
    style.typeName = "Mesh"
    if v["style_extent"] is not None:
        _attr(style, "extent", T.Float3Array, v["style_extent"])
    _attr(style, "faceVertexCounts", T.IntArray, v["style_counts"])
    _attr(style, "faceVertexIndices", T.IntArray, v["style_indices"])
    if v["style_left_handed"]:
        _attr(style, "orientation", T.Token, UsdGeom.Tokens.leftHanded, uniform=True)
    _attr(style, "points", T.Point3fArray, v["style_points"])
    _attr(style, "primvars:displayColor", T.Color3fArray, v["style_colors"], interpolation=UsdGeom.Tokens.vertex)
    _attr(style, "primvars:fertility:guideIndex", T.IntArray, v["style_gi"], interpolation=UsdGeom.Tokens.vertex)
    _attr(style, "purpose", T.Token, UsdGeom.Tokens.guide, uniform=True)
    _attr(style, "subdivisionScheme", T.Token, UsdGeom.Tokens.none, uniform=True)

    skin = Sdf.CreatePrimInLayer(layer, v["skin_path"])  # over (CreatePrimInLayer's specifier)
    _attr(skin, v["cell_name"], T.IntArray, v["cell"], interpolation=UsdGeom.Tokens.vertex)
    for path in v["guide_paths"]:
        guide = Sdf.CreatePrimInLayer(layer, path)  # over: guides show with the guide purpose
        if "purpose" not in guide.attributes:
            _attr(guide, "purpose", T.Token, UsdGeom.Tokens.guide, uniform=True)


def _fur_custom_data(v: dict, **first) -> dict:
    """``customData`` of a fur curves prim (a part or the proxy): ``first``, then the guide count
    and the curve form when known (key paths ``fertility:guideCount``, ``fertility:curveForm``)."""
    data = dict(first)
    if v["guide_count"] is not None:
        data["guideCount"] = int(v["guide_count"])
    if v["curve_form"] is not None:
        data["curveForm"] = v["curve_form"]
    return {"fertility": data}


def _author_proxy(layer, v: dict):
    """``<name>Proxy``: a decimated copy of the fur in ``proxy`` purpose (see the contract)."""
    T = Sdf.ValueTypeNames
    p = dict(v["proxy"], curve_type=v["curve_type"], curve_form=v["curve_form"])
    proxy = Sdf.CreatePrimInLayer(layer, v["proxy_path"])
    proxy.specifier = Sdf.SpecifierDef
    proxy.typeName = "BasisCurves"
    proxy.customData = _fur_custom_data(v, proxyShare=float(v["proxy_share"]))
    _author_curves(proxy, p, ids=False)
    _attr(proxy, "purpose", T.Token, UsdGeom.Tokens.proxy, uniform=True)


def _set_stage_metadata(layer, md: dict):
    root = layer.pseudoRoot
    root.SetInfo("upAxis", md["up_axis"])
    root.SetInfo("metersPerUnit", float(md["meters_per_unit"]))
    if md.get("default_prim"):
        layer.defaultPrim = md["default_prim"]
    layer.timeCodesPerSecond = float(md["time_codes_per_second"])
    layer.framesPerSecond = float(md["frames_per_second"])
    if md.get("start_time_code") is not None:
        layer.startTimeCode = float(md["start_time_code"])
    if md.get("end_time_code") is not None:
        layer.endTimeCode = float(md["end_time_code"])


def _metadata_dict(metadata) -> dict:
    defaults = dict(up_axis="Y", meters_per_unit=0.01, default_prim=None, time_codes_per_second=24.0,
                    frames_per_second=24.0, start_time_code=None, end_time_code=None, default_time=None)
    if metadata is None:
        return defaults
    if isinstance(metadata, Mapping):
        src = dict(metadata)
    else:
        src = {k: getattr(metadata, k) for k in defaults if hasattr(metadata, k)}
    defaults.update({k: v for k, v in src.items() if k in defaults})
    if defaults["up_axis"] not in ("Y", "Z"):
        raise OutputError(f"upAxis must be 'Y' or 'Z', found {defaults['up_axis']!r}")
    return defaults


def _plain(value):
    """A value USD dictionaries hold, deterministically: scalars as is, the rest as JSON text."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        v = int(value)
        return v if -(2 ** 63) <= v < 2 ** 63 else str(v)
    if isinstance(value, (float, np.floating)):
        return float(value)
    if isinstance(value, str):
        return value
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in sorted(value.items(), key=lambda kv: str(kv[0]))}
    if value is None:
        return "none"
    if isinstance(value, np.ndarray):
        value = value.tolist()
    try:
        return json.dumps(value, sort_keys=True, default=str)
    except (TypeError, ValueError):
        return str(value)


# --------------------------------------------------------------------------------------------
# the entry point


class FurWriter:
    """Writes the layers of one run part by part (see the contract), with bounded memory.

    ::

        w = FurWriter(output_path, input_path, metadata, provenance, input_stage=stage)
        w.begin_groom(content_of_the_first_part, share=proxy_share)  # style mesh, skin cells, ...
        for each part: w.add_part(content_of_that_part)              # exported, fsync started
        paths = w.finish()                                           # fur layer, entry, replace

    Each part is exported to a temporary file beside its target in ``<stem>.parts/`` as soon
    as it is given (so only one part's arrays are alive) and its fsync started; ``validate_part``
    checks it when the next part comes (the last one, in :meth:`finish`, once the fur and entry
    layers are exported); nothing replaces anything before :meth:`finish` has exported and
    checked every layer and every fsync is done. :meth:`abort` (or an
    exception inside :meth:`finish`) removes every temporary file.
    """

    def __init__(self, output_path, input_path, metadata, provenance=None, *, input_stage=None,
                 validate=None, validate_part=None, timings: dict | None = None, parts_folder=None,
                 while_flushing=None):
        """``while_flushing``: a function of no arguments that :meth:`finish` runs on a thread
        once every layer is exported, checked and its fsync under way, while it waits for the
        disk: the caller's own work beside the disk's
        (the command gives its heap's free pages back to the OS there, which its exit would
        otherwise do while the caller waits)."""
        self._while_flushing = while_flushing
        self._clock = time.perf_counter
        self._t0 = self._clock()
        self.fur_target, self.entry_target = check_output_path(output_path, input_path, stage=input_stage)
        self.parts_dir = parts_folder_for(self.fur_target) if parts_folder is None else \
            os.path.abspath(os.fspath(parts_folder))
        if os.path.dirname(self.parts_dir) != os.path.dirname(self.fur_target):
            raise OutputError(f"{parts_folder}: the part layers' folder must be beside the fur layer")
        if os.path.exists(self.parts_dir) and not os.path.isdir(self.parts_dir):
            raise OutputError(f"{output_path}: {self.parts_dir} (the folder of the part layers) is a file")
        self.ext = os.path.splitext(self.fur_target)[1]
        self.input_path, self.input_stage, self.provenance = input_path, input_stage, provenance
        self.validate, self.timings = validate, timings
        self.validate_part = validate if validate_part is None else validate_part
        self.md = _metadata_dict(metadata)
        self.grooms: list[dict] = []
        self.temps: list[tuple[str, str]] = []   # (temporary file, target)
        self._made_dir = False
        self._paths: dict[str, str] = {}
        self._skins: dict[str, int] = {}
        self._stage_for_xform = input_stage
        self._spent = dict(check=0.0, prepare=0.0, author=0.0, export=0.0)
        self._syncs = _Syncs()
        self._pending_part = None  # (tmp, its layer) exported last, not yet checked by validate_part

    def _check_pending_part(self) -> None:
        if self._pending_part is not None:
            pending, self._pending_part = self._pending_part, None
            self.validate_part(pending[0])  # finds the layer open: pending holds it (see _export_checked)

    # ------------------------------------------------------------------ grooms and parts
    def begin_groom(self, g: GroomLayerContent, *, share: float | None = None, cells_shared: bool = False):
        """Start groom ``g`` (its style mesh, skin cells, paths; its hair arrays are not used).

        ``share``: the proxy's share of the hairs (default ``core.parts.proxy_share`` of ``g``'s
        hair count); ``cells_shared``: another groom of this run has the same skin (its cells go
        to ``primvars:fertility:cell:<name>``).
        """
        t = self._clock()
        if not self.md["default_prim"]:
            # the input has none: the skin's top prim, so the entry layer can be referenced as is
            self.md["default_prim"] = str(Sdf.Path(str(g.skin_path)).GetPrefixes()[0].name) \
                if Sdf.Path.IsValidPathString(str(g.skin_path)) else None
        arrays = _check_static(g)
        for p in (g.fur_path, g.proxy_path, g.style_path):
            if p in self._paths or p in self._skins:
                raise OutputError(f"groom {g.name!r}: prim path {p} is used twice in this output")
            self._paths[p] = g.name
            if self.input_stage is not None:
                prim = self.input_stage.GetPrimAtPath(p)
                if prim and not (prim.HasAttribute("primvars:fertility:guideIndices")
                                 or prim.HasAttribute("primvars:fertility:guideIndex")
                                 or prim.GetCustomDataByKey("fertility:parts") is not None):
                    raise OutputError(f"groom {g.name!r}: {p} already holds a {prim.GetTypeName() or 'typeless'} "
                                      f"prim in the input; choose another groom name")
        if str(g.skin_path) in self._paths:
            raise OutputError(f"groom {g.name!r}: prim path {g.skin_path} is used twice in this output")
        self._skins[str(g.skin_path)] = self._skins.get(str(g.skin_path), 0) + 1
        if self.input_stage is not None:
            _check_against_input(g, arrays, self.input_stage, self.md["default_time"])
        p2w = g.parent_to_world
        if p2w is None:
            if self._stage_for_xform is None and self.input_path is not None:
                from fertility_usd.usd.stage import open_stage  # local: only needed here
                self._stage_for_xform, _ = open_stage(self.input_path, load_all=False)
            if self._stage_for_xform is None:
                _fail(g.name, "parent_to_world is missing and there is no input stage to compute it on")
            from fertility_usd.usd.read import parent_to_world
            p2w = parent_to_world(self._stage_for_xform, g.skin_path, self.md["default_time"])
        m = _check_transform(g, p2w)
        cell_name = f"primvars:fertility:cell:{g.name}" if cells_shared else "primvars:fertility:cell"
        v = _prepare_static(g, arrays, m, cell_name)
        h = int(np.asarray(g.ids).shape[0])
        v.update(matrix=m, parts=[], hairs=0, points_per_curve=None, hairs_per_part=0,
                 proxy_share=float(proxy_share(h) if share is None else share), extent_box=None)
        v["proxy_rows"] = _ProxyRows(v["proxy_share"])
        self.grooms.append(v)
        self._spent["check"] += self._clock() - t

    def add_part(self, g, *, hairs_per_part: int | None = None) -> str:
        """Export the hairs of ``g`` as the next part of the groom begun last; returns its target.

        ``g``: a :class:`GroomLayerContent`, or a list holding one, which is emptied (the content
        handed over: its arrays are freed as soon as their Vt copies are made, if nothing else
        holds them).
        """
        if isinstance(g, list):
            g = g.pop()
        v = self.grooms[-1]
        if g.name != v["name"]:
            raise OutputError(f"groom {g.name!r}: a part given while groom {v['name']!r} is being written")
        t = self._clock()
        arrays = _check_hairs(g, floats_later=True)
        h, c = arrays["points"].shape[:2]
        if v["points_per_curve"] is None:
            v["points_per_curve"] = int(c)
        elif h and c != v["points_per_curve"]:
            _fail(g.name, f"every part needs the same points per curve; found {c} after {v['points_per_curve']}")
        t1 = self._clock()
        # a session keeps its hairs in the buffer's front: made again once the part is out
        kept = ((g.points_buffer, int(c), phantoms_for(g.curve_type, g.curve_form))
                if g.keep_front and g.points_buffer is not None else None)
        hv, local, widths = _prepare_hairs(g, arrays, v["matrix"])
        pinned = kept is not None and hv["points"] is kept[0]
        try:
            index = len(v["parts"])
            hv["index"] = index
            name_of_groom = g.name
            del arrays, g  # the Vt values hold what is written (the proxy's rows are taken from them)
            name = part_name(index)
            layer = _part_layer(self.md, self.ext, name, hv)
            extent = hv["extent"]
            t2 = self._clock()
            if not os.path.isdir(self.parts_dir):
                os.makedirs(self.parts_dir, exist_ok=True)
                self._made_dir = True
            file_name = part_file_name(name_of_groom, index, self.ext)
            target = os.path.join(self.parts_dir, file_name)
            if index == 0:
                for stale in _part_files(self.parts_dir, v["name"]):
                    remove_stale_temps(os.path.join(self.parts_dir, stale))
            remove_stale_temps(target)
            tmp = temp_path(target)
            self.temps.append((tmp, target))
            written = _export_checked(layer, tmp, target, ["/" + name], self._syncs)
            # the floats' checks and the proxy's hairs once the part is on its way to disk (its fsync
            # runs meanwhile; a check that fails leaves nothing: the writer's temporary files go),
            # both on the values written: the proxy's bytes are the ones the arrays given would make
            rows = _written_rows(hv, local, h)
            _check_written_floats(name_of_groom, rows)
            v["proxy_rows"].add(rows, local, widths, int(local.shape[0] // max(h, 1)) if h else int(c))
            del rows
            del layer, hv, local, widths  # the layer held the Vt values: freed with it
        finally:
            if pinned:
                _unpin_in_place(kept[0], h, kept[1], kept[2])
            kept = None
        if self.validate_part is not None:
            # checked when the next part comes, or, the last, while the fur layer's fsync runs:
            # the end of a run then waits on the disk, not on this check
            self._check_pending_part()
            self._pending_part = (tmp, written)
        del written
        v["parts"].append(dict(name=name, asset=f"./{os.path.basename(self.parts_dir)}/{file_name}",
                               extent=extent, hairs=int(h)))
        v["hairs"] += int(h)
        v["hairs_per_part"] = max(int(v["hairs_per_part"]), int(hairs_per_part or 0), int(h))
        if extent is not None:
            e = np.asarray(extent, np.float64)
            v["extent_box"] = e if v["extent_box"] is None else np.stack([np.minimum(v["extent_box"][0], e[0]),
                                                                        np.maximum(v["extent_box"][1], e[1])])
        self._spent["check"] += t1 - t
        self._spent["prepare"] += t2 - t1
        self._spent["export"] += self._clock() - t2
        return target

    # ------------------------------------------------------------------ the fur and entry layers
    def finish(self) -> list[str]:
        """Author the fur layer and the entry layer, check them, then move every file into place:
        the parts first, then the fur layer, the entry layer last. Returns ``[fur, entry]``."""
        try:
            return self._finish()
        except BaseException:
            self.abort()
            raise

    def _finish(self) -> list[str]:
        if not self.grooms:
            raise OutputError("no groom to write")
        t = self._clock()
        from fertility_usd import __version__
        md, fur_target = self.md, self.fur_target
        for v in self.grooms:
            if not v["parts"]:
                _fail(v["name"], "no part was written")
            v["extent"] = None if v["extent_box"] is None else Vt.Vec3fArray.FromNumpy(
                np.asarray(v["extent_box"], np.float32))
            c = (v["points_per_curve"] or 2) + 2 * phantoms_for(v["curve_type"], v["curve_form"] or "")
            v["proxy"] = v.pop("proxy_rows").values(c)
        fur_dir = os.path.dirname(fur_target)
        info = {"toolVersion": __version__}
        if self.input_path is not None:
            info["input"] = _relative_asset(os.path.realpath(os.fspath(self.input_path)), os.path.realpath(fur_dir))
        for k, val in (self.provenance or {}).items():
            if str(k) not in ("toolVersion", "input", "grooms"):
                info[str(k)] = _plain(val)
        info.setdefault("parameters", {})
        info["grooms"] = {v["fur_path"]: {"skinPath": v["skin_path"], "hairs": v["hairs"],
                                          "pointsPerCurve": int(v["points_per_curve"] or 0),
                                          "curveType": v["curve_type"], "parts": len(v["parts"]),
                                          **({"curveForm": v["curve_form"]} if v["curve_form"] else {}),
                                          "styleMeshPoints": v["style_points_count"]} for v in self.grooms}
        fur_layer = Sdf.Layer.CreateAnonymous("fur" + self.ext)
        with Sdf.ChangeBlock():
            _set_stage_metadata(fur_layer, md)
            fur_layer.customLayerData = {"fertility": info}
            for v in sorted(self.grooms, key=lambda v: v["fur_path"]):
                _author_groom(fur_layer, v)
        entry_layer = None
        if self.input_path is not None:
            entry_layer = Sdf.Layer.CreateAnonymous("entry.usda")
            _set_stage_metadata(entry_layer, md)
            entry_layer.customLayerData = {"fertility": {"toolVersion": __version__,
                                                         "furLayer": "./" + os.path.basename(fur_target)}}
            entry_layer.subLayerPaths = ["./" + os.path.basename(fur_target), info["input"]]
        t3 = self._clock()
        must = [p for v in self.grooms for p in [v["fur_path"], v["proxy_path"]]
                + [v["fur_path"] + "/" + part["name"] for part in v["parts"]]]
        jobs = [(fur_layer, fur_target, must)]
        if entry_layer is not None:
            jobs.append((entry_layer, self.entry_target, []))
        for _, target, _ in jobs:
            remove_stale_temps(target)  # left by a run killed outright
        layer_temps = []
        for layer, target, must_have in jobs:
            tmp = temp_path(target)
            self.temps.append((tmp, target))
            layer_temps.append(tmp)
            written = _export_checked(layer, tmp, target, must_have, self._syncs)
            if self.validate is not None and layer is fur_layer:
                self.validate(tmp)
            del written
        self._check_pending_part()  # the last part's, beside the fsyncs
        # the caller's own work (the command's heap trim) on a thread while this one only waits
        # for the disk: its mallocs would queue behind the trim's arena lock
        beside = _OnAThread(self._while_flushing) if self._while_flushing is not None else None
        try:
            self._syncs.wait()  # every layer of the run on disk before the first replace
        finally:
            if beside is not None:
                beside.join()
        self._syncs.close()
        t4 = self._clock()
        written_parts = set()
        for tmp, target in self.temps:  # parts first (in order), then the fur layer, the entry last
            os.replace(tmp, target)
            if os.path.dirname(target) == self.parts_dir:
                written_parts.add(os.path.basename(target))
            else:
                _fsync_dir(os.path.dirname(target))
            existing = Sdf.Layer.Find(target)
            if existing:
                existing.Reload(True)
        self.temps = []
        if os.path.isdir(self.parts_dir):
            _fsync_dir(self.parts_dir)
            # parts of an earlier run that this one no longer has (fewer parts, a groom renamed)
            for name in _part_files(self.parts_dir, None):
                if name not in written_parts and name.endswith(self.ext):
                    try:
                        os.unlink(os.path.join(self.parts_dir, name))
                    except OSError:
                        pass
        if self.timings is not None:
            self.timings.update(self._spent, author=t3 - t, export=self._spent["export"] + t4 - t3,
                                replace=self._clock() - t4, total=self._clock() - self._t0)
        return [target for _, target, _ in jobs]

    def abort(self) -> None:
        """Remove every temporary file of this run (and the parts folder if this run made it empty)."""
        self._syncs.close()
        for tmp, _ in self.temps:
            if os.path.exists(tmp):
                try:
                    os.unlink(tmp)
                except OSError:
                    pass
        self.temps = []
        if self._made_dir:
            try:
                os.rmdir(self.parts_dir)
            except OSError:
                pass


_PART_FILE = re.compile(r"^(?P<groom>.+)\.part(?P<index>\d{4,})\.(usdc|usda)$")


def _part_files(folder: str, groom: str | None) -> list[str]:
    """Names of the part layers in ``folder`` (of ``groom``, or of any groom)."""
    try:
        names = sorted(os.listdir(folder))
    except OSError:
        return []
    out = []
    for name in names:
        m = _PART_FILE.match(name)
        if m and (groom is None or m.group("groom") == groom):
            out.append(name)
    return out


def write_groom_layers(output_path, input_path, metadata, grooms, provenance=None, *,
                       input_stage=None, timings: dict | None = None, validate=None,
                       hairs_per_part: int | None = None) -> list[str]:
    """Write the fur layer at ``output_path``, its part layers and its entry layer; return the
    fur and entry paths.

    Parameters
    ----------
    output_path : str | os.PathLike
        ``.usdc`` (fast, for production) or ``.usda``.
    input_path : str | None
        The input asset (``open_stage``'s second value). ``None``: no entry layer is written.
    metadata : read.StageMetadata | Mapping | None
        Stage metadata to copy (``read.stage_metadata(stage)``).
    grooms : GroomLayerContent | sequence of GroomLayerContent
        Whole grooms, cut into parts of consecutive rows here (a groom too large to hold at
        once is written through :class:`FurWriter`, part by part).
    provenance : Mapping | None
        ``parameters`` (dict) and any other keys: stored in ``customLayerData["fertility"]``.
    input_stage : Usd.Stage, optional
        The input stage: used to compute a missing ``parent_to_world``, to refuse fur / style
        prim paths that already hold a prim in the input, and by :func:`check_output_path`.
    timings : dict, optional
        Filled with seconds per step (``check``, ``prepare``, ``author``, ``export``, ``replace``).
    validate : callable, optional
        ``validate(temp_layer_path)`` runs on every exported part layer and on the fur layer
        before anything is moved into place; an exception from it leaves the previous output
        untouched.
    hairs_per_part : int, optional
        At most this many hairs per part (default ``core.parts.default_hairs_per_part``).

    Returns
    -------
    list[str]
        ``[fur_layer_path, entry_layer_path]`` (absolute), or just the fur layer.

    Raises
    ------
    OutputError
        Bad output path (see :func:`check_output_path`), inconsistent arrays (naming the groom,
        the field and the first bad row), name clashes, or a layer that fails to export/reload.
    """
    if isinstance(grooms, GroomLayerContent):
        grooms = [grooms]
    grooms = list(grooms)
    if not grooms:
        raise OutputError("no groom to write")
    writer = FurWriter(output_path, input_path, metadata, provenance, input_stage=input_stage,
                       validate=validate, timings=timings)
    skins: dict[str, int] = {}
    for g in grooms:
        skins[str(g.skin_path)] = skins.get(str(g.skin_path), 0) + 1
    try:
        for g in grooms:
            writer.begin_groom(g, cells_shared=skins[str(g.skin_path)] > 1)
            pts = np.asarray(g.points)
            h = pts.shape[0] if pts.ndim == 3 else 0
            c = pts.shape[1] if pts.ndim == 3 else 2
            n = default_hairs_per_part(c) if hairs_per_part is None else max(int(hairs_per_part), 1)
            for a in range(0, max(h, 1), n):
                writer.add_part(g.rows(slice(a, min(a + n, h))), hairs_per_part=n)
    except BaseException:
        writer.abort()
        raise
    return writer.finish()


def _check_against_input(g: GroomLayerContent, arrays: dict, stage, default_time) -> None:
    """The skin exists in the input as a Mesh and ``skin_cell`` has one value per skin point."""
    prim = stage.GetPrimAtPath(str(g.skin_path))
    if not prim or not prim.IsA(UsdGeom.Mesh):
        found = "nothing" if not prim else f"a {prim.GetTypeName() or 'typeless'} prim"
        _fail(g.name, f"skin_path {g.skin_path} is {found} in the input, not a Mesh")
    attr = UsdGeom.Mesh(prim).GetPointsAttr()
    value = attr.Get(default_time if default_time is not None else Usd.TimeCode.EarliestTime())
    n = 0 if value is None else len(value)
    if arrays["cell"].shape[0] != n:
        _fail(g.name, f"skin_cell has {arrays['cell'].shape[0]} values but {g.skin_path} has {n} points")


def _export_checked(layer, tmp: str, target: str, must_have, syncs: "_Syncs | None" = None):
    """Export ``layer`` to ``tmp``, reopen it, check it holds ``must_have``, fsync it (on
    ``syncs``' thread when given: :meth:`_Syncs.wait` before anything replaces a target).

    Returns the layer reopened from ``tmp``: while it is held, a validator's stage on ``tmp``
    finds it open instead of reading the file again (measured: that second read often took
    ~0.1 s, waiting on the fsync writing the same file out)."""
    if os.path.exists(tmp):
        os.unlink(tmp)
    flusher = _start_flushing(tmp)
    try:
        ok = layer.Export(tmp)
    except Exception as exc:  # noqa: BLE001 - Tf.ErrorException and OS errors alike
        raise OutputError(f"{target}: could not write the layer ({str(exc).strip().splitlines()[-1]})") from None
    finally:
        _stop_flushing(flusher)
    if not ok or not os.path.exists(tmp):
        raise OutputError(f"{target}: could not write the layer (export failed)")
    try:
        check = Sdf.Layer.FindOrOpen(tmp)
    except Exception as exc:  # noqa: BLE001
        why = str(exc).strip().splitlines()[-1]
        raise OutputError(f"{target}: the layer written does not load back ({why})") from None
    if check is None:
        raise OutputError(f"{target}: the layer written does not load back")
    for path in must_have:
        if not check.GetPrimAtPath(path):
            raise OutputError(f"{target}: the layer written lacks {path}")
    if syncs is not None:
        syncs.start(tmp, target)
    else:
        _fsync_file(tmp)
    return check


native.declare("fu_flush_start", native.c_void_p, ctypes.c_char_p, ctypes.c_char_p, native.c_int64, native.c_int64)
native.declare("fu_flush_stop", native.c_int64, native.c_void_p)

#: how often the flushing thread of :func:`_start_flushing` asks the kernel to write the
#: export's dirty pages out (microseconds)
FLUSH_INTERVAL_US = 5000
#: flush layers while they are exported (see :func:`_start_flushing`). On: the 1M-hair bench
#: groom, 16 runs alternated on and off, each to a fresh output, both trees byte-compiled: the
#: write stage 0.565 s against 0.606 s (medians), the whole process 0.048 s sooner (13 pairs
#: of 16). The disk writes while USD packs the file, so the fsync after it, which the end of
#: the run waits for, has less left; the export itself is hardly slower. (Before the proxy,
#: the float checks and the heap trim moved inside the part's fsync, the same comparison was
#: within the noise.)
FLUSH_WHILE_EXPORTING = True
#: bytes behind the end of the file that the flushing leaves alone (USD may still be writing them)
FLUSH_LAG = 8 << 20


def _start_flushing(tmp: str):
    """A native thread (needs no GIL: USD's ``Export`` holds it) that starts the writeback of
    the file USD is exporting ``tmp`` through, as soon as that file exists and every
    :data:`FLUSH_INTERVAL_US` while it grows, so the disk works during the export and the fsync
    after it has less left (the fsync stays: it is what makes the bytes durable). USD writes
    ``<stem of tmp>.XXXXXX`` and renames it to ``tmp``: the thread looks for that prefix.
    Returns a handle for :func:`_stop_flushing`, or None (not Linux, no kernels)."""
    lib = native.library()
    if lib is None or not FLUSH_WHILE_EXPORTING:
        return None
    folder, base = os.path.split(os.path.abspath(tmp))
    prefix = os.path.splitext(base)[0] + "."
    handle = lib.fu_flush_start(os.fsencode(folder), os.fsencode(prefix), FLUSH_INTERVAL_US, FLUSH_LAG)
    return (lib, handle) if handle else None


def _stop_flushing(flusher) -> int:
    """Stop the thread of :func:`_start_flushing` and wait for it: it holds no file after this.
    Returns how many flushes it made."""
    if flusher is None:
        return 0
    lib, handle = flusher
    return int(lib.fu_flush_stop(handle))


def _fsync_file(path: str) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


#: fsyncs under way at once: the fur and entry layers' beside the last part's (two files synced
#: side by side here, 152 MB and 16 MB: 0.37-0.39 s against 0.43 s one after the other; the
#: entry's, queued behind the two, ended the run ~0.03 s after them)
SYNC_WORKERS = 3


class _OnAThread:
    """``fn()`` on a thread of its own from now; :meth:`join` waits and raises what it raised."""

    def __init__(self, fn):
        self._error = None

        def run():
            try:
                fn()
            except BaseException as exc:  # noqa: BLE001 - handed to join's caller
                self._error = exc

        self._thread = threading.Thread(target=run, name="fertility-beside-fsync", daemon=True)
        self._thread.start()

    def join(self) -> None:
        self._thread.join()
        if self._error is not None:
            raise self._error


class _Syncs:
    """fsyncs of exported layers on threads of their own (``os.fsync`` releases the GIL): the
    disk catches up while the run goes on (the next part, the fur layer, the checks), and
    :meth:`wait` is called before the first ``os.replace``, so no target is replaced by a file
    whose bytes are not on disk."""

    def __init__(self):
        self._pool = None
        self._pending = []   # (future, target)

    def start(self, path: str, target: str) -> None:
        if self._pool is None:
            from concurrent.futures import ThreadPoolExecutor

            self._pool = ThreadPoolExecutor(max_workers=SYNC_WORKERS, thread_name_prefix="fertility-fsync")
        self._pending.append((self._pool.submit(_fsync_file, path), target))

    def wait(self) -> None:
        """Every fsync started, done; OutputError naming the target of the first that failed."""
        pending, self._pending = self._pending, []
        failed = None
        for future, target in pending:
            exc = future.exception()
            if exc is not None and failed is None:
                failed = (target, exc)
        if failed is not None:
            raise OutputError(f"{failed[0]}: could not flush the layer written to disk ({failed[1]})")

    def close(self) -> None:
        """Wait for what is pending (errors ignored: the caller is removing the files) and stop."""
        for future, _ in self._pending:
            future.exception()
        self._pending = []
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None


def _fsync_dir(folder: str) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
