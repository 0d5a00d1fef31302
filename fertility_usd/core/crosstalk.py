"""The cross-talk check: do hairs take guides that are far away *over the surface*?

For sample points with their weights, a point shows cross-talk when one of its weighted guides
(weight above ``weight_floor``) lies farther over the skin than ``multiple`` times the local
guide spacing, or on another island altogether. Distances over the skin come from Dijkstra on
the skin's edge graph, bounded by ``limit`` so that each search stays local. A straight-line
method (any point-cloud style mesh) fails this on thin parts; the geodesic style mesh should not.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse.csgraph import dijkstra

from fertility_usd.core import graph as graph_mod
from fertility_usd.core.skin import Skin
from fertility_usd.core.style_mesh import StyleMesh


@dataclass
class CrossTalk:
    share: float            # offending samples / samples checked
    offenders: int
    checked: int
    multiple: float
    offending_rows: np.ndarray   # rows (into the given queries) that showed cross-talk

    def as_dict(self):
        return {"share": self.share, "offenders": self.offenders, "checked": self.checked,
                "multiple": self.multiple}


def cross_talk(skin: Skin, style: StyleMesh, tri, bary, guide_indices, guide_weights, *, multiple: float = 3.0,
               weight_floor: float = 1e-3, max_samples: int = 2000, seed: int = 0, csr=None,
               sources_per_call: int = 48) -> CrossTalk:
    """Share of query points whose weighted guides are far over the surface.

    Parameters
    ----------
    tri, bary : (Q,), (Q, 3) query locations on ``skin``
    guide_indices, guide_weights : (Q, 3) the weights to check (from any method)
    multiple : float, allowed surface distance in units of the local scale: the larger of the
        straight-line distance to the guide and the local guide spacing (the largest
        third-nearest-neighbour distance among the point's weighted guides). Across a gap the
        path over the skin is many times the straight line; on one sheet it is at most ~1.4x.
    max_samples : int, check at most this many points (chosen with ``seed``)
    """
    tri = np.asarray(tri, np.int64)
    bary = np.asarray(bary, np.float64)
    gi = np.asarray(guide_indices, np.int64)
    gw = np.asarray(guide_weights, np.float64)
    rows = np.flatnonzero(gi[:, 0] >= 0)
    if rows.size > max_samples:
        rows = np.sort(np.random.default_rng(seed).choice(rows, max_samples, replace=False))
    if rows.size == 0:
        return CrossTalk(0.0, 0, 0, multiple, rows)
    if csr is None:
        csr = graph_mod.edge_graph(skin.points, graph_mod.unique_edges(skin.triangles, skin.n_points))
    csr = graph_mod.as_scipy(csr)
    q_pts = skin.evaluate(tri[rows], bary[rows])
    weighted = gw[rows] > weight_floor
    spacing = np.where(weighted, style.spacing[gi[rows]], 0.0)
    local = np.nanmax(np.where(np.isfinite(spacing), spacing, skin.bounding_size()), axis=1)
    reach = np.linalg.norm(style.roots[gi[rows]] - q_pts[:, None, :], axis=2).max()
    limit = float(multiple * max(local.max(), reach) * 1.01 + 1e-12)
    offending = np.zeros(rows.size, bool)
    q_corners = skin.triangles[tri[rows]]                                   # (S, 3)
    for s in range(0, rows.size, max(1, sources_per_call // 3)):
        block = slice(s, min(rows.size, s + max(1, sources_per_call // 3)))
        corners = q_corners[block]
        src = corners.ravel()
        d = dijkstra(csr, directed=False, indices=src, limit=limit)          # (3B, V)
        d = d.reshape(corners.shape[0], 3, -1)
        off = np.linalg.norm(skin.points[corners] - q_pts[block, None, :], axis=2)   # (B, 3)
        for k in range(3):
            g = gi[rows[block], k]
            w = gw[rows[block], k]
            root_corners = skin.triangles[style.root_tri[g]]                          # (B, 3)
            root_off = np.linalg.norm(skin.points[root_corners] - style.roots[g][:, None, :], axis=2)
            b = np.arange(corners.shape[0])
            # distance = |q - cq| + D(cq, cr) + |cr - root|, minimised over both corner triples
            dd = (off[:, :, None] + d[b[:, None, None], np.arange(3)[None, :, None], root_corners[:, None, :]]
                  + root_off[:, None, :])
            surface = dd.reshape(dd.shape[0], -1).min(axis=1)
            straight = np.linalg.norm(style.roots[g] - q_pts[block], axis=1)
            allowed = multiple * np.maximum(local[block], straight)
            offending[block] |= (w > weight_floor) & (surface > allowed)
    bad = rows[offending]
    return CrossTalk(float(offending.mean()), int(offending.sum()), int(rows.size), multiple, bad)
