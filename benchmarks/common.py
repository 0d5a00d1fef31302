"""Synthetic assets for the benchmarks (built here, so the figures can be reproduced anywhere)."""

from __future__ import annotations

import numpy as np


def cube_sphere(n: int, radius: float = 1.0, seed: int = 0, jitter: float = 0.2):
    """A closed sphere made of 6 projected n x n grids: ``12 n^2`` triangles, quads split.

    Returns ``points (V, 3)``, ``triangles (T, 3)`` (outward winding). Seams between the six
    grids are welded, so the mesh is one island.
    """
    rng = np.random.default_rng(seed)
    s = np.linspace(-1, 1, n + 1)
    U, V = np.meshgrid(s, s, indexing="ij")
    faces = []
    pts = []
    offset = 0
    for axis in range(3):
        for sign in (-1, 1):
            P = np.zeros((n + 1, n + 1, 3))
            P[..., axis] = sign
            P[..., (axis + 1) % 3] = U if sign > 0 else V
            P[..., (axis + 2) % 3] = V if sign > 0 else U
            pts.append(P.reshape(-1, 3))
            idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1) + offset
            a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
            faces.append(np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]))
            offset += (n + 1) ** 2
    P = np.concatenate(pts)
    T = np.concatenate(faces)
    # weld the grid seams
    key = np.round(P * n * 4).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    P = P[first]
    T = inverse.reshape(-1)[T]
    P /= np.linalg.norm(P, axis=1, keepdims=True)
    # make every triangle face outward
    a, b, c = P[T[:, 0]], P[T[:, 1]], P[T[:, 2]]
    flip = np.einsum("ij,ij->i", np.cross(b - a, c - a), a + b + c) < 0
    T[flip] = T[flip][:, [0, 2, 1]]
    edge = 2.0 / n
    P += rng.uniform(-jitter, jitter, P.shape) * edge * 0.5
    P /= np.linalg.norm(P, axis=1, keepdims=True)
    return P * radius, T


def fibonacci_sphere(count: int, radius: float = 1.0):
    """``(count, 3)`` evenly spread points on a sphere (guide roots)."""
    i = np.arange(count) + 0.5
    phi = np.arccos(1 - 2 * i / count)
    theta = np.pi * (1 + 5 ** 0.5) * i
    return radius * np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], 1)
