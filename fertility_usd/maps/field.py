"""A texture over a skin: the map's value at points given as ``(triangle, barycentrics)``.

The value at a point is the texture at the skin's UV there (``uv_corners`` interpolated with
the barycentrics, as every renderer interpolates a face-varying ``st``). It depends on the
points alone, never on how many there are or in which order, so a groom evaluated part by part
gets the same values as one evaluated whole.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fertility_usd.errors import InputError


#: points per block: bounded temporaries (a few (n,) float32 arrays) whatever the count
BLOCK = 1 << 22


@dataclass(eq=False)
class MapField:
    """``texture`` (a :class:`~fertility_usd.maps.texture.Texture`) seen through ``uv_corners``,
    ``(T, 3, 2)`` float32, the UV of every corner of the triangulated skin (float32: what USD
    stores for texCoord2f, and half the bytes gathered per lookup). ``uv_fn``, optional: a
    function ``(tri, bary) -> (Q, 2)`` shared by the maps of one skin (it may remember its
    last answer, so several maps at the same roots interpolate the UVs once)."""

    texture: object
    uv_corners: np.ndarray
    uv_fn: object = None

    @classmethod
    def build(cls, texture, uv_corners, skin_name: str, uv_fn=None):
        """Check the UVs (finite) and build; InputError naming parameter, file and prim."""
        uv = np.asarray(uv_corners, np.float32)
        bad = ~np.isfinite(uv).all(axis=(1, 2))
        if bad.any():
            t = int(np.flatnonzero(bad)[0])
            raise InputError(f"{texture.spec.where()}: the skin {skin_name} primvar {texture.spec.uv_primvar!r} "
                             f"holds non-finite UVs on {int(bad.sum())} triangles (first: triangle {t}, "
                             f"{uv[t].tolist()})")
        return cls(texture, uv, uv_fn)

    def uv(self, tri, bary) -> np.ndarray:
        """``(Q, 2)`` float32 UVs at the points."""
        if self.uv_fn is not None:
            return self.uv_fn(tri, bary)
        return interpolate_uv(self.uv_corners, tri, bary)

    def at(self, tri, bary) -> np.ndarray:
        """``(Q,)`` float32 map values at the points."""
        tri = np.asarray(tri, np.int64)
        Q = tri.shape[0]
        if Q <= BLOCK:   # the arrays themselves: a shared uv_fn recognises roots it has seen
            return self.texture.sample(self.uv(tri, bary))
        out = np.empty(Q, np.float32)
        for a in range(0, Q, BLOCK):
            b = min(Q, a + BLOCK)
            out[a:b] = self.texture.sample(self.uv(tri[a:b], bary[a:b]))
        return out

    def tiles(self) -> list[int]:
        """The existing tiles under the skin (0: a single image): every tile a triangle's UV box
        spans."""
        tex = self.texture
        if not tex.spec.udim:
            return [0]
        lo = np.clip(np.floor(self.uv_corners.min(axis=1)), -1, 10)
        hi = np.clip(np.floor(self.uv_corners.max(axis=1)), -1, 10)
        boxes = _unique_rows(np.concatenate([lo, hi], axis=1).astype(np.int64))
        tiles = set()
        for u0, v0, u1, v1 in boxes.tolist():
            for u in range(max(u0, 0), min(u1, 9) + 1):
                for v in range(max(v0, 0), min(v1, 9) + 1):
                    tiles.add(1001 + u + 10 * v)
        return [n for n in sorted(tiles) if tex.has_tile(n)]

    def bound(self) -> float:
        """An upper bound of the values anywhere on the skin (see ``Texture.bound``)."""
        return self.texture.bound(self.tiles()) if self.texture.spec.udim else self.texture.bound()

    def prefetch(self) -> None:
        """Read the pixels of every tile under the skin now (OpenImageIO decodes without the
        GIL, so this overlaps with other work on another thread)."""
        for number in self.tiles():
            self.texture.load(number)


def interpolate_uv(uv_corners, tri, bary) -> np.ndarray:
    """``(Q, 2)`` float32: ``uv_corners (T, 3, 2)`` at ``(tri (Q,), bary (Q, 3))``."""
    T = uv_corners.shape[0]
    # one gather of the six floats of each triangle, then one contiguous column at a time
    # (broadcasting over the (Q, 3, 2) gather's strided slices is several times slower)
    c = np.take(np.ascontiguousarray(uv_corners).reshape(T, 6), np.asarray(tri), axis=0)
    b = np.asarray(bary).astype(np.float32)
    out = np.empty((c.shape[0], 2), np.float32)
    for k in range(2):
        col = np.multiply(c[:, k], b[:, 0])
        col += c[:, 2 + k] * b[:, 1]
        col += c[:, 4 + k] * b[:, 2]
        out[:, k] = col
    return out


def _unique_rows(a: np.ndarray) -> np.ndarray:
    """Unique rows of small ints (tile boxes) through one packed int64 key."""
    k = ((a[:, 0] + 16) << 48) | ((a[:, 1] + 16) << 32) | ((a[:, 2] + 16) << 16) | (a[:, 3] + 16)
    k = np.unique(k)
    return np.stack([(k >> 48) - 16, ((k >> 32) & 0xFFFF) - 16, ((k >> 16) & 0xFFFF) - 16, (k & 0xFFFF) - 16], axis=1)


class SkinMaps:
    """Painted maps over one skin: ``field(spec)`` gives a :class:`MapField` (UV corners converted
    once per UV primvar, textures shared through a ``maps.texture.TextureCache``; the UVs at a set
    of roots interpolated once for all the maps that read them).

    ``corners(name) -> (T, 3, 2)`` float64 converts a skin UV primvar to triangle corners (KeyError
    when the skin has no such two-component primvar); ``uv_names`` lists the ones it has, for
    messages.
    """

    def __init__(self, skin_name: str, corners, uv_names, textures):
        self.skin_name, self._corners, self._uv_names, self.textures = skin_name, corners, list(uv_names), textures
        self._uv, self._uv32, self._fields, self._last = {}, {}, {}, {}

    def uv_corners(self, name, spec=None) -> np.ndarray:
        """``(T, 3, 2)`` float64 corner UVs of the skin primvar ``name`` (converted once)."""
        if name not in self._uv:
            where = f"{spec.where()}: " if spec is not None else ""
            try:
                self._uv[name] = self._corners(name)
            except KeyError:
                raise InputError(f"{where}the skin {self.skin_name} has no two-component primvar {name!r} for "
                                 f"the texture's st (UV primvars it has: {', '.join(self._uv_names) or '(none)'})"
                                 ) from None
            except InputError as exc:
                raise InputError(f"{where}{exc}") from None
        return self._uv[name]

    def _uv_fn(self, name):
        corners = self._uv32[name]

        def uv(tri, bary):
            last = self._last.get(name)
            if last is not None and last[0] is tri and last[1] is bary:
                return last[2]
            out = interpolate_uv(corners, tri, bary)
            self._last[name] = (tri, bary, out)   # the next map at the same roots reuses it
            return out

        return uv

    def field(self, spec) -> MapField:
        f = self._fields.get(spec)
        if f is None:
            tex = self.textures.get(spec)
            name = spec.uv_primvar
            f = MapField.build(tex, self.uv_corners(name, spec), self.skin_name)
            self._uv32.setdefault(name, f.uv_corners)
            f.uv_fn = self._uv_fn(name)
            self._fields[spec] = f
        return f

    def fields(self) -> list[MapField]:
        return list(self._fields.values())

    def forget_roots(self) -> None:
        """Drop the remembered UVs of the last roots (their arrays may be freed)."""
        self._last.clear()

    def report(self, fur) -> list[dict]:
        """Per map: file, tiles, the tiles read and, for UDIM sets, the roots that took the
        fallback (per missing tile, and outside the tiles 1001-1100)."""
        from fertility_usd.maps.sampling import udim_tiles

        out = []
        for spec, f in self._fields.items():
            tex = f.texture
            d = tex.describe()
            d["tiles_read"] = sorted(tex.tiles_read)
            if spec.udim and fur.count:
                uv = f.uv(fur.root_tri, fur.root_bary)
                tiles = udim_tiles(uv[:, 0], uv[:, 1])
                present = set(d["tiles"])
                numbers, counts = np.unique(tiles, return_counts=True)
                d["missing_tiles"] = {int(n): int(c) for n, c in zip(numbers, counts) if n and int(n) not in present}
                d["outside_udim_range"] = int(counts[numbers == 0].sum())
            out.append(d)
        return out
