"""Texture lookups as UsdUVTexture defines them, over numpy arrays (no image I/O here).

Addressing
    An image is ``texels (H, W)`` with row 0 at the *top* (as image files and OpenImageIO store
    it), while ``st`` (0, 0) is the image's *lower-left* corner and (1, 1) its upper-right
    (``spec_usdpreviewsurface``). Texel ``(row r, column c)`` has its centre at
    ``s = (c + 0.5) / W``, ``t = 1 - (r + 0.5) / H``: a lookup there returns that texel exactly,
    and in between it is bilinear in the four nearest centres, as Storm's linear sampler does.

Wrap modes (per axis)
    ``repeat`` (index modulo the size), ``mirror`` (reflected at every edge), ``clamp`` (edge
    texels extended) and ``black``: texels outside the image count as transparent black (0), so
    a lookup within half a texel of the edge blends towards 0, like a GPU border colour.

Decoding
    Integer texels are normalised to [0, 1] (``value / 255`` for 8 bits) through a lookup
    table, sRGB decoding folded into the same table; float texels are decoded with the sRGB
    transfer function when asked. Decoding happens on the four texels *before* they are
    blended (a GPU filters sRGB textures after decoding them).

UDIM
    Tile ``1001 + floor(s) + 10 floor(t)`` for ``0 <= s < 10`` and ``0 <= t < 10`` (the spec's
    tiles 1001-1100, at most ten across); :func:`udim_tiles` gives 0 outside that range.
"""

from __future__ import annotations

import numpy as np

WRAP_MODES = ("black", "clamp", "repeat", "mirror")


def srgb_to_linear(c):
    """The sRGB transfer function, decoded: ``c / 12.92`` up to 0.04045, then ``((c + 0.055) / 1.055) ** 2.4``."""
    c = np.asarray(c, np.float32)
    return np.where(c <= np.float32(0.04045), c / np.float32(12.92),
                    np.power((np.maximum(c, 0) + np.float32(0.055)) / np.float32(1.055), np.float32(2.4))
                    ).astype(np.float32)


def decode_table(dtype, srgb: bool) -> np.ndarray | None:
    """``(2**bits,)`` float32 values of every integer texel (normalised, sRGB-decoded if asked);
    ``None`` for float texels (decoded by :func:`decode_float`)."""
    dtype = np.dtype(dtype)
    if dtype.kind != "u" or dtype.itemsize > 2:
        return None
    n = 1 << (8 * dtype.itemsize)
    table = np.arange(n, dtype=np.float64) / (n - 1)
    table = table.astype(np.float32)
    return srgb_to_linear(table) if srgb else table


def decode_float(values, srgb: bool) -> np.ndarray:
    v = np.asarray(values).astype(np.float32, copy=False)
    return srgb_to_linear(v) if srgb else v


def wrap_index(i: np.ndarray, n: int, mode: str):
    """Texel indices ``i`` (any ints) wrapped into ``[0, n)``, in place when ``i`` allows; with
    ``mode == "black"`` also the mask of indices inside the image (the others are clamped and
    must be taken as 0)."""
    if mode == "repeat":
        if n & (n - 1) == 0:          # a power of two: one bitwise and (two's complement wraps)
            return np.bitwise_and(i, n - 1, out=i), None
        return np.mod(i, n, out=i), None
    if mode == "mirror":
        m = np.mod(i, 2 * n, out=i)
        return np.where(m < n, m, 2 * n - 1 - m), None
    if mode == "clamp":
        return np.clip(i, 0, n - 1, out=i), None
    if mode == "black":
        inside = (i >= 0) & (i < n)
        return np.clip(i, 0, n - 1, out=i), inside
    raise ValueError(f"wrap mode {mode!r}; valid: {', '.join(WRAP_MODES)}")


def bilinear(texels: np.ndarray, s, t, wrap_s: str = "clamp", wrap_t: str = "clamp",
             table: np.ndarray | None = None, srgb: bool = False) -> np.ndarray:
    """Bilinear lookups of one channel at ``st`` coordinates.

    Parameters
    ----------
    texels : (H, W) array, row 0 the top of the image; unsigned integers (decoded through
        ``table``) or floats (decoded by ``srgb``).
    s, t : (Q,) float arrays; (0, 0) is the lower-left corner of the image.
    wrap_s, wrap_t : one of :data:`WRAP_MODES`.
    table : (2**bits,) float32 decode table for integer texels (:func:`decode_table`).
    srgb : decode float texels with the sRGB transfer function.

    Returns
    -------
    (Q,) float32

    Coordinates are float32 texel units (a 16k image still resolves 1/1000 of a texel); indices
    int32. Integer texels without sRGB are blended as they are and normalised once at the end
    (blending is linear); with sRGB each texel goes through the table first.
    """
    H, W = texels.shape
    if H * W >= 2**31:
        raise ValueError(f"image of {W}x{H} texels: too large for one lookup table")
    flat = texels.reshape(-1)
    x = np.multiply(s, np.float32(W), dtype=np.float32)
    x -= np.float32(0.5)
    y = np.subtract(np.float32(1.0), t, dtype=np.float32)
    y *= np.float32(H)
    y -= np.float32(0.5)
    x0 = np.floor(x)
    y0 = np.floor(y)
    x -= x0                             # x, y: the fractions now
    y -= y0
    ix = x0.astype(np.int32)
    iy = y0.astype(np.int32)
    del x0, y0
    ix1 = ix + np.int32(1)
    iy1 = iy + np.int32(1)
    cx0, inx0 = wrap_index(ix, W, wrap_s)
    cx1, inx1 = wrap_index(ix1, W, wrap_s)
    cy0, iny0 = wrap_index(iy, H, wrap_t)
    cy1, iny1 = wrap_index(iy1, H, wrap_t)
    cy0 *= np.int32(W)
    cy1 *= np.int32(W)
    # a plain normalising table: blend the raw integers, scale once (an sRGB table: per texel)
    linear_int = (table is not None and flat.dtype.kind == "u"
                  and abs(float(table[table.size // 2]) - (table.size // 2) / (table.size - 1)) < 1e-7
                  and float(table[-1]) == 1.0)

    def fetch(cy, cx, iny, inx):
        idx = np.add(cy, cx)
        v = flat[idx]
        if linear_int:
            v = v.astype(np.float32)
        elif table is not None:
            v = table[v]
        else:
            v = decode_float(v, srgb)
        mask = iny if inx is None else (inx if iny is None else iny & inx)
        if mask is not None:
            v *= mask
        return v

    top = fetch(cy0, cx0, iny0, inx0)
    right = fetch(cy0, cx1, iny0, inx1)
    right -= top
    right *= x
    top += right                       # row y0 blended along x
    bottom = fetch(cy1, cx0, iny1, inx0)
    br = fetch(cy1, cx1, iny1, inx1)
    br -= bottom
    br *= x
    bottom += br                       # row y0 + 1
    bottom -= top
    bottom *= y
    top += bottom
    if linear_int:
        top *= np.float32(1.0 / (table.size - 1))
    return top


def udim_tiles(s, t) -> np.ndarray:
    """``(Q,)`` int64 UDIM tile of each ``st`` (1001-1100), 0 outside the spec's ten by ten tiles
    (and for non-finite coordinates)."""
    s = np.asarray(s, np.float64)
    t = np.asarray(t, np.float64)
    with np.errstate(invalid="ignore"):
        u = np.floor(s)
        v = np.floor(t)
        ok = (u >= 0) & (u < 10) & (v >= 0) & (v < 10)
    tile = np.zeros(s.shape, np.int64)
    tile[ok] = 1001 + u[ok].astype(np.int64) + 10 * v[ok].astype(np.int64)
    return tile


def udim_origin(tile: int) -> tuple[int, int]:
    """The ``(s, t)`` of a UDIM tile's lower-left corner."""
    k = int(tile) - 1001
    return k % 10, k // 10
