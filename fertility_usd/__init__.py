"""fertility-usd: a USD-native fur system built around a robust Mesh Style GOP.

The geometry lives in :mod:`fertility_usd.core` (numpy/scipy only), the fur operators in
:mod:`fertility_usd.gops`, and everything that touches USD in :mod:`fertility_usd.usd`.
"""

from __future__ import annotations

__version__ = "0.1.0"

from fertility_usd import process as _process  # noqa: E402

if _process.is_command_line():  # before USD's threads take malloc arenas of their own
    _process.tune_malloc()
    _process.single_thread_blas_early()  # before numpy loads OpenBLAS

from fertility_usd.errors import (  # noqa: F401  (re-exported)
    FertilityError,
    InputError,
    OutputError,
    UsageError,
    ValidationError,
)

from fertility_usd.usd.schema import register_plugins_if_available as _reg; _reg()  # noqa: E402,E702
