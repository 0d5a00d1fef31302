"""Fur operators (GOPs): every one is ``fn(fur, ctx, **params) -> Fur``, registered by name.

``registry.run(name, fur, ctx, params)`` binds and checks parameters (defaults, ranges, primvar
references) and applies an operator; ``registry.run_chain(fur, ctx, steps)`` applies a list of
them, running consecutive per-hair operators over shared blocks (``gops.hair_block``);
``list_gops()`` / ``get(name)`` describe them.
"""

from fertility_usd.gops.registry import (Param, PrimvarRef, bind_params, get, list_gops, register,
                                         register_hair_pass, run, run_chain)
from fertility_usd.gops.context import GroomContext, straight_fur
from fertility_usd.gops import clump, collide, curl, cut, frizz, length, width  # noqa: F401 (register)

import importlib.util as _ilu

if _ilu.find_spec("fertility_usd.gops.mesh_style") is not None:  # written separately; the
    from fertility_usd.gops import mesh_style  # noqa: F401  # package imports without it

__all__ = ["Param", "PrimvarRef", "GroomContext", "bind_params", "get", "list_gops", "register",
           "register_hair_pass", "run", "run_chain", "straight_fur"]
