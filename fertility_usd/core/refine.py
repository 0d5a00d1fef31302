"""Insert guide roots into the skin so that every guide owns a vertex.

The talk's colouring marks "the vertex nearest to each guide"; when several guides share a
triangle, some of them never get a vertex and silently vanish from the style mesh. The fix the
talk proposes, and the one we implement: split the triangle at every root, so a guide's cell
always starts at its own vertex, however dense the guides are.

Insertion runs in rounds: each round splits every triangle that still holds a pending root at
one of its roots (1 -> 3 triangles), then moves the other pending roots into the child that
contains them. A round is whole-array work; the number of rounds is the largest number of roots
that fell into one triangle (1 for normal grooms).

A root on an edge splits its triangle into two real children and one of zero area. The graph
only needs the new vertex's edges to the triangle's corners (their lengths are exact), so the
zero-area child is harmless and the neighbour across the edge needs no split.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(eq=False)
class RefinedSkin:
    points: np.ndarray        # (V + R, 3): the skin's points, then one per inserted root
    triangles: np.ndarray     # (T', 3) refined triangles, same winding as their parents
    tri_origin: np.ndarray    # (T',) triangle of the original skin each refined triangle lies in
    root_vertex: np.ndarray   # (G,) vertex owned by each guide (-1 for guides not inserted)
    n_original_points: int
    #: (K, 2) the edges the insertion added, ``(corner, new vertex)``: every original edge stays
    #: (a split is always 1 -> 3), so the refined edge set is the original one plus these
    new_edges: np.ndarray = None


def _bary_in_child(q, corners):
    """Barycentric coordinates of ``q (M,3)`` in child triangles given in parent barycentrics.

    ``corners`` is ``(M, 3, 3)``: the three corners of each child, each as parent barycentrics.
    Works in the 2D chart (coordinate 1, coordinate 2) of the parent, where barycentric
    coordinates are affine, so no 3D positions are needed. Degenerate children get -inf.
    """
    x = q[:, 1:]
    c0 = corners[:, 0, 1:]
    e1 = corners[:, 1, 1:] - c0
    e2 = corners[:, 2, 1:] - c0
    r = x - c0
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):  # degenerate children: set to -inf below
        beta = (r[:, 0] * e2[:, 1] - r[:, 1] * e2[:, 0]) / det
        gamma = (e1[:, 0] * r[:, 1] - e1[:, 1] * r[:, 0]) / det
        alpha = 1.0 - beta - gamma
    out = np.stack([alpha, beta, gamma], axis=1)
    out[np.abs(det) < 1e-14] = -np.inf
    return out


def insert_roots(points: np.ndarray, triangles: np.ndarray, root_tri: np.ndarray, root_bary: np.ndarray,
                 *, vertex_snap: float = 1e-9) -> RefinedSkin:
    """Insert every root into the triangulated skin.

    Parameters
    ----------
    points : (V, 3) float64
    triangles : (T, 3) int64
    root_tri : (G,) int64, triangle holding each root; -1 for a guide to leave out
    root_bary : (G, 3) float64, barycentrics of each root in its triangle
    vertex_snap : float
        A root whose barycentric weight at a corner is within this of 1 takes that corner
        instead of a new vertex, unless another guide owns it already.

    Returns
    -------
    RefinedSkin
    """
    points = np.asarray(points, np.float64)
    tris = [np.asarray(triangles, np.int64)]
    n0 = points.shape[0]
    n_tri = tris[0].shape[0]
    g_count = root_tri.shape[0]
    root_vertex = np.full(g_count, -1, np.int64)

    live = np.flatnonzero(root_tri >= 0)
    bary = np.asarray(root_bary, np.float64)[live]
    # roots that sit on a corner take it (first guide wins; the rest are inserted as new points)
    corner = np.argmax(bary, axis=1)
    at_corner = bary[np.arange(live.size), corner] >= 1.0 - vertex_snap
    cand_vertex = tris[0][root_tri[live], corner]
    snap_rows = np.flatnonzero(at_corner)
    if snap_rows.size:
        _, first = np.unique(cand_vertex[snap_rows], return_index=True)
        taken = snap_rows[first]
        root_vertex[live[taken]] = cand_vertex[taken]
        keep = np.ones(live.size, bool)
        keep[taken] = False
        live, bary = live[keep], bary[keep]

    # every row past the skin's own is written by the rounds below (each root inserted makes one
    # point and two children), so the tails need no zeros; one pass per array, not two
    triangles_all = np.empty((n_tri + 2 * live.size, 3), np.int64)
    triangles_all[:n_tri] = tris[0]
    tri_origin = np.arange(n_tri + 2 * live.size, dtype=np.int64)
    all_points = np.empty((n0 + live.size, 3))
    all_points[:n0] = points
    cur_tri = root_tri[live].astype(np.int64)
    next_tri = n_tri
    next_point = 0
    added = []
    pending = np.arange(live.size)
    while pending.size:
        # one root per triangle this round: the first pending one (stable order by guide index)
        order = np.argsort(cur_tri[pending], kind="stable")
        sorted_pending = pending[order]
        first = np.concatenate(([True], cur_tri[sorted_pending][1:] != cur_tri[sorted_pending][:-1]))
        chosen = sorted_pending[first]
        rest = sorted_pending[~first]
        k = chosen.size
        parent = cur_tri[chosen]
        corners = triangles_all[parent]
        pb = bary[chosen]
        # corners may be roots inserted in earlier rounds, so read from the growing point array
        p = (all_points[corners[:, 0]] * pb[:, 0:1] + all_points[corners[:, 1]] * pb[:, 1:2]
             + all_points[corners[:, 2]] * pb[:, 2:3])
        vid = n0 + next_point + np.arange(k)
        all_points[n0 + next_point:n0 + next_point + k] = p
        root_vertex[live[chosen]] = vid
        next_point += k
        a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
        added.append(np.stack([np.concatenate([a, b, c]), np.tile(vid, 3)], axis=1))
        child1 = next_tri + np.arange(k)
        child2 = next_tri + k + np.arange(k)
        next_tri += 2 * k
        triangles_all[parent] = np.stack([a, b, vid], axis=1)
        triangles_all[child1] = np.stack([b, c, vid], axis=1)
        triangles_all[child2] = np.stack([c, a, vid], axis=1)
        origin = tri_origin[parent]
        tri_origin[child1] = origin
        tri_origin[child2] = origin

        if rest.size:
            # move the other roots of these parents into the child that holds them
            lookup = np.full(triangles_all.shape[0], -1, np.int64)
            lookup[parent] = np.arange(k)
            j = lookup[cur_tri[rest]]
            P = pb[j]
            eye = np.eye(3)
            q = bary[rest]
            # children in parent barycentrics: (A, B, P), (B, C, P), (C, A, P)
            kids = [np.stack([np.broadcast_to(eye[0], P.shape), np.broadcast_to(eye[1], P.shape), P], 1),
                    np.stack([np.broadcast_to(eye[1], P.shape), np.broadcast_to(eye[2], P.shape), P], 1),
                    np.stack([np.broadcast_to(eye[2], P.shape), np.broadcast_to(eye[0], P.shape), P], 1)]
            coords = np.stack([_bary_in_child(q, kid) for kid in kids], axis=1)  # (M, 3 kids, 3)
            score = coords.min(axis=2)
            best = np.argmax(score, axis=1)
            new_bary = np.clip(coords[np.arange(rest.size), best], 0.0, 1.0)
            new_bary /= new_bary.sum(axis=1, keepdims=True)
            kid_ids = np.stack([parent[j], child1[j], child2[j]], axis=1)
            cur_tri[rest] = kid_ids[np.arange(rest.size), best]
            bary[rest] = new_bary
        pending = rest
    new_edges = np.concatenate(added) if added else np.zeros((0, 2), np.int64)
    return RefinedSkin(points=all_points[:n0 + next_point], triangles=triangles_all[:next_tri], tri_origin=tri_origin[:next_tri],
                       root_vertex=root_vertex, n_original_points=n0, new_edges=new_edges)
