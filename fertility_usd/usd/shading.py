"""Groom parameters connected to UsdShade ``UsdUVTexture`` outputs (painted maps, the USD way).

    float fertility:density.connect = </Char/Maps/Density.outputs:r>

A connected ``fertility:<param>`` takes its value from the texture (the connected value
replaces the attribute's own, as for any connected shader input). :func:`texture_spec` follows
the connection (through ``NodeGraph``/``Material`` outputs and interface inputs, as UsdShade
resolves them) to a ``UsdUVTexture`` shader and reads it into a
:class:`~fertility_usd.maps.texture.TextureSpec`:

- ``inputs:file``: resolved against the layer that authored the value (the strongest spec of
  the attribute), so a groom referenced from elsewhere finds its maps; ``<UDIM>`` sets are
  listed with ``UsdShade.UdimUtils`` (the tiles that exist);
- ``inputs:st`` connected to a ``UsdPrimvarReader_float2``: its ``inputs:varname`` names the
  skin's UV primvar; unconnected: the skin's ``st``;
- ``scale``, ``bias``, ``fallback``, ``wrapS``, ``wrapT``, ``sourceColorSpace`` with the spec's
  fallbacks.

Errors (:class:`~fertility_usd.errors.InputError`) name the parameter, the shader and the file.
"""

from __future__ import annotations

from fertility_usd.errors import InputError
from fertility_usd.maps.texture import OUTPUTS, UDIM_TOKEN, TextureSpec

TEXTURE_ID = "UsdUVTexture"
PRIMVAR_READER_ID = "UsdPrimvarReader_float2"
WRAPS = ("black", "clamp", "repeat", "mirror", "useMetadata")
COLOR_SPACES = ("raw", "sRGB", "auto")
_MAX_HOPS = 32


def _shader_id(prim) -> str:
    from pxr import UsdShade

    shader = UsdShade.Shader(prim)
    if not shader:
        return ""
    return str(shader.GetShaderId() or "")


def _follow(attr, what: str):
    """The attribute at the end of ``attr``'s connections: ``(prim, output name)`` of a shader."""
    stage = attr.GetPrim().GetStage()
    seen = 0
    current = attr
    while True:
        targets = list(current.GetConnections())
        if len(targets) != 1:
            if not targets:
                raise InputError(f"{what}: {current.GetPath()} is connected to nothing")
            raise InputError(f"{what}: {current.GetPath()} has {len(targets)} connections "
                             f"({', '.join(map(str, targets))}); a parameter takes one texture output")
        target = targets[0]
        prim = stage.GetPrimAtPath(target.GetPrimPath())
        if not prim:
            raise InputError(f"{what}: connected to {target}, whose prim does not exist")
        src = prim.GetAttribute(target.name)
        if _shader_id(prim):
            return prim, target.name
        if not src or not src.HasAuthoredConnections():
            raise InputError(f"{what}: connected to {target}, which is no shader output "
                             f"(a {prim.GetTypeName() or 'typeless prim'} with nothing connected behind it)")
        current = src
        seen += 1
        if seen > _MAX_HOPS:
            raise InputError(f"{what}: more than {_MAX_HOPS} connections in a row from {attr.GetPath()} (a cycle?)")


def _input_attr(shader, name):
    """The attribute giving ``inputs:name`` its value (through interface connections), or None."""
    inp = shader.GetInput(name)
    if not inp:
        return None
    attrs = inp.GetValueProducingAttributes()
    if attrs:
        return attrs[0]
    return inp.GetAttr()


def _input_value(shader, name, default):
    attr = _input_attr(shader, name)
    if attr is None:
        return default
    v = attr.Get()
    return default if v is None else v


def _vec4(value, what, name) -> tuple:
    try:
        t = tuple(float(x) for x in value)
    except TypeError:
        t = (float(value),) * 4
    if len(t) != 4 or not all(x == x and abs(x) != float("inf") for x in t):
        raise InputError(f"{what}: inputs:{name} must be four finite numbers, found {value!r}")
    return t


def _authoring_layer(attr):
    from pxr import Usd

    stack = attr.GetPropertyStack(Usd.TimeCode.Default())
    for spec in stack:
        if spec.HasDefaultValue() or spec.layer.GetNumTimeSamplesForPath(spec.path):
            return spec.layer
    return stack[0].layer if stack else attr.GetStage().GetRootLayer()


def _resolve_file(file_attr, what) -> tuple[str, str, tuple]:
    """``(as authored, resolved path, UDIM tiles ((number, path), ...))``."""
    from pxr import Sdf, UsdShade

    value = file_attr.Get() if file_attr is not None else None
    authored = value.path if isinstance(value, Sdf.AssetPath) else (str(value) if value else "")
    if not authored:
        raise InputError(f"{what}: inputs:file is empty")
    layer = _authoring_layer(file_attr)
    if UDIM_TOKEN in authored:
        tiles = []
        for path, tile in UsdShade.UdimUtils.ResolveUdimTilePaths(authored, layer):
            try:
                number = int(tile)
            except (TypeError, ValueError):
                continue
            if 1001 <= number <= 1100:
                tiles.append((number, str(path)))
        pattern = str(UsdShade.UdimUtils.ResolveUdimPath(authored, layer) or "")
        if not pattern or pattern == authored:
            pattern = layer.ComputeAbsolutePath(authored) if not layer.anonymous else authored
        return authored, pattern, tuple(sorted(tiles))
    resolved = value.resolvedPath if isinstance(value, Sdf.AssetPath) else ""
    if not resolved:
        resolved = layer.ComputeAbsolutePath(authored) if not layer.anonymous else authored
    return authored, str(resolved), ()


def texture_spec(attr) -> TextureSpec | None:
    """The :class:`TextureSpec` behind a connected ``fertility:<param>`` attribute (None when
    it has no connection). InputError for anything but one connection to a ``UsdUVTexture``
    output ``r``, ``g``, ``b`` or ``a`` with a readable description."""
    from pxr import UsdShade

    if not attr or not attr.HasAuthoredConnections():
        return None
    param = f"{attr.GetPrim().GetPath()}.{attr.GetName()}"
    prim, out_name = _follow(attr, param)
    shader = UsdShade.Shader(prim)
    sid = _shader_id(prim)
    where = f"{param} <- {prim.GetPath()}.{out_name}"
    if sid != TEXTURE_ID:
        raise InputError(f"{where}: the shader is a {sid!r}, not a {TEXTURE_ID}")
    output = out_name[len("outputs:"):] if out_name.startswith("outputs:") else out_name
    if output not in OUTPUTS:
        raise InputError(f"{where}: a parameter takes one channel; connect outputs:r, outputs:g, outputs:b "
                         f"or outputs:a (found {out_name})")
    file_attr = _input_attr(shader, "file")
    authored, path, tiles = _resolve_file(file_attr, where)
    where = f"{where} ({authored})"

    def token(name, default, valid):
        v = str(_input_value(shader, name, default) or default)
        if v not in valid:
            raise InputError(f"{where}: inputs:{name} is {v!r}; valid: {', '.join(valid)}")
        return v

    uv = "st"
    st_inp = shader.GetInput("st")
    if st_inp and st_inp.HasConnectedSource():
        sources = st_inp.GetConnectedSources()[0]
        if len(sources) != 1:
            raise InputError(f"{where}: inputs:st has {len(sources)} connections; it takes one "
                             f"{PRIMVAR_READER_ID}")
        reader = sources[0].source.GetPrim()
        rid = _shader_id(reader)
        if rid != PRIMVAR_READER_ID:
            raise InputError(f"{where}: inputs:st is connected to {reader.GetPath()}, a {rid or reader.GetTypeName()!r}, "
                             f"not a {PRIMVAR_READER_ID} (the UVs must come from a skin primvar)")
        name = _input_value(UsdShade.Shader(reader), "varname", "")
        uv = str(name or "")
        if not uv:
            raise InputError(f"{where}: {reader.GetPath()}.inputs:varname is empty; name the skin's UV primvar")
        if uv.startswith("primvars:"):
            uv = uv[len("primvars:"):]

    return TextureSpec(
        param=param, shader=str(prim.GetPath()), file=authored, path=path, output=output, uv_primvar=uv,
        scale=_vec4(_input_value(shader, "scale", (1.0, 1.0, 1.0, 1.0)), where, "scale"),
        bias=_vec4(_input_value(shader, "bias", (0.0, 0.0, 0.0, 0.0)), where, "bias"),
        fallback=_vec4(_input_value(shader, "fallback", (0.0, 0.0, 0.0, 1.0)), where, "fallback"),
        wrap_s=token("wrapS", "useMetadata", WRAPS), wrap_t=token("wrapT", "useMetadata", WRAPS),
        color_space=token("sourceColorSpace", "auto", COLOR_SPACES), tiles=tiles)
