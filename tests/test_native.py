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


@pytest.mark.parametrize("sample, extra, layer", [
    ("creature_groomed.usda", [], "fur.usdc"),                   # two grooms, a GOP chain, an undercoat
    ("creature_groomed.usda", ["--hairs-per-part", "3000"], "fur.usdc"),   # several parts
    ("hand.usda", ["--seed", "5"], "fur.usdc"),
    ("hand.usda", ["--curve-type", "linear"], "fur.usda"),       # linear fur, text layers
    ("creature_painted.usda", [], "fur.usdc"),                   # painted maps: density, Clump, Length
    ("suzanne.usdc", ["--density", "3000"], "fur.usdc"),         # made by Blender: ears, eye islands
    ("tail_groomed.usda", ["--curve-form", "pinned"], "fur.usdc"),
])
def test_a_groom_writes_the_same_bytes_with_and_without_the_kernels(tmp_path, samples_dir, sample, extra, layer):
    if native.library() is None:
        pytest.skip(native.status())
    from installed import exe

    for name, env in (("kernels", {}), ("numpy", {"FERTILITY_NATIVE": "0"})):
        out = tmp_path / name
        out.mkdir()
        proc = subprocess.run([exe(), "groom", str(samples_dir / sample), "-o", str(out / layer), "-q", *extra],
                              capture_output=True, text=True, env=dict(os.environ, **env), timeout=600)
        assert proc.returncode == 0, proc.stderr
    kernels, numpy_ = _layer_hashes(tmp_path / "kernels"), _layer_hashes(tmp_path / "numpy")
    assert len(kernels) >= 3 and kernels == numpy_


def test_a_library_built_from_other_sources_is_not_loaded(tmp_path):
    # a checkout updated without a rebuild: the library's kernels may have other signatures,
    # which would crash rather than fail; the loader sees it and runs numpy
    import shutil

    if native.library() is None:
        pytest.skip(native.status())
    pkg = tmp_path / "fertility_usd"
    import pathlib

    shutil.copytree(pathlib.Path(native.__file__).parents[2], pkg, ignore=shutil.ignore_patterns("__pycache__"))
    (pkg / "core" / "native" / "mesh.c").write_text((pkg / "core" / "native" / "mesh.c").read_text() + "/* changed */\n")
    code = "from fertility_usd.core import native; print(native.status())"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, check=True,
                         env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"})
    assert "built from other sources" in out.stdout, out.stdout
