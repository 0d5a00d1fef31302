"""Compiled kernels for the loops numpy runs in many passes (optional, same bits as numpy).

The C sources beside this file build into one extension, ``_kernels``, when the package is
installed with a C compiler at hand (``pip install .``; the build is optional: without a
compiler the install still succeeds and every caller runs its numpy code). Each kernel
computes exactly what its numpy counterpart computes, operation for operation, so a groom
gives the same bytes with or without them; the tests compare the two on every kernel.

Calls go through :mod:`ctypes`, which releases the GIL for the whole call: the worker threads
of :mod:`fertility_usd.core.threads` then run kernels side by side on the cores.

``FERTILITY_NATIVE=0`` turns the kernels off (numpy everywhere), for comparison.
"""

from __future__ import annotations

import ctypes
import importlib.util
import os

import numpy as np

#: the ABI the Python side was written against (``fu_abi_version`` in module.c)
ABI_VERSION = 2

_state: dict = {}

c_int64 = ctypes.c_int64
c_double = ctypes.c_double
c_void_p = ctypes.c_void_p


def _load():
    spec = importlib.util.find_spec("fertility_usd.core.native._kernels")
    if spec is None or not spec.origin or not os.path.exists(spec.origin):
        return None, "the compiled kernels are not installed (installed without a C compiler?)"
    try:
        lib = ctypes.CDLL(spec.origin)
    except OSError as exc:
        return None, f"the compiled kernels at {spec.origin} do not load: {exc}"
    lib.fu_abi_version.restype = c_int64
    lib.fu_abi_version.argtypes = []
    found = int(lib.fu_abi_version())
    if found != ABI_VERSION:
        return None, (f"the compiled kernels at {spec.origin} are version {found}, this package needs "
                      f"{ABI_VERSION}: reinstall the package")
    lib.fu_source_hash.restype = ctypes.c_char_p
    lib.fu_source_hash.argtypes = []
    built = lib.fu_source_hash().decode("ascii")
    here = source_hash()
    if here is not None and built != here:
        return None, ("the compiled kernels were built from other sources than the ones beside them "
                      "(updated without a rebuild): reinstall the package (pip install -e . in a checkout)")
    for name, (restype, argtypes) in _SIGNATURES.items():
        fn = getattr(lib, name)
        fn.restype = restype
        fn.argtypes = argtypes
    return lib, None


def source_hash() -> str | None:
    """sha256 of the C sources and headers beside this file, as setup.py computes it (None:
    none shipped)."""
    import hashlib

    folder = os.path.dirname(os.path.abspath(__file__))
    names = sorted(n for n in os.listdir(folder) if n.endswith((".c", ".h")))
    if not names:
        return None
    h = hashlib.sha256()
    for n in names:
        h.update(n.encode() + b"\0")
        with open(os.path.join(folder, n), "rb") as f:
            h.update(f.read())
    return h.hexdigest()


#: every kernel's C signature: name -> (restype, argtypes); pointers are ``c_void_p``
_SIGNATURES: dict = {}


def declare(name: str, restype, *argtypes) -> None:
    """Declare a kernel's C signature (by the module that calls it, at import)."""
    _SIGNATURES[name] = (restype, list(argtypes))
    lib = _state.get("lib")
    if lib is not None:
        fn = getattr(lib, name)
        fn.restype = restype
        fn.argtypes = list(argtypes)


def library():
    """The loaded kernels (a ``ctypes.CDLL``), or None: not built, or ``FERTILITY_NATIVE=0``."""
    if os.environ.get("FERTILITY_NATIVE", "1") == "0":
        return None
    if "lib" not in _state:
        _state["lib"], _state["why"] = _load()
    return _state["lib"]


def status() -> str:
    """One line for ``--version`` and reports: whether the kernels run, and why not."""
    if os.environ.get("FERTILITY_NATIVE", "1") == "0":
        return "numpy (FERTILITY_NATIVE=0)"
    lib = library()
    return "compiled kernels" if lib is not None else f"numpy ({_state['why']})"


def ptr(a: np.ndarray, dtype) -> int:
    """The data address of ``a``, which must be C-contiguous and of ``dtype`` (checked: a
    kernel reads raw memory, so a wrong layout would be read silently wrong)."""
    if a.dtype != np.dtype(dtype) or not a.flags.c_contiguous:
        raise TypeError(f"native kernel argument must be a C-contiguous {np.dtype(dtype)} array; "
                        f"found {a.dtype}, contiguous={a.flags.c_contiguous}, shape {a.shape}")
    return a.ctypes.data
