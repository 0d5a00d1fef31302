"""Cut: trim a fraction of every hair's arc length from the tip.

Defining property: the hair keeps its first ``(1 - amount) * L`` of arc length, resampled at
``C`` evenly spaced arc lengths (the point count stays ``C``); widths are carried along at the
same arc parameters. ``amount = 1`` collapses a hair onto its root.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from fertility_usd.core.curves import dense_arc, interpolate_dense, locate_dense
from fertility_usd.gops.context import for_chunks, output_points, rows_of
from fertility_usd.gops.registry import Param, register


@register("Cut", params=[
    Param("amount", 0.0, (0.0, 1.0), "fraction of the arc length trimmed from the tip"),
], doc=__doc__, local=True)
def cut(fur, ctx, amount=0.0):
    H, C = fur.count, fur.points_per_curve
    out = output_points(fur, ctx)
    widths = fur.widths if getattr(ctx, "in_place", False) else np.empty_like(fur.widths)
    grid = np.linspace(0.0, 1.0, C)[None, :]
    def work(a, b):
        p = fur.points[a:b]
        u = (1.0 - rows_of(amount, a, b)) * grid
        i0, f = locate_dense(p, np.broadcast_to(u, (b - a, C)), dense_arc(p))
        new_p = interpolate_dense(p, i0, f)
        new_w = interpolate_dense(fur.widths[a:b], i0, f)
        out[a:b] = new_p
        widths[a:b] = new_w

    for_chunks(H, work, getattr(ctx, "threads", None))
    return replace(fur, points=out, widths=widths)
