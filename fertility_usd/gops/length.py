"""Length: scale every hair about its root.

Defining property: every segment vector of hair ``h`` is multiplied by
``f_h = scale * (1 + random * (2 u_h - 1))``, ``u_h`` hashed from ``(seed, "Length", id)``; the
root does not move, the shape is kept and the arc length becomes ``f_h * L_h``.
"""

from __future__ import annotations

import numpy as np

from fertility_usd.gops.hair_block import HairPass
from fertility_usd.gops.registry import Param, register_hair_pass


@register_hair_pass("Length", params=[
    Param("scale", 1.0, (0.0, 1e6), "length multiplier"),
    Param("random", 0.0, (0.0, 1.0), "relative variation: the factor is uniform in scale*[1-r, 1+r]"),
], doc=__doc__)
def length(fur, ctx, scale=1.0, random=0.0):
    f = np.asarray(scale, np.float64) * np.ones(fur.count)
    r = np.asarray(random, np.float64)
    if np.any(r > 0):
        f = f * (1.0 + r * (2.0 * ctx.random("Length", fur.ids) - 1.0))
    f = f.astype(np.float32)  # a float64 factor would lift every block to float64

    def run(block):  # block points are relative to the root: scaling about it is one multiply
        block.points *= f[block.start:block.stop]

    return HairPass(run)
