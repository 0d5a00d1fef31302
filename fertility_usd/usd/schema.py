"""The fertility-usd codeless schema: plugin registration and reading groom prims.

The schema (``FertilityGroom`` and one ``Fertility<Name>Gop`` prim type per fur operator) is a
codeless USD schema: a ``generatedSchema.usda`` and a ``plugInfo.json`` in the folder
:func:`plugin_dir` returns, no compiled library. USD learns about it through
``Plug.Registry().RegisterPlugins(folder)``, which must happen *before* the USD schema registry
is first used in the process (the registry is built once; plugins registered later are ignored).
``import fertility_usd`` does this (:func:`register_plugins_if_available`); the other way is the
environment variable ``PXR_PLUGINPATH_NAME`` pointing at :func:`plugin_dir`, set before USD
starts (the only way for usdview and other tools).

The same call registers the validator plugin (``fertility_usd/usd/plugin_validators``): a
python-type USD plugin whose ``plugInfo.json`` declares the validators of
:mod:`fertility_usd.usd.validators`, so ``UsdValidation.ValidationRegistry()`` discovers them.

Reading (:func:`read_grooms`) gives every value with the schema fallbacks applied, so callers
never need to know the defaults; unknown child prims of a groom are not GOPs and are skipped
(listed in :attr:`GroomSpec.ignored_children` so a caller can report them).
"""

from __future__ import annotations

import importlib.resources
import os
import threading
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fertility_usd.errors import InputError

PLUGIN_NAME = "fertilityUsd"                      # the schema plugin (plugInfo.json "Name")
VALIDATOR_PLUGIN_NAME = "fertility_usd.usd.plugin_validators"  # the python validator plugin
GROOM_TYPE = "FertilityGroom"
GOP_BASE_TYPE = "FertilityGop"
# GOP prim type -> GOP name (the operator name in fertility_usd.gops), in schema order.
GOP_TYPES: dict[str, str] = {
    "FertilityMeshStyleGop": "MeshStyle",
    "FertilityLengthGop": "Length",
    "FertilityCutGop": "Cut",
    "FertilityWidthGop": "Width",
    "FertilityClumpGop": "Clump",
    "FertilityCurlGop": "Curl",
    "FertilityFrizzGop": "Frizz",
    "FertilityCollideGop": "Collide",
}
NAMESPACE = "fertility:"
PRIMVAR_SUFFIX = ":primvar"

_lock = threading.Lock()
_registered: list[str] | None = None  # plugin names once registered in this process


# --------------------------------------------------------------------------------------------
# Where the plugins live
# --------------------------------------------------------------------------------------------

def plugin_dir() -> Path:
    """The folder holding the schema's ``plugInfo.json`` and ``generatedSchema.usda``.

    The installed package ``fertility_usd.schemas`` when it exists (a wheel or an install),
    otherwise the ``schemas/`` folder of the source checkout this module runs from.
    """
    try:
        ref = importlib.resources.files("fertility_usd.schemas")
        path = Path(str(ref))
        if (path / "plugInfo.json").is_file():
            return path
    except (ModuleNotFoundError, TypeError, ValueError):
        pass
    checkout = Path(__file__).resolve().parents[2] / "schemas"
    if (checkout / "plugInfo.json").is_file():
        return checkout
    raise FileNotFoundError(
        "fertility-usd schema plugin not found: neither the package fertility_usd.schemas nor "
        f"{checkout} holds a plugInfo.json (broken install?)")


def validator_plugin_dir() -> Path:
    """The folder of the validator plugin's ``plugInfo.json``."""
    return Path(__file__).resolve().parent / "plugin_validators"


def plugin_dirs() -> list[Path]:
    """Every folder to put on ``PXR_PLUGINPATH_NAME`` (schema first, then validators)."""
    dirs = [plugin_dir()]
    vdir = validator_plugin_dir()
    if (vdir / "plugInfo.json").is_file():
        dirs.append(vdir)
    return dirs


# --------------------------------------------------------------------------------------------
# Registration
# --------------------------------------------------------------------------------------------

def _schema_registry_knows_groom() -> bool:
    from pxr import Usd

    return Usd.SchemaRegistry().FindConcretePrimDefinition(GROOM_TYPE) is not None


def register_plugins(*, strict: bool = True) -> list[str]:
    """Register the schema (and validator) plugins with USD. Idempotent; needs ``pxr``.

    Returns the plugin names registered. If the USD schema registry was built before this call
    (some code used ``Usd.SchemaRegistry`` or opened a stage first), the registration cannot
    take effect any more: with ``strict`` that raises :class:`InputError`, otherwise it warns.
    """
    global _registered
    with _lock:
        if _registered is None:
            _registered = _register_once()
    if not _schema_registry_knows_groom():
        msg = (f"the fertility-usd schema ({GROOM_TYPE}...) was registered after USD's schema "
               "registry was built, so USD does not know it in this process. Import fertility_usd "
               "before using pxr.Usd, or set PXR_PLUGINPATH_NAME to "
               f"{os.pathsep.join(str(d) for d in plugin_dirs())}")
        if strict:
            raise InputError(msg)
        warnings.warn(msg, RuntimeWarning, stacklevel=2)
    return list(_registered)


def _register_once() -> list[str]:
    from pxr import Plug

    reg = Plug.Registry()
    names = {plug.name for folder in plugin_dirs() for plug in reg.RegisterPlugins(str(folder))}
    # RegisterPlugins returns only *new* plugins: one already found through PXR_PLUGINPATH_NAME
    # is not returned, and is fine.
    for name in (PLUGIN_NAME, VALIDATOR_PLUGIN_NAME):
        if reg.GetPluginWithName(name) is not None:
            names.add(name)
    if PLUGIN_NAME not in names:
        raise InputError(f"{plugin_dir()}: USD did not accept the fertility-usd schema plugin")
    return sorted(names)


def register_plugins_if_available() -> bool:
    """Register the plugins if ``pxr`` can be imported; never raises. True when registered.

    Called by ``import fertility_usd``, so it must not fail when usd-core is not installed, and a
    late registration only warns (the reader then raises a clear error when it meets a groom).
    """
    try:
        import pxr  # noqa: F401
    except ImportError:
        return False
    try:
        register_plugins(strict=False)
    except Exception as exc:  # noqa: BLE001 - importing the package must keep working
        warnings.warn(f"fertility-usd: USD plugin registration failed: {exc}", RuntimeWarning,
                      stacklevel=2)
        return False
    return True


def ensure_schema() -> None:
    """Raise :class:`InputError` unless USD knows the fertility-usd schema in this process."""
    register_plugins(strict=True)


# --------------------------------------------------------------------------------------------
# Reading grooms
# --------------------------------------------------------------------------------------------

@dataclass
class GopSpec:
    type_name: str            # prim type, e.g. "FertilityCurlGop"
    gop_name: str             # operator name, e.g. "Curl"
    prim_path: str
    # param (camelCase, without namespace) -> value, {"primvar": name} when a skin primvar
    # drives it per hair, or {"map": TextureSpec} when it is connected to a UsdUVTexture output.
    # Every schema parameter is present (fallbacks applied).
    params: dict[str, Any] = field(default_factory=dict)
    active: bool = True


@dataclass
class GroomSpec:
    path: str
    name: str
    skin: str                       # Mesh prim path
    guides: list[str]               # BasisCurves prim paths, target order (= guide numbering)
    density: float = 1000.0
    seed: int = 0
    points_per_curve: int = 0       # 0: take the guides' count
    curve_type: str = "cubic"       # "cubic" | "linear"
    curve_form: str = "explicit"    # cubic curves: "explicit" | "pinned" (usd.fur_curves)
    output_name: str = ""           # never empty after reading: defaults to the groom's name
    density_primvar: str = ""       # "" = none
    density_map: Any = None         # maps.texture.TextureSpec when fertility:density is connected
    islands_without_guides: str = "bald"  # "bald" | "nearest"
    gops: list[GopSpec] = field(default_factory=list)
    ignored_children: list[str] = field(default_factory=list)  # child prims that are no GOP


def _value(prim, name: str):
    attr = prim.GetAttribute(name)
    if not attr:
        return None
    value = attr.Get()
    return value


def _plain(value):
    """USD value -> plain python (tokens/strings stay str, Vt arrays become lists)."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    try:
        return list(value)
    except TypeError:
        return value


def _gop_params(prim) -> dict[str, Any]:
    """All ``fertility:<param>`` values of a GOP prim, with primvar overrides applied."""
    from fertility_usd.usd.shading import texture_spec

    params: dict[str, Any] = {}
    overrides: dict[str, str] = {}
    maps: dict[str, Any] = {}
    for attr in prim.GetAttributes():
        name = attr.GetName()
        if not name.startswith(NAMESPACE):
            continue
        rest = name[len(NAMESPACE):]
        if ":" not in rest and attr.HasAuthoredConnections():
            maps[rest] = texture_spec(attr)  # the connected value replaces the attribute's own
            continue
        value = attr.Get()
        if rest.endswith(PRIMVAR_SUFFIX):
            param = rest[: -len(PRIMVAR_SUFFIX)]
            if ":" in param:
                continue
            if value is not None and not isinstance(value, str):
                raise InputError(f"{attr.GetPath()}: a primvar override must be a string naming a "
                                 f"skin primvar, found {type(value).__name__} {value!r}")
            if value:
                overrides[param] = str(value)
        elif ":" not in rest:
            params[rest] = _plain(value)
    for param, primvar in overrides.items():
        params[param] = {"primvar": primvar}
    for param, spec in maps.items():
        params[param] = {"map": spec}
    return params


def _targets(prim, rel_name: str) -> list:
    rel = prim.GetRelationship(rel_name)
    if not rel:
        return []
    return list(rel.GetForwardedTargets())


def read_groom(prim) -> GroomSpec:
    """One ``FertilityGroom`` prim -> :class:`GroomSpec` (every value, fallbacks applied)."""
    from pxr import UsdGeom

    path = str(prim.GetPath())
    stage = prim.GetStage()

    skin_targets = _targets(prim, "fertility:skin")
    if not skin_targets:
        raise InputError(f"{path}: fertility:skin has no target; point it at one Mesh prim")
    if len(skin_targets) > 1:
        raise InputError(f"{path}: fertility:skin has {len(skin_targets)} targets "
                         f"({', '.join(map(str, skin_targets))}); it takes exactly one Mesh prim")
    skin_prim = stage.GetPrimAtPath(skin_targets[0])
    if not skin_prim:
        raise InputError(f"{path}: fertility:skin targets {skin_targets[0]}, which does not exist")
    if not skin_prim.IsA(UsdGeom.Mesh):
        raise InputError(f"{path}: fertility:skin targets {skin_targets[0]}, a "
                         f"{skin_prim.GetTypeName() or 'typeless prim'}, not a Mesh")

    guide_targets = _targets(prim, "fertility:guides")
    if not guide_targets:
        raise InputError(f"{path}: fertility:guides has no target; point it at one or more "
                         "BasisCurves prims")
    guides = []
    for target in guide_targets:
        gprim = stage.GetPrimAtPath(target)
        if not gprim:
            raise InputError(f"{path}: fertility:guides targets {target}, which does not exist")
        if not gprim.IsA(UsdGeom.BasisCurves):
            raise InputError(f"{path}: fertility:guides targets {target}, a "
                             f"{gprim.GetTypeName() or 'typeless prim'}, not a BasisCurves")
        guides.append(str(target))
    if len(set(guides)) != len(guides):
        raise InputError(f"{path}: fertility:guides lists a prim twice ({guides})")

    def get(name, default):
        value = _value(prim, NAMESPACE + name)
        return default if value is None else value

    spec = GroomSpec(
        path=path, name=prim.GetName(), skin=str(skin_targets[0]), guides=guides,
        density=float(get("density", 1000.0)), seed=int(get("seed", 0)),
        points_per_curve=int(get("pointsPerCurve", 0)),
        curve_type=str(get("curveType", "cubic")),
        curve_form=str(get("curveForm", "explicit")),
        output_name=str(get("outputName", "")) or prim.GetName(),
        density_primvar=str(get("densityPrimvar", "")),
        islands_without_guides=str(get("islandsWithoutGuides", "bald")),
    )
    from fertility_usd.usd.shading import texture_spec

    spec.density_map = texture_spec(prim.GetAttribute(NAMESPACE + "density"))
    if spec.curve_type not in ("cubic", "linear"):
        raise InputError(f"{path}: fertility:curveType is {spec.curve_type!r}; "
                         "allowed: cubic, linear")
    if spec.curve_form not in ("explicit", "pinned"):
        raise InputError(f"{path}: fertility:curveForm is {spec.curve_form!r}; "
                         "allowed: explicit, pinned")
    if spec.islands_without_guides not in ("bald", "nearest"):
        raise InputError(f"{path}: fertility:islandsWithoutGuides is "
                         f"{spec.islands_without_guides!r}; allowed: bald, nearest")
    if not spec.density >= 0:
        raise InputError(f"{path}: fertility:density is {spec.density}; it must be >= 0")
    if spec.points_per_curve < 0 or spec.points_per_curve == 1:
        raise InputError(f"{path}: fertility:pointsPerCurve is {spec.points_per_curve}; use 0 "
                         "(the guides' count) or at least 2")

    from pxr import Usd

    for child in prim.GetFilteredChildren(Usd.PrimIsDefined & ~Usd.PrimIsAbstract):
        type_name = str(child.GetTypeName())
        if type_name in GOP_TYPES:
            spec.gops.append(GopSpec(type_name=type_name, gop_name=GOP_TYPES[type_name],
                                     prim_path=str(child.GetPath()), params=_gop_params(child),
                                     active=child.IsActive()))
        elif type_name.startswith("Fertility") and type_name.endswith("Gop"):  # a typo, not a note
            raise InputError(f"{child.GetPath()}: unknown operator type {type_name!r}; valid: "
                             f"{', '.join(sorted(GOP_TYPES))}")
        else:
            spec.ignored_children.append(str(child.GetPath()))
    return spec


def read_grooms(stage) -> list[GroomSpec]:
    """Every ``FertilityGroom`` prim of ``stage`` (in stage traversal order).

    Raises :class:`InputError` naming the prim for a missing or wrong skin/guides target, a
    bad setting, or when USD does not know the schema (registered too late) while the stage
    contains prims typed ``FertilityGroom``. Inactive GOP children are returned with
    ``active=False``; deactivated grooms are not traversed. Children that are no GOP are ignored
    and listed in ``ignored_children``.
    """
    from pxr import Usd

    grooms = []
    for prim in stage.Traverse(Usd.TraverseInstanceProxies()):
        type_name = prim.GetTypeName()
        if type_name == GROOM_TYPE:
            if not _schema_registry_knows_groom():
                ensure_schema()  # raises the clear "registered too late" error
            grooms.append(read_groom(prim))
    return grooms
