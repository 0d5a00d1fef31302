"""Style mesh build time against the bare minimum, accuracy of the colouring, and weights speed.

Run: ``python benchmarks/bench_style_mesh.py [--n 289] [--guides 5000] [--queries 1000000]``
(n=289 gives ~1M triangles). Prints tables; nothing is asserted here.

"Bare minimum" is what any geodesic style mesh must do at least: a CSR edge graph built from
the triangles (the fastest way we know: packed int64 keys sorted, no COO conversion) and one
multi-source ``scipy.sparse.csgraph.dijkstra(min_only=True)`` from the guide vertices.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import Delaunay, cKDTree

sys.path.insert(0, os.path.dirname(__file__))
from common import cube_sphere, fibonacci_sphere  # noqa: E402

from fertility_usd.cli import tune_memory  # noqa: E402
from fertility_usd.core import graph, sampling  # noqa: E402
from fertility_usd.core.skin import triangulate  # noqa: E402
from fertility_usd.core.style_mesh import build_style_mesh  # noqa: E402
from fertility_usd.core.weights import interpolation_weights  # noqa: E402


def best_of(fn, repeat):
    best, out = np.inf, None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def main():
    tune_memory()  # as the command line does (see fertility_usd.cli.tune_memory)
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=289)
    ap.add_argument("--guides", type=int, default=5000)
    ap.add_argument("--queries", type=int, default=1_000_000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()

    P, T = cube_sphere(args.n)
    skin = triangulate(P, np.full(len(T), 3), T.ravel(), name="/Sphere")
    roots = fibonacci_sphere(args.guides)
    print(f"skin: {skin.n_points} points, {skin.n_triangles} triangles; guides: {args.guides}")

    # bare minimum: CSR edge graph from the triangles + one multi-source Dijkstra
    _, seeds = cKDTree(P).query(roots)
    seeds = np.unique(seeds)

    def bare():
        csr = graph.edge_graph(P, graph.unique_edges(T, len(P)), assume_unique=True)
        # directed=True: the CSR stores both directions, and scipy then skips the transpose
        # scan of an undirected search (the fastest call we know; the style mesh makes the same)
        return dijkstra(csr, directed=True, indices=seeds, min_only=True, return_predecessors=True)

    # bare and each variant alternate within every repeat, so a slow spell of the machine hits
    # them alike; each row is the best of its repeats
    variants = [("style mesh, plain edges", dict(straighten=False)),
                ("style mesh, straightened borders (default)", dict()),
                ("style mesh, opposite-vertex edges", dict(straighten=False, opposite_edges=True))]
    best = {"bare": np.inf}
    styles = {}
    for _ in range(args.repeat):
        t = time.perf_counter()
        bare()
        best["bare"] = min(best["bare"], time.perf_counter() - t)
        for label, kw in variants:
            t = time.perf_counter()
            style = build_style_mesh(skin, roots, **kw)
            dt = time.perf_counter() - t
            if dt < best.get(label, np.inf):
                best[label] = dt
                styles[label] = style
    t_bare = best["bare"]
    rows = [("bare minimum (CSR graph + 1 Dijkstra)", t_bare, None)]
    rows += [(label, best[label], styles[label].timings) for label, _ in variants]
    print()
    print(f"{'build':46s} {'seconds':>8s} {'x bare':>7s}   stages")
    for label, t, stages in rows:
        st = "" if stages is None else "  ".join(f"{k}={v:.3f}" for k, v in stages.items() if k != "total")
        print(f"{label:46s} {t:8.3f} {t / t_bare:7.2f}   {st}")

    # colouring accuracy on a flat irregular sheet (exact answer: Voronoi of the roots)
    rng = np.random.default_rng(1)
    m = 400
    g = np.stack(np.meshgrid(np.linspace(0, 1, m), np.linspace(0, 1, m)), -1).reshape(-1, 2)
    inner = ((g > 0) & (g < 1)).all(1)
    g[inner] += rng.uniform(-0.3, 0.3, (int(inner.sum()), 2)) / (m - 1)
    tri = Delaunay(g).simplices
    sheet = triangulate(np.c_[g, np.zeros(len(g))], np.full(len(tri), 3), tri.ravel())
    sroots = np.c_[rng.random((2000, 2)), np.zeros(2000)]
    _, exact = cKDTree(sroots).query(sheet.points)
    print()
    print(f"flat sheet {sheet.n_triangles} triangles, 2000 random guides: vertices labelled like the exact Voronoi")
    for label, kw in [("plain edges", dict(straighten=False)), ("straightened borders (default)", dict()),
                      ("opposite-vertex edges", dict(straighten=False, opposite_edges=True)),
                      ("both", dict(opposite_edges=True))]:
        t = time.perf_counter()
        s = build_style_mesh(sheet, sroots, **kw)
        dt = time.perf_counter() - t
        print(f"  {label:34s} {100 * (s.vertex_cell == exact).mean():6.2f} %   build {dt:.3f} s")

    # weights
    style = styles["style mesh, straightened borders (default)"]
    # fur roots as the groom scatters them (ordered by id, so neighbours in memory are
    # neighbours on the skin, as in a real run)
    roots_s = sampling.sample_roots(skin, args.queries / skin.triangle_areas().sum(), seed=1)
    qt, qb = roots_s.tri, roots_s.bary
    def cold(**kw):
        # the per-point prims are cached on the style mesh by the first call: time it cold, as
        # a groom runs it (once per style mesh)
        style.__dict__.pop("_vertex_prim", None)
        style.__dict__.pop("_prim_table", None)
        return interpolation_weights(style, skin, qt, qb, **kw)

    t_w, (gi, gw) = best_of(cold, args.repeat)
    t_w1, _ = best_of(lambda: cold(threads=1), 1)
    print()
    print(f"weights for {qt.size} fur roots: {t_w:.3f} s ({os.cpu_count()} threads), "
          f"{t_w1:.3f} s (1 thread), including the per-point prims it caches; min weight {gw.min():.2e}, max |sum-1| {np.abs(gw.sum(1) - 1).max():.1e}")


if __name__ == "__main__":
    main()
