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

import numpy as np

from fertility_usd.core.curves import dense_arc_cm
from fertility_usd.core.sampling import hash_u64
from fertility_usd.gops.hair_block import HairPass
from fertility_usd.gops.registry import Param, register_hair_pass

_MULT = np.array([1.0, 1.93, 3.71])
_AMP = np.array([1.0, 0.5, 0.25]) / 1.75
_AMP2 = np.concatenate([_AMP, _AMP]).astype(np.float32)


@register_hair_pass("Frizz", params=[
    Param("amount", 0.1, (0.0, 100.0), "displacement at the tip, relative to the hair length"),
    Param("fraction", 1.0, (0.0, 1.0), "share of hairs affected (chosen by hashed id)"),
    Param("frequency", 3.0, (0.0, 1000.0), "base noise cycles from root to tip"),
], doc=__doc__)
def frizz(fur, ctx, amount=0.1, fraction=1.0, frequency=3.0):
    H, C = fur.count, fur.points_per_curve
    key = ctx.key("Frizz", 0)
    sel = ctx.random("Frizz", fur.ids, stream=1) < np.asarray(fraction, np.float64)
    amt = np.broadcast_to(np.asarray(amount, np.float64), (H,))
    freq = np.asarray(frequency, np.float64)
    t = np.linspace(0.0, 1.0, C)
    env = t * t
    K = _MULT.size
    shifts = (np.arange(K, dtype=np.uint64) * np.uint64(16))[None, :, None]
    if freq.ndim == 0:  # one basis for every hair: the noise is a small matrix product per axis
        x = (2.0 * np.pi * float(freq)) * _MULT[:, None] * t[None, :]                    # (K, C)
        basis_t = np.ascontiguousarray(((np.concatenate([np.sin(x), np.cos(x)]) * env[None, :]).T).astype(np.float32))

    def run(block):
        a, b = block.start, block.stop
        rows = np.flatnonzero(sel[a:b])
        if rows.size == 0:
            return
        ids = fur.ids[a:b][rows]
        # 3 axes x K phases: one 64-bit hash per axis, K 16-bit fields each, 2 pi / 65536 resolution
        h = hash_u64(key, ids, (2, 3, 4))                                                     # (3, r)
        phi = ((h[:, None, :] >> shifts) & np.uint64(0xFFFF)).astype(np.float32)            # (3, K, r)
        phi *= np.float32(2.0 * np.pi / 65536.0)
        P = block.points
        # every hair of the block is displaced, the unaffected ones by zero: gathering and
        # scattering the affected hairs' points along the block's last axis costs more
        scale = np.zeros(block.size, np.float32)
        scale[rows] = amt[a:b][rows] * dense_arc_cm(P)[-1][rows]
        if freq.ndim == 0:
            coef = np.zeros((3, 2 * K, block.size), np.float32)
            coef[:, :K, rows] = np.cos(phi)
            coef[:, K:, rows] = np.sin(phi)
            coef *= _AMP2[:, None]
            for axis in range(3):  # (C, 2K) @ (2K, n): this axis's noise at every point (float32)
                d = basis_t @ coef[axis]
                d *= scale
                P[axis] += d
        else:
            f = freq[a:b][rows]
            x = (2.0 * np.pi) * f[:, None, None] * _MULT[None, :, None] * t[None, None, :]  # (r,K,C)
            ph = phi.transpose(2, 0, 1)                                                     # (r,3,K)
            d = np.einsum("k,nakc->nac", _AMP, np.sin(x[:, None, :, :] + ph[..., None])) * env
            d *= scale[rows, None, None]
            P[:, :, rows] += d.transpose(1, 2, 0).astype(np.float32)

    return HairPass(run)
