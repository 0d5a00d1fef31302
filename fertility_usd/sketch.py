"""Grooms evaluated in memory at a modest density, for looking at an asset (``inspect``,
``preview``) rather than writing it; and the edges of a triangle list.

Both ``inspection`` and ``preview`` use these; neither imports the other for them.
"""

from __future__ import annotations

import numpy as np

from fertility_usd.errors import UsageError

__all__ = ["groom_in_memory", "triangle_edges"]


def triangle_edges(triangles) -> np.ndarray:
    """``(E, 2)`` the distinct edges (sorted corner pairs) of ``triangles (T, 3)``."""
    t = np.asarray(triangles, np.int64).reshape(-1, 3)
    if t.size == 0:
        return np.zeros((0, 2), np.int64)
    e = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    return np.unique(e, axis=0)


def _painted_bound(r, src, skin) -> float:
    """The bound of a request's painted density map (the most hairs per unit area it gives)."""
    from fertility_usd import pipeline
    from fertility_usd.maps.texture import TextureCache

    return pipeline._skin_maps(skin, src, TextureCache()).field(r.density_map).bound()


def groom_in_memory(stage, *, hairs, density=None, method=None, groom=None, log=None, max_memory=None, pixels=0,
                    what="preview"):
    """``[(binding, fur)]`` for the grooms of ``stage`` at a modest density (about ``hairs`` hairs
    each; ``density`` overrides), or only the groom named ``groom`` (UsageError when none is).

    The grooms are planned first and refused (``MemoryBudgetError``) when their estimate, with
    ``pixels`` pixels of picture, is over the budget (``max_memory`` or the machine's).
    """
    from fertility_usd import pipeline, plan
    from fertility_usd.core.skin import triangulate
    from fertility_usd.usd import read

    reqs = pipeline._requests(stage, None, None, {"method": method})
    if groom is not None:
        reqs = [r for r in reqs if r.name == groom]
        if not reqs:
            raise UsageError(f"no groom named {groom!r} in the asset")
    out = []
    for r in reqs:
        if density is None:
            src = read.read_skin(stage, r.skin)
            skin = triangulate(src.points, src.face_counts, src.face_indices, src.hole_indices, name=src.prim_path)
            area = float(skin.triangle_areas().sum())
            if r.density_map is not None:  # painted: at most area x the map's bound hairs
                top = _painted_bound(r, src, skin)
                r.density_scale = min(1.0, hairs / max(area * top, 1e-30)) if top > 0 else 1.0
            else:
                r.density = min(float(r.density), hairs / max(area, 1e-30))
        else:
            r.density = float(density)
            r.density_map = None  # a density given replaces a painted one, as groom --density does
        pipeline._validate_request(r)
    shared = {}
    run_plan = pipeline.plan_run(stage, reqs, log=log, shared=shared, max_memory=max_memory, what=what)
    if pixels:
        run_plan.extra["picture"] = plan.PER_PIXEL * int(pixels)
    run_plan.check()
    with plan.memory_errors(f"grooming in memory for the {what}", run_plan):
        for r in reqs:
            binding = pipeline.bind_groom(stage, r, log=log, shared=shared)
            out.append((binding, pipeline.grow_fur(binding)))
    return out
