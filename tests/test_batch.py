"""Issue 5, batch mode: one process per asset with a timeout; a crash takes down that asset only."""

from __future__ import annotations

import io
import os
import shutil
import subprocess
import sys

import pytest

from installed import exe  # tests/ is on sys.path under pytest

pytest.importorskip("pxr")
from pxr import Sdf  # noqa: E402

from fertility_usd import batch  # noqa: E402




def run(args, timeout=600):
    return subprocess.run([exe()] + [str(a) for a in args], capture_output=True, text=True, timeout=timeout)


@pytest.fixture
def assets(tmp_path, samples_dir):
    folder = tmp_path / "assets"
    folder.mkdir()
    shutil.copy(samples_dir / "hand.usda", folder / "hand.usda")
    shutil.copy(samples_dir / "creature_head.usda", folder / "creature_head.usda")
    (folder / "broken.usda").write_text("#usda 1.0\ndef Mesh \"Skin\" {\n  point3f[] points = [(0, 0\n")
    (folder / "notes.txt").write_text("not an asset\n")
    (folder / "old.entry.usda").write_text("#usda 1.0\n")  # one of ours: left out
    out = tmp_path / "out"
    out.mkdir()
    return folder, out


def lines_of(stdout):
    return {ln.split()[1].rstrip(":"): ln for ln in stdout.splitlines() if not ln.startswith("batch:")}


def test_folder_batch_one_line_per_asset_and_exit_2_on_failure(assets):
    folder, out = assets
    proc = run(["batch", folder, "--out-dir", out, "--density", "50", "--jobs", "2"])
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr
    lines = lines_of(proc.stdout)
    assert set(lines) == {"hand.usda", "creature_head.usda", "broken.usda"}, proc.stdout
    assert lines["hand.usda"].startswith("ok") and lines["creature_head.usda"].startswith("ok")
    assert lines["broken.usda"].startswith("error") and "broken.usda" in lines["broken.usda"]
    assert "batch: 3 asset(s): 2 ok, 1 error; failed: broken.usda" in proc.stdout
    for stem in ("hand", "creature_head"):
        assert Sdf.Layer.FindOrOpen(str(out / f"{stem}.usdc")) is not None
        assert (out / f"{stem}.entry.usda").exists()
    assert not (out / "broken.usdc").exists()
    assert [n for n in os.listdir(out) if ".tmp-" in n] == []


def test_list_file_all_ok_exit_0(assets, tmp_path):
    folder, out = assets
    listing = tmp_path / "list.txt"
    listing.write_text("# the farm's list\n\nassets/hand.usda\n  assets/creature_head.usda  \n")
    proc = run(["batch", listing, "--out-dir", out, "--density", "50", "--seed", "3"])
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "batch: 2 asset(s): 2 ok" in proc.stdout
    assert (out / "hand.usdc").exists() and (out / "creature_head.usdc").exists()


def test_timeout_kills_that_asset_only(assets):
    folder, out = assets
    os.remove(folder / "broken.usda")
    proc = run(["batch", folder, "--out-dir", out, "--density", "200000", "--timeout", "1.5"])
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = lines_of(proc.stdout)
    assert lines["creature_head.usda"].startswith("timeout") and "1.5 s" in lines["creature_head.usda"]
    assert not (out / "creature_head.usdc").exists()
    # the next run to the same target cleans whatever the killed child left
    proc = run(["batch", folder, "--out-dir", out, "--density", "50"])
    assert proc.returncode == 0, proc.stdout
    assert [n for n in os.listdir(out) if ".tmp-" in n] == []


CRASHER = r"""
import os, signal, sys
if "evil" in os.path.basename(sys.argv[1]):
    os.kill(os.getpid(), signal.SIGSEGV)   # what a crash in USD's text parser looks like from outside
if "abort" in os.path.basename(sys.argv[1]):
    raise RuntimeError("a bug")            # an internal error: exit 1 with a traceback
from fertility_usd.cli import main
sys.exit(main(["groom"] + sys.argv[1:]))
"""


def test_crashing_child_does_not_take_down_the_batch(assets):
    folder, out = assets
    shutil.copy(folder / "hand.usda", folder / "evil.usda")
    shutil.copy(folder / "hand.usda", folder / "abort.usda")
    stream = io.StringIO()
    results = batch.run_batch(folder, out, groom_args=["--density", "50"], jobs=2, stream=stream,
                              command=[sys.executable, "-c", CRASHER])
    by = {os.path.basename(r.asset): r for r in results}
    assert [os.path.basename(r.asset) for r in results] == sorted(by)  # input order
    assert by["evil.usda"].status == "crashed" and "SIGSEGV" in by["evil.usda"].message
    assert by["abort.usda"].status == "crashed" and "exit 1" in by["abort.usda"].message
    assert "a bug" in by["abort.usda"].message
    assert by["broken.usda"].status == "error"
    assert by["hand.usda"].status == "ok" and by["creature_head.usda"].status == "ok"
    text = stream.getvalue()
    assert "crashed  evil.usda: killed by signal SIGSEGV" in text
    assert "2 ok, 1 error, 2 crashed" in text
    assert not (out / "evil.usdc").exists()


@pytest.mark.parametrize("args, fragment", [
    (["--out-dir", "{tmp}/nowhere"], "does not exist"),
    (["--out-dir", "{out}", "--jobs", "0"], "--jobs"),
    (["--out-dir", "{out}", "--timeout", "0"], "--timeout"),
    (["--out-dir", "{out}", "--timeout", "soon"], "--timeout"),
    # groom flags are checked once, up front, with the groom's own rules: no asset is started
    (["--out-dir", "{out}", "--density", "-5"], "--density must be > 0"),
    (["--out-dir", "{out}", "--cvs", "1"], "--cvs must be >= 2"),
    (["--out-dir", "{out}", "--cvs", "many"], "--cvs"),
    (["--out-dir", "{out}", "--curve-type", "bezier"], "--curve-type"),
])
def test_batch_usage_errors(assets, tmp_path, args, fragment):
    folder, out = assets
    args = [a.format(tmp=tmp_path, out=out) for a in args]
    proc = run(["batch", folder] + args)
    assert proc.returncode == 2
    errors = [ln for ln in proc.stderr.splitlines() if ln.startswith("fertility-usd: error")]
    assert len(errors) == 1 and fragment in errors[0], proc.stderr
    assert os.listdir(out) == [] if os.path.isdir(out) else True


def test_batch_refuses_two_assets_writing_one_output(tmp_path, samples_dir):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    shutil.copy(samples_dir / "hand.usda", tmp_path / "a" / "hand.usda")
    shutil.copy(samples_dir / "hand.usda", tmp_path / "b" / "hand.usda")
    (tmp_path / "list.txt").write_text("a/hand.usda\nb/hand.usda\n")
    proc = run(["batch", tmp_path / "list.txt", "--out-dir", tmp_path])
    assert proc.returncode == 2 and "would both write" in proc.stderr


def test_empty_folder_and_missing_list(tmp_path):
    (tmp_path / "empty").mkdir()
    proc = run(["batch", tmp_path / "empty", "--out-dir", tmp_path])
    assert proc.returncode == 2 and "no .usd" in proc.stderr
    proc = run(["batch", tmp_path / "nope.txt", "--out-dir", tmp_path])
    assert proc.returncode == 2 and "no such asset list" in proc.stderr


def test_list_assets_forms(tmp_path, samples_dir):
    shutil.copy(samples_dir / "hand.usda", tmp_path / "hand.usda")
    assert batch.list_assets(tmp_path / "hand.usda") == [str(tmp_path / "hand.usda")]
    assert batch.list_assets(tmp_path) == [str(tmp_path / "hand.usda")]
