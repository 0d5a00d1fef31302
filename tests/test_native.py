"""The compiled kernels (fertility_usd.core.native): built where CI installs, same bits as numpy."""

import os
import subprocess
import sys

import pytest

from fertility_usd.core import native


def test_kernels_are_built_and_loaded_under_ci():
    # CI installs with a compiler: a build that silently fell back to numpy must fail here
    if os.environ.get("CI") != "true" and native.library() is None:
        pytest.skip(native.status())
    assert native.library() is not None, native.status()
    assert native.status() == "compiled kernels"


def test_the_switch_turns_them_off():
    out = subprocess.run([sys.executable, "-c", "from fertility_usd.core import native; print(native.status())"],
                         capture_output=True, text=True, env=dict(os.environ, FERTILITY_NATIVE="0"), check=True)
    assert out.stdout.strip() == "numpy (FERTILITY_NATIVE=0)"


def test_ptr_refuses_a_wrong_layout():
    import numpy as np

    with pytest.raises(TypeError, match="C-contiguous float64"):
        native.ptr(np.zeros((4, 3))[:, :2], np.float64)
    with pytest.raises(TypeError, match="float64"):
        native.ptr(np.zeros(3, np.float32), np.float64)


def test_version_says_which_kernels_run():
    out = subprocess.run([sys.executable, "-m", "fertility_usd", "--version"], capture_output=True, text=True, check=True)
    assert out.stdout.strip().endswith(f"({native.status()})")
    off = subprocess.run([sys.executable, "-m", "fertility_usd", "--version"], capture_output=True, text=True,
                         check=True, env=dict(os.environ, FERTILITY_NATIVE="0"))
    assert off.stdout.strip().endswith("(numpy (FERTILITY_NATIVE=0))")
