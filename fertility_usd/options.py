"""Command-line option definitions shared by ``cli`` and ``batch``.

Both modules import this one, so neither imports the other for its flags (``batch`` passes on
exactly the override flags ``groom`` has: a flag added here reaches both).
"""

from __future__ import annotations

import argparse


def parse_size(text: str) -> int:
    """argparse type of ``--max-memory``: ``8GiB``, ``500MiB``, ``1.5G``, ``2000000000`` -> bytes."""
    from fertility_usd.plan import parse_size as parse

    try:
        return parse(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_override_options(p, suffix: str = "") -> list:
    """The flags that override a groom's own values (``groom``, and ``batch`` for every asset).

    Returns the argparse actions added, so ``batch`` passes on exactly these flags.
    """
    before = len(p._actions)
    p.add_argument("--skin", help="UsdGeomMesh prim path of the skin" + suffix)
    p.add_argument("--guides", nargs="+", metavar="PRIM", help="UsdGeomBasisCurves prim path(s) of the guides" + suffix)
    p.add_argument("--density", type=float, help="fur roots per unit of skin area (stage units)" + suffix)
    p.add_argument("--seed", type=int, help="random seed" + suffix)
    p.add_argument("--cvs", type=int, help="points per output curve (default: the guides' count)" + suffix)
    p.add_argument("--time", type=float, help="time code to read (default: the stage's default time)" + suffix)
    p.add_argument("--curve-type", choices=("cubic", "linear"), help="output curve type (default cubic)" + suffix)
    p.add_argument("--curve-form", choices=("explicit", "pinned"),
                   help="how cubic curves are written: explicit (default: root and tip repeated, drawn on the skin "
                        "by every renderer; 4 more points per hair) or pinned (wrap = pinned; fewer points, only "
                        "for renderers that honour it, docs/renderers.md)" + suffix)
    p.add_argument("--islands", choices=("bald", "nearest"),
                   help="skin islands without guides: no fur (bald, default) or take the nearest guide" + suffix)
    p.add_argument("--method", choices=("geodesic", "legacy"),
                   help="style mesh: geodesic (default) or the legacy point-cloud one, for comparison" + suffix)
    p.add_argument("--hairs-per-part", type=int, metavar="N",
                   help="at most N hairs per part of a groom (default 1048576 = 2**20, fewer for hairs of "
                        "more than 16 points: at most 2**24 points per part); parts are bound, grown and "
                        "written one at a time, each a payload of its own" + suffix)
    return p._actions[before:]


def add_memory_option(p, what: str = "the run") -> None:
    """``--max-memory SIZE``: the budget a plan must fit (default: container limit / free memory)."""
    p.add_argument("--max-memory", type=parse_size, metavar="SIZE",
                   help=f"memory {what} may use, e.g. 8GiB or 500MiB (default: the smaller of the container's "
                        "limit and the memory available, less a margin); a larger plan is refused before any work")


def add_output_option(p) -> None:
    """``--max-output SIZE``: what the fur layers may take on disk (default: the free space)."""
    p.add_argument("--max-output", type=parse_size, metavar="SIZE",
                   help="disk space the fur layers may take, e.g. 20GiB (default: the free space of the output's "
                        "folder less a margin); a groom whose estimated layers are larger is refused before any work")
