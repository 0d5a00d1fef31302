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

import numpy as np

from fertility_usd.core.curves import dense_arc_cm
from fertility_usd.gops.hair_block import HairPass
from fertility_usd.gops.registry import Param, register_hair_pass

RAMP = 0.1


def _normalise_cm(v):
    """Normalise component-major vectors ``v (3, ...)`` in place; returns their old lengths."""
    n = v[0] * v[0]
    n += v[1] * v[1]
    n += v[2] * v[2]
    np.sqrt(n, out=n)
    inv = np.divide(1.0, n, out=np.zeros_like(n), where=n > 1e-300)
    v *= inv
    return n


def transport_frames(P, root_normal):
    """Tangents and parallel-transported normals of component-major curves ``P (3, C, n)``.

    Returns unit ``T (3, C, n)`` (central differences, one-sided at the ends; a zero tangent
    falls back to the root normal ``(n, 3)``) and unit ``N (3, C, n)`` perpendicular to ``T``.
    Component-major layout keeps every step a contiguous ``(n,)`` expression.
    """
    _, C, n = P.shape
    T = np.empty_like(P)
    np.subtract(P[:, 2:], P[:, :-2], out=T[:, 1:-1])
    np.subtract(P[:, 1], P[:, 0], out=T[:, 0])
    np.subtract(P[:, -1], P[:, -2], out=T[:, -1])
    length = _normalise_cm(T)
    bad = length <= 1e-300
    if bad.any():
        c, r = np.nonzero(bad)
        T[:, c, r] = root_normal[r].T
    t0 = T[:, 0]
    near_x = np.abs(t0[0]) > 0.9
    cur = np.zeros((3, n), P.dtype)
    cur[0] = ~near_x
    cur[1] = near_x
    N = np.empty_like(P)
    cur = cur - np.einsum("kn,kn->n", cur, t0) * t0
    tmp = np.empty((3, n), P.dtype)
    for i in range(C):  # along the hair (C steps), every hair at once: project, no normalising
        ti = T[:, i]
        np.multiply(ti, np.einsum("kn,kn->n", cur, ti), out=tmp)
        np.subtract(cur, tmp, out=N[:, i])
        cur = N[:, i]
    length = _normalise_cm(N)      # projections only shrink N (by cos of each turn): rescale once
    bad = length < 1e-9            # a kink of ~90 degrees or more: rebuild from the tangent there
    if bad.any():
        c, r = np.nonzero(bad)
        t = T[:, c, r]
        alt = np.where(np.abs(t[0]) > 0.9, 0.0, 1.0)
        ref = np.stack([alt, 1.0 - alt, np.zeros_like(alt)])
        ref -= np.einsum("kn,kn->n", ref, t) * t
        _normalise_cm(ref)
        N[:, c, r] = ref
    return T, N


@register_hair_pass("Curl", params=[
    Param("radius", 0.05, (0.0, 1e6), "helix radius (scene units)"),
    Param("frequency", 2.0, (0.0, 1e4), "full turns from root to tip (per hair)"),
    Param("random_phase", 1.0, (0.0, 1.0), "share of a random per-hair phase offset (0: in step)"),
], doc=__doc__)
def curl(fur, ctx, radius=0.05, frequency=2.0, random_phase=1.0):
    H = fur.count
    phase = ((2.0 * np.pi) * np.asarray(random_phase, np.float64)
             * ctx.random("Curl", fur.ids)).astype(np.float32)
    two_pi_f = (2.0 * np.pi * np.broadcast_to(np.asarray(frequency, np.float64), (H,))).astype(np.float32)
    rad = np.broadcast_to(np.asarray(radius, np.float64), (H,)).astype(np.float32)

    def run(block):
        # float32, relative to the root: offsets are ~radius, so float32's 6e-8 relative error
        # is far below anything visible
        a, b = block.start, block.stop
        P = block.points
        T, N = transport_frames(P, fur.root_normal[a:b].astype(np.float32))
        u = dense_arc_cm(P)                                        # (C, n), then normalised
        L = u[-1].copy()
        u *= np.divide(1.0, L, out=np.zeros_like(L), where=L > 0)
        th = u * two_pi_f[a:b]
        th += phase[a:b]
        c = np.cos(th)
        s = np.sin(th, out=th)
        r = np.clip(u * np.float32(1.0 / RAMP), 0.0, 1.0, out=u)
        r *= r * (3.0 - 2.0 * r)
        r *= rad[a:b]
        c *= r              # r cos(th)
        s *= r              # r sin(th)
        # offset = rc N + rs (T x N), one coordinate at a time
        offset = np.empty_like(c)
        for k, (k1, k2) in enumerate(((1, 2), (2, 0), (0, 1))):
            np.multiply(T[k1], N[k2], out=offset)
            offset -= T[k2] * N[k1]
            offset *= s
            offset += c * N[k]
            P[k] += offset

    return HairPass(run)
