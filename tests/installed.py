"""The installed ``fertility-usd`` command, for tests that run it as a user would."""

from __future__ import annotations

import shutil

import pytest


def exe() -> str:
    """Path of the installed command; the test fails (not skips) when it is missing."""
    path = shutil.which("fertility-usd")
    if path is None:
        pytest.fail("the fertility-usd command is not installed (pip install . puts it on PATH)")
    return path
