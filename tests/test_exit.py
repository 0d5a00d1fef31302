"""The executable leaves with ``os._exit`` after a groom that wrote and validated its layers:
nothing it prints or writes may be lost on the way out, and errors still exit the usual way."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest

from fertility_usd.cli import main


@pytest.mark.parametrize("how", ["executable", "module"])
def test_fast_exit_keeps_output_and_summary(samples_dir, tmp_path, how):
    exe = shutil.which("fertility-usd")
    cmd = [exe] if how == "executable" else [sys.executable, "-m", "fertility_usd"]
    out, report = tmp_path / "fur.usdc", tmp_path / "report.json"
    p = subprocess.run(cmd + ["groom", str(samples_dir / "hand.usda"), "-o", str(out), "--report", str(report)],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    assert "wrote" in p.stderr.splitlines()[-1]          # the last summary line got out
    assert json.loads(report.read_text())["fur"]["count"] > 0
    assert out.stat().st_size > 0 and (tmp_path / "fur.entry.usda").exists()
    assert not [f for f in tmp_path.iterdir() if ".tmp" in f.name]


def test_errors_exit_normally(tmp_path):
    exe = shutil.which("fertility-usd")
    p = subprocess.run([exe, "groom", str(tmp_path / "missing.usda"), "-o", str(tmp_path / "f.usdc")],
                       capture_output=True, text=True)
    assert p.returncode == 2 and p.stderr.startswith("fertility-usd: error:")


def test_main_returns_in_process(samples_dir, tmp_path):
    # the library entry (main) never leaves the interpreter, even after a successful groom
    assert main(["groom", str(samples_dir / "hand.usda"), "-o", str(tmp_path / "fur.usdc"), "-q"]) == 0
