"""Issue 5, kill test: ``groom`` killed with SIGKILL at any moment leaves the previous output or none.

A groom of the creature head at a high density takes a few seconds. It is started over a
previous, complete output and killed at several moments (early, mid-run, the instant its
temporary file appears, i.e. inside the write). After each kill the output path must hold the
previous bytes (or the new complete output, when the run won the race), load with
``Sdf.Layer.FindOrOpen`` and pass ``fertility-usd validate``. A killed run may leave its
temporary file; the next run to the same target removes it.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import signal
import socket
import subprocess
import time

import pytest

from installed import exe  # tests/ is on sys.path under pytest

pytest.importorskip("pxr")
from pxr import Sdf  # noqa: E402

from fertility_usd.usd import write  # noqa: E402

HEAVY = ["--density", "30000", "--seed", "1", "-q"]  # ~600k hairs: a few seconds
LIGHT = ["--density", "50", "--seed", "1", "-q"]
DELAYS = (0.2, 0.5, 1.0, 2.0)




def digest(path):
    with open(path, "rb") as fh:
        return hashlib.sha256(fh.read()).hexdigest()


def temps(folder):
    return sorted(n for n in os.listdir(folder) if ".tmp-" in n)


def outputs(folder):
    return {n: digest(os.path.join(folder, n)) for n in ("fur.usdc", "fur.entry.usda")
            if os.path.exists(os.path.join(folder, n))}


def start(asset, out, args):
    return subprocess.Popen([exe(), "groom", asset, "-o", out] + args, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)


def kill(proc):
    try:
        proc.send_signal(signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait(timeout=60)


def check_output_whole(folder, before, completed):
    """The output is the previous one, or (when the run finished first) a new complete one."""
    now = outputs(folder)
    assert set(now) == {"fur.usdc", "fur.entry.usda"}, sorted(os.listdir(folder))
    if now != before:
        # only a run that got to its renames may change the files; its fur layer is complete
        assert completed or now["fur.usdc"] != before["fur.usdc"]
        proc = subprocess.run([exe(), "validate", os.path.join(folder, "fur.usdc"), "--no-builtin"],
                              capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stdout + proc.stderr
    layer = Sdf.Layer.FindOrOpen(os.path.join(folder, "fur.usdc"))
    assert layer is not None and layer.GetPrimAtPath("/Creature/Fur")
    assert Sdf.Layer.FindOrOpen(os.path.join(folder, "fur.entry.usda")) is not None
    return now


@pytest.fixture
def asset(tmp_path, samples_dir):
    path = tmp_path / "creature_head.usda"
    shutil.copy(samples_dir / "creature_head.usda", path)
    return str(path)


def test_sigkill_at_several_moments_leaves_previous_output(tmp_path, asset):
    out = str(tmp_path / "fur.usdc")
    first = subprocess.run([exe(), "groom", asset, "-o", out] + LIGHT, capture_output=True, text=True, timeout=300)
    assert first.returncode == 0, first.stderr
    before = outputs(str(tmp_path))
    input_digest = digest(asset)

    heavy_args = list(HEAVY)
    for _ in range(3):  # the groom keeps getting faster: raise the density until a run lasts > 2.5 s
        t0 = time.perf_counter()
        full = start(asset, out, heavy_args)
        assert full.wait(timeout=600) == 0, full.stderr.read()
        heavy_seconds = time.perf_counter() - t0
        if heavy_seconds > max(DELAYS) + 0.5:
            break
        heavy_args[1] = str(float(heavy_args[1]) * 2)
    assert heavy_seconds > 1.0, f"the heavy groom takes only {heavy_seconds:.2f}s: kills would all come late"
    heavy = outputs(str(tmp_path))
    assert heavy["fur.usdc"] != before["fur.usdc"]

    # back to the light output, then kill heavy runs over it
    assert subprocess.run([exe(), "groom", asset, "-o", out] + LIGHT, timeout=300).returncode == 0
    assert outputs(str(tmp_path)) == before
    for delay in DELAYS:
        proc = start(asset, out, heavy_args)
        time.sleep(delay)
        completed = proc.poll() is not None
        kill(proc)
        now = check_output_whole(str(tmp_path), before, completed)
        assert now in (before, heavy), delay
        if now != before:  # the run completed before the kill: start over from the light output
            assert subprocess.run([exe(), "groom", asset, "-o", out] + LIGHT, timeout=300).returncode == 0
    assert digest(asset) == input_digest


def test_sigkill_inside_the_write(tmp_path, asset):
    """Killed the moment its temporary file appears: the previous output stays, the temp is cleaned next run."""
    out = str(tmp_path / "fur.usdc")
    assert subprocess.run([exe(), "groom", asset, "-o", out] + LIGHT, timeout=300).returncode == 0
    before = outputs(str(tmp_path))
    caught = 0
    for attempt in range(2):
        proc = start(asset, out, HEAVY)
        deadline = time.monotonic() + 300
        while proc.poll() is None and not temps(str(tmp_path)) and time.monotonic() < deadline:
            time.sleep(0.002)
        completed = proc.poll() is not None
        kill(proc)
        now = check_output_whole(str(tmp_path), before, completed)
        if not completed and now == before:
            caught += 1
        if now != before:
            assert subprocess.run([exe(), "groom", asset, "-o", out] + LIGHT, timeout=300).returncode == 0
    assert caught >= 1, "never killed a run inside its write"
    left = temps(str(tmp_path))
    # a stale temp of a dead process is removed by the next run to the same target
    rerun = subprocess.run([exe(), "groom", asset, "-o", out] + LIGHT, capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    assert temps(str(tmp_path)) == [], (left, temps(str(tmp_path)))
    assert outputs(str(tmp_path)) == before  # same inputs, same bytes


def test_stale_temps_of_dead_processes_only_are_removed(tmp_path):
    target = str(tmp_path / "fur.usdc")
    host = write._host()
    dead = subprocess.Popen(["true"])
    dead.wait()
    live = os.getppid()
    names = {
        "dead_here": f".fur.tmp-{host}-{dead.pid}.usdc",
        "live_here": f".fur.tmp-{host}-{live}.usdc",
        "other_host_new": ".fur.tmp-elsewhere-123.usdc",
        "other_host_old": ".fur.tmp-elsewhere-124.usdc",
        "other_target": f".hair.tmp-{host}-{dead.pid}.usdc",
        "other_ext": f".fur.tmp-{host}-{dead.pid}.usda",
        "usd_own_dead": f".fur.tmp-{host}-{dead.pid}.eg4ZKB",
        "usd_own_live": f".fur.tmp-{host}-{live}.Ab12Cd",
        "not_ours": ".fur.usdc.bak",
    }
    for n in names.values():
        (tmp_path / n).write_text("x")
    old = time.time() - 2 * write.STALE_SECONDS
    os.utime(tmp_path / names["other_host_old"], (old, old))
    removed = sorted(os.path.basename(p) for p in write.remove_stale_temps(target))
    assert removed == sorted([names["dead_here"], names["other_host_old"], names["usd_own_dead"]])
    left = set(os.listdir(tmp_path))
    assert left == set(names.values()) - set(removed)


def test_temp_names_carry_host_and_pid(tmp_path):
    tmp = write.temp_path(str(tmp_path / "fur.usdc"))
    name = os.path.basename(tmp)
    assert name.startswith(".fur.tmp-") and name.endswith(f"-{os.getpid()}.usdc")
    assert write._host() in name and socket.gethostname()  # host part sanitised


def test_a_killed_runs_report_temp_is_removed_by_the_next_report(tmp_path, samples_dir):
    # the JSON report is written like the layers: to a host+pid temp, then moved into place
    dead = subprocess.Popen(["true"])
    dead.wait()
    stale = tmp_path / f".report.tmp-{write._host()}-{dead.pid}.json"
    stale.write_text('{"half": ')
    out = tmp_path / "fur.usdc"
    proc = subprocess.run([exe(), "groom", os.path.join(samples_dir, "hand.usda"), "-o", str(out),
                           "--report", str(tmp_path / "report.json")] + LIGHT,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert not stale.exists()
    assert sorted(n for n in os.listdir(tmp_path) if n.startswith(".")) == []
    assert (tmp_path / "report.json").read_text().startswith("{")
