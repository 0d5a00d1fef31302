"""One ``UsdUVTexture`` lookup as data, and the image(s) behind it (OpenImageIO at this edge).

:class:`TextureSpec` is what the shading network says (``usd.shading`` reads it): the file, the
output connected (``r``, ``g``, ``b`` or ``a``), ``scale``, ``bias``, ``fallback``, the wrap
modes, ``sourceColorSpace`` and the skin primvar giving ``st``, plus where it was authored (for
messages). :class:`Texture` opens it: every header up front (so a missing or unreadable file,
or a channel the image lacks, fails before any work), the pixels of one channel of a tile only
when a lookup first falls on it, kept in the file's own type (8-bit maps stay one byte a texel).

UsdUVTexture rules followed (``spec_usdpreviewsurface``):

- value ``= texture * scale + bias`` per channel; integer images are normalised to [0, 1]
  first; ``fallback`` (not scaled) where a lookup has no texel: a UDIM tile that does not
  exist, or ``st`` outside the tiles 1001-1100.
- channels: a one-channel image gives ``r = g = b`` = its channel, a two-channel one
  ``r = g = b`` = the first and ``a`` = the second; RGB and RGBA as they are. ``a`` of an image
  without alpha is the constant 1 in the spec: never a painted map, so it is refused here.
- ``sourceColorSpace``: ``raw`` as stored, ``sRGB`` decoded (colour channels; alpha stays
  linear), ``auto``: sRGB for 8-bit images of three or four channels, raw otherwise. That is
  Storm's rule; file colour-space tags are not consulted (image libraries tag every 8-bit PNG
  sRGB, grey data maps included).
- ``wrapS``/``wrapT``: ``black``, ``clamp``, ``repeat``, ``mirror``; ``useMetadata`` takes the
  file's ``wrapS``/``wrapT`` or ``wrapmodes`` (``periodic`` = repeat) metadata, else ``black``.
  Inside a UDIM set each tile is clamped at its edges (its neighbours are other files).
"""

from __future__ import annotations

import math
import os
import threading
from dataclasses import dataclass, field

import numpy as np

from fertility_usd.errors import InputError
from fertility_usd.maps import sampling

UDIM_TOKEN = "<UDIM>"
OUTPUTS = ("r", "g", "b", "a")


@dataclass(frozen=True)
class TextureSpec:
    """A parameter connected to one output of a ``UsdUVTexture`` shader."""

    param: str                      # what it drives, for messages: "</Groom/Length>.fertility:scale"
    shader: str                     # the UsdUVTexture prim path
    file: str                       # as authored, e.g. "maps/density.<UDIM>.exr"
    path: str                       # resolved against the layer that authored it (may hold <UDIM>)
    output: str = "r"               # r, g, b, a
    uv_primvar: str = "st"          # the skin primvar giving st
    scale: tuple = (1.0, 1.0, 1.0, 1.0)
    bias: tuple = (0.0, 0.0, 0.0, 0.0)
    fallback: tuple = (0.0, 0.0, 0.0, 1.0)
    wrap_s: str = "useMetadata"
    wrap_t: str = "useMetadata"
    color_space: str = "auto"       # raw, sRGB, auto
    tiles: tuple = ()               # UDIM: ((tile number, path), ...) of the tiles that exist

    @property
    def udim(self) -> bool:
        return UDIM_TOKEN in self.file or UDIM_TOKEN in self.path

    @property
    def channel(self) -> int:
        return OUTPUTS.index(self.output)

    def where(self) -> str:
        """``param <- shader.outputs:x (file)``: the three things every message names."""
        return f"{self.param} <- {self.shader}.outputs:{self.output} ({self.file})"


@dataclass
class _Tile:
    path: str
    width: int
    height: int
    nchannels: int
    dtype: np.dtype                 # how the channel is kept in memory
    channel: int                    # channel index read (-1: constant 1, never for maps)
    srgb: bool
    wrap_s: str
    wrap_t: str
    texels: np.ndarray | None = None


def _oiio():
    try:
        import OpenImageIO as oiio
    except ImportError as exc:  # pragma: no cover - a dependency of the package
        raise InputError(f"reading texture maps needs OpenImageIO (the openimageio package): {exc}") from None
    return oiio


def _keep_dtype(oiio, fmt) -> np.dtype:
    base = str(fmt)
    if base in ("uint8", "uint16"):
        return np.dtype(base)
    if base == "half":
        return np.dtype(np.float16)
    return np.dtype(np.float32)


def _wrap_from_metadata(spec) -> tuple[str | None, str | None]:
    def attr(name):
        v = spec.getattribute(name)
        return str(v) if v is not None else None

    s, t = attr("wrapS"), attr("wrapT")
    modes = attr("wrapmodes")
    if modes and (s is None or t is None):
        parts = [p.strip() for p in modes.split(",")]
        parts = (parts + parts)[:2]
        s = s or parts[0]
        t = t or parts[1]
    norm = {"periodic": "repeat", "black": "black", "clamp": "clamp", "repeat": "repeat", "mirror": "mirror"}
    return norm.get((s or "").lower()), norm.get((t or "").lower())


class Texture:
    """The image(s) of a :class:`TextureSpec`, sampled with :meth:`sample`.

    Raises :class:`InputError` naming parameter, shader and file when a file is missing or
    unreadable, when no tile of a UDIM set exists, when tiles disagree on their channels, or
    when the output asks for a channel the image lacks.
    """

    def __init__(self, spec: TextureSpec, store: dict | None = None):
        self.spec = spec
        self._lock = threading.Lock()
        self._store = {} if store is None else store   # (path, channel, dtype) -> texels, shared
        self.tiles_read: set[int] = set()
        self.missing: dict[int, int] = {}      # UDIM tile -> roots that fell on it (fallback used)
        self.outside = 0                       # lookups outside the tiles 1001-1100 (fallback used)
        if spec.udim:
            if not spec.tiles:
                raise InputError(f"{spec.where()}: no tile of the UDIM set exists ({spec.path.replace(UDIM_TOKEN, '1001')} "
                                 "... tiles 1001-1100 looked for)")
            self._tiles = {int(n): self._open(p) for n, p in spec.tiles}
        else:
            self._tiles = {0: self._open(spec.path)}

    # ------------------------------------------------------------------ headers
    def _fail(self, path, why):
        raise InputError(f"{self.spec.where()}: cannot read {path}: {why}")

    def _open(self, path) -> _Tile:
        spec = self.spec
        if not os.path.isfile(path):
            self._fail(path, "no such file")
        oiio = _oiio()
        inp = oiio.ImageInput.open(path)
        if inp is None:
            self._fail(path, (oiio.geterror() or "not an image OpenImageIO reads").strip().splitlines()[-1])
        try:
            ispec = inp.spec()
            n = int(ispec.nchannels)
            w, h = int(ispec.width), int(ispec.height)
            meta_s, meta_t = _wrap_from_metadata(ispec)
            fmt = ispec.format
            alpha = int(ispec.alpha_channel)
        finally:
            inp.close()
        if w <= 0 or h <= 0 or n <= 0:
            self._fail(path, f"empty image ({w}x{h}, {n} channels)")
        out = spec.output
        if n == 1:
            ch = 0 if out != "a" else -1
        elif n == 2:
            ch = 0 if out != "a" else 1
        elif n == 3:
            ch = spec.channel if out != "a" else -1
        else:
            ch = spec.channel if out != "a" else (alpha if 0 <= alpha < n else 3)
        if ch < 0:
            raise InputError(f"{spec.where()}: {path} has {n} channel{'s' if n > 1 else ''} and no alpha; "
                             "UsdUVTexture's outputs:a is then the constant 1, not a map: connect outputs:r")
        dtype = _keep_dtype(oiio, fmt)
        cs = spec.color_space
        if cs == "sRGB":
            srgb = True
        elif cs == "raw":
            srgb = False
        else:  # auto: Storm's rule
            srgb = str(fmt) == "uint8" and n in (3, 4)
        if out == "a" or (n == 2 and ch == 1):
            srgb = False  # alpha is never colour
        if spec.udim:
            ws = wt = "clamp"
        else:
            ws = spec.wrap_s if spec.wrap_s != "useMetadata" else (meta_s or "black")
            wt = spec.wrap_t if spec.wrap_t != "useMetadata" else (meta_t or "black")
        return _Tile(path=path, width=w, height=h, nchannels=n, dtype=dtype, channel=ch, srgb=srgb,
                     wrap_s=ws, wrap_t=wt)

    # ------------------------------------------------------------------ pixels
    def has_tile(self, number: int) -> bool:
        """Whether tile ``number`` exists (0: the single image of a non-UDIM texture)."""
        return number in self._tiles

    def load(self, number: int = 0) -> None:
        """Read the pixels of tile ``number`` now (they are read on first lookup otherwise)."""
        self._texels(number)

    def _texels(self, number: int) -> _Tile:
        tile = self._tiles[number]
        if tile.texels is None:
            with self._lock:
                key = (tile.path, tile.channel, tile.dtype.name)
                if tile.texels is None and key in self._store:
                    tile.texels = self._store[key]
                    self.tiles_read.add(number)
                if tile.texels is None:
                    oiio = _oiio()
                    inp = oiio.ImageInput.open(tile.path)
                    if inp is None:
                        self._fail(tile.path, (oiio.geterror() or "unreadable").strip().splitlines()[-1])
                    try:
                        fmt = {"uint8": oiio.UINT8, "uint16": oiio.UINT16, "float16": oiio.HALF}.get(
                            tile.dtype.name, oiio.FLOAT)
                        data = inp.read_image(0, 0, tile.channel, tile.channel + 1, fmt)
                        err = oiio.geterror() if data is None else ""
                    finally:
                        inp.close()
                    if data is None:
                        self._fail(tile.path, (err or "pixels unreadable").strip().splitlines()[-1])
                    a = np.asarray(data).reshape(tile.height, tile.width)
                    tile.texels = self._store[key] = np.ascontiguousarray(a, dtype=tile.dtype)
                    self.tiles_read.add(number)
        return tile

    def _lookup(self, tile: _Tile, s, t) -> np.ndarray:
        table = sampling.decode_table(tile.dtype, tile.srgb)
        return sampling.bilinear(tile.texels, s, t, tile.wrap_s, tile.wrap_t, table=table, srgb=tile.srgb)

    # ------------------------------------------------------------------ lookups
    def sample(self, st) -> np.ndarray:
        """``(Q,)`` float32 values at ``st (Q, 2)``: texture x scale + bias, fallback where no texel.

        Reads the pixels of the tiles hit (once); counts the lookups that took the fallback in
        :attr:`missing` (per UDIM tile) and :attr:`outside`.
        """
        st = np.asarray(st)
        s, t = st[:, 0], st[:, 1]
        c = self.spec.channel
        scale = np.float32(self.spec.scale[c])
        bias = np.float32(self.spec.bias[c])
        fallback = np.float32(self.spec.fallback[c])
        if not self.spec.udim:
            v = self._lookup(self._texels(0), s, t)
            v *= scale
            v += bias
            return v
        out = np.full(s.shape, fallback, np.float32)
        tiles = sampling.udim_tiles(s, t)
        present = np.unique(tiles)
        for number in present.tolist():
            if number == 0:
                with self._lock:
                    self.outside += int(np.count_nonzero(tiles == 0))
                continue
            mask = tiles == number
            if number not in self._tiles:
                with self._lock:
                    self.missing[number] = self.missing.get(number, 0) + int(np.count_nonzero(mask))
                continue
            u0, v0 = sampling.udim_origin(number)
            v = self._lookup(self._texels(number), s[mask] - u0, t[mask] - v0)
            v *= scale
            v += bias
            out[mask] = v
        return out

    def tiles_touched(self, st) -> list[int]:
        """The tiles (0 for a single image) that lookups at ``st (Q, 2)`` fall on and that exist."""
        if not self.spec.udim:
            return [0]
        st = np.asarray(st, np.float64)
        return [n for n in np.unique(sampling.udim_tiles(st[:, 0], st[:, 1])).tolist() if n in self._tiles]

    def bound(self, tiles=None) -> float:
        """An upper bound of :meth:`sample` over ``tiles`` (default: every tile): for integer
        images from their value range alone (no pixels read), for float images from the texels,
        rounded up to a power of two, so that repainting below it changes nothing else."""
        c = self.spec.channel
        scale, bias = float(self.spec.scale[c]), float(self.spec.bias[c])
        hi = max(bias, float(self.spec.fallback[c])) if self.spec.udim else bias
        is_float = False
        for number in (self._tiles if tiles is None else tiles):
            tile = self._tiles[number]
            if tile.dtype.kind == "u":
                lo_t, hi_t = 0.0, 1.0
            else:
                lo_t, hi_t = self.value_range_raw(self._texels(number))
                is_float = True
            hi = max(hi, lo_t * scale + bias, hi_t * scale + bias)
        if not hi > 0:
            return 0.0
        return float(2.0 ** math.ceil(math.log2(hi))) if is_float else float(hi)

    @staticmethod
    def value_range_raw(tile: _Tile) -> tuple[float, float]:
        a = tile.texels
        if tile.dtype.kind == "u":
            table = sampling.decode_table(tile.dtype, tile.srgb)
            return float(table[int(a.min())]), float(table[int(a.max())])
        finite = np.isfinite(a)
        if not finite.all():
            raise InputError(f"{tile.path}: holds {int((~finite).sum())} non-finite texels (NaN or infinity)")
        lo, hi = float(a.min()), float(a.max())
        if tile.srgb:
            lo, hi = (float(x) for x in sampling.srgb_to_linear(np.array([lo, hi], np.float32)))
        return lo, hi

    def value_range(self) -> tuple[float, float]:
        """``(min, max)`` of the values over every texel of every tile (reads them all: for ``inspect``)."""
        c = self.spec.channel
        scale, bias = float(self.spec.scale[c]), float(self.spec.bias[c])
        lo, hi = math.inf, -math.inf
        for number in self._tiles:
            a, b = self.value_range_raw(self._texels(number))
            a, b = sorted((a * scale + bias, b * scale + bias))
            lo, hi = min(lo, a), max(hi, b)
        return lo, hi

    def describe(self) -> dict:
        """What ``inspect`` lists: file, resolved path, tiles, size, channels, modes."""
        first = next(iter(self._tiles.values()))
        return {"parameter": self.spec.param, "shader": self.spec.shader, "file": self.spec.file,
                "path": self.spec.path, "output": self.spec.output, "uv": self.spec.uv_primvar,
                "tiles": sorted(n for n in self._tiles if n) if self.spec.udim else [],
                "size": [first.width, first.height], "channels": first.nchannels,
                "type": first.dtype.name if first.dtype.kind != "f" else ("half" if first.dtype.itemsize == 2 else "float"),
                "srgb": first.srgb, "wrap": [first.wrap_s, first.wrap_t],
                "scale": float(self.spec.scale[self.spec.channel]), "bias": float(self.spec.bias[self.spec.channel])}

    def files(self) -> list[str]:
        """The image files this texture reads (one, or a UDIM set's existing tiles)."""
        return [t.path for t in self._tiles.values()]

    @property
    def nbytes(self) -> int:
        """Bytes of texels this texture holds (tiles read so far; shared with others using them)."""
        return sum(t.texels.nbytes for t in self._tiles.values() if t.texels is not None)


class TextureCache:
    """Textures by spec, opened once per run (grooms and parameters sharing a file share it)."""

    def __init__(self):
        self._by_spec: dict[TextureSpec, Texture] = {}
        self._pixels: dict = {}
        self._lock = threading.Lock()

    def get(self, spec: TextureSpec) -> Texture:
        with self._lock:
            tex = self._by_spec.get(spec)
            if tex is None:
                tex = self._by_spec[spec] = Texture(spec, self._pixels)
            return tex

    def textures(self) -> list[Texture]:
        return list(self._by_spec.values())

    @property
    def nbytes(self) -> int:
        """Bytes of texels held by the whole cache."""
        return sum(a.nbytes for a in self._pixels.values())


def write_image(path, pixels, pixel_type: str = "uint8", attributes: dict | None = None) -> str:
    """Write ``pixels (H, W)`` or ``(H, W, C)`` (row 0 the top; floats in [0, 1] for integer
    types) with OpenImageIO as ``pixel_type`` (``uint8``, ``uint16``, ``half``, ``float``):
    the samples, tests and benchmarks make their maps with it. Written to a temporary file
    first, so a failed write leaves no half image. Returns the path."""
    oiio = _oiio()
    a = np.asarray(pixels)
    if a.ndim == 2:
        a = a[:, :, None]
    H, W, C = a.shape
    types = {"uint8": oiio.UINT8, "uint16": oiio.UINT16, "half": oiio.HALF, "float": oiio.FLOAT}
    if pixel_type not in types:
        raise ValueError(f"pixel type {pixel_type!r}; valid: {', '.join(types)}")
    path = os.fspath(path)
    root, ext = os.path.splitext(path)
    tmp = f"{root}.tmp{os.getpid()}{ext}"
    out = oiio.ImageOutput.create(path)
    if out is None:
        raise InputError(f"{path}: OpenImageIO cannot write this format ({oiio.geterror()})")
    spec = oiio.ImageSpec(W, H, C, types[pixel_type])
    for key, value in (attributes or {}).items():
        spec.attribute(key, value)
    if a.dtype.kind == "f" and pixel_type in ("uint8", "uint16"):
        top = 255 if pixel_type == "uint8" else 65535
        a = np.clip(np.round(a * top), 0, top).astype(np.uint8 if pixel_type == "uint8" else np.uint16)
    elif pixel_type == "half":
        a = a.astype(np.float16)
    elif pixel_type == "float":
        a = a.astype(np.float32)
    try:
        if not out.open(tmp, spec):
            raise InputError(f"{path}: cannot write ({out.geterror()})")
        ok = out.write_image(np.ascontiguousarray(a))
        out.close()
        if not ok:
            raise InputError(f"{path}: cannot write ({out.geterror()})")
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path
