#!/usr/bin/env python3
"""What the explicit curve form costs: bytes on disk and write time, explicit against pinned.

    python benchmarks/bench_curve_form.py                     # 1M hairs, 6 and 16 points, 3 rounds
    python benchmarks/bench_curve_form.py --hairs 200000 --rounds 1

Synthetic hairs (straight, tapered vertex widths, every per-hair primvar) written by
``usd.write.write_groom_layers`` as .usdc, the two forms alternated within each round so a
shared machine loads both alike; ``write`` is the whole call (prepare, author, export, reopen,
replace), ``read`` is ``usd.fur_curves.read_fur_curves`` on the layer's prim spec.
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

from pxr import Sdf  # noqa: E402

from fertility_usd.usd import write  # noqa: E402
from fertility_usd.usd.fur_curves import read_fur_curves  # noqa: E402


def groom(hairs: int, cpc: int, form: str) -> write.GroomLayerContent:
    rng = np.random.default_rng(0)
    n_guides = 5000
    roots = rng.random((hairs, 3)).astype(np.float32)
    points = roots[:, None, :] + (np.linspace(0, 0.1, cpc, dtype=np.float32)[None, :, None]
                                  * np.array([0, 0, 1.0], np.float32))
    return write.GroomLayerContent(
        name="Fur", skin_path="/Creature/Skin", points=points,
        widths=np.broadcast_to(np.linspace(0.01, 0.001, cpc, dtype=np.float32), (hairs, cpc)),
        guide_indices=rng.integers(0, n_guides, (hairs, 3)), guide_weights=rng.random((hairs, 3)),
        surface_face=rng.integers(0, 500_000, hairs), surface_triangle=rng.integers(0, 2, hairs),
        surface_bary=rng.random((hairs, 2)) * 0.5, ids=np.arange(hairs), st=rng.random((hairs, 2)),
        style_points=rng.random((n_guides, 3)), style_triangles=rng.integers(0, n_guides, (2 * n_guides, 3)),
        style_guide_index=np.arange(n_guides), skin_cell=np.repeat(np.arange(n_guides), 100),
        parent_to_world=np.eye(4), curve_form=form)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--hairs", type=int, default=1_000_000)
    ap.add_argument("--points", type=int, nargs="+", default=[6, 16])
    ap.add_argument("--rounds", type=int, default=3)
    a = ap.parse_args()
    print(f"{a.hairs} hairs, .usdc, {os.cpu_count()} cores; seconds are min / max over {a.rounds} rounds")
    print("| points per hair | form | points in the layer | bytes on disk | write s | read s |")
    print("| --- | --- | --- | --- | --- | --- |")
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "in.usda"
        src.write_text("#usda 1.0\n")
        for cpc in a.points:
            rows = {}
            for _ in range(a.rounds):
                for form in ("pinned", "explicit"):
                    g = groom(a.hairs, cpc, form)
                    out = Path(tmp) / f"{form}_{cpc}.usdc"
                    t = time.perf_counter()
                    write.write_groom_layers(out, src, {"up_axis": "Z"}, [g], {})
                    w = time.perf_counter() - t
                    layer = Sdf.Layer.OpenAsAnonymous(str(out))
                    t = time.perf_counter()
                    curves = read_fur_curves(layer.GetPrimAtPath(g.fur_path))
                    r = time.perf_counter() - t
                    n = len(layer.GetPrimAtPath(g.fur_path).attributes["points"].default)
                    assert curves.points.shape == (a.hairs, cpc, 3)
                    del layer, curves, g
                    row = rows.setdefault(form, {"w": [], "r": [], "bytes": 0, "n": n})
                    row["w"].append(w)
                    row["r"].append(r)
                    row["bytes"] = out.stat().st_size
            for form in ("pinned", "explicit"):
                row = rows[form]
                print(f"| {cpc} | {form} | {row['n']:,} | {row['bytes'] / 2**20:.0f} MiB "
                      f"({row['bytes'] / rows['pinned']['bytes']:.2f}x) | {min(row['w']):.2f} / {max(row['w']):.2f} "
                      f"| {min(row['r']):.2f} / {max(row['r']):.2f} |")


if __name__ == "__main__":
    main()
