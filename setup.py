"""The compiled kernels of ``fertility_usd.core.native``: the one part of the build that
pyproject.toml cannot declare for every setuptools the package builds with (its own table for
extensions is still experimental). Everything else is in pyproject.toml.

Every ``.c`` file in ``fertility_usd/core/native`` is compiled into one library. The build is
optional: without a C compiler the install still succeeds and every caller runs its numpy
counterpart, with the same results. No contraction into FMA and no fast math: the kernels must
round as numpy does.
"""

import glob
import os

from setuptools import Extension, setup

HERE = os.path.dirname(os.path.abspath(__file__))
SOURCES = sorted(os.path.relpath(p, HERE) for p in glob.glob(os.path.join(HERE, "fertility_usd", "core", "native", "*.c")))

setup(ext_modules=[Extension("fertility_usd.core.native._kernels", sources=SOURCES, optional=True,
                             extra_compile_args=["-O2", "-ffp-contract=off", "-fno-fast-math", "-fno-math-errno",
                                                 "-std=c99"])])
