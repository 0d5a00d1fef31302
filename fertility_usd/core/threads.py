"""Worker threads: how many, and running independent blocks of an array job on them.

numpy releases the GIL inside its loops, so blocks of a job run side by side on the cores when
each block is a few large operations (gathers and products over ~64k rows). Loops of many
small operations gain nothing, or lose: the threads then hand the GIL back and forth between
every operation (measured in ``benchmarks/bench_chain.py``; see ``gops.context.for_chunks``).
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager

_this_thread = threading.local()  # .held: cores :func:`fewer_workers` leaves alone, on this thread


def requested_workers() -> int | None:
    """The worker count ``FERTILITY_THREADS`` asks for, or None when it is unset or not a count."""
    env = os.environ.get("FERTILITY_THREADS", "")
    return int(env) if env.isdigit() and int(env) > 0 else None


def worker_count() -> int:
    """``FERTILITY_THREADS`` if set, else the core count (at most 8); on a thread inside
    :func:`fewer_workers`, that many fewer (at least 1)."""
    n = requested_workers() or max(1, min(8, os.cpu_count() or 1))
    held = getattr(_this_thread, "held", 0)
    return max(1, n - held)


@contextmanager
def fewer_workers(held: int = 1):
    """Inside the block, array jobs started from this thread leave ``held`` cores alone.

    For work that runs beside a compiled loop holding a core without the GIL (the style mesh's
    search): with the usual worker count, its blocks would take that core's time slices too,
    and the search, which everything after it waits for, would run slower than the work beside
    it gains. Results do not change: they never depend on the worker count.
    """
    before = getattr(_this_thread, "held", 0)
    _this_thread.held = before + int(held)
    try:
        yield
    finally:
        _this_thread.held = before


def leaving_a_core(fn, *args):
    """``fn(*args)`` inside :func:`fewer_workers` (for a pool's ``submit``)."""
    with fewer_workers(1):
        return fn(*args)


def run_blocks(work, starts, threads: int | None = None) -> None:
    """Call ``work(start)`` for every start, on ``threads`` workers (default :func:`worker_count`).

    ``work`` must write only its own block of any shared output; results then do not depend on
    the thread count.
    """
    starts = list(starts)
    threads = worker_count() if threads is None else int(threads)
    if threads > 1 and len(starts) > 1:
        with ThreadPoolExecutor(min(threads, len(starts))) as pool:
            list(pool.map(work, starts))
    else:
        for s in starts:
            work(s)
