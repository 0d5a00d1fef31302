"""A fur prim's hairs, whatever form its cubic curves are written in.

Renderers disagree on ``wrap = pinned`` (docs/renderers.md): Storm, hdPrman and Arnold >= 7.1.3
start a pinned cubic curve at its first point; Blender 4.5's importer, Cycles and MoonRay ignore
``pinned`` and draw the curve from about ``(P0 + 4 P1 + P2) / 6``, off the skin. So cubic fur has
two forms, recorded on the prim as ``customData["fertility"]["curveForm"]`` (key path
``fertility:curveForm``):

``explicit`` (the default)
    ``type = cubic``, ``basis = bspline``, ``wrap = nonperiodic``, and every hair's root and tip
    repeated twice more (:data:`fertility_usd.core.curves.BSPLINE_PHANTOMS`): ``C`` hair points
    are ``C + 4`` points in the layer, ``curveVertexCounts`` are ``C + 4``, and vertex widths get
    the same phantom values. Any reader then draws the curve from the root to the tip: it is what
    USD's own ``HdsiPinnedCurveExpandingSceneIndex`` makes of a pinned curve.
``pinned``
    ``type = cubic``, ``basis = bspline``, ``wrap = pinned``, ``C`` points per hair: smaller, for
    renderers that honour ``pinned``.

Linear fur is written as it is (``type = linear``, ``wrap = nonperiodic``) whatever the form
asked: a polyline starts at its first point in every reader. No form is recorded on it.

:func:`read_fur_curves` is the one place that turns a fur prim (a composed ``Usd.Prim`` or a
layer's ``Sdf.PrimSpec``) back into hair points ``(H, C, 3)``: validate, inspect, preview and the
animation / clip / assemble code all call it. It trusts the recorded form after checking it
against the data, and detects the form from ``wrap`` and the repeated end points where nothing
is recorded (a layer written before the record, or edited by hand).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pxr import Sdf, Usd

from fertility_usd.core.curves import BSPLINE_PHANTOMS, has_pinned_ends, unpin_ends
from fertility_usd.errors import InputError

__all__ = ["CURVE_FORMS", "DEFAULT_CURVE_FORM", "FORM_KEY", "FurCurves", "phantoms_for",
           "read_fur_curves", "topology_tokens"]

#: key path of the recorded form in a fur prim's customData
FORM_KEY = "fertility:curveForm"
CURVE_FORMS = ("explicit", "pinned")
DEFAULT_CURVE_FORM = "explicit"


def phantoms_for(curve_type: str, form: str) -> int:
    """Phantom points per hair end in the layer: 2 for explicit cubic fur, else 0."""
    return BSPLINE_PHANTOMS if curve_type == "cubic" and form == "explicit" else 0


def topology_tokens(curve_type: str, form: str) -> tuple[str, str, str]:
    """``(type, basis, wrap)`` written for fur of ``curve_type`` in ``form``."""
    if curve_type == "linear":
        return "linear", "bspline", "nonperiodic"
    return "cubic", "bspline", "pinned" if form == "pinned" else "nonperiodic"


@dataclass(eq=False)
class FurCurves:
    """One fur prim read back. ``H`` hairs of ``C`` hair points (phantom points dropped)."""

    path: str
    curve_type: str             # "cubic" | "linear" (the prim's type token)
    form: str                   # "explicit" | "pinned" | "linear" | "plain" (cubic curves as they are)
    recorded: str | None        # the form the prim records (None: detected)
    phantoms: int               # phantom points per hair end in the layer
    counts: np.ndarray          # (H,) int64 curveVertexCounts as stored
    uniform: bool               # one count for every hair, adding up to the points
    points: np.ndarray          # (H, C, 3) float32 hair points in the prim's space (a view of the
                                #   stored array, maybe read-only); (0, 2, 3) if not uniform
    widths: np.ndarray          # float32 hair widths: (H, C) vertex, (1,) constant, (H,) uniform, (0,) none
    widths_interpolation: str   # "vertex" | "constant" | "uniform" | "" (none) | as authored

    @property
    def hairs(self) -> int:
        return int(self.counts.shape[0])

    @property
    def points_per_hair(self) -> int:
        return int(self.points.shape[1]) if self.uniform else 0


class _Source:
    """Uniform access to a composed prim (values at a time) or a layer's prim spec (defaults)."""

    def __init__(self, prim, time):
        self.spec = isinstance(prim, Sdf.PrimSpec)
        self.prim = prim
        self.time = Usd.TimeCode.Default() if time is None else time

    @property
    def path(self) -> str:
        return str(self.prim.path if self.spec else self.prim.GetPath())

    def value(self, name):
        if self.spec:
            attr = self.prim.attributes.get(name)
            return None if attr is None else attr.default
        attr = self.prim.GetAttribute(name)
        return attr.Get(self.time) if attr else None

    def info(self, name, key):
        if self.spec:
            attr = self.prim.attributes.get(name)
            return None if attr is None else (attr.GetInfo(key) if attr.HasInfo(key) else None)
        attr = self.prim.GetAttribute(name)
        return attr.GetMetadata(key) if attr else None

    def recorded_form(self):
        if self.spec:
            return ((self.prim.customData or {}).get("fertility") or {}).get("curveForm")
        return self.prim.GetCustomDataByKey(FORM_KEY)


def read_fur_curves(prim, time=None) -> FurCurves:
    """The hair points and widths of the fur prim ``prim`` (``Usd.Prim`` or ``Sdf.PrimSpec``).

    ``time``: the time code a ``Usd.Prim``'s values are read at (default: the default time); a
    prim spec gives its default values.

    Raises
    ------
    InputError
        The prim records a form its data contradicts (naming the prim, the form and the first
        curve that breaks it), or records an unknown form.
    """
    src = _Source(prim, time)
    path = src.path
    tokens = [str(src.value(n) or fallback) for n, fallback in
              (("type", "cubic"), ("basis", "bezier"), ("wrap", "nonperiodic"))]
    curve_type, basis, wrap = tokens
    counts_v = src.value("curveVertexCounts")
    counts = np.zeros(0, np.int64) if counts_v is None else np.asarray(counts_v, np.int64).reshape(-1)
    pts_v = src.value("points")
    flat = np.zeros((0, 3), np.float32) if pts_v is None else np.asarray(pts_v, np.float32).reshape(-1, 3)
    H = counts.size
    K = int(counts[0]) if H else 0
    uniform = H > 0 and bool((counts == K).all()) and int(counts.sum()) == flat.shape[0]
    layer_pts = flat.reshape(H, K, 3) if uniform else None

    w_v = src.value("widths")
    w_flat = np.zeros(0, np.float32) if w_v is None else np.asarray(w_v, np.float32).reshape(-1)
    w_interp = str(src.info("widths", "interpolation") or ("" if w_v is None else "vertex"))
    vertex_w = uniform and w_interp == "vertex" and w_flat.size == H * K

    recorded = src.recorded_form()
    recorded = None if recorded is None else str(recorded)
    if curve_type == "linear":
        form = "linear"
    elif recorded is not None:
        if recorded not in CURVE_FORMS:
            raise InputError(f"{path}: customData {FORM_KEY} is {recorded!r}; expected one of "
                             f"{', '.join(CURVE_FORMS)}")
        form = recorded
        _check_recorded(path, form, basis, wrap, counts, uniform, layer_pts,
                        w_flat.reshape(H, K) if vertex_w else None)
    elif wrap == "pinned":
        form = "pinned"
    elif (basis == "bspline" and wrap == "nonperiodic" and uniform and K >= 2 * BSPLINE_PHANTOMS + 2
          and has_pinned_ends(layer_pts).all()
          and (not vertex_w or has_pinned_ends(w_flat.reshape(H, K)).all())):
        form = "explicit"
    else:
        form = "plain"
    n = BSPLINE_PHANTOMS if form == "explicit" else 0

    if uniform:
        points = unpin_ends(layer_pts, n)   # a view: no copy of a large groom
    else:
        points = np.zeros((0, 2, 3), np.float32)
    if vertex_w:
        widths = unpin_ends(w_flat.reshape(H, K), n)
    else:
        widths = w_flat
    return FurCurves(path=path, curve_type=curve_type, form=form, recorded=recorded, phantoms=n,
                     counts=counts, uniform=uniform, points=points, widths=widths,
                     widths_interpolation=w_interp)


def _check_recorded(path, form, basis, wrap, counts, uniform, layer_pts, vertex_widths) -> None:
    """The data holds the recorded form, or InputError naming the rule broken."""
    if form == "pinned":
        if wrap != "pinned":
            raise InputError(f"{path}: records {FORM_KEY} = 'pinned' but wrap is {wrap!r}")
        return
    if basis != "bspline" or wrap != "nonperiodic":
        raise InputError(f"{path}: records {FORM_KEY} = 'explicit' (a nonperiodic bspline) but basis is "
                         f"{basis!r} and wrap {wrap!r}")
    if counts.size == 0:
        return
    least = 2 * BSPLINE_PHANTOMS + 2
    if (counts < least).any():
        i = int(np.flatnonzero(counts < least)[0])
        raise InputError(f"{path}: records {FORM_KEY} = 'explicit' but curve {i} has {int(counts[i])} "
                         f"points (at least {least}: a hair's 2 plus {BSPLINE_PHANTOMS} phantom points per end)")
    if not uniform:
        raise InputError(f"{path}: records {FORM_KEY} = 'explicit' but its curves do not all have one "
                         f"point count adding up to the points")
    for what, values in (("points", layer_pts), ("widths", vertex_widths)):
        if values is None:
            continue
        ok = has_pinned_ends(values)
        if not ok.all():
            i = int(np.flatnonzero(~ok)[0])
            raise InputError(f"{path}: records {FORM_KEY} = 'explicit' but curve {i} of {ok.size} does not "
                             f"repeat its first and last {what} {BSPLINE_PHANTOMS} more times "
                             f"({int((~ok).sum())} curve(s) do not)")
