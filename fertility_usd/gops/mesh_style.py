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

from fertility_usd.core.frames import minimal_rotations
from fertility_usd.errors import FertilityError
from fertility_usd.gops.context import for_chunks, output_points
from fertility_usd.gops.registry import register


@dataclass(eq=False)
class GuideShapes:
    offsets: np.ndarray   # (G, C, 3) guide points minus the guide's first point, world space
    normals: np.ndarray   # (G, 3) unit skin normal at each guide's snapped root (zeros if unused)


#: the least angle between a hair's first segment and the skin (sine of ~3 degrees)
MIN_ELEVATION = 0.05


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
    # guide offsets as three contiguous (G, C) planes: gathers and arithmetic per coordinate
    planes = np.ascontiguousarray(np.moveaxis(guides.offsets, -1, 0))

    def block(a, b):
        n_h = fur.root_normal[a:b]
        acc = np.zeros((3, b - a, C))
        for k in range(3):
            w = gw[a:b, k]
            if not (w > 0).any():
                continue
            g = gi[a:b, k]
            # weight folded into the rotation: 9 products per hair instead of 3 per point
            M = minimal_rotations(guides.normals[g], n_h) * w[:, None, None]
            d = np.take(planes, g, axis=1)
            for i in range(3):
                acc[i] += M[:, i, 0, None] * d[0] + M[:, i, 1, None] * d[1] + M[:, i, 2, None] * d[2]
        offsets = np.moveaxis(acc, 0, -1)
        _lift_first_segment(offsets, (face_normals[fur.root_tri[a:b]], n_h))
        out[a:b] = offsets + fur.root_position[a:b, None, :]

    for_chunks(H, block, size=16384)
    widths = fur.widths
    if widths.shape[1] != C:  # the chain starts from roots only: keep each hair's root width
        widths = np.repeat(widths[:, :1], C, axis=1)
    return replace(fur, points=out, widths=widths)
