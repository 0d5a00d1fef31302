"""Collide: push hair points that went inside the skin back out.

Each hair is walked from the root, segment by segment (every hair at once, ``C - 1`` steps):
the segment from the previous, already corrected point to the next point is ray-cast against
the skin (embreex; one scene per context). Every crossing is classified by the geometric
normal of the hit triangle: entering (the ray runs against the outward normal) or leaving; up
to ``MAX_CROSSINGS`` crossings are followed along the segment. A point whose last crossing was
an entry is inside: it moves along that triangle's unit normal to ``offset`` above the hit
triangle's plane. Moving a point can put the new segment through the skin again (concave
regions), so the step is re-checked up to ``PASSES`` times.

Defining property: the previous point is outside and every crossing between it and the new
point is followed, so on a closed, outward-facing skin no point is left inside (tested on a
sphere with hairs bent into it). Roots are lifted by ``1e-6 * skin size`` along their normal for
the first cast so the root's own triangle is not reported as a crossing.
Requires embreex (no build on Linux aarch64: a clear FertilityError there).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from fertility_usd.gops.context import output_points
from fertility_usd.gops.registry import Param, register

MAX_CROSSINGS = 4
PASSES = 3


def _cast(scene, o, d, dist):
    r = scene.run(np.ascontiguousarray(o, np.float32), np.ascontiguousarray(d, np.float32),
                  dists=np.ascontiguousarray(dist, np.float32), output=1)
    return r["primID"], r["tfar"].astype(np.float64), r["Ng"].astype(np.float64)


def inside_after(scene, start, end, eps):
    """For segments ``start -> end`` (n, 3) whose start is outside: ``(inside (n,), hit (n,3),
    normal (n,3))`` of the last entering crossing."""
    n = start.shape[0]
    seg = end - start
    length = np.sqrt(np.einsum("ij,ij->i", seg, seg))
    d = np.divide(seg, length[:, None], out=np.zeros_like(seg), where=length[:, None] > 0)
    inside = np.zeros(n, bool)
    hit = np.zeros((n, 3))
    nrm = np.zeros((n, 3))
    travelled = np.zeros(n)
    active = np.flatnonzero(length > 0)
    for _ in range(MAX_CROSSINGS):
        if active.size == 0:
            break
        o = start[active] + (travelled[active] + eps)[:, None] * d[active]
        remaining = length[active] - travelled[active] - eps
        ok = remaining > 0
        active, o, remaining = active[ok], o[ok], remaining[ok]
        if active.size == 0:
            break
        prim, tfar, ng = _cast(scene, o, d[active], remaining)
        got = prim >= 0
        active, tfar, ng, o = active[got], tfar[got], ng[got], o[got]
        ng = ng / np.maximum(np.linalg.norm(ng, axis=1, keepdims=True), 1e-300)
        entering = np.einsum("ij,ij->i", ng, d[active]) < 0
        inside[active] = entering
        hit[active] = o + tfar[:, None] * d[active]
        nrm[active] = ng
        travelled[active] += eps + tfar
    return inside, hit, nrm


@register("Collide", params=[
    Param("offset", 1e-3, (0.0, 1e6), "distance above the skin a pushed point ends at"),
], doc=__doc__)
def collide(fur, ctx, offset=1e-3):
    H, C = fur.count, fur.points_per_curve
    scene = ctx.ray_scene()
    size = max(ctx.skin.bounding_size(), 1e-12)
    eps = 1e-6 * size
    out = output_points(fur, ctx)
    if out is not fur.points:
        out[...] = fur.points
    off = np.broadcast_to(np.asarray(offset, np.float64), (H,))
    prev = fur.root_position + eps * fur.root_normal
    for i in range(1, C):
        cur = out[:, i].copy()
        rows = np.arange(H)
        start = prev
        for _ in range(PASSES):
            inside, hit, nrm = inside_after(scene, start[rows], cur[rows], eps)
            if not inside.any():
                break
            rows = rows[inside]
            hit, nrm = hit[inside], nrm[inside]
            depth = np.einsum("ij,ij->i", hit - cur[rows], nrm)
            cur[rows] += (depth + off[rows] + eps)[:, None] * nrm
        out[:, i] = cur
        prev = cur
    return replace(fur, points=out)
