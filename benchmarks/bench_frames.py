#!/usr/bin/env python3
"""Per-frame cost with the binding stored: 1M hairs x 16 points on a ~1M-triangle skin.

    python benchmarks/bench_frames.py                 # n=289 (~1M triangles), 1M hairs, 5 frames
    python benchmarks/bench_frames.py --hairs 200000 --n 128 --frames 3

Synthetic (``benchmarks/common.py``): a cube sphere skin, hairs at random (triangle, barycentric)
locations grown along the normal with a bend, bound at rest (root frames, rest shapes in them),
then every frame the skin is deformed (a travelling wave) and
``animate.FrameEvaluator.evaluate`` puts every hair back on it, in the parent space, as float32.
``compute`` is that call; ``write`` is one per-frame layer (``usd.clips.write_frame_layer``, .usdc).
RSS is sampled after every frame: it must not grow with the number of frames.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import cube_sphere  # noqa: E402

from fertility_usd import animate  # noqa: E402
from fertility_usd.cli import tune_memory  # noqa: E402
from fertility_usd.core.skin import Skin  # noqa: E402


def rss_mb() -> float:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=289, help="cube sphere resolution (12 n^2 triangles)")
    ap.add_argument("--hairs", type=int, default=1_000_000)
    ap.add_argument("--cvs", type=int, default=16)
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--no-write", action="store_true", help="skip writing the per-frame layers")
    a = ap.parse_args(argv)
    tune_memory()  # as the command line does (see fertility_usd.cli.tune_memory)

    rng = np.random.default_rng(0)
    P, T = cube_sphere(a.n)
    skin = Skin(points=P, triangles=T, tri_face=np.arange(T.shape[0]), tri_fan=np.zeros(T.shape[0], np.int32),
                n_faces=T.shape[0])
    H, C = a.hairs, a.cvs
    tri = np.sort(rng.integers(0, T.shape[0], H))  # roots come in triangle order (core.sampling)
    bary = rng.dirichlet([1.0, 1.0, 1.0], H)
    t = time.perf_counter()
    root, F = animate.root_frames(P, T, animate.vertex_normals(P, T), tri, bary)
    s = np.linspace(0.0, 1.0, C)[None, :, None]
    hairs = root[:, None, :] + 0.05 * s * F[:, None, 2, :] + 0.02 * s**2 * F[:, None, 0, :]
    ev = animate.FrameEvaluator.from_rest(skin, tri, bary, hairs, F)
    del hairs, root
    t_bind = time.perf_counter() - t
    print(f"skin: {P.shape[0]} points, {T.shape[0]} triangles; fur: {H} hairs x {C} points; "
          f"{os.cpu_count()} CPUs (FERTILITY_THREADS={os.environ.get('FERTILITY_THREADS', 'all')})")
    print(f"rest set-up (frames + rest shapes, once): {t_bind:.2f} s; RSS {rss_mb():.0f} MB")
    widths = None
    if not a.no_write:
        from pxr import Vt
        from fertility_usd.usd import clips
        widths = Vt.FloatArray([0.001])
    tmp = tempfile.mkdtemp(prefix="bench_frames_")
    print(f"{'frame':>5} {'compute s':>10} {'write s':>8} {'RSS MB':>8}")
    rows = []
    for f in range(a.frames):
        phase = 0.4 * f
        deformed = P * (1.0 + 0.08 * np.sin(4.0 * P[:, 1:2] + phase))
        p2w = np.eye(4)
        p2w[3, :3] = (0.01 * f, 0.0, 0.0)
        t0 = time.perf_counter()
        pts = ev.evaluate(deformed, p2w)
        t1 = time.perf_counter()
        tw = 0.0
        if widths is not None:
            path = os.path.join(tmp, clips.frame_name(1001 + f))
            clips.write_frame_layer(path, 1001 + f, [("/Fur", pts.reshape(-1, 3), widths)], {})
            tw = time.perf_counter() - t1
            os.unlink(path)
        del pts, deformed
        rows.append((t1 - t0, tw, rss_mb()))
        print(f"{1001 + f:>5} {t1 - t0:>10.3f} {tw:>8.3f} {rows[-1][2]:>8.0f}")
    c = np.array([r[0] for r in rows])
    m = np.array([r[2] for r in rows])
    print(f"compute per frame: median {np.median(c):.3f} s (target < 1 s); "
          f"RSS after frame 2 -> last: {m[min(1, len(m) - 1)]:.0f} -> {m[-1]:.0f} MB")
    os.rmdir(tmp)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
