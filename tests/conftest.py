"""Shared fixtures (keep this minimal; fixtures used by one test file live in that file)."""

from __future__ import annotations

from pathlib import Path

import pytest

try:  # register the schema plugin before any test module imports pxr.Usd (registering late fails)
    import fertility_usd  # noqa: F401
except ImportError:  # pragma: no cover
    pass

REPO_ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The root of the source checkout."""
    return REPO_ROOT


@pytest.fixture(scope="session")
def samples_dir(repo_root: Path) -> Path:
    """``samples/``: build_samples.py and the committed .usda assets."""
    return repo_root / "samples"


@pytest.fixture
def kernels():
    """The compiled kernels (fertility_usd.core.native): a test comparing them with numpy
    skips where they are not built, and fails under CI, which always builds them."""
    import os

    from fertility_usd.core import native

    if native.library() is None:
        if os.environ.get("CI") == "true":
            pytest.fail(native.status())
        pytest.skip(native.status())
