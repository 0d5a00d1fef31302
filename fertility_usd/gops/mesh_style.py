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
    #: what the offsets were resampled from (linear guides: the used guides' points, counts and
    #: rows), for a later resample after an edit to reuse the rows it cannot change
    source: tuple = None


#: the least angle between a hair's first segment and the skin (sine of ~3 degrees)
MIN_ELEVATION = 0.05


def _lift_first_segment(offsets: np.ndarray, normals) -> None:
    """Make every hair leave the skin: raise the whole hair (not just one point, so its shape is
    kept) until its first segment rises at least ``MIN_ELEVATION`` above each given normal's
    tangent plane. A guide lying almost flat on the skin would otherwise send neighbouring
    hairs, turned into slightly different frames, a little way into it.

    ``offsets`` is coordinate-major ``(n, 3, C)`` (offsets from the root), changed in place;
    ``normals`` a sequence of ``(n, 3)`` unit normals.
    """
    d = length = None
    for n in normals:
        for _ in range(2):
            if d is None:  # the first segments, again only after a lift changed them
                d = offsets[:, :, 1] - offsets[:, :, 0]
                length = np.sqrt(np.einsum("ij,ij->i", d, d))
            short = MIN_ELEVATION * length - np.einsum("ij,ij->i", d, n)
            rows = np.flatnonzero(short > 0)
            if rows.size == 0:
                break
            offsets[rows, :, 1:] += ((1.05 * short[rows])[:, None] * n[rows])[:, :, None].astype(offsets.dtype)
            d = None


@register("MeshStyle", params=[], doc="Shape every hair by blending its three guides (weights from the style "
                                      "mesh), each guide turned from its root frame into the hair's root frame; every hair leaves the skin at "
                                      "3 degrees or more.", local=True)
def mesh_style(fur, ctx):
    guides = getattr(ctx, "guides", None)
    if guides is None:
        raise FertilityError("MeshStyle needs the groom's guide shapes on the context (ctx.guides)")
    H = fur.count
    C = guides.offsets.shape[1]
    out = output_points(fur, ctx) if fur.points.shape[1:] == (C, 3) else np.empty((H, C, 3), np.float32)
    gi = fur.guide_indices
    gw = fur.guide_weights
    face_normals = ctx.skin.face_normals()
    # float32 like the layer: offsets are hair-sized, so float32's 6e-8 relative error is far
    # below anything visible, and every pass moves half the bytes. Coordinate-major guide
    # offsets (G, 3, C): gathering a hair's three guides gives a (9, C) block in place.
    offsets_g = np.ascontiguousarray(np.swapaxes(guides.offsets, 1, 2), np.float32)
    normals_g = guides.normals.astype(np.float32)

    def block(a, b):
        n = b - a
        n_h = fur.root_normal[a:b]
        n_h32 = n_h.astype(np.float32)
        g = gi[a:b]
        w = gw[a:b].astype(np.float32)
        # [hair, out coordinate, guide, in coordinate]: each guide's weighted rotation
        M = np.empty((n, 3, 3, 3), np.float32)
        for k in range(3):
            minimal_rotations(normals_g[g[:, k]], n_h32, scale=w[:, k], out=M[:, :, k, :])
        # all three guides in one batched (3, 9) @ (9, C) product per hair (an unused slot
        # has weight 0, so whichever guide it names adds nothing)
        acc = np.matmul(M.reshape(n, 3, 9), np.take(offsets_g, g, axis=0).reshape(n, 9, C))
        _lift_first_segment(acc, (face_normals[fur.root_tri[a:b]], n_h))
        root = fur.root_position[a:b].astype(np.float32)
        o = out[a:b]
        for k in range(3):  # per coordinate: (n, C) rows, not numpy's slow 3-wide transposed loop
            np.add(acc[:, k, :], root[:, k, None], out=o[:, :, k])

    for_chunks(H, block, size=16384)
    widths = fur.widths
    if widths.shape[1] != C:  # the chain starts from roots only: keep each hair's root width
        widths = np.repeat(widths[:, :1].astype(np.float32), C, axis=1)
    return replace(fur, points=out, widths=widths)
