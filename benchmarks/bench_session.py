"""Interactive grooming: GroomSession updates against its own first bind + grow, and memory.

Run: ``python benchmarks/bench_session.py [--n 289] [--guides 5000] [--hairs 1000000] [--points 16]``

The asset is bench_chain's: a ~1M-triangle closed skin (n=289), 5000 guides of 16 points, 1M
hairs x 16 points, the chain MeshStyle + Clump + Curl + Frizz + Length + Width, here as a
``FertilityGroom`` prim of an in-memory stage (so parameter edits are edits of the stage).

Timed in one process, side by side (the machine is shared: compare the ratios): the session's
first bind + grow, a fresh ``bind_groom`` + ``grow_fur`` of the same stage (the "full groom"
without reading or writing files), then updates after edits made on the stage: 10 guides change
shape, one guide root moves by a tenth of the guide spacing, one guide added, one deleted, one
operator parameter. Each edit kind is repeated (different guides) and the best and median are
shown. After the edits the session's fur is compared with a fresh groom of the edited stage.

Memory: peak resident size of a process running ``pipeline.groom`` (read to written layer)
against one running a session (bind + grow, the edits above, a write), each in a fresh process.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from bench_chain import CHAIN, build_stage  # noqa: E402

_TYPES = {"MeshStyle": "FertilityMeshStyleGop", "Clump": "FertilityClumpGop", "Curl": "FertilityCurlGop",
          "Frizz": "FertilityFrizzGop", "Length": "FertilityLengthGop", "Width": "FertilityWidthGop"}


def groomed_stage(n, guides, points, hairs):
    from pxr import Sdf

    stage, area, _ = build_stage(n, guides, points)
    g = stage.DefinePrim("/Sphere/Groom", "FertilityGroom")
    g.CreateRelationship("fertility:skin").SetTargets([Sdf.Path("/Sphere/Skin")])
    g.CreateRelationship("fertility:guides").SetTargets([Sdf.Path("/Sphere/Guides")])
    g.CreateAttribute("fertility:outputName", Sdf.ValueTypeNames.String).Set("Fur")
    g.CreateAttribute("fertility:density", Sdf.ValueTypeNames.Float).Set(hairs / area)
    g.CreateAttribute("fertility:seed", Sdf.ValueTypeNames.Int).Set(1)
    g.CreateAttribute("fertility:pointsPerCurve", Sdf.ValueTypeNames.Int).Set(points)
    g.CreateAttribute("fertility:curveType", Sdf.ValueTypeNames.Token).Set("linear")
    for name, params in CHAIN:
        gop = stage.DefinePrim(f"/Sphere/Groom/{name}", _TYPES[name])
        for k, v in params.items():
            gop.CreateAttribute(f"fertility:{k}", Sdf.ValueTypeNames.Float).Set(v)
    return stage


def _guides(stage):
    from pxr import UsdGeom

    gc = UsdGeom.BasisCurves(stage.GetPrimAtPath("/Sphere/Guides"))
    return gc, np.asarray(gc.GetPointsAttr().Get(), np.float64), np.asarray(gc.GetCurveVertexCountsAttr().Get())


def _set(gc, pts, counts=None):
    from pxr import Vt

    gc.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(pts, np.float32)))
    if counts is not None:
        gc.GetCurveVertexCountsAttr().Set(Vt.IntArray.FromNumpy(np.asarray(counts, np.int32)))


def _status_kib(field):
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    return 0


def timing_run(args):
    from fertility_usd.cli import tune_memory
    from fertility_usd import pipeline
    from fertility_usd.session import GroomSession

    tune_memory()
    stage = groomed_stage(args.n, args.guides, args.points, args.hairs)
    clock = time.perf_counter
    t = clock()
    session = GroomSession(stage)
    first = clock() - t
    H = session.fur().count
    req = session.requests[0]
    t = clock()
    b = pipeline.bind_groom(stage, req)
    pipeline.grow_fur(b)
    full = clock() - t
    del b
    gc, pts, counts = _guides(stage)
    C = int(counts[0])
    G = counts.size
    spacing = float(np.nanmedian(session.binding().style.spacing))
    rng = np.random.default_rng(7)
    rows = {}

    def timed(kind, edit):
        edit()
        t0 = clock()
        rep = session.update()
        dt = clock() - t0
        style = session.binding().style.timings if "guide roots changed" in " ".join(rep["changes"]) else {}
        rows.setdefault(kind, []).append((dt, rep["hairs"], rep["seconds"], "; ".join(rep["changes"]), dict(style)))

    for _ in range(args.repeat):
        def shape():
            for g in rng.choice(G, 10, replace=False):
                pts[g * C + 1:(g + 1) * C] += rng.normal(scale=0.003, size=(C - 1, 3))
            _set(gc, pts)
        timed("10 guides change shape", shape)

    for _ in range(args.repeat):
        def root():
            g = int(rng.integers(G))
            p = pts[g * C]
            d = np.cross(p / np.linalg.norm(p), rng.normal(size=3))
            pts[g * C:(g + 1) * C] += 0.1 * spacing * d / np.linalg.norm(d)
            _set(gc, pts)
        timed("one root moves 0.1 spacing", root)

    for _ in range(args.repeat):
        def add():
            nonlocal pts, counts
            g = int(rng.integers(G))
            # half a spacing from a guide along the skin (a step off it would drop the new root
            # as far from the skin: no edit at all)
            p = pts[g * C] / np.linalg.norm(pts[g * C])
            d = np.cross(p, [0.6, 0.8, 0.0])
            new = pts[g * C:(g + 1) * C] + 0.5 * spacing * d / np.linalg.norm(d)
            pts = np.concatenate([pts, new])
            counts = np.append(counts, C)
            _set(gc, pts, counts)
        timed("one guide added", add)

        def delete():
            nonlocal pts, counts
            g = int(rng.integers(counts.size))
            pts = np.delete(pts, np.s_[g * C:(g + 1) * C], axis=0)
            counts = counts[:-1]
            _set(gc, pts, counts)
        timed("one guide deleted", delete)

    for k in range(args.repeat):
        timed("a Frizz parameter", lambda: stage.GetPrimAtPath("/Sphere/Groom/Frizz").GetAttribute(
            "fertility:amount").Set(0.05 + 0.01 * (k + 1)))

    t = clock()
    b = pipeline.bind_groom(stage, pipeline.groom_requests(stage, None, None, pipeline.groom_overrides())[0])
    fresh = pipeline.grow_fur(b)
    fresh_s = clock() - t
    cur = session.fur()
    same = (np.array_equal(cur.points.view(np.uint32), fresh.points.view(np.uint32))
            and np.array_equal(cur.widths.view(np.uint32), fresh.widths.view(np.uint32))
            and np.array_equal(cur.guide_indices, fresh.guide_indices)
            and np.array_equal(cur.guide_weights.view(np.uint64), fresh.guide_weights.view(np.uint64)))
    return {"hairs": H, "points": C, "guides": G, "first": first, "full": full, "fresh_after": fresh_s,
            "rows": rows, "bitwise": bool(same), "spacing": spacing}


def memory_run(args, which):
    from fertility_usd.cli import tune_memory
    from fertility_usd import pipeline
    from fertility_usd.session import GroomSession

    tune_memory()
    folder = tempfile.mkdtemp()
    stage = groomed_stage(args.n, args.guides, args.points, args.hairs)
    path = os.path.join(folder, "asset.usdc")
    stage.GetRootLayer().Export(path)
    del stage
    base = _status_kib("VmRSS")
    out = os.path.join(folder, "fur.usdc")
    if which == "groom":
        pipeline.groom(path, out, quiet=True)
    else:
        session = GroomSession(path)
        gc, pts, counts = _guides(session.stage)
        C = int(counts[0])
        rng = np.random.default_rng(3)
        for g in rng.choice(counts.size, 10, replace=False):
            pts[g * C + 1:(g + 1) * C] += 0.003
        _set(gc, pts)
        session.update()
        pts[7 * C:8 * C] += 0.002
        _set(gc, pts)
        session.update()
        session.stage.GetPrimAtPath("/Sphere/Groom/Frizz").GetAttribute("fertility:amount").Set(0.07)
        session.update()
        session.write(out)
    return {"base_mib": base / 1024, "peak_mib": _status_kib("VmHWM") / 1024}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=289)
    ap.add_argument("--guides", type=int, default=5000)
    ap.add_argument("--hairs", type=int, default=1_000_000)
    ap.add_argument("--points", type=int, default=16)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--one", choices=("timing", "groom", "session"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        r = timing_run(args) if args.one == "timing" else memory_run(args, args.one)
        print(json.dumps(r))
        return
    common = ["--n", str(args.n), "--guides", str(args.guides), "--hairs", str(args.hairs),
              "--points", str(args.points), "--repeat", str(args.repeat)]

    def child(which):
        out = subprocess.run([sys.executable, __file__, "--one", which] + common, check=True,
                             capture_output=True, text=True).stdout
        return json.loads(out.strip().splitlines()[-1])

    r = child("timing")
    print(f"{r['hairs']} hairs x {r['points']} points, {r['guides']} guides, skin n={args.n} "
          f"(~{12 * args.n * args.n} triangles), chain {' + '.join(n for n, _ in CHAIN)}; {os.cpu_count()} cores, "
          "machine shared: read the ratios")
    print(f"session's first bind + grow {r['first']:.3f} s; a fresh bind_groom + grow_fur beside it {r['full']:.3f} s "
          f"(after the edits: {r['fresh_after']:.3f} s)")
    print(f"\n{'edit':<28}{'best s':>9}{'median s':>10}{'x first':>9}{'x full':>8}{'hairs':>9}  goal   steps of the best run")
    goals = {"10 guides change shape": 0.050, "one root moves 0.1 spacing": 0.150, "one guide added": 0.150,
             "one guide deleted": 0.150}
    for kind, runs in r["rows"].items():
        ts = sorted(x[0] for x in runs)
        best = min(runs, key=lambda x: x[0])
        med = float(np.median(ts))
        goal = goals.get(kind)
        steps = ", ".join(f"{k} {v:.3f}" for k, v in best[2].items() if v and k != "total")
        print(f"{kind:<28}{ts[0]:9.3f}{med:10.3f}{ts[0] / r['first']:9.3f}{ts[0] / r['full']:8.3f}{best[1]:9d}  "
              f"{'<%.0f ms' % (goal * 1000) if goal else '      '} {steps}")
    print("\nthe style mesh's own steps in the best run of each root edit (ms):")
    for kind, runs in r["rows"].items():
        best = min(runs, key=lambda x: x[0])
        if best[4]:
            print(f"  {kind}: " + ", ".join(f"{k} {1000 * v:.1f}" for k, v in best[4].items()))
    roots = [x for kind, runs in r["rows"].items() for x in runs if "guide roots changed" in x[3]]
    whole = [x for x in roots if " whole" in x[3].split("; weights")[0] or "coloured whole" in x[3]]
    print(f"  root edits with a step made whole (a tie, a large region): {len(whole)} of {len(roots)}")
    print("\nwhat the last run of each did:")
    for kind, runs in r["rows"].items():
        print(f"  {kind}: {runs[-1][3]}")
    print(f"session fur after all edits equals a fresh groom of the edited stage, bit for bit: {r['bitwise']}")
    g = child("groom")
    s = child("session")
    print(f"\npeak resident size: groom (read to written layer) {g['peak_mib']:.0f} MiB, session (bind + grow, "
          f"three updates, a write) {s['peak_mib']:.0f} MiB: {s['peak_mib'] / g['peak_mib']:.2f}x (goal <= 1.3x)")


if __name__ == "__main__":
    main()
