"""Width: widths from root to tip.

Defining property: ``w(t) = root + (tip - root) * t ** profile`` with ``t`` the normalised arc
length along the hair (``profile = 1``: linear; hairs of zero length use ``t = i / (C - 1)``).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from fertility_usd.core.curves import dense_arc_cm
from fertility_usd.gops.hair_block import HairPass, block_values
from fertility_usd.gops.registry import Param, register_hair_pass


@register_hair_pass("Width", params=[
    Param("root", 0.01, (0.0, 1e6), "width at the root"),
    Param("tip", 0.001, (0.0, 1e6), "width at the tip"),
    Param("profile", 1.0, (0.01, 100.0), "exponent of the root-to-tip ramp (1: linear)"),
], doc=__doc__)
def width(fur, ctx, root=0.01, tip=0.001, profile=1.0):
    H, C = fur.count, fur.points_per_curve
    in_place = getattr(ctx, "in_place", False) and fur.widths.shape == (H, C) and fur.widths.dtype == np.float32
    out = fur.widths if in_place else np.empty((H, C), np.float32)
    fallback = np.linspace(0.0, 1.0, C, dtype=np.float32)[:, None]

    def run(block):
        s = dense_arc_cm(block.points)                     # (C, n)
        L = s[-1]
        t = np.divide(s, L, out=np.repeat(fallback, block.size, axis=1), where=L > 0)
        p = block_values(profile, block)
        if np.ndim(p) or p != 1.0:
            np.power(t, p, out=t)
        r0 = block_values(root, block)
        t *= block_values(tip, block) - r0
        t += r0
        out[block.start:block.stop] = t.T

    return HairPass(run, finish=lambda f: replace(f, widths=out), moves_points=False)
