"""Sloppy-but-usable skin topology, counted: the groom proceeds and the report carries the counts.

Degenerate (zero-area) triangles, duplicate points, non-manifold edges (more than two
triangles on one edge) and edges between faces wound oppositely never stop a groom; they are
counted here so the artist hears of them (``report["grooms"][i]["skin"]`` and one log line).
"""

from __future__ import annotations

import numpy as np

from fertility_usd.core import native
from fertility_usd.core.sampling import splitmix64
from fertility_usd.core.skin import Skin

native.declare("fu_edge_runs", None, native.c_void_p, native.c_int64, native.c_void_p)
native.declare("fu_duplicate_points", native.c_int64, native.c_void_p, native.c_int64)


def topology_counts(skin: Skin) -> dict:
    """Sloppy-but-usable topology, counted (the groom proceeds; the report carries these).

    Returns ``{"degenerate_triangles", "duplicate_points", "non_manifold_edges",
    "inconsistent_winding_edges"}``: zero-area triangles; points with exactly the coordinates of
    an earlier point; edges shared by more than two triangles; edges shared by exactly two
    triangles that run the same way in both (neighbouring faces wound oppositely). Cached.
    """
    if "topology" in skin._cache:
        return dict(skin._cache["topology"])
    # sort-based counting (np.unique with axis=0 or return_inverse costs seconds on 1M faces)
    from fertility_usd.core import graph  # the half-edge sort is shared with the style mesh's graph

    dup = _duplicate_points(skin)
    he = graph.skin_half_edges(skin)
    try:
        if he is None:  # 2**31 points and more: beyond USD's int32 face-vertex indices
            raise ValueError(f"{skin.name}: {skin.n_points} points are too many to pack its edges in int64 keys")
        key = he[0]
        lib = native.library()
        if lib is not None:
            runs = np.zeros(2, np.int64)
            lib.fu_edge_runs(native.ptr(key, np.int64), key.size, runs.ctypes.data)
            non_manifold, inconsistent = int(runs[0]), int(runs[1])
        else:
            non_manifold, inconsistent = _edge_runs(key)
    finally:
        graph.release_half_edges(skin, "topology")
    out = {"degenerate_triangles": int((skin.triangle_areas() <= 0).sum()),
           "duplicate_points": int(dup),
           "non_manifold_edges": non_manifold,
           "inconsistent_winding_edges": inconsistent}
    skin._cache["topology"] = out
    return dict(out)


def _edge_runs(key: np.ndarray) -> tuple[int, int]:
    """``(non-manifold edges, inconsistently wound edges)`` of sorted half-edge keys."""
    # sorted keys of one edge differ in the direction bit at most: xor <= 1
    new_edge = np.empty(key.size, bool)
    new_edge[:1] = True
    step = np.bitwise_xor(key[1:], key[:-1])
    np.greater(step, 1, out=new_edge[1:])
    del step
    start = np.flatnonzero(new_edge)
    cnt = np.diff(start, append=key.size)
    # an edge of two half-edges is consistently wound when exactly one runs forward
    pair = start[cnt == 2]
    inconsistent = int(((key[pair] & 1) == (key[pair + 1] & 1)).sum())
    return int((cnt > 2).sum()), inconsistent


def _duplicate_points(skin: Skin) -> int:
    """Points with exactly the coordinates of another point (each extra copy counted)."""
    dup = 0
    lib = native.library()
    if lib is not None and skin.n_points > 1:
        # the same hash in a table of the points: equal coordinates only match (exact even
        # where two different points share a hash)
        p = np.ascontiguousarray(skin.points, np.float64)
        dup = int(lib.fu_duplicate_points(native.ptr(p, np.float64), p.shape[0]))
        if dup < 0:
            raise MemoryError(f"{skin.name}: no memory to find duplicates among {p.shape[0]} points")
    elif skin.n_points > 1:
        # hash the exact coordinate bits, sort the hashes, confirm equal neighbours exactly
        # (a lexsort over three float columns costs ~10x more)
        p = np.ascontiguousarray(skin.points) + 0.0  # -0.0 and 0.0 are the same point
        bits = p.view(np.uint64)
        # a full mix of each coordinate's bits: round coordinates (grids at integer positions)
        # would collide under a plain multiply, and colliding different points in one run of
        # equal hashes could hide a duplicate, depending on their order
        h = splitmix64(splitmix64(splitmix64(bits[:, 0]) ^ bits[:, 1]) ^ bits[:, 2])
        order = np.argsort(h)  # equal points end up adjacent in any order: the count doesn't depend on it
        hs = h[order]
        same = np.flatnonzero(hs[1:] == hs[:-1])
        if same.size:
            dup = int((p[order[same]] == p[order[same + 1]]).all(axis=1).sum())
    return dup


def topology_note(skin: Skin) -> str | None:
    """One line for the log when :func:`topology_counts` (or skipped faces) finds anything."""
    c = topology_counts(skin)
    parts = []
    if skin.skipped_faces.size:
        parts.append(f"{skin.skipped_faces.size} face(s) skipped (holes or fewer than 3 corners)")
    labels = {"degenerate_triangles": "degenerate (zero-area) triangle(s)", "duplicate_points": "duplicate point(s)",
              "non_manifold_edges": "non-manifold edge(s)",
              "inconsistent_winding_edges": "edge(s) between faces of inconsistent winding"}
    parts += [f"{c[k]} {label}" for k, label in labels.items() if c[k]]
    return f"{skin.name}: proceeding with " + ", ".join(parts) if parts else None
