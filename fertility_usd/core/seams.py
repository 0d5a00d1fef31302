"""The seam check: do hairs side by side take different guides?

Two roots close together on one sheet of skin should take nearly the same guides with nearly
the same weights; where they do not, the fur shows a parting that nobody groomed. The check
takes every pair of roots closer than ``radius`` times the guide spacing ``sqrt(area / guides)``
that lie on one connected island and whose smooth normals agree (dot product above
``normal_min``: the two sides of a thin ear are close but not side by side), and measures the
L1 distance of their weight vectors over the union of their guides (a guide one hair has and
the other lacks counts with its full weight). A pair differing by more than ``threshold`` is a
seam; the share of such pairs is the figure (0 on a continuous weighting, up to 2 for disjoint
guide sets).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from fertility_usd.core import graph as graph_mod
from fertility_usd.core.skin import Skin


@dataclass
class Seams:
    share: float            # seam pairs / pairs checked
    seams: int
    pairs: int
    radius: float           # the pair distance used (``radius`` x spacing, stage units)
    threshold: float
    seam_pairs: np.ndarray  # (S, 2) rows (into the given queries) of the seam pairs

    def as_dict(self):
        return {"share": self.share, "seams": self.seams, "pairs": self.pairs, "radius": self.radius,
                "threshold": self.threshold}


def weight_distance(gi_a, gw_a, gi_b, gw_b) -> np.ndarray:
    """``(n,)`` L1 distance between two sets of ``(n, 3)`` guide weights, over the union of guides.

    A guide listed in several slots of a row counts once with its summed weight; a guide only
    one row has counts with its full weight. Rows of -1 guides are compared like any other id.
    """
    ids = np.concatenate([np.asarray(gi_a), np.asarray(gi_b)], axis=1)            # (n, 6)
    w = np.concatenate([np.asarray(gw_a, np.float64), -np.asarray(gw_b, np.float64)], axis=1)
    out = np.zeros(ids.shape[0])
    # six columns: each slot sums the signed weights of its guide, the first slot of a guide
    # counts the sum (36 column comparisons instead of a per-row sort)
    for j in range(6):
        total = np.zeros(ids.shape[0])
        first = np.ones(ids.shape[0], bool)
        for i in range(6):
            same = ids[:, i] == ids[:, j]
            total += np.where(same, w[:, i], 0.0)
            if i < j:
                first &= ~same
        out += np.where(first, np.abs(total), 0.0)
    return out


def seam_share(skin: Skin, tri, bary, guide_indices, guide_weights, *, guides: int, radius: float = 0.03,
               normal_min: float = 0.7, threshold: float = 0.25, csr=None, max_pairs: int = 2_000_000,
               seed: int = 0) -> Seams:
    """Share of close root pairs whose guide weights differ by more than ``threshold`` (L1).

    Parameters
    ----------
    skin : Skin
    tri, bary : (Q,), (Q, 3) the roots on ``skin``
    guide_indices, guide_weights : (Q, 3) their weights; rows with guide -1 (bald) are left out
    guides : int, the number of guides in use (the spacing is ``sqrt(skin area / guides)``)
    radius : float, pair distance in units of that spacing
    normal_min : float, smallest dot product of the two roots' smooth normals
    threshold : float, L1 distance above which a pair is a seam
    csr : optional edge graph whose first ``V`` vertices are the skin's points (islands)
    max_pairs : int, check at most this many pairs (chosen with ``seed``)
    """
    tri = np.asarray(tri, np.int64)
    bary = np.asarray(bary, np.float64)
    gi = np.asarray(guide_indices, np.int64)
    gw = np.asarray(guide_weights, np.float64)
    area = float(skin.triangle_areas().sum())
    spacing = np.sqrt(area / max(int(guides), 1))
    r = float(radius * spacing)
    rows = np.flatnonzero(gi[:, 0] >= 0)
    empty = Seams(0.0, 0, 0, r, threshold, np.zeros((0, 2), np.int64))
    if rows.size < 2 or r <= 0:
        return empty
    pts = skin.evaluate(tri[rows], bary[rows])
    pairs = cKDTree(pts).query_pairs(r, output_type="ndarray")
    if pairs.shape[0] == 0:
        return empty
    if pairs.shape[0] > max_pairs:
        pick = np.sort(np.random.default_rng(seed).choice(pairs.shape[0], max_pairs, replace=False))
        pairs = pairs[pick]
    if csr is None:
        csr = graph_mod.edge_graph(skin.points, graph_mod.unique_edges(skin.triangles, skin.n_points))
    _, island = connected_components(graph_mod.as_scipy(csr), directed=False)
    root_island = island[skin.triangles[tri[rows], 0]]
    normals = skin.smooth_normals_at(tri[rows], bary[rows])
    a, b = pairs[:, 0], pairs[:, 1]
    keep = (root_island[a] == root_island[b]) & (np.einsum("ij,ij->i", normals[a], normals[b]) > normal_min)
    a, b = rows[a[keep]], rows[b[keep]]
    if a.size == 0:
        return empty
    d = weight_distance(gi[a], gw[a], gi[b], gw[b])
    bad = d > threshold
    return Seams(float(bad.mean()), int(bad.sum()), int(a.size), r, threshold, np.stack([a[bad], b[bad]], axis=1))
