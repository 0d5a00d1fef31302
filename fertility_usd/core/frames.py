"""Root frames: carrying a guide's shape from its root to a hair's root.

A guide's shape is its offsets from its own root. A hair grows that shape turned by the
*minimal rotation* that takes the guide's root normal onto the hair's root normal. No tangent
field is needed (so there is no tangent seam to hide anywhere on the skin), the twist about the
normal is the least possible, and a hair at a guide's root reproduces the guide exactly.
"""

from __future__ import annotations

import numpy as np


def minimal_rotations(a: np.ndarray, b: np.ndarray, *, eps: float = 1e-9) -> np.ndarray:
    """``(N, 3, 3)`` rotation matrices taking unit vectors ``a[i]`` onto ``b[i]``.

    ``R = c I + [s]x + s s^T / (1 + c)`` with ``s = a x b``, ``c = a . b`` (Rodrigues without
    trigonometry). Opposite vectors (``c ~ -1``) have no unique minimal rotation: they get the
    identity, and callers never meet them between neighbouring guides and hairs.
    """
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    ax, ay, az = a[:, 0], a[:, 1], a[:, 2]
    bx, by, bz = b[:, 0], b[:, 1], b[:, 2]
    s = np.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], axis=1)  # np.cross is slow
    c = ax * bx + ay * by + az * bz
    k = np.zeros_like(c)
    ok = c > -1.0 + eps
    k[ok] = 1.0 / (1.0 + c[ok])
    R = np.empty((a.shape[0], 3, 3))
    sx, sy, sz = s[:, 0], s[:, 1], s[:, 2]
    R[:, 0, 0] = c + k * sx * sx
    R[:, 0, 1] = -sz + k * sx * sy
    R[:, 0, 2] = sy + k * sx * sz
    R[:, 1, 0] = sz + k * sy * sx
    R[:, 1, 1] = c + k * sy * sy
    R[:, 1, 2] = -sx + k * sy * sz
    R[:, 2, 0] = -sy + k * sz * sx
    R[:, 2, 1] = sx + k * sz * sy
    R[:, 2, 2] = c + k * sz * sz
    R[~ok] = np.eye(3)
    return R
