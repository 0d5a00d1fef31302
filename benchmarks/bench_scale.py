"""Scale: whole ``fertility-usd groom`` processes at 1M, 3M and 10M hairs x 16 points.

Run: ``python benchmarks/bench_scale.py [--hairs 1000000 3000000 10000000] [--cvs 16] [--n 289]
[--guides 5000] [--hairs-per-part N]``

The asset of ``bench_groom.py`` (a ~1M-triangle closed skin, 5000 guides, here of ``--cvs``
points), groomed by the installed command in a process of its own per hair count, the way a
pipeline runs it. Printed per run: hairs, parts, wall time, the peak resident size of that
process alone (``os.wait4``'s rusage of the child), the stage timings the process reports, and
the bytes on disk (fur layer, part layers, entry layer); then each run against the first one
(the memory and time the issue bounds: at most 1.5x the peak and 10x the wall of the 1M run at
10M). Every run is printed, not the best.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))
from bench_groom import build_asset  # noqa: E402


def _bytes(out):
    from fertility_usd.usd.write import entry_path_for, parts_folder_for

    total = os.path.getsize(out) + os.path.getsize(entry_path_for(out))
    folder = parts_folder_for(out)
    parts = sum(os.path.getsize(os.path.join(folder, f)) for f in os.listdir(folder)) if os.path.isdir(folder) else 0
    return total + parts, parts


def run(exe, asset, out, density, hairs_per_part):
    report = out[:-5] + ".json"
    cmd = [exe, "groom", asset, "-o", out, "--density", f"{density:.6f}", "--report", report, "-q"]
    if hairs_per_part:
        cmd += ["--hairs-per-part", str(hairs_per_part)]
    t = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t
    err = proc.stderr.read()
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        sys.exit(err)
    rep = json.load(open(report))
    size, part_bytes = _bytes(out)
    return dict(wall=wall, peak=usage.ru_maxrss / 1024.0, rep=rep, bytes=size, part_bytes=part_bytes)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=289)
    ap.add_argument("--guides", type=int, default=5000)
    ap.add_argument("--cvs", type=int, default=16)
    ap.add_argument("--hairs", type=int, nargs="+", default=[1_000_000, 3_000_000, 10_000_000])
    ap.add_argument("--hairs-per-part", type=int, default=0, help="0: the command's default")
    ap.add_argument("--work", default="/tmp/fertility-bench")
    args = ap.parse_args()
    os.makedirs(args.work, exist_ok=True)
    asset = os.path.join(args.work, f"sphere_{args.n}_{args.guides}_{args.cvs}.usdc")
    area = 4 * 3.141592653589793
    if not os.path.exists(asset):
        t = time.perf_counter()
        build_asset(asset, args.n, args.guides, args.cvs)
        print(f"built {asset} in {time.perf_counter() - t:.1f} s")
    exe = shutil.which("fertility-usd")
    if exe is None:
        sys.exit("fertility-usd is not installed (pip install .)")
    rows = []
    for hairs in args.hairs:
        out = os.path.join(args.work, f"scale_{hairs}.usdc")
        r = run(exe, asset, out, hairs / area, args.hairs_per_part)
        rows.append((hairs, r))
        fur = r["rep"]["grooms"][0]["fur"]
        print(f"  {fur['count']} hairs done: {r['wall']:.1f} s, {r['peak']:.0f} MiB", flush=True)
    print(f"\nasset: {12 * args.n ** 2} triangles, {args.guides} guides x {args.cvs} points "
          f"(every hair {args.cvs} points); machine: {os.cpu_count()} cores")
    keys = ("read", "style_mesh", "roots", "weights", "gops", "write", "total")
    print(f"{'hairs':>9s} {'parts':>5s} {'wall s':>7s} {'peak MiB':>9s} {'disk MB':>8s} {'parts MB':>8s}   "
          "stages inside the process (s)")
    for hairs, r in rows:
        fur = r["rep"]["grooms"][0]["fur"]
        tm = r["rep"]["timings"]
        print(f"{fur['count']:9d} {fur['parts']['count']:5d} {r['wall']:7.2f} {r['peak']:9.0f} "
              f"{r['bytes'] / 1e6:8.1f} {r['part_bytes'] / 1e6:8.1f}   "
              + "  ".join(f"{k}={tm[k]:.2f}" for k in keys))
    base = rows[0][1]
    print(f"\nagainst the {rows[0][1]['rep']['fur']['count']}-hair run:")
    for hairs, r in rows:
        print(f"{r['rep']['fur']['count']:9d}  wall x{r['wall'] / base['wall']:.2f}  peak x{r['peak'] / base['peak']:.2f}"
              f"  hairs x{r['rep']['fur']['count'] / base['rep']['fur']['count']:.2f}")


if __name__ == "__main__":
    main()
