"""Seams in the weights and cross-talk on the bundled samples and the Blender-made monkey head.

Run: ``python benchmarks/bench_seams.py [--density 2000] [ASSET ...]``

For every groom: roots at ``--density`` hairs per unit area (the fur's own roots), then the seam
share (:func:`fertility_usd.core.seams.seam_share`: root pairs within 0.03 x the guide spacing
``sqrt(area / guides)`` on one island with normals agreeing > 0.7, whose guide weights differ by
more than 0.25 in L1) and the cross-talk share (:func:`fertility_usd.core.crosstalk.cross_talk`,
2000 hairs). Also prints what the seam pairs' hairs are weighted by (how many guides), which
points at the cause when the share is not small.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

import fertility_usd  # noqa: F401
from fertility_usd.core.crosstalk import cross_talk
from fertility_usd.core.seams import seam_share
from fertility_usd.preview import groom_in_memory
from fertility_usd.usd import stage as stage_mod

SAMPLES = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "samples")
DEFAULT = ["suzanne.usdc", "hand.usda", "creature_head.usda", "creature_groomed.usda"]


def measure(path, density):
    stage = stage_mod.open_stage(path)[0]
    rows = []
    for binding, fur in groom_in_memory(stage, density=density):
        style, skin = binding.style, binding.skin
        t = time.perf_counter()
        s = seam_share(skin, fur.root_tri, fur.root_bary, fur.guide_indices, fur.guide_weights,
                       guides=int(style.used.sum()), csr=style.skin_graph)
        ct = cross_talk(skin, style, fur.root_tri, fur.root_bary, fur.guide_indices, fur.guide_weights,
                        csr=style.skin_graph, max_samples=2000, seed=0)
        nz = (fur.guide_weights > 1e-9).sum(axis=1)
        kinds = np.bincount(nz[s.seam_pairs.ravel()], minlength=4)[1:] if s.seams else np.zeros(3, int)
        rows.append((os.path.basename(path), binding.request.name, fur.count, s, ct, kinds,
                     time.perf_counter() - t))
    return rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("assets", nargs="*")
    ap.add_argument("--density", type=float, default=2000.0)
    args = ap.parse_args()
    paths = args.assets or [os.path.join(SAMPLES, a) for a in DEFAULT]
    print(f"{'asset':24s} {'groom':10s} {'hairs':>7s} {'pairs':>7s} {'seams':>7s} {'seam %':>7s} "
          f"{'xtalk %':>8s}  seam hairs by guides weighted (1/2/3)")
    for p in paths:
        for name, groom, hairs, s, ct, kinds, dt in measure(p, args.density):
            print(f"{name:24s} {groom:10s} {hairs:7d} {s.pairs:7d} {s.seams:7d} {100 * s.share:7.2f} "
                  f"{100 * ct.share:8.2f}  {'/'.join(str(int(k)) for k in kinds)}")


if __name__ == "__main__":
    main()
