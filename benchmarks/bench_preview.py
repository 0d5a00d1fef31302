"""Preview of a 1M-hair groom at 1024x1024 (target: under 10 s on a 2-core machine).

    python benchmarks/bench_preview.py [--hairs 1000000] [--size 1024] [--asset samples/creature_head.usda]

Grooms the asset in memory (not timed in the preview figure), then times the picture:
ray casting the skin, shading, style edges, fur lines (depth tested), guides, PNG writing.
Prints a table.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--asset", default=os.path.join(HERE, "..", "samples", "creature_head.usda"))
    p.add_argument("--hairs", type=int, default=1_000_000)
    p.add_argument("--size", type=int, default=1024)
    p.add_argument("--view", default="front")
    a = p.parse_args(argv)

    from fertility_usd import preview

    t = time.perf_counter()
    scene = preview.scene_from_asset(a.asset, hairs=a.hairs, density=None)
    t_groom = time.perf_counter() - t
    # scene_from_asset caps the density at the groom's own; force the hair count asked for
    if scene.numbers["hairs"] < 0.9 * a.hairs:
        from fertility_usd.core.skin import triangulate  # noqa: F401  (area from the scene itself)
        import numpy as np
        tri = scene.skin_triangles
        P = scene.skin_points
        area = 0.5 * np.linalg.norm(np.cross(P[tri[:, 1]] - P[tri[:, 0]], P[tri[:, 2]] - P[tri[:, 0]]), axis=1).sum()
        t = time.perf_counter()
        scene = preview.scene_from_asset(a.asset, density=a.hairs / area)
        t_groom = time.perf_counter() - t
    H = scene.numbers["hairs"]
    C = scene.fur_points.shape[1]
    t0 = time.perf_counter()
    cam = preview.Camera.framing(scene, a.view, a.size, a.size)
    t_cam = time.perf_counter() - t0
    pic = preview.render(scene, cam)
    t = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        preview.write_png(os.path.join(tmp, "bench.png"), pic.rgb)
    t_png = time.perf_counter() - t
    total = time.perf_counter() - t0
    rows = [("groom in memory (not in total)", t_groom), ("camera framing", t_cam)]
    rows += [(k, v) for k, v in pic.timings.items()] + [("png", t_png), ("TOTAL preview", total)]
    print(f"preview of {H} hairs x {C} points at {a.size}x{a.size} ({os.cpu_count()} cpus)")
    print(f"{'step':32s} {'seconds':>9s}")
    for name, sec in rows:
        print(f"{name:32s} {sec:9.3f}")
    print(f"fur level of detail: every {pic.fur_stride} hair(s) drawn")
    print(f"skin on {100 * pic.hit.mean():.1f}% of pixels, fur on {100 * (pic.fur > 0).mean():.1f}%")
    print("target < 10 s:", "OK" if total < 10 else "MISSED")
    return 0 if total < 10 else 1


if __name__ == "__main__":
    sys.exit(main())
