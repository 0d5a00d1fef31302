"""Process-wide malloc settings of the ``fertility-usd`` command (glibc; elsewhere nothing).

A one-shot groom allocates and frees arrays of hundreds of MB; on a virtual machine a page
touched for the first time costs more than the arithmetic done on it. So the command keeps
freed heap for reuse and lets every thread allocate from one arena (see
:func:`tune_malloc`). These are settings for a whole process, made by the command line only:
``import fertility_usd`` applies them before USD starts its worker threads when, and only
when, the process is the ``fertility-usd`` command itself (:func:`is_command_line`), since an
arena a thread has taken cannot be given back; a library caller's process is left alone.
"""

from __future__ import annotations

import os
import sys


def is_command_line() -> bool:
    """True in the ``fertility-usd`` command's own process (the console script, or
    ``python -m fertility_usd``)."""
    argv = getattr(sys, "argv", None) or [""]   # embedded interpreters may have none
    argv0 = os.path.basename(str(argv[0]))
    if argv0 in ("fertility-usd", "fertility-usd.exe"):
        return True
    return list(getattr(sys, "orig_argv", [])[1:3]) == ["-m", "fertility_usd"]


_BLAS_SET_HERE = []


def single_thread_blas_early() -> bool:
    """``OPENBLAS_NUM_THREADS=1`` before numpy loads (unless it is set already): OpenBLAS then
    makes no thread pool at all, where made at load and parked by ``cli.single_thread_blas``
    it cost ~0.02 s of every start. True when set here."""
    if os.environ.get("OPENBLAS_NUM_THREADS") or os.environ.get("FERTILITY_MEMORY_TUNING", "1") == "0":
        return False
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    _BLAS_SET_HERE.append(True)
    return True


def blas_set_here() -> bool:
    """Whether :func:`single_thread_blas_early` set ``OPENBLAS_NUM_THREADS`` (not the user)."""
    return bool(_BLAS_SET_HERE)


def tune_malloc() -> bool:
    """Keep freed heap and use one malloc arena for every thread; True when applied.

    1. glibc returns big freed blocks to the OS at once (and serves big ones by mmap), so the
       next array of that size faults its pages in again: freed heap is kept instead.
    2. glibc gives every thread that allocates an arena of its own; a worker thread's arrays
       then come from heaps the main thread never reuses (and those over 64 MB straight from
       mmap, returned at free), so every stage faults fresh pages. One arena for all threads
       (ours allocate a few large arrays, not many small ones): on the 1M-hair groom 105k ->
       80k page faults, 1.12 -> 0.90 GiB peak, system time 0.56-0.71 -> 0.40-0.44 s, when
       set before USD's threads exist (set later, the arenas they took stay in use).
    ``FERTILITY_MEMORY_TUNING=0`` or another libc: nothing changes.
    """
    if not sys.platform.startswith("linux") or os.environ.get("FERTILITY_MEMORY_TUNING", "1") == "0":
        return False
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6")
        M_TRIM_THRESHOLD, M_TOP_PAD, M_MMAP_THRESHOLD, M_ARENA_MAX = -1, -2, -3, -8
        libc.mallopt(M_MMAP_THRESHOLD, 1 << 30)
        libc.mallopt(M_TRIM_THRESHOLD, 1 << 31)
        libc.mallopt(M_TOP_PAD, 1 << 28)
        libc.mallopt(M_ARENA_MAX, 1)
    except (OSError, AttributeError):  # not glibc (e.g. musl): keep the defaults
        return False
    return True
