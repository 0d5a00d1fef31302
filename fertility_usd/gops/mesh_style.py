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

from fertility_usd.core import native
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

    ``offsets`` is hair-minor ``(3, C, n)`` (offsets from the root), changed in place;
    ``normals`` a sequence of ``(n, 3)`` unit normals. Per hair: for each normal, at most two
    lifts, the second only when the first fell short (float32 rounding); the compiled kernel
    takes the same steps.
    """
    d = length = None
    for n in normals:
        n = np.asarray(n, np.float64)
        for _ in range(2):
            if d is None:  # the first segments, again only after a lift changed them
                d = offsets[:, 1] - offsets[:, 0]
                # sums written out left to right (not einsum, whose order is its own)
                length = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
            short = np.float32(MIN_ELEVATION) * length - (d[0] * n[:, 0] + d[1] * n[:, 1] + d[2] * n[:, 2])
            rows = np.flatnonzero(short > 0)
            if rows.size == 0:
                break
            up = ((1.05 * short[rows]) * n[rows].T).astype(offsets.dtype)
            offsets[:, 1:, rows] += up[:, None, :]
            d = None


def _styled_block(M: np.ndarray, O: np.ndarray) -> np.ndarray:
    """``(3, C, n)`` float32: each hair's ``(3, 9)`` rotation block times its ``(9, C)`` guide
    offsets, hair-minor. ``M (3, 3, 3, n)`` [out coordinate, guide, in coordinate, hair];
    ``O (3, C, 3, n)`` [coordinate, point, guide, hair].

    The nine products are summed in a fixed order (guide, then coordinate), not BLAS's, so the
    compiled kernel gives the same bits; hair-minor, every pass runs over long rows.
    """
    acc = M[:, 0, 0, None, :] * O[0, :, 0][None]
    term = np.empty_like(acc)
    for t in range(1, 9):
        k, j = divmod(t, 3)
        np.multiply(M[:, k, j, None, :], O[j, :, k][None], out=term)
        acc += term
    return acc


native.declare("fu_mesh_style", native.c_int64, *([native.c_int64] * 4), *([native.c_void_p] * 8), native.c_double,
               native.c_void_p)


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
    # below anything visible, and every pass moves half the bytes
    normals_g = np.ascontiguousarray(guides.normals, np.float32)
    lib = native.library()
    if lib is not None and C >= 2 and out.dtype == np.float32 and out.flags.c_contiguous:
        # the compiled block: one pass per hair, the same steps as _numpy_block; guide offsets
        # (G, 3, C), a hair's three guides read in place
        offsets_g = np.ascontiguousarray(np.swapaxes(guides.offsets, 1, 2), np.float32)
        face_normals64 = np.ascontiguousarray(face_normals, np.float64)

        def block(a, b):
            gw32 = np.ascontiguousarray(gw[a:b], np.float32)
            g = np.ascontiguousarray(gi[a:b], np.int64)
            n_h = np.ascontiguousarray(fur.root_normal[a:b], np.float64)
            root = np.ascontiguousarray(fur.root_position[a:b], np.float64)
            tri = np.ascontiguousarray(fur.root_tri[a:b], np.int64)
            bad = lib.fu_mesh_style(b - a, C, offsets_g.shape[0], face_normals64.shape[0],
                                    native.ptr(offsets_g, np.float32), native.ptr(normals_g, np.float32),
                                    native.ptr(g, np.int64), native.ptr(gw32, np.float32), native.ptr(n_h, np.float64),
                                    native.ptr(root, np.float64), native.ptr(tri, np.int64),
                                    native.ptr(face_normals64, np.float64), MIN_ELEVATION, native.ptr(out[a:b], np.float32))
            if bad:
                raise IndexError(f"MeshStyle: a guide index beyond the {offsets_g.shape[0]} guides or a root "
                                 f"triangle beyond the skin's {face_normals64.shape[0]}")

        for_chunks(H, block, size=16384)
    else:
        # hair-minor guide offsets (3, C, G): a block's gathered guides, its rotations and its
        # sums are long rows, one per coordinate and point
        offsets_t = np.ascontiguousarray(np.transpose(guides.offsets, (2, 1, 0)), np.float32)
        for_chunks(H, lambda a, b: _numpy_block(fur, offsets_t, normals_g, face_normals, out, a, b), size=16384)
    widths = fur.widths
    if widths.shape[1] != C:  # the chain starts from roots only: keep each hair's root width
        widths = np.repeat(widths[:, :1].astype(np.float32), C, axis=1)
    return replace(fur, points=out, widths=widths)


def _numpy_block(fur, offsets_t, normals_g, face_normals, out, a, b):
    """MeshStyle on hairs ``a:b`` into ``out[a:b]`` (the compiled kernel's reference)."""
    gi = fur.guide_indices
    gw = fur.guide_weights
    n = b - a
    n_h = fur.root_normal[a:b]
    n_h32 = n_h.astype(np.float32)
    g = gi[a:b]
    w = gw[a:b].astype(np.float32)
    # [out coordinate, guide, in coordinate, hair]: each guide's weighted rotation
    M = np.empty((3, 3, 3, n), np.float32)
    for k in range(3):
        minimal_rotations(normals_g[g[:, k]], n_h32, scale=w[:, k], out=M[:, k].transpose(2, 0, 1))
    # all three guides in one (3, 9) @ (9, C) product per hair (an unused slot has weight
    # 0, so whichever guide it names adds nothing)
    acc = _styled_block(M, np.take(offsets_t, g.T, axis=2))
    _lift_first_segment(acc, (face_normals[fur.root_tri[a:b]], n_h))
    root = fur.root_position[a:b].astype(np.float32)
    o = out[a:b]
    for k in range(3):
        np.add(acc[k], root[None, :, k], out=o[:, :, k].T)
