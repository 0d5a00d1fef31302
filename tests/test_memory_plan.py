"""The memory plan and the budget: sizes, cgroup limits read from files, refusals end to end."""

from __future__ import annotations

import hashlib
import json
import os
import resource
import subprocess
import sys
import time

import numpy as np
import pytest

from fertility_usd import plan
from fertility_usd.errors import MemoryBudgetError, OutputError
from installed import exe  # tests/ is on sys.path under pytest

GiB, MiB = plan.GiB, plan.MiB


# ------------------------------------------------------------------------------ sizes

@pytest.mark.parametrize("text, value", [("8GiB", 8 * GiB), ("500MiB", 500 * MiB), ("1.5G", 1_500_000_000),
                                         ("2000000", 2_000_000), ("64 kib", 64 * 1024), ("1e9", 10 ** 9)])
def test_parse_size(text, value):
    assert plan.parse_size(text) == value


@pytest.mark.parametrize("text", ["", "lots", "8 GiBs", "-1GiB", "0", "nanGiB"])
def test_parse_size_refuses(text):
    with pytest.raises(ValueError, match="size"):
        plan.parse_size(text)


# ------------------------------------------------------------------------------ the budget

def _cgroup(tmp_path, files: dict):
    for rel, text in files.items():
        p = tmp_path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return str(tmp_path)


def test_cgroup_v2_limit(tmp_path):
    root = _cgroup(tmp_path, {"memory.max": "1073741824\n"})
    assert plan.cgroup_limit(root, proc_cgroup="0::/\n") == (GiB, os.path.join(root, "memory.max"))


def test_cgroup_v2_max_is_no_limit(tmp_path):
    root = _cgroup(tmp_path, {"memory.max": "max\n"})
    assert plan.cgroup_limit(root, proc_cgroup="0::/\n") == (None, None)


def test_cgroup_v1_limit_and_its_no_limit_value(tmp_path):
    root = _cgroup(tmp_path, {"memory/memory.limit_in_bytes": "536870912\n"})
    assert plan.cgroup_limit(root, proc_cgroup="4:memory:/\n")[0] == 512 * MiB
    root2 = _cgroup(tmp_path / "b", {"memory/memory.limit_in_bytes": "9223372036854771712\n"})
    assert plan.cgroup_limit(root2, proc_cgroup="4:memory:/\n") == (None, None)


def test_cgroup_own_path_below_the_root_and_the_tightest_wins(tmp_path):
    # a job scheduler's cgroup below an unlimited root (v2) and a v1 memory cgroup of the process
    root = _cgroup(tmp_path, {"memory.max": "max", "jobs/42/memory.max": "3221225472",
                              "memory/slurm/7/memory.limit_in_bytes": "2147483648"})
    limit, path = plan.cgroup_limit(root, proc_cgroup="4:memory:/slurm/7\n0::/jobs/42\n")
    assert limit == 2 * GiB and path.endswith("slurm/7/memory.limit_in_bytes")


def test_budget_is_the_smaller_source_less_the_margin(tmp_path):
    root = _cgroup(tmp_path, {"memory.max": str(4 * GiB)})
    meminfo = tmp_path / "meminfo"
    meminfo.write_text("MemTotal:       24000000 kB\nMemAvailable:    1048576 kB\n")  # 1 GiB
    b = plan.memory_budget(root=root, meminfo=str(meminfo), proc_cgroup="0::/\n", rss_now=0)
    assert b.bytes == GiB - 128 * MiB and "memory available" in b.source
    meminfo.write_text("MemAvailable:   16777216 kB\n")  # 16 GiB: the container's 4 GiB wins
    b = plan.memory_budget(root=root, meminfo=str(meminfo), proc_cgroup="0::/\n", rss_now=0)
    assert b.bytes == 4 * GiB - int(0.1 * 4 * GiB) and "container limit" in b.source and "memory.max" in b.source
    assert plan.memory_budget("500MiB").bytes == 500 * MiB


# ------------------------------------------------------------------------------ the estimate

def test_estimate_grows_with_hairs_points_and_triangles():
    base = plan.plan_groom("g", hairs=10 ** 6, points_per_curve=6, triangles=10 ** 5)
    assert plan.plan_groom("g", hairs=2 * 10 ** 6, points_per_curve=6, triangles=10 ** 5).peak_bytes > base.peak_bytes
    assert plan.plan_groom("g", hairs=10 ** 6, points_per_curve=16, triangles=10 ** 5).peak_bytes > base.peak_bytes
    assert plan.plan_groom("g", hairs=10 ** 6, points_per_curve=6, triangles=10 ** 6).peak_bytes > base.peak_bytes
    # hand-computed: every term of 1000 hairs x 10 points on 100 triangles, MeshStyle alone
    small = plan.plan_groom("g", hairs=1000, points_per_curve=10, triangles=100, threads=2)
    assert small.peak_bytes == (plan.PER_TRIANGLE * 100 + plan.PER_HAIR * 1000 + plan.PER_HAIR_POINT * 10000
                                + plan.MESH_STYLE_BLOCK_PER_POINT * 10 * 1000)


def test_part_size_bounds_the_hair_terms():
    whole = plan.plan_groom("g", hairs=10 ** 8, points_per_curve=16, triangles=10 ** 6)
    parts = plan.plan_groom("g", hairs=10 ** 8, points_per_curve=16, triangles=10 ** 6, part_hairs=10 ** 6)
    one = plan.plan_groom("g", hairs=10 ** 6, points_per_curve=16, triangles=10 ** 6)
    assert parts.peak_bytes == one.peak_bytes < whole.peak_bytes / 50


def test_refusal_names_hairs_points_gib_budget_and_what_to_change():
    g = plan.plan_groom("Fur", hairs=6671, points_per_curve=100000, triangles=4448)
    rp = plan.RunPlan([g], held_bytes=180 * MiB, budget=plan.Budget(8 * GiB, "--max-memory"))
    with pytest.raises(MemoryBudgetError) as e:
        rp.check()
    msg = str(e.value)
    assert "\n" not in msg
    assert "6671 hairs x 100000 points per hair" in msg and "GiB" in msg and "8.00 GiB" in msg
    assert "--cvs" in msg and "--max-memory" in msg
    assert plan.RunPlan([g], held_bytes=0, budget=plan.Budget(100 * GiB, "x")).fits


# ------------------------------------------------------------------------------ end to end

_PEAK = ("import resource, subprocess, sys; p = subprocess.run(sys.argv[1:], capture_output=True, text=True); "
         "import json; print(json.dumps([resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, p.returncode, "
         "p.stderr]))")


def run_measured(args, env=None):
    """``(peak resident KiB, exit code, stderr)`` of the installed command, in a parent of its own."""
    out = subprocess.run([sys.executable, "-c", _PEAK, exe(), *args], capture_output=True, text=True,
                         timeout=600, env=env)
    return json.loads(out.stdout)


def _sha(path):
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


def _refused_in_one_line(tmp_path, samples_dir, flags, starts):
    """The installed command on the hand: exit 2, one line starting ``starts``, under 300 MiB, in
    under 2 s (a generous bound for the interpreter and pxr on a loaded machine), nothing written."""
    out = tmp_path / "out"
    out.mkdir()
    t = time.perf_counter()
    peak_kib, rc, err = run_measured(["groom", str(samples_dir / "hand.usda"), "-o", str(out / "fur.usdc"),
                                      "--report", str(out / "report.json"), *flags])
    took = time.perf_counter() - t
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fertility-usd: error: " + starts), err
    assert os.listdir(out) == []                      # nothing written, no temporary left
    assert peak_kib * 1024 < 300 * MiB, peak_kib
    assert took < 2.0 * (3 if os.environ.get("CI") else 1), took
    return lines[0]


def test_the_cvs_typo_is_refused_as_typed(tmp_path, samples_dir):
    """The issue's first case exactly as a user types it (default parts): 100000 points per hair
    would fit part by part (a part of 167 hairs) and write ~8 GB; it is refused before any work
    for its points per hair."""
    line = _refused_in_one_line(tmp_path, samples_dir, ["--density", "2000", "--cvs", "100000"], "--cvs 100000")
    assert "4096 points a hair may have" in line


def test_a_density_far_too_high_is_refused_for_its_size_on_disk(tmp_path, samples_dir):
    """The issue's second case (tens of millions of hairs on the hand) fits its memory part by
    part; its layers (~10 GiB) are planned against the disk they may take."""
    line = _refused_in_one_line(tmp_path, samples_dir, ["--density", "2e7", "--max-output", "2GiB"], "output plan")
    assert "66714" in line and "hairs x 6 points per hair" in line and "GiB of fur layers" in line
    assert "2.00 GiB" in line and "--max-output" in line and "--density" in line


def test_the_output_budget_is_the_free_space_less_a_margin(tmp_path):
    b = plan.output_budget(None, str(tmp_path), free=100 * GiB)
    assert b.bytes == 95 * GiB and "free space 100.00 GiB" in b.source and str(tmp_path) in b.source
    assert plan.output_budget(None, str(tmp_path), free=100 * MiB).bytes == 0     # under the 256 MiB margin
    assert plan.output_budget("3GiB", str(tmp_path)).bytes == 3 * GiB
    g = plan.plan_groom("Fur", hairs=10**6, points_per_curve=6, triangles=1000, layer_points=10)
    assert g.output_bytes == 10**6 * (12 * 10 + 48)
    rp = plan.RunPlan([g], held_bytes=0, budget=plan.Budget(100 * GiB, "x"),
                      output_budget=plan.output_budget(None, ".", free=GiB))
    assert rp.fits_memory and rp.fits_output and rp.fits
    rp.output_budget = plan.Budget(100 * MiB, "--max-output")
    assert rp.fits_memory and not rp.fits_output and not rp.fits
    with pytest.raises(OutputError, match=r"output plan: 1000000 hairs x 6 points per hair make an estimated "):
        rp.check()


def test_guides_longer_than_a_hair_may_be_are_refused_without_cvs(tmp_path):
    from painted import plane_asset
    from pxr import Usd, UsdGeom, Vt

    asset = tmp_path / "plane.usda"
    plane_asset(asset, n=4, guides=3)
    stage = Usd.Stage.Open(str(asset))
    curves = UsdGeom.BasisCurves(stage.GetPrimAtPath("/Plane/Guides"))
    counts = list(curves.GetCurveVertexCountsAttr().Get())
    pts = np.asarray(curves.GetPointsAttr().Get())
    first = pts[: counts[0]]
    long_guide = first[0] + (first[-1] - first[0]) * np.linspace(0, 1, 5000)[:, None]
    curves.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(np.concatenate([long_guide, pts[counts[0]:]]).astype(np.float32)))
    curves.GetCurveVertexCountsAttr().Set([5000] + counts[1:])
    stage.GetRootLayer().Save()
    out = tmp_path / "fur.usdc"
    proc = subprocess.run([exe(), "groom", str(asset), "-o", str(out)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "fertility-usd: error: groom 'Fur': guide 0 of /Plane/Guides has 5000 points, over the 4096 points a hair "
        "may have; give the fur fewer points per curve (--cvs, or fertility:pointsPerCurve on the groom)"]
    proc = subprocess.run([exe(), "groom", str(asset), "-o", str(out), "--cvs", "8", "-q"], capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr


# one part (--hairs-per-part over the hairs): the memory plan itself refuses
@pytest.mark.parametrize("flags", [["--density", "2e5", "--cvs", "1000", "--hairs-per-part", "1000000000"],
                                   ["--density", "2e7", "--hairs-per-part", "1000000000"]])  # tens of millions of hairs
def test_a_groom_too_big_is_refused_in_one_line_without_allocating(tmp_path, samples_dir, flags):
    out = tmp_path / "out"
    out.mkdir()
    peak_kib, rc, err = run_measured(["groom", str(samples_dir / "hand.usda"), "-o", str(out / "fur.usdc"),
                                      "--report", str(out / "report.json"), "--max-memory", "8GiB", *flags])
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fertility-usd: error: memory plan"), err
    assert "hairs x" in lines[0] and "points per hair" in lines[0] and "GiB" in lines[0]
    assert "budget of 8.00 GiB" in lines[0]
    assert os.listdir(out) == []                      # nothing written, no temporary left
    assert peak_kib * 1024 < 300 * MiB, peak_kib


def test_dry_run_prints_the_plan_and_writes_nothing(tmp_path, samples_dir):
    out = tmp_path / "fur.usdc"
    proc = subprocess.run([exe(), "groom", str(samples_dir / "hand.usda"), "-o", str(out), "--dry-run", "-q"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert "hairs x 6 points per hair" in proc.stdout and "budget" in proc.stdout and "fits" in proc.stdout
    assert os.listdir(tmp_path) == []


def test_a_groom_that_fits_runs_as_before_with_a_plan_in_its_report(tmp_path, samples_dir):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    asset = str(samples_dir / "hand.usda")
    for folder, extra in ((a, []), (b, ["--max-memory", "1GiB"])):
        proc = subprocess.run([exe(), "groom", asset, "-o", str(folder / "fur.usdc"), "--report",
                               str(folder / "report.json"), "-q", *extra], capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr
    assert _sha(a / "fur.usdc") == _sha(b / "fur.usdc")
    rep = json.load(open(b / "report.json"))
    p = rep["plan"]
    assert p["budget"] == {"bytes": GiB, "source": "--max-memory"} and p["fits"]
    assert abs(p["hairs"] - rep["fur"]["count"]) <= 0.01 * rep["fur"]["count"] + 5  # no bald island on the hand
    assert p["points_per_curve"] == rep["fur"]["points_per_curve"]
    assert p["held_bytes"] < p["estimated_peak_bytes"] < GiB


def test_the_container_limit_file_is_read_through_the_same_path(tmp_path, samples_dir):
    """FERTILITY_CGROUP_ROOT stands in for /sys/fs/cgroup: the default budget comes from its file."""
    root = _cgroup(tmp_path / "cg", {"memory.max": str(200 * MiB)})
    env = dict(os.environ, FERTILITY_CGROUP_ROOT=root)
    out = tmp_path / "out"
    out.mkdir()
    peak_kib, rc, err = run_measured(["groom", str(samples_dir / "hand.usda"), "-o", str(out / "fur.usdc")], env=env)
    assert rc == 2 and "container limit 200 MiB" in err and "memory.max" in err, err
    assert len(err.strip().splitlines()) == 1 and os.listdir(out) == []
    # a roomy limit: the same groom runs, and the report says where its budget came from
    (tmp_path / "cg" / "memory.max").write_text(str(4 * GiB))
    proc = subprocess.run([exe(), "groom", str(samples_dir / "hand.usda"), "-o", str(out / "fur.usdc"), "-q",
                           "--report", str(out / "r.json")], capture_output=True, text=True, timeout=600, env=env)
    assert proc.returncode == 0, proc.stderr
    b = json.load(open(out / "r.json"))["plan"]["budget"]
    assert b["bytes"] <= 4 * GiB - int(0.1 * 4 * GiB) and b["source"] != "--max-memory"


def _capped_env():
    """Few threads and malloc arenas: under RLIMIT_AS every thread's stack and arena counts, so a
    many-core machine would otherwise spend the cap before any hair."""
    return dict(os.environ, FERTILITY_THREADS="1", PXR_WORK_THREAD_LIMIT="1", MALLOC_ARENA_MAX="2",
                OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="RLIMIT_AS caps allocations on Linux")
def test_an_allocation_that_fails_anyway_is_one_line_naming_the_stage(tmp_path, samples_dir):
    """The plan let it through (--max-memory far too high) and the memory is not there: a real
    MemoryError from a capped address space, reported in one line, nothing left behind."""
    out = tmp_path / "out"
    out.mkdir()
    cap = 3 * GiB

    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (cap, cap))

    proc = subprocess.run([exe(), "groom", str(samples_dir / "hand.usda"), "-o", str(out / "fur.usdc"),
                           "--density", "20000", "--cvs", "4000", "--max-memory", "1000GiB", "--hairs-per-part", "1000000000"],
                          capture_output=True, text=True, timeout=600, preexec_fn=limit,
                          env=_capped_env())
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert lines[-1].startswith("fertility-usd: error: out of memory while grooming 'Fur'"), proc.stderr
    assert "Traceback" not in proc.stderr
    assert os.listdir(out) == []


# ------------------------------------------------------------------------------ every command growing fur

def test_batch_imports_no_cli():
    """cli and batch share their flags through options: batch alone does not import cli."""
    code = "import sys, fertility_usd.batch; sys.exit('fertility_usd.cli' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_batch_splits_the_budget_over_its_jobs():
    from fertility_usd.batch import memory_args

    assert memory_args(None, 1) == []
    assert memory_args(8 * GiB, 1) == ["--max-memory", str(8 * GiB)]
    assert memory_args(8 * GiB, 4) == ["--max-memory", str(2 * GiB)]


def test_batch_refuses_each_asset_too_big_for_its_share(tmp_path, samples_dir):
    out = tmp_path / "fur"
    out.mkdir()
    proc = subprocess.run([exe(), "batch", str(samples_dir / "hand.usda"), "--out-dir", str(out), "--density", "2e7",
                           "--hairs-per-part", "1000000000", "--max-memory", "8GiB", "--jobs", "2"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 2
    assert "error    hand.usda: memory plan (groom): " in proc.stdout and "budget of 4.00 GiB" in proc.stdout
    assert os.listdir(out) == []


def test_batch_passes_the_output_budget_to_every_asset(tmp_path, samples_dir):
    out = tmp_path / "fur"
    out.mkdir()
    proc = subprocess.run([exe(), "batch", str(samples_dir / "hand.usda"), "--out-dir", str(out), "--density", "2e7",
                           "--max-output", "2GiB"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 2
    assert "error    hand.usda: output plan: " in proc.stdout and "2.00 GiB they may take (--max-output)" in proc.stdout
    assert os.listdir(out) == []


def test_a_shot_plans_its_layers_on_disk(tmp_path, samples_dir):
    """A shot's binding and frames against --max-output: refused in one line before the binding,
    nothing written; with room, the estimate is over what it writes, by little."""
    hand = str(samples_dir / "hand_closing.usda")
    out = tmp_path / "out"
    out.mkdir()
    args = ["groom", hand, "-o", str(out / "shot.usda"), "--frames", "1001-1004", "--per-frame-layers",
            str(out / "frames"), "--density", "20000"]
    proc = subprocess.run([exe(), *args, "--max-output", "20MiB"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fertility-usd: error: output plan (shot): "), proc.stderr
    assert "over 4 frame(s)" in lines[0] and "20 MiB they may take (--max-output)" in lines[0]
    assert os.listdir(out) == []
    proc = subprocess.run([exe(), *args, "--max-output", "1GiB"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    said = [line for line in proc.stderr.splitlines() if "plan of the shot's layers" in line]
    assert said, proc.stderr
    written = sum(os.path.getsize(os.path.join(r, f)) for r, _, fs in os.walk(out) for f in fs)
    estimate = plan.parse_size(said[0].split("~")[1].split(" on disk")[0].replace(" ", ""))
    assert written <= estimate <= 1.3 * written, (estimate, written)


@pytest.mark.parametrize("args", [["--frames", "1001-1004", "--per-frame-layers", "{out}/frames"],
                                  ["--frames", "1001-1004"]])
def test_a_shot_too_big_is_refused_before_its_binding(tmp_path, samples_dir, args):
    out = tmp_path / "out"
    out.mkdir()
    args = [a.format(out=out) for a in args]
    peak_kib, rc, err = run_measured(["groom", str(samples_dir / "hand_closing.usda"), "-o", str(out / "cache.usda"),
                                      "--density", "2e7", "--max-memory", "4GiB", *args])
    assert rc == 2, err
    line = err.strip().splitlines()[-1]
    assert line.startswith("fertility-usd: error: memory plan ("), err   # the frames, when the binding fits by parts
    assert "66714167 hairs x" in line, err
    assert "Traceback" not in err and os.listdir(out) == [] and peak_kib * 1024 < 300 * MiB


def test_a_shot_whose_frames_do_not_fit_is_refused_and_says_why(tmp_path, samples_dir):
    """1M hairs bind in ~0.6 GiB, but a layer of 8 frames of time samples needs ~9 GiB."""
    out = tmp_path / "out"
    out.mkdir()
    proc = subprocess.run([exe(), "groom", str(samples_dir / "hand_closing.usda"), "-o", str(out / "cache.usda"),
                           "--frames", "1001-1008", "--density", "3e5", "--max-memory", "4GiB"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 2, proc.stderr
    line = proc.stderr.strip().splitlines()[-1]
    assert line.startswith("fertility-usd: error: memory plan (evaluating frames): ") and "--per-frame-layers" in line
    assert os.listdir(out) == []


def test_a_dask_worker_checks_its_own_budget(tmp_path, samples_dir):
    """What a worker does when it loads the shot: the stored hairs against its own machine."""
    from fertility_usd import farm

    folder = tmp_path / "frames"
    farm.run_shot(str(samples_dir / "hand_closing.usda"), str(tmp_path / "cache.usda"), frames="1001-1002",
                  per_frame_layers=str(folder), density=2000, quiet=True)
    job = farm.ShotJob(input=str(samples_dir / "hand_closing.usda"), frames=(1001, 1002), folder=str(folder),
                       output=str(tmp_path / "cache.usda"), rest_time=1001.0, groom={"density": 2000},
                       quiet=True, max_memory=64 * MiB)
    with pytest.raises(MemoryBudgetError, match=r"memory plan \(evaluating frames on "):
        farm.load_shot(job)
    farm.load_shot(job, check_memory=False)  # the serial run planned the whole shot already


@pytest.mark.parametrize("cmd", [["preview", "{hand}", "-o", "{out}/p.png", "--size", "100000", "100000"],
                                 ["inspect", "{hand}", "--max-memory", "150MiB"]])
def test_preview_and_inspect_plan_before_growing(tmp_path, samples_dir, cmd):
    out = tmp_path / "out"
    out.mkdir()
    cmd = [c.format(hand=samples_dir / "hand.usda", out=out) for c in cmd]
    proc = subprocess.run([exe(), *cmd], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fertility-usd: error: memory plan (")
    assert os.listdir(out) == []


def test_the_container_entry_point_reads_cpu_and_memory_under_one_cgroup_root(tmp_path, samples_dir):
    """docker/entrypoint.sh, as the image runs it, on a cgroup-like folder: 2 CPUs, 200 MiB."""
    root = _cgroup(tmp_path / "cg", {"cpu.max": "150000 100000\n", "memory.max": f"{200 * MiB}\n"})
    entry = os.path.join(os.path.dirname(__file__), "..", "docker", "entrypoint.sh")
    env = dict(os.environ, FERTILITY_CGROUP_ROOT=root, PATH=os.path.dirname(exe()) + os.pathsep + os.environ["PATH"])
    env.pop("FERTILITY_THREADS", None)
    out = tmp_path / "out"
    out.mkdir()
    proc = subprocess.run(["sh", entry, "groom", str(samples_dir / "hand.usda"), "-o", str(out / "fur.usdc"),
                           "--dry-run", "-q"], capture_output=True, text=True, timeout=600, env=env)
    assert proc.returncode == 0, proc.stderr
    assert f"container limit 200 MiB ({os.path.join(root, 'memory.max')})" in proc.stdout
    assert "over the budget" in proc.stdout  # 200 MiB less the margin cannot hold the interpreter
    code = "import os; print(os.environ['FERTILITY_THREADS'])"
    proc = subprocess.run(["sh", "-c", f'sed "s/^exec fertility-usd.*/exec python -c \\"{code}\\"/" {entry} | sh'],
                          capture_output=True, text=True, timeout=600, env=env)
    assert proc.stdout.strip() == "2", proc.stderr


def test_a_painted_density_is_planned_at_its_bound(tmp_path):
    """A painted density map: the plan counts the map's brightest texel over the whole skin (an
    upper bound: never fewer hairs than are made)."""
    import numpy as np

    pytest.importorskip("OpenImageIO")
    from painted import plane_asset

    from fertility_usd.maps.texture import write_image
    from fertility_usd.pipeline import groom

    img = np.zeros((8, 8), np.uint8)
    img[:, :4] = 255                      # half the plane at full density, half bald
    write_image(tmp_path / "d.png", img, "uint8")
    asset = plane_asset(tmp_path / "plane.usda", density={"file": "./d.png", "scale": (20000.0,) * 3 + (1.0,),
                                                          "wrapS": "clamp", "wrapT": "clamp"})
    rep = groom(str(asset), str(tmp_path / "fur.usdc"), quiet=True, max_memory="4GiB")
    made, planned = rep["fur"]["count"], rep["plan"]["hairs"]
    assert 9000 < made < 11000 and made <= planned <= 20000 * 1.01
