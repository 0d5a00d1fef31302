"""Frizz: smooth random displacement growing from root to tip, on a share of the hairs.

Defining property: an affected hair (``u_h < fraction``, ``u_h`` hashed from
``(seed, "Frizz", id)``) moves by ``d_i = amount * L * t_i**2 * n(t_i)`` with ``L`` its arc length,
``t_i = i / (C - 1)`` and ``n`` a smooth 3-D noise: per axis a sum of three sinusoids at
``frequency * (1, 1.93, 3.71)`` cycles per hair with amplitudes ``(1, 0.5, 0.25) / 1.75`` and
phases hashed from the hair id, so ``|n| <= sqrt(3)`` and each axis is within ``[-1, 1]``. The
root never moves (``t = 0``); the envelope grows as ``t**2`` towards the tip. Other hairs are
untouched. A hair's noise depends only on its id, not on its neighbours or the hair count.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from fertility_usd.core.curves import dense_arc
from fertility_usd.core.sampling import hash_u64
from fertility_usd.gops.context import for_chunks, output_points
from fertility_usd.gops.registry import Param, register

_MULT = np.array([1.0, 1.93, 3.71])
_AMP = np.array([1.0, 0.5, 0.25]) / 1.75
_AMP2 = np.concatenate([_AMP, _AMP]).astype(np.float32)


@register("Frizz", params=[
    Param("amount", 0.1, (0.0, 100.0), "displacement at the tip, relative to the hair length"),
    Param("fraction", 1.0, (0.0, 1.0), "share of hairs affected (chosen by hashed id)"),
    Param("frequency", 3.0, (0.0, 1000.0), "base noise cycles from root to tip"),
], doc=__doc__)
def frizz(fur, ctx, amount=0.1, fraction=1.0, frequency=3.0):
    H, C = fur.count, fur.points_per_curve
    out = output_points(fur, ctx)
    key = ctx.key("Frizz", 0)
    sel = ctx.random("Frizz", fur.ids, stream=1) < np.asarray(fraction, np.float64)
    amt = np.broadcast_to(np.asarray(amount, np.float64), (H,))
    freq = np.asarray(frequency, np.float64)
    t = np.linspace(0.0, 1.0, C)
    env = t * t
    K = _MULT.size
    d_dtype = np.float32
    if freq.ndim == 0:  # one basis for every hair: the noise is a small matrix product
        x = (2.0 * np.pi * float(freq)) * _MULT[:, None] * t[None, :]          # (K, C)
        basis = (np.concatenate([np.sin(x), np.cos(x)]) * env[None, :]).astype(np.float32)  # (2K, C)

    def work(a, b):
        o = out[a:b]
        p = fur.points[a:b]
        if o is not p:
            o[...] = p
        rows = np.flatnonzero(sel[a:b])
        if rows.size == 0:
            return
        ids = fur.ids[a:b][rows]
        # 3 axes x K phases: one 64-bit hash per axis, K 16-bit fields each, 2 pi / 65536 resolution
        h = np.stack([hash_u64(key, ids, 2), hash_u64(key, ids, 3), hash_u64(key, ids, 4)], axis=1)
        shifts = (np.arange(K, dtype=np.uint64) * np.uint64(16))
        fields = (h[:, :, None] >> shifts[None, None, :]) & np.uint64(0xFFFF)   # (n, 3, K)
        phi = fields.astype(np.float32) * np.float32(2.0 * np.pi / 65536.0)
        pr = p[rows]
        s = dense_arc(pr)
        scale = (amt[a:b][rows] * s[:, -1]).astype(d_dtype)[:, None, None]
        if freq.ndim == 0:
            coef = np.empty(phi.shape[:2] + (2 * K,), np.float32)
            np.cos(phi, out=coef[..., :K])
            np.sin(phi, out=coef[..., K:])
            coef *= _AMP2
            d = (coef.reshape(-1, 2 * K) @ basis).reshape(coef.shape[0], 3, C)  # one GEMM (float32)
        else:
            f = freq[a:b][rows]
            x = (2.0 * np.pi) * f[:, None, None] * _MULT[None, :, None] * t[None, None, :]  # (n,K,C)
            d = np.einsum("k,nakc->nac", _AMP, np.sin(x[:, None, :, :] + phi[..., None])) * env
        d *= scale
        o[rows] = pr + d.transpose(0, 2, 1)

    for_chunks(H, work, getattr(ctx, "threads", None))
    return replace(fur, points=out)
