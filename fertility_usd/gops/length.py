"""Length: scale every hair about its root.

Defining property: every segment vector of hair ``h`` is multiplied by
``f_h = scale * (1 + random * (2 u_h - 1))``, ``u_h`` hashed from ``(seed, "Length", id)``; the
root does not move, the shape is kept and the arc length becomes ``f_h * L_h``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from fertility_usd.gops.context import for_chunks, output_points
from fertility_usd.gops.registry import Param, register


@register("Length", params=[
    Param("scale", 1.0, (0.0, 1e6), "length multiplier"),
    Param("random", 0.0, (0.0, 1.0), "relative variation: the factor is uniform in scale*[1-r, 1+r]"),
], doc=__doc__)
def length(fur, ctx, scale=1.0, random=0.0):
    H = fur.count
    f = np.asarray(scale, np.float64) * np.ones(H)
    r = np.asarray(random, np.float64)
    if np.any(r > 0):
        f = f * (1.0 + r * (2.0 * ctx.random("Length", fur.ids) - 1.0))
    f = f.astype(fur.points.dtype)  # a float64 factor would lift every chunk to float64
    out = output_points(fur, ctx)
    def work(a, b):  # p' = f p + (1 - f) root
        p = fur.points[a:b]
        fa = f[a:b, None]
        shift = p[:, 0] * (1.0 - fa)                       # (n, 3), read before p is overwritten
        o = np.multiply(p, fa[:, :, None], out=out[a:b])
        # one coordinate at a time: broadcasting (n, 1, 3) over (n, C, 3) runs numpy's inner
        # loop over 3 elements, several times slower than these strided (n, C) adds
        for k in range(3):
            o[:, :, k] += shift[:, k, None]

    for_chunks(H, work, getattr(ctx, "threads", None))
    return replace(fur, points=out)
