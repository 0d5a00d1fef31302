"""The ``fertility-usd`` command: a thin layer over :mod:`fertility_usd.pipeline` and friends.

Exit codes: 0 success, 2 usage or input error (one line on stderr, no traceback), 1 internal
error (a bug: the traceback is kept), 130 interrupted (``watch`` stops on Ctrl-C with 0: that is
how it ends).
"""

from __future__ import annotations

import argparse
import sys

from fertility_usd import __version__
from fertility_usd.errors import FertilityError
from fertility_usd.options import add_memory_option, add_output_option, add_override_options


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, like every other user error
        self.exit(2, f"fertility-usd: error: {message} (see: {self.prog} --help)\n")


def _log_options(p, quiet=False):
    if quiet:
        p.add_argument("-q", "--quiet", action="store_true", help="only warnings and errors on stderr")
    p.add_argument("-v", "--verbose", action="store_true", help="also debug lines (every step with its time)")
    p.add_argument("--log-format", choices=("text", "json"), default="text",
                   help="text (a progress bar on a terminal, timestamped lines otherwise) or json (one object a line)")


def _logger(a):
    from fertility_usd.progress import Logger

    return Logger(sys.stderr, quiet=a.quiet, verbose=a.verbose, fmt=a.log_format)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="fertility-usd", description="USD-native fur: robust Mesh Style GOP, fur layers for USD.")
    p.add_argument("--version", action=_VersionAction)
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    g = sub.add_parser("groom", help="grow fur on a USD asset and write it on a new layer")
    g.add_argument("input", help="USD asset (.usda, .usdc, .usd, .usdz)")
    g.add_argument("-o", "--output", required=True, help="fur layer to write (.usdc or .usda)")
    add_override_options(g)
    g.add_argument("--report", metavar="REPORT.json", help="write a JSON report")
    g.add_argument("--crosstalk", type=int, default=0, metavar="N",
                   help="check N sample hairs for cross-talk and report the share (default 0: off)")
    g.add_argument("--no-validate", action="store_true", help="skip validating the written layer")
    g.add_argument("--skel-bind", action="store_true",
                   help="skin bound to a skeleton (UsdSkel): write the fur once at the bind pose, bound to the "
                        "skeleton, for the renderer to skin (instead of --frames); docs/skel.md")
    g.add_argument("-q", "--quiet", action="store_true", help="no summary on stderr")
    add_memory_option(g, "the groom (each worker process, with --frames)")
    add_output_option(g)
    g.add_argument("--dry-run", action="store_true",
                   help="read the skin and guides, print the memory plan (hairs, points, estimated peak, budget) "
                        "and stop: nothing is grown or written (but --report)")
    _log_options(g)
    _shot_options(g)

    w = sub.add_parser("watch", help="groom, then rewrite the fur layer after every save of the asset's layers")
    w.add_argument("input", help="USD asset (.usda, .usdc, .usd); its sublayers and references are watched too")
    w.add_argument("-o", "--output", required=True, help="fur layer to keep up to date (.usdc or .usda)")
    add_override_options(w)
    w.add_argument("--interval", type=float, default=0.25, metavar="SECONDS",
                   help="how often the layer files' modification times are looked at (default 0.25)")
    w.add_argument("--no-validate", action="store_true", help="skip validating each written layer")
    w.add_argument("--max-updates", type=int, help=argparse.SUPPRESS)

    asm = sub.add_parser("assemble", help="write the value-clip stitch layer over a folder of per-frame layers")
    asm.add_argument("folder", help="the --per-frame-layers folder")
    asm.add_argument("-o", "--output", required=True, help="stitch layer to write (.usda or .usdc)")
    asm.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")

    v = sub.add_parser("validate", help="run the project's and USD's validators on a layer")
    v.add_argument("layer")
    v.add_argument("--no-builtin", action="store_true", help="only the project's validators")

    sub.add_parser("gops", help="list the fur operators with their parameters")

    from fertility_usd import batch  # one process per asset, with a timeout
    batch.add_parser(sub)

    i = sub.add_parser("inspect", help="what an asset or a fur layer holds, and the problems worth a look")
    i.add_argument("path", help="USD asset, fur layer or entry layer")
    i.add_argument("--json", action="store_true", help="print JSON (shape: docs/inspect.md)")
    i.add_argument("--hairs", type=int, default=20000, help="hairs to evaluate per groom on an asset (default 20000)")
    i.add_argument("--crosstalk", type=int, default=1000, metavar="N", help="hairs to check for cross-talk (default 1000)")
    add_memory_option(i, "evaluating an asset's grooms")

    pv = sub.add_parser("preview", help="a headless picture of a groom (ray cast)")
    pv.add_argument("input", help="USD asset (or an entry layer)")
    pv.add_argument("fur_layer", nargs="?", help="fur layer we wrote (default: groom the asset in memory)")
    pv.add_argument("-o", "--output", required=True, help="picture to write (.png)")
    pv.add_argument("--view", default="front", help="front, side, top, back, or a direction x,y,z (object to camera)")
    pv.add_argument("--size", type=int, nargs=2, default=(800, 600), metavar=("W", "H"), help="pixels (default 800 600)")
    pv.add_argument("--compare-legacy", action="store_true",
                    help="legacy point-cloud style mesh and the geodesic one side by side, with the cross-talk share")
    pv.add_argument("--hairs", type=int, default=30000, help="hairs when grooming in memory (default 30000)")
    pv.add_argument("--density", type=float, help="fur density when grooming in memory (overrides --hairs)")
    pv.add_argument("--crosstalk", type=int, default=0, metavar="N",
                    help="check N hairs for cross-talk and draw offenders red (--compare-legacy: default all)")
    pv.add_argument("--groom", help="name of the groom to show (default: the first)")
    pv.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    add_memory_option(pv, "grooming in memory and drawing")
    return p


def _shot_options(g):
    s = g.add_argument_group("shots and the farm (docs/farm.md)")
    s.add_argument("--frames", metavar="FIRST-LAST[:STEP]", nargs="?", const="",
                   help="animate: bind at rest, write these frames (time samples, or --per-frame-layers); "
                        "alone: the stage's startTimeCode-endTimeCode, else the skeleton animation's range")
    s.add_argument("--rest-time", type=float, metavar="T",
                   help="time of the rest pose to bind at (default: the stage's startTimeCode, else the first frame)")
    s.add_argument("--per-frame-layers", metavar="DIR",
                   help="one layer per frame in DIR plus a value-clip stitch layer at -o (a .usda)")
    s.add_argument("--chunk", metavar="I/N",
                   help="run slice I (from 0) of N of the frames; N alone takes I from JOB_COMPLETION_INDEX etc.")
    s.add_argument("--dask", metavar="ADDRESS", help="distribute the frames over this dask.distributed scheduler")
    s.add_argument("--workers", type=int, metavar="N", help="distribute the frames over a local dask cluster of N processes")


def _cmd_shot(a):
    from fertility_usd import farm

    from fertility_usd.errors import UsageError

    if a.time is not None:
        raise UsageError("--time reads one pose; with --frames use --rest-time for the binding")
    if a.dry_run:
        raise UsageError("--dry-run plans one groom; with --frames the shot is planned before its binding anyway "
                         "(its plan lines go to stderr)")
    farm.run_shot(a.input, a.output, frames=a.frames, rest_time=a.rest_time, per_frame_layers=a.per_frame_layers,
                  chunk=a.chunk, dask_address=a.dask, workers=a.workers, quiet=a.quiet, skin=a.skin,
                  guides=a.guides, density=a.density, seed=a.seed, cvs=a.cvs, curve_type=a.curve_type,
                  curve_form=a.curve_form, islands=a.islands, method=a.method, max_memory=a.max_memory,
                  max_output=a.max_output, hairs_per_part=a.hairs_per_part)
    return 0


def _cmd_assemble(a):
    from fertility_usd import farm

    farm.assemble(a.folder, a.output, quiet=a.quiet)
    return 0


#: set once a command has written, validated and fsynced everything it writes: the process may
#: then leave without freeing its heap (:func:`entry`)
_OUTPUTS_SAFE = False


def _cmd_groom(a):
    global _OUTPUTS_SAFE
    from fertility_usd.pipeline import groom

    if a.frames is not None:
        if a.skel_bind:
            from fertility_usd.errors import UsageError
            raise UsageError("--skel-bind writes one layer for the whole shot (the renderer skins it); "
                             "use either --skel-bind (one bound layer) or --frames (a per-frame cache)")
        return _cmd_shot(a)
    if any(v is not None for v in (a.rest_time, a.per_frame_layers, a.chunk, a.dask, a.workers)):
        from fertility_usd.errors import UsageError
        raise UsageError("--rest-time, --per-frame-layers, --chunk, --dask and --workers need --frames")

    result = groom(a.input, a.output, skin=a.skin, guides=a.guides, density=a.density, seed=a.seed, cvs=a.cvs,
                   time=a.time, curve_type=a.curve_type, curve_form=a.curve_form, islands=a.islands, method=a.method,
                   report=a.report, quiet=a.quiet, crosstalk_samples=a.crosstalk, validate=not a.no_validate,
                   log=_logger(a), max_memory=a.max_memory, max_output=a.max_output, dry_run=a.dry_run,
                   hairs_per_part=a.hairs_per_part, skel_bind=a.skel_bind)
    if a.dry_run:
        _print_plan(result["plan"])
    else:
        _OUTPUTS_SAFE = True   # groom() returns after every layer is validated, fsynced and in place
    return 0


def _print_plan(plan: dict) -> None:
    """The plan of a ``--dry-run`` on stdout: one line a groom, then the total and the budget."""
    from fertility_usd.plan import format_size

    for g in plan["grooms"]:
        print(f"{g['name']}: {g['hairs']} hairs x {g['points_per_curve']} points per hair on {g['triangles']} "
              f"triangles: estimated {format_size(g['estimated_peak_bytes'])}")
    b = plan["budget"]
    print(f"plan: estimated peak {format_size(plan['estimated_peak_bytes'])} (with "
          f"{format_size(plan['held_bytes'])} held when planning); budget {format_size(b['bytes'])} ({b['source']}): "
          + ("fits" if plan.get("fits_memory", plan["fits"]) else "over the budget: the groom would be refused"))
    if "output_budget" in plan:
        o = plan["output_budget"]
        print(f"plan: fur layers on disk ~{format_size(plan['estimated_output_bytes'])}; room {format_size(o['bytes'])} "
              f"({o['source']}): " + ("fits" if plan["fits_output"] else "over it: the groom would be refused"))


def _cmd_watch(a):
    from fertility_usd.errors import UsageError
    from fertility_usd.watch import watch

    if not a.interval > 0:
        raise UsageError(f"--interval must be > 0 seconds; got {a.interval}")
    return watch(a.input, a.output, interval=a.interval, max_updates=a.max_updates, validate=not a.no_validate,
                 skin=a.skin, guides=a.guides, density=a.density, seed=a.seed, cvs=a.cvs, time=a.time,
                 curve_type=a.curve_type, curve_form=a.curve_form, islands=a.islands, method=a.method,
                 hairs_per_part=a.hairs_per_part)


def _cmd_validate(a):
    from fertility_usd.usd import validators

    issues = validators.validate_layer_file(a.layer, include_builtin=not a.no_builtin)
    errors = validators.errors_in(issues)
    for issue in issues:
        print(f"{issue.severity}: {issue.prim}: {issue.rule}: {issue.message}")
    print(f"{a.layer}: {len(errors)} error(s), {len(issues) - len(errors)} other issue(s)")
    return 1 if errors else 0


def _cmd_gops(a):
    from fertility_usd import gops

    for name in gops.list_gops():
        spec = gops.get(name)
        print(f"{name}: {spec.doc.splitlines()[0] if spec.doc else ''}")
        for p in spec.params:
            print(f"    {p.describe()}")
    return 0


def _cmd_inspect(a):
    import json

    from fertility_usd import inspection

    try:
        result = inspection.inspect_path(a.path, hairs=a.hairs, crosstalk_samples=a.crosstalk,
                                         max_memory=a.max_memory)
    except FertilityError as exc:
        if a.json:
            print(json.dumps(inspection.error_result(a.path, exc), indent=2, sort_keys=True))
        raise
    if a.json:
        print(json.dumps(result, indent=2, sort_keys=True, default=_json_default))
    else:
        print("\n".join(inspection.text_lines(result)))
    return 0


def _json_default(o):
    from fertility_usd.pipeline import _json_default as convert

    return convert(o)


def _cmd_preview(a):
    from fertility_usd import preview

    r = preview.preview_file(a.input, a.output, fur_layer=a.fur_layer, view=a.view, size=tuple(a.size),
                             compare=a.compare_legacy, hairs=a.hairs, density=a.density,
                             crosstalk_samples=a.crosstalk, groom=a.groom, max_memory=a.max_memory)
    if not a.quiet:
        if "compare" in r:
            for m, n in r["compare"].items():
                print(f"{m}: cross-talk {n['crosstalk_share']:.3f} ({n['crosstalk_offenders']}/{n['crosstalk_checked']} "
                      f"hairs), style mesh {n['triangles']} triangles, {n['edges']} edges")
        else:
            print(f"{r['hairs']} hairs, skin on {100 * r['skin_share']:.1f}% of the picture, "
                  f"fur on {r['fur_pixels']} pixels" + (f", cross-talk {r['crosstalk']['crosstalk_share']:.3f}"
                                                         if "crosstalk" in r else ""))
        print(f"wrote {r['output']} in {r['seconds']:.2f}s")
    return 0


def tune_memory() -> None:
    """Make first touches of memory cheap: the largest single cost of a big groom on a VM.

    1. numpy asks the kernel for transparent huge pages on big arrays; with the common
       ``defrag = madvise`` setting every such fault may stall on memory compaction (measured
       here: 144 MB first filled in 0.46 s with it, 0.08 s without; on the 1M-hair groom
       system time 0.72-0.83 -> 0.56-0.66 s). Turned off.
    2. the malloc settings of :func:`fertility_usd.process.tune_malloc` (freed heap kept, one
       arena); the command line has them from ``import fertility_usd`` already, before USD's
       threads start.
    Linux only; elsewhere nothing changes. ``FERTILITY_MEMORY_TUNING=0`` skips both. Called by
    the command line; a pipeline script calling :func:`fertility_usd.pipeline.groom` may call it
    too (it changes process-wide settings, so the library never does it by itself).
    """
    import os
    import sys as _sys

    if not _sys.platform.startswith("linux") or os.environ.get("FERTILITY_MEMORY_TUNING", "1") == "0":
        return
    try:
        import numpy as np

        core = getattr(np, "_core", None) or np.core  # numpy 2 / numpy 1.x (bpy pins 1.26)
        core.multiarray._set_madvise_hugepage(False)
    except (ImportError, AttributeError):  # another numpy layout: NUMPY_MADVISE_HUGEPAGE=0 does the same
        pass
    from fertility_usd.process import tune_malloc

    tune_malloc()


def single_thread_blas() -> None:
    """Run OpenBLAS on the calling thread (unless ``OPENBLAS_NUM_THREADS`` says otherwise).

    The groom's matrix products are small (3x3 frames, 65536-row chunks), and our own worker
    threads already share the cores; after each product OpenBLAS's threads spin in
    ``sched_yield`` for a while, measured taking most of a core (~0.26 s) beside a 1M-hair
    groom's read and its multi-threaded stages. numpy's copy is loaded by now: its thread count
    is set through the library; scipy's reads the variable when it loads. The results of a
    product do not depend on OpenBLAS's thread count (it splits the output, not the sums).
    """
    import os

    from fertility_usd.process import blas_set_here

    if ((os.environ.get("OPENBLAS_NUM_THREADS") and not blas_set_here())
            or os.environ.get("FERTILITY_MEMORY_TUNING", "1") == "0"):
        return
    os.environ["OPENBLAS_NUM_THREADS"] = "1"  # set at import already when numpy was not loaded yet
    try:
        import ctypes

        with open("/proc/self/maps") as fh:
            libs = sorted({line.split()[-1] for line in fh if "openblas" in line and line.rstrip().endswith(".so")})
        for path in libs:
            lib = ctypes.CDLL(path)
            for name in ("openblas_set_num_threads64_", "openblas_set_num_threads", "scipy_openblas_set_num_threads"):
                setter = getattr(lib, name, None)
                if setter is not None:
                    setter(1)
                    break
    except (OSError, AttributeError):  # no /proc, no such library: nothing to do
        pass


def _cmd_batch(a):
    from fertility_usd import batch

    return batch.cmd_batch(a)


class _VersionAction(argparse.Action):
    """``--version``: the release and whether the compiled kernels run (looked up only when asked)."""

    def __init__(self, option_strings, dest, **kwargs):
        super().__init__(option_strings, dest, nargs=0, help="show the version and the kernels in use, and exit")

    def __call__(self, parser, namespace, values, option_string=None):
        from fertility_usd.core import native

        print(f"fertility-usd {__version__} ({native.status()})")
        parser.exit()


def main(argv=None) -> int:
    tune_memory()
    single_thread_blas()
    parser = _parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help(sys.stderr)
        return 2
    handler = {"groom": _cmd_groom, "validate": _cmd_validate, "gops": _cmd_gops, "inspect": _cmd_inspect,
               "preview": _cmd_preview, "assemble": _cmd_assemble, "batch": _cmd_batch,
               "watch": _cmd_watch}[args.command]
    try:
        return handler(args)
    except FertilityError as exc:
        msg = " ".join(str(exc).split("\n"))
        print(f"fertility-usd: error: {msg}", file=sys.stderr)
        return exc.exit_code
    except MemoryError:  # a stage that does not name itself: still one line, no traceback
        print(f"fertility-usd: error: out of memory during {args.command}; nothing was written; lower --density "
              f"or --cvs, or run where more memory is free", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("fertility-usd: interrupted", file=sys.stderr)
        return 130


def entry() -> None:
    """The ``fertility-usd`` executable (and ``python -m fertility_usd``): :func:`main`, then exit.

    After a groom that wrote, validated and fsynced its layers, the process leaves with
    ``os._exit`` once stdout and stderr are flushed: an ordinary exit frees a ~1 GiB heap
    array by array and page by page (and waits for USD's and numpy's teardown), work nobody
    needs; the kernel takes the pages back at once. Only here, never in :func:`main` or the
    library: a caller in the same process keeps its interpreter.
    """
    code = main()
    if _OUTPUTS_SAFE and code == 0:
        import os

        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(0)
    sys.exit(code)


if __name__ == "__main__":  # pragma: no cover
    entry()
