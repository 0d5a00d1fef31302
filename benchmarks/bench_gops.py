"""Benchmark: the GOP chain Clump -> Curl -> Frizz -> Length -> Width on synthetic fur.

Synthetic input: a UV sphere skin (radius 1, ``--tris`` triangles, default ~500k), roots from
``core.sampling.sample_roots`` at the density giving ``--hairs`` hairs (default 1M), straight
hairs of length 0.2 along the smooth normal with ``--points`` points (default 16). The context is
``in_place=True`` (the pipeline owns the fur), so operators overwrite the arrays they get.
Clump's time includes building the skin's edge graph and the geodesic colouring (both cached in
the context afterwards); the graph build is also timed on its own below the table.

    python3 benchmarks/bench_gops.py [--hairs 1000000] [--points 16] [--tris 500000]

The chain runs through ``gops.run_chain``, as the pipeline runs it (Curl, Frizz, Length and Width
share one conversion of every block of hairs, reported on its own line). Prints seconds per
operator and the process's peak RSS (``resource.getrusage``).
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fertility_usd.core.sampling import sample_roots  # noqa: E402
from fertility_usd import shapes  # noqa: E402
from fertility_usd.core.skin import triangulate  # noqa: E402
from fertility_usd.gops import GroomContext, run_chain, straight_fur  # noqa: E402


def uv_sphere(n_tris: int, r: float = 1.0):
    nv = max(4, int(round(np.sqrt(n_tris / 4.0))))
    return triangulate(*shapes.uv_sphere(2 * nv, nv, r))


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


CHAIN = [
    ("Clump", {"density": 400.0, "amount": 0.6, "profile": 1.5}),
    ("Curl", {"radius": 0.005, "frequency": 2.0}),
    ("Frizz", {"amount": 0.05, "fraction": 0.5, "frequency": 3.0}),
    ("Length", {"scale": 1.1, "random": 0.2}),
    ("Width", {"root": 0.002, "tip": 0.0002}),
]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hairs", type=int, default=1_000_000)
    ap.add_argument("--points", type=int, default=16)
    ap.add_argument("--tris", type=int, default=500_000)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    from fertility_usd.cli import tune_memory
    tune_memory()  # as the command line does (first touches of fresh memory are slow here)

    t0 = time.perf_counter()
    skin = uv_sphere(args.tris)
    t_skin = time.perf_counter() - t0
    area = skin.triangle_areas().sum()
    t0 = time.perf_counter()
    roots = sample_roots(skin, args.hairs / area, args.seed)
    t_roots = time.perf_counter() - t0
    t0 = time.perf_counter()
    fur = straight_fur(skin, roots, 0.2, args.points, 0.001)
    t_fur = time.perf_counter() - t0
    ctx = GroomContext(skin, seed=args.seed, in_place=True)

    print(f"skin: UV sphere, {skin.n_triangles} triangles, {skin.n_points} points ({t_skin:.2f} s)")
    print(f"fur:  {fur.count} hairs x {fur.points_per_curve} points; sample_roots {t_roots:.3f} s, "
          f"straight fur {t_fur:.3f} s")
    print(f"{'operator':<16} {'seconds':>8}  params")
    timings = []
    t0 = time.perf_counter()
    fur = run_chain(fur, ctx, CHAIN, timings=timings)  # as the pipeline runs it
    total = time.perf_counter() - t0
    params_of = dict(CHAIN)
    for name, dt in timings:
        print(f"{name:<16} {dt:8.3f}  {params_of.get(name, '(converting blocks of hairs)')}")
    print(f"{'chain':<16} {total:8.3f}")
    assert np.isfinite(fur.points).all()
    print(f"clumps: {int(fur.extra['clump'].max()) + 1}")
    ctx.graph = None
    t0 = time.perf_counter()
    ctx.edge_graph()
    print(f"(edge graph alone: {time.perf_counter() - t0:.3f} s, included in Clump above)")
    print(f"peak RSS: {peak_rss_mib():.0f} MiB")


if __name__ == "__main__":
    main()
