"""The compiled kernels of ``fertility_usd.core.native``: the one part of the build that
pyproject.toml cannot declare for every setuptools the package builds with (its own table for
extensions is still experimental). Everything else is in pyproject.toml.

Every ``.c`` file in ``fertility_usd/core/native`` is compiled into one library (with its ``.h`` files). The build is
optional: without a C compiler the install still succeeds and every caller runs its numpy
counterpart, with the same results. No contraction into FMA and no fast math: the kernels must
round as numpy does.
"""

import glob
import hashlib
import os

from setuptools import Extension, setup

HERE = os.path.dirname(os.path.abspath(__file__))
NATIVE = os.path.join(HERE, "fertility_usd", "core", "native")
SOURCES = sorted(os.path.relpath(p, HERE) for p in glob.glob(os.path.join(NATIVE, "*.c")))
HEADERS = sorted(os.path.relpath(p, HERE) for p in glob.glob(os.path.join(NATIVE, "*.h")))



def source_hash(paths) -> str:
    """sha256 over the sources' names and bytes: built into the library, and checked by the
    loader against the sources beside it (a checkout pulled without a rebuild must not call a
    library whose kernels have other signatures: it would crash, not fail)."""
    h = hashlib.sha256()
    for p in sorted(paths, key=os.path.basename):
        h.update(os.path.basename(p).encode() + b"\0")
        with open(os.path.join(HERE, p), "rb") as f:
            h.update(f.read())
    return h.hexdigest()


setup(ext_modules=[Extension("fertility_usd.core.native._kernels", sources=SOURCES, depends=HEADERS, optional=True,
                             define_macros=[("FU_SOURCE_HASH", '"' + source_hash(SOURCES + HEADERS) + '"')],
                             extra_compile_args=["-O2", "-ffp-contract=off", "-fno-fast-math", "-fno-math-errno",
                                                 "-std=c99"])])
