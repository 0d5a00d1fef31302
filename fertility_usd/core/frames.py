"""Root frames: carrying a guide's shape from its root to a hair's root.

A guide's shape is its offsets from its own root. A hair grows that shape turned by the
*minimal rotation* that takes the guide's root normal onto the hair's root normal. No tangent
field is needed (so there is no tangent seam to hide anywhere on the skin), the twist about the
normal is the least possible, and a hair at a guide's root reproduces the guide exactly.
"""

from __future__ import annotations

import numpy as np


def minimal_rotations(a: np.ndarray, b: np.ndarray, *, scale: np.ndarray | None = None,
                      out: np.ndarray | None = None, eps: float = 1e-9) -> np.ndarray:
    """``(N, 3, 3)`` rotation matrices taking unit vectors ``a[i]`` onto ``b[i]``.

    ``R = c I + [s]x + s s^T / (1 + c)`` with ``s = a x b``, ``c = a . b`` (Rodrigues without
    trigonometry). Opposite vectors (``c ~ -1``) have no unique minimal rotation: they get the
    identity, and callers never meet them between neighbouring guides and hairs.

    Parameters
    ----------
    a, b : (N, 3) float, unit vectors (both float32: computed in float32; else float64)
    scale : (N,) float, optional
        Multiplies each matrix (a blending weight folded in for free).
    out : (N, 3, 3) float array or strided view, optional
        Written in place (any float type) and returned.
    """
    # float32 in, float32 arithmetic (MeshStyle's hot path); anything else in float64
    dtype = np.float32 if np.asarray(a).dtype == np.float32 and np.asarray(b).dtype == np.float32 else np.float64
    a = np.asarray(a, dtype)
    b = np.asarray(b, dtype)
    ax, ay, az = a[:, 0], a[:, 1], a[:, 2]
    bx, by, bz = b[:, 0], b[:, 1], b[:, 2]
    sx = ay * bz - az * by  # np.cross is slow
    sy = az * bx - ax * bz
    sz = ax * by - ay * bx
    c = ax * bx + ay * by + az * bz
    ok = c > -1.0 + eps
    k = np.divide(1.0, 1.0 + c, out=np.zeros_like(c), where=ok)
    c = np.where(ok, c, dtype(1.0))  # opposite: the identity
    # w R = (w c) I + [w s]x + k (w s) s^T: the weight scales c and one factor of s
    if scale is None:
        wx, wy, wz, wc = sx, sy, sz, c
    else:
        w = np.asarray(scale, dtype)
        wx, wy, wz, wc = sx * w, sy * w, sz * w, c * w
    kx, ky, kz = k * wx, k * wy, k * wz
    R = np.empty((a.shape[0], 3, 3), dtype) if out is None else out
    R[:, 0, 0] = kx * sx + wc
    R[:, 0, 1] = kx * sy - wz
    R[:, 0, 2] = kx * sz + wy
    R[:, 1, 0] = ky * sx + wz
    R[:, 1, 1] = ky * sy + wc
    R[:, 1, 2] = ky * sz - wx
    R[:, 2, 0] = kz * sx - wy
    R[:, 2, 1] = kz * sy + wx
    R[:, 2, 2] = kz * sz + wc
    return R
