"""The GOP registry: operator names, their parameters, defaults and valid ranges.

An operator is a pure function ``fn(fur, ctx, **params) -> Fur`` registered with::

    @register("Cut", params=[Param("amount", 0.0, (0.0, 1.0), "fraction trimmed")], doc="...")
    def cut(fur, ctx, amount=0.0): ...

An operator that changes each hair from that hair alone registers a *pass* instead
(:func:`register_hair_pass`, see ``gops.hair_block``): ``fn(fur, ctx, **params) -> HairPass``.
``run`` applies either kind to a whole fur; ``run_chain`` applies a list of operators and lets
consecutive passes share one conversion of every block of hairs.

Driving a parameter per hair
    Every numeric parameter may be given as ``{"primvar": "name"}`` or the string ``"primvar:name"``. The context looks
    the skin primvar up and interpolates it at every hair root (``GroomContext.hair_values``);
    the per-hair values **replace** the scalar (they do not multiply the default), are checked
    against the same range, and reach the operator as an ``(H,)`` array. Operators therefore
    accept a scalar or an ``(H,)`` array for every numeric parameter and broadcast with
    ``np.asarray(p)[..., None]``. A parameter registered with ``per_hair=False`` is a property
    of the skin rather than of a hair (Clump's ``density``): it too takes a primvar, but the
    operator receives the :class:`PrimvarRef` and reads the whole map (``ctx.primvar(name)``).

Driving a parameter by a painted map
    ``{"map": TextureSpec}`` (a parameter connected to a ``UsdUVTexture`` output, see
    ``usd.shading``) works the same way through :class:`MapRef`: per-hair values sampled at the
    roots' UVs (``ctx.hair_values``), replacing the scalar and checked against the range; a
    ``per_hair=False`` parameter receives the :class:`MapRef` (``ctx.density_field(ref)``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from fertility_usd.errors import UsageError


@dataclass(frozen=True)
class Param:
    """One operator parameter: ``bounds`` are inclusive; ``kind`` is ``float``, ``int`` or ``bool``."""

    name: str
    default: Any
    bounds: tuple = (-np.inf, np.inf)
    doc: str = ""
    kind: type = float
    per_hair: bool = True

    def describe(self) -> str:
        lo, hi = self.bounds
        return f"{self.name}={self.default!r} in [{lo:g}, {hi:g}]: {self.doc}"


@dataclass(frozen=True)
class PrimvarRef:
    """A parameter value bound to a skin primvar; resolved per hair by the context."""

    name: str


@dataclass(frozen=True)
class GopSpec:
    """``fn(fur, ctx, **params) -> Fur`` applies the operator; ``hair_pass``, for per-hair
    operators, is the function giving their :class:`~fertility_usd.gops.hair_block.HairPass`."""

    name: str
    fn: Callable
    params: tuple = field(default_factory=tuple)
    doc: str = ""
    hair_pass: Callable | None = None
    #: each hair's result depends on that hair alone (its points, root, guides, id, parameters),
    #: so the operator may run on any subset of the hairs and give those hairs the same bits
    local: bool = False

    def param(self, name: str) -> Param:
        for p in self.params:
            if p.name == name:
                return p
        raise KeyError(name)


@dataclass(frozen=True)
class MapRef:
    """A parameter value bound to a painted map (a ``maps.texture.TextureSpec``); resolved per
    hair by the context."""

    spec: Any

    @property
    def name(self) -> str:
        return self.spec.where()


_REGISTRY: dict[str, GopSpec] = {}


def register(name: str, params=(), doc: str = "", local: bool = False):
    """Decorator registering ``fn`` as operator ``name`` (the name used in groom descriptions).

    ``local``: the operator changes each hair from that hair alone (see :attr:`GopSpec.local`).
    """

    def deco(fn):
        spec = GopSpec(name=name, fn=fn, params=tuple(params), doc=doc or (fn.__doc__ or "").strip(), local=local)
        _REGISTRY[name] = spec
        fn.gop = spec
        return fn

    return deco


def register_hair_pass(name: str, params=(), doc: str = ""):
    """Decorator registering ``fn(fur, ctx, **params) -> HairPass`` as per-hair operator ``name``."""

    def deco(make_pass):
        from fertility_usd.gops.hair_block import run_passes

        def apply(fur, ctx, **kw):
            return run_passes(fur, ctx, [make_pass(fur, ctx, **kw)])

        spec = GopSpec(name=name, fn=apply, params=tuple(params), doc=doc or (make_pass.__doc__ or "").strip(),
                       hair_pass=make_pass, local=True)
        _REGISTRY[name] = spec
        make_pass.gop = spec
        return make_pass

    return deco


def list_gops() -> list[str]:
    """Registered operator names, sorted."""
    return sorted(_REGISTRY)


def get(name: str) -> GopSpec:
    """The operator ``name``; :class:`UsageError` listing the valid names otherwise."""
    try:
        return _REGISTRY[name]
    except KeyError:
        raise UsageError(f"unknown operator {name!r}; valid operators: {', '.join(list_gops())}") from None


def _primvar_ref(value):
    if isinstance(value, (PrimvarRef, MapRef)):
        return value
    if isinstance(value, dict) and set(value) == {"map"}:
        return MapRef(value["map"])
    if isinstance(value, dict) and set(value) == {"primvar"} and isinstance(value["primvar"], str):
        return PrimvarRef(value["primvar"])
    if isinstance(value, str) and value.startswith("primvar:") and len(value) > len("primvar:"):
        return PrimvarRef(value[len("primvar:"):])
    return None


def check_value(gop: str, p: Param, value, where: str = ""):
    """Coerce ``value`` (scalar or array) to ``p.kind`` and check ``p.bounds``; returns it."""
    lo, hi = p.bounds
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise UsageError(f"{gop}.{p.name}: expected a number in [{lo:g}, {hi:g}], got {value!r}") from None
    if arr.ndim > 1:
        raise UsageError(f"{gop}.{p.name}: expected a number or one value per hair, got shape {arr.shape}")
    finite = np.isfinite(arr)
    bad = ~finite | (arr < lo) | (arr > hi)
    if bad.any():
        first = arr.reshape(-1)[np.flatnonzero(bad.reshape(-1))[0]]
        src = f" ({where})" if where else ""
        raise UsageError(f"{gop}.{p.name}{src}: {first!r} is out of range; valid range is "
                         f"[{lo:g}, {hi:g}]")
    if p.kind is int:
        if (arr != np.round(arr)).any():
            raise UsageError(f"{gop}.{p.name}: expected an integer in [{lo:g}, {hi:g}], got {value!r}")
        return int(arr) if arr.ndim == 0 else arr.astype(np.int64)
    if p.kind is bool:
        return bool(arr) if arr.ndim == 0 else arr.astype(np.float64)
    return float(arr) if arr.ndim == 0 else arr


def bind_params(name: str, given: dict | None = None) -> dict:
    """Fill defaults and check ``given`` against operator ``name``'s parameters.

    Values may be numbers, ``(H,)`` arrays or primvar references (kept as :class:`PrimvarRef`
    for the context to resolve). Raises :class:`UsageError` for an unknown operator or
    parameter (listing the valid names) or an out-of-range value (giving the range).
    """
    spec = get(name)
    given = dict(given or {})
    valid = [p.name for p in spec.params]
    unknown = [k for k in given if k not in valid]
    if unknown:
        raise UsageError(f"{name}: unknown parameter {unknown[0]!r}; valid parameters: "
                         f"{', '.join(valid) if valid else '(none)'}")
    out = {}
    for p in spec.params:
        if p.name not in given:
            out[p.name] = p.default
            continue
        value = given[p.name]
        ref = _primvar_ref(value)
        if ref is not None:
            out[p.name] = ref
            continue
        out[p.name] = check_value(name, p, value)
    return out


def resolve_params(spec: GopSpec, fur, ctx, params: dict | None) -> dict:
    """``params`` bound and checked, primvar references resolved for ``fur`` (per hair)."""
    bound = bind_params(spec.name, params)
    resolved = {}
    for p in spec.params:
        v = bound[p.name]
        if isinstance(v, MapRef):
            if p.per_hair:
                v = check_value(spec.name, p, ctx.hair_values(fur, v), where=f"map {v.name}")
        elif isinstance(v, PrimvarRef):
            if p.per_hair:
                v = check_value(spec.name, p, ctx.hair_values(fur, v.name), where=f"primvar {v.name!r}")
            else:  # a skin-wide map (e.g. a density map); the operator receives the raw primvar
                v = PrimvarRef(v.name)
        resolved[p.name] = v
    return resolved


def run(name: str, fur, ctx, params: dict | None = None):
    """Bind ``params``, resolve primvar references through ``ctx`` and apply operator ``name``."""
    spec = get(name)
    return spec.fn(fur, ctx, **resolve_params(spec, fur, ctx, params))


#: the ``run_chain`` timing entry for converting blocks of hairs in and out of per-hair passes
BLOCKS_STAGE = "per-hair blocks"


def run_chain(fur, ctx, steps, timings: list | None = None):
    """Apply ``steps``, a sequence of ``(name, params)``, in order: the fur :func:`run` gives
    step by step (to float32 rounding: a run of passes converts its blocks once, not per
    operator), faster. An unknown operator or a bad parameter met inside a run of passes is
    reported before that run touches any point.

    Consecutive per-hair operators run as one group over blocks of hairs (``gops.hair_block``).
    ``timings``: a list that receives ``(name, seconds)`` per step, plus one
    ``(BLOCKS_STAGE, seconds)`` per group for converting its blocks.
    """
    from fertility_usd.gops.hair_block import run_passes

    clock = time.perf_counter
    group = []  # [(name, HairPass, seconds to make it)]

    def flush(fur):
        if not group:
            return fur
        spent = [] if timings is not None else None
        fur = run_passes(fur, ctx, [hp for _, hp, _ in group], seconds=spent)
        if timings is not None:
            timings.extend((name, made + ran) for (name, _, made), ran in zip(group, spent))
            timings.append((BLOCKS_STAGE, spent[-1]))
        group.clear()
        return fur

    for index, (name, params) in enumerate(steps):
        spec = get(name)
        if spec.hair_pass is None:
            fur = flush(fur)
        if hasattr(ctx, "step"):
            ctx.step = index  # operators that need the whole groom find their step's plan by it
        t = clock()
        resolved = resolve_params(spec, fur, ctx, params)
        if spec.hair_pass is not None:
            group.append((name, spec.hair_pass(fur, ctx, **resolved), clock() - t))
            continue
        fur = spec.fn(fur, ctx, **resolved)
        if timings is not None:
            timings.append((name, clock() - t))
    return flush(fur)
