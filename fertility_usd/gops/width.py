"""Width: widths from root to tip.

Defining property: ``w(t) = root + (tip - root) * t ** profile`` with ``t`` the normalised arc
length along the hair (``profile = 1``: linear; hairs of zero length use ``t = i / (C - 1)``).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from fertility_usd.core.curves import dense_arc
from fertility_usd.gops.context import for_chunks, rows_of
from fertility_usd.gops.registry import Param, register


@register("Width", params=[
    Param("root", 0.01, (0.0, 1e6), "width at the root"),
    Param("tip", 0.001, (0.0, 1e6), "width at the tip"),
    Param("profile", 1.0, (0.01, 100.0), "exponent of the root-to-tip ramp (1: linear)"),
], doc=__doc__)
def width(fur, ctx, root=0.01, tip=0.001, profile=1.0):
    H, C = fur.count, fur.points_per_curve
    in_place = getattr(ctx, "in_place", False) and fur.widths.shape == (H, C) and fur.widths.dtype == np.float32
    out = fur.widths if in_place else np.empty((H, C), np.float32)
    fallback = np.linspace(0.0, 1.0, C, dtype=np.float32)
    def work(a, b):
        s = dense_arc(fur.points[a:b])
        L = s[:, -1:]
        t = np.divide(s, L, out=np.broadcast_to(fallback, s.shape).copy(), where=L > 0)
        p = rows_of(profile, a, b, np.float32)
        if np.ndim(p) or p != 1.0:
            np.power(t, p, out=t)
        r0 = rows_of(root, a, b, np.float32)
        t *= rows_of(tip, a, b, np.float32) - r0
        t += r0
        out[a:b] = t

    for_chunks(H, work, getattr(ctx, "threads", None))
    return replace(fur, widths=out)
