"""The memory plan against the measured peak of whole ``fertility-usd groom`` processes.

Run: ``python benchmarks/bench_memory_plan.py [--n 289] [--guides 5000] [--runs 1e6:6,1e6:16,...]``

Builds (once, cached in ``--work``) the asset of ``bench_groom.py`` (a ~1M-triangle closed skin,
n=289, and 5000 guides), then for every ``HAIRS:POINTS`` of ``--runs``:

1. ``fertility-usd groom --dry-run --report``: the plan's estimated peak (what a real run
   would be refused on), in a process of its own;
2. the real groom, in a fresh child process, whose peak resident size is read with
   ``resource.getrusage(RUSAGE_CHILDREN)`` by a small parent process started for that run only
   (so one run's peak never hides behind a bigger earlier one).

Prints estimated and measured peak and their ratio; the acceptance is an estimate within 25% of
the measure and never more than 25% under it. Runs go in the order given, one at a time: put
the biggest last (on a shared machine, run them when it is quiet).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from bench_groom import build_asset  # noqa: E402

_PEAK = ("import resource, subprocess, sys; p = subprocess.run(sys.argv[1:]); "
         "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, p.returncode)")

MiB = 1 << 20


def child_peak(cmd) -> tuple[int, int]:
    """``(peak resident bytes, exit code)`` of ``cmd`` run alone in a fresh parent process."""
    out = subprocess.run([sys.executable, "-c", _PEAK, *cmd], capture_output=True, text=True)
    if not out.stdout.split():
        raise RuntimeError(out.stderr)
    kib, rc = out.stdout.split()[-2:]
    return int(kib) * 1024, int(rc)


def refusals(work):
    """The two refusals: wall time and peak resident size of the whole refused process."""
    exe = shutil.which("fertility-usd")
    hand = os.path.join(os.path.dirname(__file__), "..", "samples", "hand.usda")
    out = os.path.join(work, "refused")
    os.makedirs(out, exist_ok=True)
    print(f"{'case':<34s} {'exit':>4s} {'best wall s':>11s} {'peak MiB':>9s}  files left")
    for name, flags in (("--density 2000 --cvs 100000", ["--density", "2000", "--cvs", "100000"]),
                        ("--density 2e7 --max-output 2GiB", ["--density", "2e7", "--max-output", "2GiB"]),
                        ("--density 2e7, one part", ["--density", "2e7", "--hairs-per-part", "1000000000"]),
                        ("(a groom that fits, for scale)", ["--dry-run"])):
        walls, peaks = [], []
        for _ in range(3):
            t = time.perf_counter()
            peak, rc = child_peak([exe, "groom", hand, "-o", os.path.join(out, "fur.usdc"), *flags])
            walls.append(time.perf_counter() - t)
            peaks.append(peak)
        print(f"{name:<34s} {rc:4d} {min(walls):11.2f} {max(peaks) / MiB:9.0f}  {len(os.listdir(out))}")
    print("(the whole process: interpreter, imports, reading the skin and guides, the plan)")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=289, help="cube-sphere resolution (12 n^2 triangles)")
    ap.add_argument("--guides", type=int, default=5000)
    ap.add_argument("--runs", default="1e6:6,1e6:16,1e6:32,3e6:6,3e6:16,3e6:32,1e7:6,1e7:16",
                    help="comma-separated HAIRS:POINTS, run in this order")
    ap.add_argument("--work", default="/tmp/fertility-bench-plan")
    ap.add_argument("--curve-form", default="explicit", choices=("explicit", "pinned"))
    ap.add_argument("--refusals", action="store_true",
                    help="only time the two refusals of the issue on samples/hand.usda (best of 3)")
    args = ap.parse_args()
    os.makedirs(args.work, exist_ok=True)
    if args.refusals:
        return refusals(args.work)
    asset = os.path.join(args.work, f"sphere_{args.n}_{args.guides}_6.usdc")
    if not os.path.exists(asset):
        t = time.perf_counter()
        build_asset(asset, args.n, args.guides, 6)
        print(f"built {asset} in {time.perf_counter() - t:.1f} s")
    exe = shutil.which("fertility-usd")
    if exe is None:
        sys.exit("fertility-usd is not installed (pip install .)")
    area = 4 * np.pi
    print(f"asset: {12 * args.n ** 2} triangles, {args.guides} guides, cubic fur, --curve-form {args.curve_form}; "
          "machine shared: peaks are per process")
    print(f"{'hairs':>10s} {'points':>6s} {'estimate MiB':>12s} {'measured MiB':>12s} {'est/meas':>8s} "
          f"{'wall s':>7s}  verdict")
    worst = []
    for item in args.runs.split(","):
        h_s, c_s = item.split(":")
        hairs, cvs = int(float(h_s)), int(c_s)
        density = f"{hairs / area:.6f}"
        out = os.path.join(args.work, "plan_fur.usdc")
        rep = os.path.join(args.work, "plan_report.json")
        base = [exe, "groom", asset, "-o", out, "--density", density, "--cvs", str(cvs), "-q",
                "--max-memory", "1000GiB", "--report", rep,
                "--curve-form", args.curve_form]
        subprocess.run(base + ["--dry-run"], check=True, capture_output=True)
        estimate = json.load(open(rep))["plan"]["estimated_peak_bytes"]
        t = time.perf_counter()
        peak, rc = child_peak(base)
        wall = time.perf_counter() - t
        if rc != 0:
            print(f"{hairs:10d} {cvs:6d} {estimate / MiB:12.0f} {'(failed)':>12s}  exit {rc}")
            continue
        got = json.load(open(rep))["fur"]["count"]
        ratio = estimate / peak
        ok = 0.75 <= ratio <= 1.25
        worst.append(ratio)
        print(f"{got:10d} {cvs:6d} {estimate / MiB:12.0f} {peak / MiB:12.0f} {ratio:8.2f} {wall:7.1f}  "
              + ("within 25%" if ok else ("OVER by more than 25%" if ratio > 1 else "UNDER by more than 25%")))
    if worst:
        print(f"\nestimate / measured: {min(worst):.2f} .. {max(worst):.2f} (acceptance: 0.75 .. 1.25)")


if __name__ == "__main__":
    main()
