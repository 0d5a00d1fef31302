"""A real consumer: Blender 4.5's own USD importer and its evaluated curves (what Cycles renders).

The hand sample is groomed (density 2000, 6 points per hair) in every case of :data:`CASES`; one
Blender process (``tests/blender_curves.py``, the ``interop`` extra's ``bpy``) imports every
case's entry layer and evaluates its curves with a geometry-nodes Resample Curve in Evaluated
mode. Checked per case: Blender sees exactly our hair count; every drawn hair starts within
1e-3 of its length from its root and ends within 1e-3 of its tip; its radius is our width / 2.
The ``pinned`` case records the reason explicit is the default: Blender ignores ``wrap = pinned``
and draws those hairs off the skin.

Without ``bpy`` the tests skip, except under ``CI=true``, where they fail (CI installs the
``interop`` extra). A new layout of the fur (another case) is one more entry in :data:`CASES`.
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pxr")

from pxr import Usd, UsdGeom  # noqa: E402

from fertility_usd import pipeline  # noqa: E402
from fertility_usd.usd.fur_curves import read_fur_curves  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
HAND = REPO / "samples" / "hand.usda"
SCRIPT = Path(__file__).with_name("blender_curves.py")
TOLERANCE = 1e-3   # of the hair's length

TAPERED = """#usda 1.0
(
    defaultPrim = "Hand"
    metersPerUnit = 1
    upAxis = "Z"
    subLayers = [@{hand}@]
)

def Scope "Grooms"
{{
    def FertilityGroom "Tapered"
    {{
        rel fertility:skin = </Hand/Skin>
        rel fertility:guides = [</Hand/Guides>]
        float fertility:density = 2000
        int fertility:pointsPerCurve = 6
        token fertility:curveType = "{curve_type}"

        def FertilityMeshStyleGop "Style" {{}}
        def FertilityWidthGop "Width"
        {{
            float fertility:root = 0.004
            float fertility:tip = 0.001
        }}
    }}
}}
"""


@dataclass(frozen=True)
class Case:
    name: str
    fur_paths: tuple                 # grooms whose parts Blender must show, each part one curves object
    groom: dict = field(default_factory=dict)   # pipeline.groom overrides
    tapered: bool = False            # a Width GOP: vertex widths instead of one constant width
    on_skin: bool = True             # False: the form Blender is known to draw off the skin


CASES = (
    Case("cubic", ("/Hand/Fur",), {"curve_type": "cubic"}),
    Case("linear", ("/Hand/Fur",), {"curve_type": "linear"}),
    Case("cubic_tapered", ("/Hand/Tapered",), {"curve_type": "cubic"}, tapered=True),
    Case("linear_tapered", ("/Hand/Tapered",), {"curve_type": "linear"}, tapered=True),
    Case("cubic_pinned", ("/Hand/Fur",), {"curve_type": "cubic", "curve_form": "pinned"}, on_skin=False),
    # with parts: several payloads, each its own curves object in Blender
    Case("cubic_parts", ("/Hand/Fur",), {"curve_type": "cubic", "hairs_per_part": 3000}),
    Case("linear_parts", ("/Hand/Fur",), {"curve_type": "linear", "hairs_per_part": 3000}),
)


def _bpy_or_skip():
    if importlib.util.find_spec("bpy") is not None:  # found, not imported: bpy and pxr must not share a process
        return
    if os.environ.get("CI") == "true":
        pytest.fail("CI=true but bpy is not importable: CI must install the interop extra "
                    "(pip install '.[test,dask,interop]')")
    pytest.skip("bpy (Blender as a Python module) is not installed: pip install '.[interop]'")


def _groom(case: Case, folder: Path) -> Path:
    out = folder / f"{case.name}.usdc"
    source = HAND
    if case.tapered:
        source = folder / f"{case.name}_input.usda"
        source.write_text(TAPERED.format(hand=HAND.as_posix(), curve_type=case.groom.get("curve_type", "cubic")))
        kwargs = {k: v for k, v in case.groom.items() if k != "curve_type"}
    else:
        kwargs = dict(case.groom, density=2000, cvs=6)
    pipeline.groom(str(source), str(out), quiet=True, **kwargs)
    return out.with_name(f"{case.name}.entry.usda")


@pytest.fixture(scope="module")
def blender(tmp_path_factory):
    """``{case name: (entry layer, npz arrays)}``: every case groomed, then one Blender run."""
    _bpy_or_skip()
    folder = tmp_path_factory.mktemp("blender")
    entries = {c.name: _groom(c, folder) for c in CASES}
    out = folder / "evaluated.npz"
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    proc = subprocess.run([sys.executable, str(SCRIPT), str(out), *(f"{n}={p}" for n, p in entries.items())],
                          capture_output=True, text=True, timeout=600, env=env, cwd=folder)
    assert proc.returncode == 0, f"Blender run failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    data = dict(np.load(out))
    return {n: (entries[n], data) for n in entries}


def _parts(entry: Path, groom_path: str) -> list[str]:
    """The part prims of a groom (``usd.read.fur_parts``), as the entry layer composes them."""
    from fertility_usd.usd.read import fur_parts

    stage = Usd.Stage.Open(str(entry))
    return [str(p.GetPath()) for p in fur_parts(stage.GetPrimAtPath(groom_path))]


def _ours(entry: Path, fur_path: str):
    """Our hair points ``(H, C, 3)`` (the prim's space, as Blender's object space) and widths."""
    stage = Usd.Stage.Open(str(entry))
    prim = stage.GetPrimAtPath(fur_path)
    if not prim.IsA(UsdGeom.BasisCurves):  # a groom of one part
        prim = stage.GetPrimAtPath(_parts(entry, fur_path)[0])
    curves = read_fur_curves(prim)
    assert curves.uniform and curves.hairs > 1000
    return curves


def offsets_along(evaluated, curves):
    """``(start, end)``: each drawn hair's distance from our root and from our tip, over its length."""
    pos, off, cnt = evaluated
    hairs = curves.points.astype(np.float64)
    length = np.linalg.norm(np.diff(hairs, axis=1), axis=2).sum(axis=1)
    first = pos[off].astype(np.float64)
    last = pos[off + cnt - 1].astype(np.float64)
    start = np.linalg.norm(first - hairs[:, 0], axis=1) / length
    end = np.linalg.norm(last - hairs[:, -1], axis=1) / length
    return start, end


def _evaluated(data, case_name, fur_path):
    key = f"{case_name}/{fur_path.rsplit('/', 1)[1]}"
    return data[key + "/position"], data[key + "/offsets"], data[key + "/counts"], data[key + "/radius"], \
        data[key + "/control_counts"]


@pytest.mark.parametrize("case", [c for c in CASES if c.on_skin], ids=lambda c: c.name)
def test_blender_draws_every_hair_from_root_to_tip(blender, case):
    entry, data = blender[case.name]
    objects = sorted(str(o) for o in data[f"{case.name}/objects"])
    parts = [p for g in case.fur_paths for p in _parts(entry, g)]
    assert (len(parts) > 1) == ("hairs_per_part" in case.groom)
    assert objects == sorted(p.rsplit("/", 1)[1] for p in parts)   # render purpose: no proxy
    for fur_path in parts:
        ours = _ours(entry, fur_path)
        pos, off, cnt, radius, control_counts = _evaluated(data, case.name, fur_path)
        assert off.size == ours.hairs                                 # exactly our hair count
        assert (control_counts == ours.counts).all()                  # every point of the layer imported
        start, end = offsets_along((pos, off, cnt), ours)
        assert start.max() <= TOLERANCE, f"{case.name}: a hair starts {start.max():.3g} of its length off its root"
        assert end.max() <= TOLERANCE, f"{case.name}: a hair ends {end.max():.3g} of its length short of its tip"
        # Blender's radius is our width / 2
        w = ours.widths.astype(np.float64)
        if ours.widths_interpolation == "constant":
            assert not case.tapered
            np.testing.assert_allclose(radius, w[0] / 2, rtol=1e-5)
        else:
            assert case.tapered and w.shape == ours.points.shape[:2]
            np.testing.assert_allclose(radius[off], w[:, 0] / 2, rtol=1e-4)
            np.testing.assert_allclose(radius[off + cnt - 1], w[:, -1] / 2, rtol=1e-4)
            if ours.curve_type == "linear":  # the evaluated points are the control points
                np.testing.assert_allclose(radius.reshape(w.shape), w / 2, rtol=1e-5)
            else:                            # between the hair's own widths
                hair = np.repeat(np.arange(ours.hairs), cnt)
                assert (radius >= (w.min(axis=1) / 2)[hair] * (1 - 1e-4)).all()
                assert (radius <= (w.max(axis=1) / 2)[hair] * (1 + 1e-4)).all()


def test_blender_ignores_pinned(blender):
    """Why ``explicit`` is the default: the same hairs written ``wrap = pinned`` float off the skin
    in Blender (median ~0.2 of their length on this groom)."""
    entry, data = blender["cubic_pinned"]
    ours = _ours(entry, "/Hand/Fur/Part0000")
    pos, off, cnt, _, _ = _evaluated(data, "cubic_pinned", "/Hand/Fur/Part0000")
    assert off.size == ours.hairs
    start, end = offsets_along((pos, off, cnt), ours)
    assert np.median(start) > 0.05 and np.median(end) > 0.05
    explicit_entry, explicit = blender["cubic"]
    e_pos, e_off, e_cnt, _, _ = _evaluated(explicit, "cubic", "/Hand/Fur/Part0000")
    e_start, _ = offsets_along((e_pos, e_off, e_cnt), _ours(explicit_entry, "/Hand/Fur/Part0000"))
    print(f"\nroot offset / hair length in Blender: pinned median {np.median(start):.3g} max {start.max():.3g}; "
          f"explicit median {np.median(e_start):.3g} max {e_start.max():.3g}")
