"""Curl: wind every hair helically around its own path.

Defining property: point ``i`` moves to ``p_i + r(u_i) (cos th_i N_i + sin th_i B_i)``, where
``u`` is the normalised arc length of the incoming hair, ``(N, B)`` a parallel-transported
frame perpendicular to the path's tangent, ``th = 2 pi frequency u + phase`` and
``r(u) = radius * smoothstep(u / 0.1)``. So the distance from the un-curled path is ``radius``
beyond the first 10% of the hair and ramps in from zero at the root (the root stays on the
skin), and the hair makes ``frequency`` full turns from root to tip: **frequency is turns per
hair**, not per unit length, so it survives Length and scene units (use ``C`` of at least ~6
points per turn; fewer aliases). ``random_phase`` in [0, 1] scales a per-hair phase offset
hashed from ``(seed, "Curl", id)``; 0 winds neighbouring hairs in step.

The frame starts from world X projected off the root tangent (world Y when the tangent is
within ~25 degrees of X), and is carried along by projection (discrete parallel transport),
so it does not twist along the hair.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from fertility_usd.core.curves import dense_arc
from fertility_usd.gops.context import chunks, output_points, rows_of
from fertility_usd.gops.registry import Param, register

RAMP = 0.1


def _normalise(v, fallback=None):
    n = np.sqrt(np.einsum("...i,...i->...", v, v))[..., None]
    if fallback is not None:
        bad = n[..., 0] < 1e-300
        if bad.any():
            v = v.copy()
            v[bad] = fallback[bad] if np.ndim(fallback) == v.ndim else fallback
            n = np.sqrt(np.einsum("...i,...i->...", v, v))[..., None]
    return np.divide(v, n, out=np.zeros_like(v), where=n > 0)


def transport_frames(p, root_normal):
    """Unit tangents ``T`` and parallel-transported normals ``N``, each ``(n, C, 3)``."""
    n, C, _ = p.shape
    T = np.empty_like(p)
    T[:, 1:-1] = p[:, 2:] - p[:, :-2]
    T[:, 0] = p[:, 1] - p[:, 0]
    T[:, -1] = p[:, -1] - p[:, -2]
    T = _normalise(T, np.repeat(root_normal[:, None, :], C, axis=1))
    t0 = T[:, 0]
    ref = np.zeros((n, 3))
    near_x = np.abs(t0[:, 0]) > 0.9
    ref[~near_x, 0] = 1.0
    ref[near_x, 1] = 1.0
    N = np.empty_like(p)
    cur = ref - np.einsum("ij,ij->i", ref, t0)[:, None] * t0
    cur = _normalise(cur)
    N[:, 0] = cur
    for i in range(1, C):  # along the hair (C steps), every hair at once
        ti = T[:, i]
        cur = cur - np.einsum("ij,ij->i", cur, ti)[:, None] * ti
        nn = np.sqrt(np.einsum("ij,ij->i", cur, cur))
        bad = nn < 1e-12   # tangent flipped onto the previous normal: keep the last good one
        if bad.any():
            cur[bad] = N[bad, i - 1]
            nn[bad] = 1.0
        cur = cur / nn[:, None]
        N[:, i] = cur
    return T, N


@register("Curl", params=[
    Param("radius", 0.05, (0.0, 1e6), "helix radius (scene units)"),
    Param("frequency", 2.0, (0.0, 1e4), "full turns from root to tip (per hair)"),
    Param("random_phase", 1.0, (0.0, 1.0), "share of a random per-hair phase offset (0: in step)"),
], doc=__doc__)
def curl(fur, ctx, radius=0.05, frequency=2.0, random_phase=1.0):
    H = fur.count
    out = output_points(fur, ctx)
    phase = (2.0 * np.pi) * np.asarray(random_phase, np.float64) * ctx.random("Curl", fur.ids)
    for a, b in chunks(H):
        p = fur.points[a:b]
        T, N = transport_frames(p, fur.root_normal[a:b])
        B = np.cross(T, N)
        s = dense_arc(p)
        L = s[:, -1:]
        u = np.divide(s, L, out=np.zeros_like(s), where=L > 0)
        th = u * (2.0 * np.pi * rows_of(frequency, a, b))
        th += phase[a:b, None]
        r = np.clip(u * (1.0 / RAMP), 0.0, 1.0)
        r = r * r * (3.0 - 2.0 * r) * rows_of(radius, a, b)
        c = np.cos(th)
        c *= r
        sn = np.sin(th)
        sn *= r
        N *= c[..., None]
        B *= sn[..., None]
        N += B
        N += p
        out[a:b] = N
    return replace(fur, points=out)
