"""The GOP registry: operator names, their parameters, defaults and valid ranges.

An operator is a pure function ``fn(fur, ctx, **params) -> Fur`` registered with::

    @register("Curl", params=[Param("radius", 0.05, (0.0, 1e6), "helix radius")], doc="...")
    def curl(fur, ctx, radius=0.05): ...

Driving a parameter per hair
    Every numeric parameter may be given as ``{"primvar": "name"}`` or the string ``"primvar:name"``. The context looks
    the skin primvar up and interpolates it at every hair root (``GroomContext.hair_values``);
    the per-hair values **replace** the scalar (they do not multiply the default), are checked
    against the same range, and reach the operator as an ``(H,)`` array. Operators therefore
    accept a scalar or an ``(H,)`` array for every numeric parameter and broadcast with
    ``np.asarray(p)[..., None]``. A parameter registered with ``per_hair=False`` is a property
    of the skin rather than of a hair (Clump's ``density``): it too takes a primvar, but the
    operator receives the :class:`PrimvarRef` and reads the whole map (``ctx.primvar(name)``).
"""

from __future__ import annotations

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
    name: str
    fn: Callable
    params: tuple = field(default_factory=tuple)
    doc: str = ""

    def param(self, name: str) -> Param:
        for p in self.params:
            if p.name == name:
                return p
        raise KeyError(name)


_REGISTRY: dict[str, GopSpec] = {}


def register(name: str, params=(), doc: str = ""):
    """Decorator registering ``fn`` as operator ``name`` (the name used in groom descriptions)."""

    def deco(fn):
        spec = GopSpec(name=name, fn=fn, params=tuple(params), doc=doc or (fn.__doc__ or "").strip())
        _REGISTRY[name] = spec
        fn.gop = spec
        return fn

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
    if isinstance(value, PrimvarRef):
        return value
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


def run(name: str, fur, ctx, params: dict | None = None):
    """Bind ``params``, resolve primvar references through ``ctx`` and apply operator ``name``."""
    spec = get(name)
    bound = bind_params(name, params)
    resolved = {}
    for p in spec.params:
        v = bound[p.name]
        if isinstance(v, PrimvarRef):
            if p.per_hair:
                v = check_value(name, p, ctx.hair_values(fur, v.name), where=f"primvar {v.name!r}")
            else:  # a skin-wide map (e.g. a density map); the operator receives the raw primvar
                v = PrimvarRef(v.name)
        resolved[p.name] = v
    return spec.fn(fur, ctx, **resolved)
