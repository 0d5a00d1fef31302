"""MeshStyle: every hair takes the blended shape of its three guides (the talk's Mesh Style GOP).

The guides and weights come from the style mesh (``core.style_mesh`` / ``core.weights``); the
pipeline stores the weights on the fur (``guide_indices``, ``guide_weights``) and the guide
shapes on the context (``ctx.guides``: a :class:`GuideShapes`). Each guide's offsets from its
root are turned by the minimal rotation from the guide's root normal to the hair's root normal
(``core.frames``), weighted and summed, and grown from the hair's root. So a hair on a curved
part leaves the skin the way its guides leave theirs, and never grows into it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from fertility_usd.errors import FertilityError
from fertility_usd.gops.context import chunks, output_points
from fertility_usd.gops.registry import register


@dataclass(eq=False)
class GuideShapes:
    offsets: np.ndarray   # (G, C, 3) guide points minus the guide's first point, world space
    normals: np.ndarray   # (G, 3) unit skin normal at each guide's snapped root (zeros if unused)


#: the least angle between a hair's first segment and the skin (sine of ~3 degrees)
MIN_ELEVATION = 0.05


def _turn_and_add(acc, rows, d, n_from, n_to, w):
    """``acc[:, rows] += w * R(n_from -> n_to) d`` without building matrices (Rodrigues).

    ``R v = c v + s x v + s (s . v) / (1 + c)`` with ``s = n_from x n_to``, ``c = n_from . n_to``
    (the minimal rotation of ``core.frames``); opposite normals get no turn.
    """
    s = np.cross(n_from, n_to)
    c = np.einsum("ij,ij->i", n_from, n_to)
    ok = c > -1.0 + 1e-9
    f = np.where(ok, 1.0 / np.where(ok, 1.0 + c, 1.0), 0.0)
    c = np.where(ok, c, 1.0)
    s = np.where(ok[:, None], s, 0.0)
    sx, sy, sz = (s[:, i, None] for i in range(3))
    dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
    cw = (c * w)[:, None]
    sdw = (sx * dx + sy * dy + sz * dz) * (f * w)[:, None]
    wc = w[:, None]
    acc[0, rows] += cw * dx + wc * (sy * dz - sz * dy) + sx * sdw
    acc[1, rows] += cw * dy + wc * (sz * dx - sx * dz) + sy * sdw
    acc[2, rows] += cw * dz + wc * (sx * dy - sy * dx) + sz * sdw


def _lift_first_segment(offsets: np.ndarray, normals) -> None:
    """Make every hair leave the skin: raise the whole hair (not just one point, so its shape is
    kept) until its first segment rises at least ``MIN_ELEVATION`` above each given normal's
    tangent plane. A guide lying almost flat on the skin would otherwise send neighbouring
    hairs, turned into slightly different frames, a little way into it.
    """
    for n in normals:
        for _ in range(2):
            d = offsets[:, 1] - offsets[:, 0]
            length = np.linalg.norm(d, axis=1)
            short = MIN_ELEVATION * length - np.einsum("ij,ij->i", d, n)
            rows = np.flatnonzero(short > 0)
            if rows.size == 0:
                break
            offsets[rows, 1:] += (1.05 * short[rows])[:, None, None] * n[rows, None, :]


@register("MeshStyle", params=[], doc="Shape every hair by blending its three guides (weights from the style "
                                      "mesh), each guide turned from its root frame into the hair's root frame; every hair leaves the skin at "
                                      "3 degrees or more.")
def mesh_style(fur, ctx):
    guides = getattr(ctx, "guides", None)
    if guides is None:
        raise FertilityError("MeshStyle needs the groom's guide shapes on the context (ctx.guides)")
    H = fur.count
    C = guides.offsets.shape[1]
    out = output_points(fur, ctx) if fur.points.shape[1:] == (C, 3) else np.empty((H, C, 3))
    gi = fur.guide_indices
    gw = fur.guide_weights
    face_normals = ctx.skin.face_normals()
    for a, b in chunks(H):
        n_h = fur.root_normal[a:b]
        acc = np.zeros((3, b - a, C))  # x, y, z planes: contiguous columns are ~3x faster here
        for k in range(3):
            w = gw[a:b, k]
            rows = np.flatnonzero(w > 0)
            if rows.size == 0:
                continue
            g = gi[a:b, k][rows]
            _turn_and_add(acc, rows, guides.offsets[g], guides.normals[g], n_h[rows], w[rows])
        offsets = np.moveaxis(acc, 0, -1)
        _lift_first_segment(offsets, (face_normals[fur.root_tri[a:b]], n_h))
        out[a:b] = offsets + fur.root_position[a:b, None, :]
    widths = fur.widths
    if widths.shape[1] != C:  # the chain starts from roots only: keep each hair's root width
        widths = np.repeat(widths[:, :1], C, axis=1)
    return replace(fur, points=out, widths=widths)
