"""Sloppy-but-usable skin topology, counted: the groom proceeds and the report carries the counts.

Degenerate (zero-area) triangles, duplicate points, non-manifold edges (more than two
triangles on one edge) and edges between faces wound oppositely never stop a groom; they are
counted here so the artist hears of them (``report["grooms"][i]["skin"]`` and one log line).
"""

from __future__ import annotations

import numpy as np

from fertility_usd.core.skin import Skin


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
    tri = skin.triangles
    n = max(skin.n_points, 1)
    a = tri.reshape(-1)
    b = tri[:, [1, 2, 0]].reshape(-1)
    real = a != b
    a, b = a[real], b[real]
    # one key per half-edge, its direction in the lowest bit
    key = np.sort(((np.minimum(a, b) * n + np.maximum(a, b)) << 1) | (a < b))
    edge = key >> 1
    start = np.flatnonzero(np.concatenate(([True], edge[1:] != edge[:-1])))
    cnt = np.diff(np.append(start, edge.size))
    forward = np.add.reduceat(key & 1, start) if start.size else np.zeros(0, np.int64)
    dup = 0
    if skin.n_points > 1:
        # hash the exact coordinate bits, sort the hashes, confirm equal neighbours exactly
        # (a lexsort over three float columns costs ~10x more)
        p = np.ascontiguousarray(skin.points) + 0.0  # -0.0 and 0.0 are the same point
        bits = p.view(np.uint64)
        h = (bits[:, 0] * np.uint64(0x9E3779B97F4A7C15)) ^ (bits[:, 1] * np.uint64(0xC2B2AE3D27D4EB4F)) \
            ^ (bits[:, 2] * np.uint64(0x165667B19E3779F9))
        order = np.argsort(h, kind="stable")
        hs = h[order]
        same = np.flatnonzero(hs[1:] == hs[:-1])
        if same.size:
            dup = int((p[order[same]] == p[order[same + 1]]).all(axis=1).sum())
    out = {"degenerate_triangles": int((skin.triangle_areas() <= 0).sum()),
           "duplicate_points": int(dup),
           "non_manifold_edges": int((cnt > 2).sum()),
           "inconsistent_winding_edges": int(((cnt == 2) & (forward != 1)).sum())}
    skin._cache["topology"] = out
    return dict(out)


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
