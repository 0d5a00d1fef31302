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


def _layer_hashes(folder):
    import hashlib
    import pathlib

    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(pathlib.Path(folder).rglob("*")) if p.is_file() and p.suffix in (".usdc", ".usda")}


@pytest.mark.parametrize("sample, extra", [
    ("creature_groomed.usda", []),                              # two grooms, a GOP chain, an undercoat
    ("creature_groomed.usda", ["--hairs-per-part", "3000"]),    # several parts
    ("hand.usda", ["--seed", "5"]),
    ("creature_painted.usda", []),                              # painted maps: density, Clump, Length
    ("suzanne.usdc", ["--density", "3000"]),                    # made by Blender: ears, eye islands
])
def test_a_groom_writes_the_same_bytes_with_and_without_the_kernels(tmp_path, samples_dir, sample, extra):
    if native.library() is None:
        pytest.skip(native.status())
    from installed import exe

    for name, env in (("kernels", {}), ("numpy", {"FERTILITY_NATIVE": "0"})):
        out = tmp_path / name
        out.mkdir()
        proc = subprocess.run([exe(), "groom", str(samples_dir / sample), "-o", str(out / "fur.usdc"), "-q", *extra],
                              capture_output=True, text=True, env=dict(os.environ, **env), timeout=600)
        assert proc.returncode == 0, proc.stderr
    kernels, numpy_ = _layer_hashes(tmp_path / "kernels"), _layer_hashes(tmp_path / "numpy")
    assert len(kernels) >= 3 and kernels == numpy_
