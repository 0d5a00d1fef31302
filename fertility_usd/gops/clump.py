"""Clump: pull hairs towards the centre hair of their clump.

Clump centres are fur roots of their own: :func:`core.sampling.sample_roots` at ``density``
(centres per unit area; a primvar name gives a density map per skin point, a connected
texture one painted at any resolution) with a seed derived from the
groom seed, so they are stable under the same rules as hair roots. Membership is decided *over
the surface*: the skin's vertices are coloured by geodesic (edge-graph Dijkstra) distance from
each centre's nearest vertex, and a hair joins the clump of its root triangle's dominant corner
(largest barycentric weight). Two sides of a thin part (an ear, a lip) therefore never share a
clump even when close in space. The centre hair of a clump is the member whose root is nearest
the clump centre (ties: the lower id).

Defining property: with ``c`` the centre hair and ``t_i = i / (C - 1)`` (fur points are evenly
spaced along the arc, so the point index is the arc parameter),
``p'_i = p_i + amount * t_i ** profile * (c_i - p_i)``: roots stay where they are, and at the tip
the distance to the centre hair's tip shrinks by exactly ``amount`` (``|p'_tip - c_tip| =
(1 - amount) |p_tip - c_tip|``). Hairs on an island without a centre are left alone.
``fur.extra["clump"]`` receives the clump index of every hair (-1: none).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from fertility_usd.core.sampling import sample_roots, sample_roots_field
from fertility_usd.core.threads import run_blocks
from fertility_usd.gops.context import for_chunks, output_points, rows_of
from fertility_usd.gops.registry import MapRef, Param, PrimvarRef, register


def clump_centres(ctx, density):
    """Clump centres: ``(seeds (K,) skin vertex of each centre, distinct; cpos (K, 3) centre points)``."""
    skin = ctx.skin
    seed = ctx.key("Clump", 1) & 0x7FFFFFFFFFFFFFFF
    if isinstance(density, MapRef):  # painted: the map's value is the centres per unit area
        mf = ctx.map_field(density)
        centres = sample_roots_field(skin, 1.0, seed, mf.at, mf.bound())
    elif isinstance(density, PrimvarRef):
        centres = sample_roots(skin, 1.0, seed, density_map=ctx.primvar(density.name))
    else:
        centres = sample_roots(skin, float(density), seed)
    if centres.count == 0:
        return np.zeros(0, np.int64), np.zeros((0, 3))
    cvert = skin.triangles[centres.tri, np.argmax(centres.bary, axis=1)]
    seeds, first = np.unique(cvert, return_index=True)   # one centre per vertex
    cpos = skin.evaluate(centres.tri[first], centres.bary[first])
    return seeds, cpos


def clump_field(ctx, density):
    """``(label (V,) int64 clump seed of every skin vertex or -1, cpos (S, 3) seed centres)``.

    The geodesic colouring of the skin by the clump centres (:func:`clump_centres`): one per
    skin and density, cached on the context (a groom grown part by part colours its skin once).
    """
    cache_key = ("clump_field", repr(density))
    cached = ctx._cache.get(cache_key)
    if cached is not None:
        return cached
    seeds, cpos = clump_centres(ctx, density)
    if seeds.size == 0:
        out = (np.full(ctx.skin.n_points, -1, np.int64), cpos)
    else:
        label, _ = ctx.colour_vertices(seeds)
        out = (label, cpos)
    ctx._cache[cache_key] = out
    return out


def hair_clumps(skin, label, cpos, root_tri, root_bary, root_position):
    """``(hc (H,) clump seed of every hair or -1, d2 (H,) squared distance to its centre)``.

    A hair joins the clump of its root triangle's dominant corner; each row from its own root
    alone (so a hair gets the same values whatever other hairs it is computed with).
    """
    H = root_tri.shape[0]
    hc = np.empty(H, np.int64)
    d2 = np.empty(H)
    if cpos.shape[0] == 0:
        hc[:] = -1
        d2[:] = np.inf
        return hc, d2

    def block(s, size=1 << 16):  # large gathers: the blocks share the cores
        sl = slice(s, s + size)
        hv = skin.triangles[root_tri[sl], np.argmax(root_bary[sl], axis=1)]
        h = label[hv]
        d = root_position[sl] - cpos[np.maximum(h, 0)]
        dd = np.einsum("ij,ij->i", d, d)
        dd[h < 0] = np.inf
        hc[sl], d2[sl] = h, dd

    run_blocks(block, range(0, H, 1 << 16))
    return hc, d2


class CentreSearch:
    """The centre hair of every clump seed, over hairs met in any number of batches (parts).

    The centre hair is the member nearest the centre, ties by the lower id: a min over
    ``(d2, id)`` that does not depend on how the hairs are batched or ordered.
    """

    def __init__(self, n_seeds: int):
        self.d2 = np.full(n_seeds, np.inf)
        self.ids = np.full(n_seeds, np.iinfo(np.int64).max, np.int64)
        self.tri = np.zeros(n_seeds, np.int64)
        self.bary = np.zeros((n_seeds, 3))

    def add(self, hc, d2, ids, tri, bary) -> None:
        member = np.flatnonzero(hc >= 0)
        if member.size == 0:
            return
        h, d, i = hc[member], d2[member], ids[member]
        # this batch's best per seed: sort by (seed, d2, id), first of each seed
        o = np.lexsort((i, d, h))
        h, d, i, rows = h[o], d[o], i[o], member[o]
        head = np.ones(h.size, bool)
        head[1:] = h[1:] != h[:-1]
        h, d, i, rows = h[head], d[head], i[head], rows[head]
        better = (d < self.d2[h]) | ((d == self.d2[h]) & (i < self.ids[h]))
        h, d, i, rows = h[better], d[better], i[better], rows[better]
        self.d2[h], self.ids[h] = d, i
        self.tri[h], self.bary[h] = tri[rows], bary[rows]

    def used(self) -> np.ndarray:
        """Seeds with at least one member, in seed order (clump ``k`` is ``used()[k]``)."""
        return np.flatnonzero(np.isfinite(self.d2))


def clump_membership(fur, ctx, density):
    """``(clump (H,) int64 index or -1, centre_hair (K,) row index of each clump's centre hair)``."""
    label, cpos = clump_field(ctx, density)
    return clump_members(fur, ctx, None, cpos, label)


def clump_members(fur, ctx, seeds, cpos, label):
    """Membership from the geodesic colouring ``label`` (skin vertex -> index into the centres
    ``cpos (S, 3)``; ``seeds`` is unused, kept for callers holding the centres' vertices);
    see :func:`clump_membership`."""
    H = fur.count
    if cpos.shape[0] == 0 or H == 0:
        return np.full(H, -1, np.int64), np.zeros(0, np.int64)
    hc, d2 = hair_clumps(ctx.skin, label, cpos, fur.root_tri, fur.root_bary, fur.root_position)
    member = hc >= 0
    # nearest member per clump (scatter-min, no sort), ties broken by the lower hair id
    best = np.full(cpos.shape[0], np.inf)
    np.minimum.at(best, hc[member], d2[member])
    cand = np.flatnonzero(member & (d2 == best[np.maximum(hc, 0)]))
    cand = cand[np.lexsort((fur.ids[cand], hc[cand]))]
    grp = hc[cand]
    head = np.ones(cand.size, bool)
    head[1:] = grp[1:] != grp[:-1]
    used = grp[head]
    centre_hair = cand[head]
    # renumber clumps densely over the used ones
    remap = np.full(cpos.shape[0], -1, np.int64)
    remap[used] = np.arange(used.size)
    clump = np.where(member, remap[np.maximum(hc, 0)], -1)
    return clump, centre_hair


@dataclass(eq=False)
class ClumpPlan:
    """A Clump step's clumps over the whole groom, for fur grown part by part.

    ``remap (S,)``: clump index of every seed (-1: no member anywhere); ``centre_points (K, C, 3)``
    float32: every clump's centre hair as it enters the step (grown on its own through the steps
    before it: ``pipeline.grow_parts``); ``density``: the step's density parameter.
    """

    density: object
    remap: np.ndarray
    centre_points: np.ndarray


@register("Clump", params=[
    Param("density", 50.0, (1e-9, 1e12), "clump centres per unit area (a primvar: a density map)",
          per_hair=False),
    Param("amount", 0.5, (0.0, 1.0), "share of the distance to the centre hair closed at the tip"),
    Param("profile", 1.0, (0.01, 100.0), "exponent of the root-to-tip ramp t**profile"),
], doc=__doc__)
def clump(fur, ctx, density=50.0, amount=0.5, profile=1.0):
    H = fur.count
    plan = (getattr(ctx, "plans", None) or {}).get(getattr(ctx, "step", None))
    if isinstance(plan, ClumpPlan):  # one part of a groom: the clumps of the whole groom
        label, cpos = clump_field(ctx, density)
        hc, _ = hair_clumps(ctx.skin, label, cpos, fur.root_tri, fur.root_bary, fur.root_position)
        clump_id = np.where(hc >= 0, plan.remap[np.maximum(hc, 0)], -1) if plan.remap.size else np.full(H, -1, np.int64)
        return pull_to_centres(fur, ctx, clump_id, plan.centre_points, amount, profile)
    clump_id, centre_hair = clump_membership(fur, ctx, density)
    return pull_to_centres(fur, ctx, clump_id, fur.points[centre_hair].copy(), amount, profile)


def pull_to_centres(fur, ctx, clump_id, centre_pts, amount=0.5, profile=1.0):
    """Pull every hair towards its clump's centre hair (the operator once membership is known).

    Parameters
    ----------
    fur : Fur, ``H`` hairs of ``C`` points
    clump_id : (H,) int64, each hair's clump (-1: none)
    centre_pts : (K, C, 3) float32, the points of every clump's centre hair *before* the pull
        (a copy: the fur may be written in place)
    amount, profile : scalars or (H,) arrays (the operator's parameters)
    """
    H, C = fur.count, fur.points_per_curve
    extra = dict(fur.extra)
    extra["clump"] = clump_id
    if centre_pts.shape[0] == 0:   # no centre landed on the skin (tiny density): nothing to pull
        out = output_points(fur, ctx)
        if out is not fur.points:
            out[...] = fur.points
        return replace(fur, points=out, extra=extra)
    out = output_points(fur, ctx)
    t = np.linspace(0.0, 1.0, C, dtype=np.float32)[None, :]
    amount = np.asarray(amount, np.float32)
    amount_h = np.where(clump_id >= 0, amount, np.float32(0.0)) if amount.ndim else None

    def work(a, b):
        p = fur.points[a:b]
        o = out[a:b]
        cid = clump_id[a:b]
        amt = amount_h[a:b, None] if amount_h is not None else amount
        w = np.power(t, rows_of(profile, a, b, np.float32)) * amt          # (n or 1, C)
        if amount_h is None and (cid < 0).any():
            w = w * (cid >= 0)[:, None]
        delta = centre_pts[np.maximum(cid, 0)]                            # (n, C, 3)
        delta -= p
        delta *= w[..., None]
        np.add(p, delta, out=o)

    for_chunks(H, work, getattr(ctx, "threads", None))
    return replace(fur, points=out, extra=extra)
