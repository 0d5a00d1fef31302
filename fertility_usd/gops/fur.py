"""The fur container every GOP reads and returns.

All hairs of one groom have the same number of points ``C``, so the curves are one dense
``(H, C, 3)`` block: operators are whole-array expressions, and chunking is a slice of rows.

Points and widths are float32, the precision the layer stores: half the memory and half the
bytes every operator moves. Per-hair root data stays float64. Operators compute in float32 on
offsets from the root where they can; absolute points carry float32's ~6e-8 relative
quantisation, the same the written layer has.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np


@dataclass(eq=False)
class Fur:
    ids: np.ndarray            # (H,) int64, stable hair ids (see core.sampling)
    root_tri: np.ndarray       # (H,) int64, triangle of the triangulated skin
    root_bary: np.ndarray      # (H, 3) float64
    root_position: np.ndarray  # (H, 3) float64, world space, on the skin
    root_normal: np.ndarray    # (H, 3) float64, unit, smooth (interpolated vertex normals)
    points: np.ndarray         # (H, C, 3) float32 (as the layer stores them), points[:, 0] ~ root_position
    widths: np.ndarray         # (H, C) float32
    guide_indices: np.ndarray  # (H, 3) int64
    guide_weights: np.ndarray  # (H, 3) float64, rows sum to 1
    extra: dict = field(default_factory=dict)  # per-hair arrays GOPs add (e.g. "clump" (H,))

    @property
    def count(self) -> int:
        return int(self.ids.shape[0])

    @property
    def points_per_curve(self) -> int:
        return int(self.points.shape[1])

    def subset(self, rows) -> "Fur":
        """The hairs at ``rows`` (an index or boolean array), every per-hair array sliced alike."""
        return replace(
            self, ids=self.ids[rows], root_tri=self.root_tri[rows], root_bary=self.root_bary[rows],
            root_position=self.root_position[rows], root_normal=self.root_normal[rows],
            points=self.points[rows], widths=self.widths[rows], guide_indices=self.guide_indices[rows],
            guide_weights=self.guide_weights[rows], extra={k: v[rows] for k, v in self.extra.items()})
