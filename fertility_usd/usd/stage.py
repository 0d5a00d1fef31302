"""Opening the input stage, with every failure turned into one :class:`InputError` line.

``open_stage(path_or_stage)`` accepts a file path or an already open ``Usd.Stage`` and returns
``(stage, input_path)``; ``input_path`` is the real path of the root layer, or ``None`` for an
in-memory stage. It refuses, naming the file or the asset:

- a missing file, a folder, an unreadable file, a file that is not a USD layer;
- a sublayer, reference or payload asset that does not resolve (USD itself only warns about
  those and composes the stage without them, which would silently groom the wrong asset);
- sublayer / reference cycles.
"""

from __future__ import annotations

import os
import re

from pxr import Ar, Pcp, Sdf, Tf, Usd

from fertility_usd.errors import InputError

__all__ = ["open_stage", "check_composition"]

_QUOTED = re.compile(r"in file [^\n]* : '(.*)'")
_ASSET = re.compile(r"@([^@]+)@")

_ASSET_ERRORS = {
    Pcp.ErrorType_InvalidAssetPath: "asset does not resolve",
    Pcp.ErrorType_InvalidSublayerPath: "sublayer does not resolve",
    Pcp.ErrorType_MutedAssetPath: "asset is muted",
    Pcp.ErrorType_ArcCycle: "composition cycle",
    Pcp.ErrorType_SublayerCycle: "sublayer cycle",
}


#: longest parser message quoted in our one error line (USD's text parser quotes the rest of the
#: file after a type error: hundreds of megabytes for a large array)
MAX_MESSAGE = 300


def _tf_message(exc: Exception) -> str:
    """The first message of a ``Tf.ErrorException`` (the C++ noise left out), shortened.

    Parser errors read ``<rule> at '<text>' in <prim.property>``; the quoted text can be the
    whole rest of the file, so it is cut to a few words and the property kept.
    """
    text = str(exc)
    start = text.find(" : '")
    if start < 0:
        lines = text[:2000].strip().splitlines()
        return " ".join((lines[-1] if lines else "").split())[:MAX_MESSAGE]
    start += 4
    end = text.find("\n\tError in", start)
    chunk = text[start:end if end >= 0 else len(text)].rstrip().rstrip("'").rstrip()
    where = re.search(r" in <([^<>]*)>$", chunk[-1000:])
    rule, sep, rest = chunk.partition(" at '")
    msg = " ".join(rule[:MAX_MESSAGE].split())
    if sep:
        snippet = " ".join(rest[:60].split())
        msg += f" at '{snippet}{' ...' if len(rest) > 60 else ''}'"
    if where and (len(chunk) > len(rule) + 1000 or not msg.endswith(where.group(0))):
        msg += f" in <{where.group(1)}>"
    return msg


def open_stage(path_or_stage, *, load_all: bool = True):
    """Open the input and check that it composed completely.

    Parameters
    ----------
    path_or_stage : str | os.PathLike | Usd.Stage
    load_all : bool
        Load every payload (``Usd.Stage.LoadAll``); ``False`` opens with ``LoadNone``.

    Returns
    -------
    (Usd.Stage, str | None)
        The stage and the real path of its root layer (``None`` when it has no file).

    Raises
    ------
    InputError
        Missing / unreadable / non-USD file, or an unresolved sublayer / reference / payload.
    """
    if isinstance(path_or_stage, Usd.Stage):
        stage = path_or_stage
        if load_all:
            stage.Load()
        root = stage.GetRootLayer()
        input_path = None if root.anonymous or not root.realPath else os.path.realpath(root.realPath)
        check_composition(stage)
        return stage, input_path

    try:
        path = os.fspath(path_or_stage)
    except TypeError:
        raise InputError(f"input must be a file path or a Usd.Stage, found {type(path_or_stage).__name__}") from None
    if not os.path.exists(path):
        raise InputError(f"{path}: the input file does not exist")
    if os.path.isdir(path):
        raise InputError(f"{path}: the input is a folder, not a USD file")
    if not os.access(path, os.R_OK):
        raise InputError(f"{path}: the input file is not readable (permission denied)")
    fmt = Sdf.FileFormat.FindByExtension(os.path.splitext(path)[1].lstrip(".")) if os.path.splitext(path)[1] else None
    if fmt is None:
        raise InputError(f"{path}: not a USD file (unknown extension {os.path.splitext(path)[1] or '(none)'!r}; "
                         f"expected .usd, .usda, .usdc or .usdz)")
    load = Usd.Stage.LoadAll if load_all else Usd.Stage.LoadNone
    try:
        stage = Usd.Stage.Open(path, load)
    except Tf.ErrorException as exc:
        raise InputError(f"{path}: not a readable USD layer ({_tf_message(exc)})") from None
    if stage is None:
        raise InputError(f"{path}: not a readable USD layer")
    check_composition(stage)
    return stage, os.path.realpath(path)


def check_composition(stage) -> None:
    """Raise :class:`InputError` for the first unresolved asset or cycle of ``stage``.

    Two checks: the composition errors USD recorded (references, payloads, sublayers that
    were composed), and every sublayer path of every used layer resolving on disk.
    """
    errors = stage.GetCompositionErrors() if hasattr(stage, "GetCompositionErrors") else []
    relevant = [e for e in errors if e.errorType in _ASSET_ERRORS]
    if relevant:
        # sublayers first: a missing sublayer changes everything below it
        relevant.sort(key=lambda e: e.errorType != Pcp.ErrorType_InvalidSublayerPath)
        e = relevant[0]
        text = str(e).strip().splitlines()[0]
        assets = _ASSET.findall(text)
        asset = assets[0] if assets else "?"
        if e.errorType == Pcp.ErrorType_InvalidSublayerPath:
            what = "sublayer"
        elif " for payload " in text:
            what = "payload"
        elif " for reference " in text:
            what = "reference"
        else:
            what = "asset"
        if e.errorType in (Pcp.ErrorType_ArcCycle, Pcp.ErrorType_SublayerCycle):
            problem = f"{_ASSET_ERRORS[e.errorType]}: {text}"
        elif e.errorType == Pcp.ErrorType_MutedAssetPath:
            problem = f"{what} @{asset}@ is muted"
        else:
            problem = f"{what} @{asset}@ does not resolve"
        site = getattr(e, "rootSite", None)
        where = str(site.path) if site is not None and hasattr(site, "path") else ""
        at = f" (at {where})" if where and where != "/" else ""
        more = f"; {len(relevant) - 1} more composition error(s)" if len(relevant) > 1 else ""
        raise InputError(f"{_root_name(stage)}: {problem}{at}{more}")

    resolver = Ar.GetResolver()
    for layer in stage.GetLayerStack(includeSessionLayers=False):
        for sub in layer.subLayerPaths:
            absolute = layer.ComputeAbsolutePath(sub) if not layer.anonymous else sub
            if not absolute or not resolver.Resolve(absolute):
                raise InputError(f"{layer.identifier}: sublayer does not resolve: @{sub}@")


def _root_name(stage) -> str:
    root = stage.GetRootLayer()
    return root.realPath or root.identifier
