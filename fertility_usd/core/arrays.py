"""Small array helpers that numpy has, but slowly for our sizes.

``np.unique`` on a plain int array hashes (numpy >= 2.3) and then sorts the uniques; on the
~10^5-10^6 packed keys the style mesh dedupes, a plain sort and a neighbour comparison is
4-5x faster (``benchmarks/bench_style_mesh.py`` measures the stages that use it).
"""

from __future__ import annotations

import numpy as np


def sorted_unique(keys: np.ndarray) -> np.ndarray:
    """``(U,)`` the distinct values of the 1-D int array ``keys``, ascending (``np.unique``)."""
    k = np.sort(np.asarray(keys).ravel())
    if k.size:
        k = k[np.concatenate(([True], k[1:] != k[:-1]))]
    return k


def first_of_each(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distinct values of ``keys`` ascending and the index of each one's first occurrence.

    Same result as ``np.unique(keys, return_index=True)``.
    """
    keys = np.asarray(keys).ravel()
    order = np.argsort(keys, kind="stable")
    k = keys[order]
    start = np.concatenate(([True], k[1:] != k[:-1])) if k.size else np.zeros(0, bool)
    return k[start], order[start]


def surely_finite(a: np.ndarray) -> bool:
    """True when every value of the float array ``a`` is finite, known from one float64 sum (a
    NaN or an infinity anywhere makes it non-finite); False when it is not, or when only the
    sum overflowed: the caller then looks value by value (``np.isfinite``, a pass and a
    temporary of ``a``'s size that nearly every array never needs)."""
    with np.errstate(invalid="ignore", over="ignore"):  # inf - inf, or an overflow: the slow path says
        total = np.sum(a, dtype=np.float64) if a.size else 0.0
    return bool(np.isfinite(total))
