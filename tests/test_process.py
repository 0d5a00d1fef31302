"""The command's process settings: made in the fertility-usd process only, never in a library caller's."""

from __future__ import annotations

import subprocess
import sys

from fertility_usd import process


def test_a_library_caller_is_not_the_command_line(monkeypatch):
    assert not process.is_command_line()          # pytest's own process
    monkeypatch.setattr(sys, "argv", ["/usr/local/bin/fertility-usd", "groom"])
    assert process.is_command_line()
    monkeypatch.setattr(sys, "argv", ["/opt/tools/fertility-usd-wrapper"])
    assert not process.is_command_line()


def test_python_dash_m_is_the_command_line():
    code = "import fertility_usd.process as p, sys; sys.exit(0 if p.is_command_line() else 3)"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 3   # python -c: a library caller
    out = subprocess.run([sys.executable, "-m", "fertility_usd", "--version"], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.startswith("fertility-usd ")
