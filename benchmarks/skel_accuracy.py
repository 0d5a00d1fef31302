#!/usr/bin/env python3
"""How closely the fur follows a skinned skin: the Blender sample against ``UsdSkel.BakeSkinning``.

    python benchmarks/skel_accuracy.py            # samples/tail_groomed.usda, frames 1-24
    python benchmarks/skel_accuracy.py --density 2000

Runs the installed ``fertility-usd`` on ``samples/tail_groomed.usda`` (Blender 4.5's export: a
tail skinned to 3 bones) three ways: ``--frames`` (time samples), ``--frames --per-frame-layers``
(value clips), and ``--skel-bind`` (the fur bound to the skeleton, then skinned here by
``UsdSkel.BakeSkinning``). Per frame it prints the largest root distance to the hair's spot on
the baked skin as a share of the tail's size (rest bounding-box diagonal), and the largest
change of a hair's first-segment angle to the smooth normal from its rest angle (degrees).
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

import fertility_usd  # noqa: E402,F401
import skel_reference as R  # noqa: E402
from pxr import Usd  # noqa: E402

SKIN, FUR = "/root/Armature/Tail/Tail", "/root/Armature/Tail/Fur/Part0000"  # the fur in one part


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--density", default="400")
    a = ap.parse_args(argv)
    exe = shutil.which("fertility-usd")
    if exe is None:
        sys.exit("skel_accuracy: the fertility-usd command is not installed")
    sample = ROOT / "samples" / "tail_groomed.usda"
    frames = list(range(1, 25))
    work = Path(tempfile.mkdtemp(prefix="skel_accuracy_"))
    base = [exe, "groom", str(sample), "--density", a.density, "-q"]
    subprocess.run(base + ["-o", str(work / "fur.usdc"), "--frames", "1-24"], check=True)
    subprocess.run(base + ["-o", str(work / "cache.usda"), "--frames", "1-24", "--per-frame-layers",
                           str(work / "frames")], check=True)
    subprocess.run(base + ["-o", str(work / "bound.usdc"), "--skel-bind"], check=True)
    baked = R.baked_stage(sample, 1, 24)
    results = {
        "time samples": R.measure(Usd.Stage.Open(str(work / "fur.entry.usda")), baked, SKIN, FUR, frames),
        "value clips": R.measure(Usd.Stage.Open(str(work / "cache.usda")), baked, SKIN, FUR, frames),
        "--skel-bind, baked": R.measure(R.baked_stage(work / "bound.entry.usda", 1, 24), baked, SKIN, FUR, frames),
    }
    fur_stage = Usd.Stage.Open(str(work / "fur.entry.usda"))
    hairs = len(fur_stage.GetPrimAtPath(FUR).GetAttribute("curveVertexCounts").Get())
    size = results["time samples"][0][3]
    print(f"sample: {sample.name}, {hairs} hairs, size (rest bounding-box diagonal) {size:.3f}, frames 1-24")
    print(f"{'frame':>5} " + " ".join(f"{k + ' root/size':>26} {'angle deg':>9}" for k in results))
    for i, f in enumerate(frames):
        print(f"{f:>5} " + " ".join(f"{rows[i][1]:>26.2e} {rows[i][2]:>9.4f}" for rows in results.values()))
    for k, rows in results.items():
        d = np.array([r[1] for r in rows])
        g = np.array([r[2] for r in rows])
        print(f"{k}: worst root distance {d.max():.2e} of the size (frame {frames[int(d.argmax())]}), "
              f"worst first-segment angle change {g.max():.4f} deg")
    shutil.rmtree(work)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
