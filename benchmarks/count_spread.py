"""How close root counts come to density x area: the spread of the total over seeds.

Run: ``python benchmarks/count_spread.py [--seeds 100]``

For a UV sphere (triangles shrinking towards the poles) and a cube sphere (even triangles), at
0.03, 0.3 and 3 hairs per triangle, the total of ``core.sampling.triangle_counts`` over
``--seeds`` seeds, as a percentage off ``density * area``, against the same rounding with
independent hashed offsets per triangle (``floor(e_t + u_t)``, ``u_t = hash(seed, t)``), which
is what the golden-ratio dealing replaced.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from common import cube_sphere  # noqa: E402


def independent_counts(skin, density, seed):
    from fertility_usd.core.sampling import hash_uniform, key_of

    u = hash_uniform(key_of("fertility.sample_roots", int(seed)), np.arange(skin.n_triangles, dtype=np.uint64))
    return np.floor(density * skin.triangle_areas() + u).astype(np.int64)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=100)
    args = ap.parse_args()
    from fertility_usd import shapes
    from fertility_usd.core.sampling import triangle_counts
    from fertility_usd.core.skin import triangulate

    P, T = cube_sphere(40)
    skins = [("UV sphere", triangulate(*shapes.uv_sphere(96, 48, 1.0))),
             ("cube sphere", triangulate(P, np.full(len(T), 3), T.ravel()))]
    print(f"total hairs off density x area, over {args.seeds} seeds (std and largest, %)")
    print(f"{'skin':<24}{'hairs/tri':>10}{'hairs':>9}   {'these counts':>22}   {'independent offsets':>22}")
    for name, skin in skins:
        area = skin.triangle_areas().sum()
        for per_tri in (0.03, 0.3, 3.0):
            density = per_tri * skin.n_triangles / area
            expect = density * area
            ours = np.array([triangle_counts(skin, density, s).sum() for s in range(args.seeds)]) / expect - 1
            indep = np.array([independent_counts(skin, density, s).sum() for s in range(args.seeds)]) / expect - 1
            cell = lambda e: f"std {100 * e.std():5.2f}  max {100 * np.abs(e).max():5.2f}"  # noqa: E731
            print(f"{name + ' ' + str(skin.n_triangles):<24}{per_tri:>10g}{expect:>9.0f}   {cell(ours):>22}   "
                  f"{cell(indep):>22}")


if __name__ == "__main__":
    main()
