"""Per-hair operators, run block by block on one shared component-major copy of the fur.

Curl, Frizz, Length and Width change a hair from that hair alone (its points, its id, its root,
its parameters). Their arithmetic wants the coordinates apart, ``(3, C, n)``, while the fur
stores them interleaved, ``(H, C, 3)``: numpy runs loops over a 3-wide last axis several times
slower than over long rows, and converting a block costs about as much as a simple operator.
So a run of consecutive per-hair operators converts each block of hairs once, lets every
operator work on it in turn, and writes it back once (``benchmarks/bench_chain.py`` reports the
conversion as its own stage, "per-hair blocks").

An operator of this kind is registered with :func:`registry.register_hair_pass`: its function
takes the fur, the context and its parameters, reads anything it needs *except the points*
(which change along the run: earlier operators of the run have not been applied yet when it is
called), and returns a :class:`HairPass`. The registry runs a pass alone (``registry.run``) or
grouped with its neighbours (``registry.run_chain``); the results are the same either way.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from fertility_usd.gops.context import for_chunks, output_points


@dataclass(eq=False)
class HairBlock:
    """Rows ``start:stop`` of the fur as a per-hair operator sees them.

    ``points`` is ``(3, C, n)`` float32, every hair relative to its own first point: float32 then
    holds hair-sized offsets at full precision, and scaling about the root is one multiply. A
    pass changes it in place (and keeps ``points[:, 0]`` at zero: roots stay on the skin).
    """

    start: int
    stop: int
    points: np.ndarray

    @property
    def size(self) -> int:
        return self.stop - self.start


@dataclass(eq=False)
class HairPass:
    """What a per-hair operator returns: ``run(block)`` for every block, then ``finish(fur)``.

    ``finish`` (optional) returns the fur with whatever else the operator changed (Width: the
    widths it wrote). ``moves_points=False`` tells the runner the points come out as they went
    in, so a run of such passes skips writing them back.
    """

    run: Callable[[HairBlock], None]
    finish: Callable | None = None
    moves_points: bool = True


def block_values(value, block: HairBlock, dtype=np.float32):
    """A per-hair parameter for ``block``: a scalar stays a scalar, an ``(H,)`` array gives the
    block's ``(n,)`` rows, which broadcast along the last axis of ``(C, n)`` block arrays."""
    v = np.asarray(value, dtype)
    return v[block.start:block.stop] if v.ndim == 1 else v


def run_passes(fur, ctx, passes, seconds: list | None = None):
    """Apply ``passes`` (a sequence of :class:`HairPass`) in order, block by block.

    ``seconds``: a list that receives the time spent in each pass's ``run`` (summed over the
    blocks, in order of ``passes``; thread time when blocks run on several threads) followed by
    the time spent converting blocks in and out.
    """
    H, C = fur.count, fur.points_per_curve
    moves = any(p.moves_points for p in passes)
    out = output_points(fur, ctx) if moves else fur.points
    timed = seconds is not None
    clock = time.perf_counter
    spent = [0.0] * (len(passes) + 1)
    spent_lock = threading.Lock()

    def work(a, b):
        mine = [0.0] * len(spent)
        t = clock() if timed else 0.0
        p = fur.points[a:b]
        root = p[:, 0].copy()
        P = np.empty((3, C, b - a), np.float32)
        for k in range(3):  # one coordinate at a time: (n, C) rows in, contiguous (C, n) out
            np.subtract(p[:, :, k].T, root[:, k], out=P[k])
        block = HairBlock(a, b, P)
        for i, hair_pass in enumerate(passes):
            if timed:
                now = clock()
                mine[-1] += now - t
                t = now
            hair_pass.run(block)
            if timed:
                now = clock()
                mine[i] += now - t
                t = now
        if moves:
            o = out[a:b]
            for k in range(3):
                np.add(P[k].T, root[:, k, None], out=o[:, :, k])
        if timed:
            mine[-1] += clock() - t
            with spent_lock:  # blocks may run on several threads
                for i, x in enumerate(mine):
                    spent[i] += x

    if H:
        for_chunks(H, work, getattr(ctx, "threads", None))
    fur = replace(fur, points=out)
    for hair_pass in passes:
        if hair_pass.finish is not None:
            fur = hair_pass.finish(fur)
    if timed:
        seconds.extend(spent)
    return fur
