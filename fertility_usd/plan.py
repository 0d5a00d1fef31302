"""The memory plan of a run, made before any large allocation, and the budget it must fit.

A groom's memory grows with three sizes known as soon as the skin and the guides are read:
the hairs ``H`` (``density x skin area``, times the density map's mean where one is painted),
the points per hair ``C`` and the skin's triangles ``T``. :func:`plan_groom` turns them into
an estimated peak (bytes above what the process holds when it plans), :func:`memory_budget`
finds what the run may use (``--max-memory``, else the smaller of the container's limit and the
memory available, less a margin), and :meth:`RunPlan.check` refuses a plan over its budget
with one line that says what to change, in well under a second and without allocating it.

The estimate is a sum of byte counts per hair, per hair point and per triangle, taken from the
arrays each stage keeps and from its largest temporary (``benchmarks/bench_memory_plan.py``
prints it against the measured peak of whole runs). Plain arithmetic, no pxr.

Where the budget comes from (``memory_budget``)
    1. ``--max-memory SIZE`` (``max_memory=``) when given: used as it is.
    2. Otherwise the smallest of the container's limits -- cgroup v2 ``memory.max`` and cgroup
       v1 ``memory/memory.limit_in_bytes``, each read at the cgroup root and at the process's
       own cgroup below it (``/proc/self/cgroup``) -- and the machine's ``MemAvailable``
       (``/proc/meminfo``) plus what this process already holds; less a margin of
       :data:`MARGIN_SHARE` of it, at least :data:`MARGIN_MIN`.
    The cgroup root is ``/sys/fs/cgroup`` unless ``FERTILITY_CGROUP_ROOT`` names another
    folder (a test points it at its own files; a container that mounts the cgroup elsewhere
    too), and ``/proc/meminfo`` is ``FERTILITY_MEMINFO`` when set. ``max`` (v2) or a v1 limit
    of 2**62 or more means no limit. Nothing readable: no limit from that source.

The output's size on disk is planned too (:func:`layer_bytes`, :func:`output_budget`): the fur
layers a groom writes, against ``--max-output SIZE`` or else the free space of the output's
folder less a margin; a groom whose layers would not fit is refused before any work (no disk
filled with a half-written groom). Memory is bounded by the part, the disk is not: a groom of
tens of millions of hairs fits its memory and may still be refused here.
"""

from __future__ import annotations

import math
import os
import re
import shutil
from contextlib import contextmanager
from dataclasses import dataclass, field

KiB, MiB, GiB = 1 << 10, 1 << 20, 1 << 30

#: share of the limit kept free (the interpreter's own growth, page cache, a neighbour)
MARGIN_SHARE = 0.10
#: the least margin kept free
MARGIN_MIN = 128 * MiB

_UNITS = {"": 1, "b": 1, "k": 1000, "kb": 1000, "m": 1000 ** 2, "mb": 1000 ** 2, "g": 1000 ** 3, "gb": 1000 ** 3,
          "t": 1000 ** 4, "tb": 1000 ** 4, "kib": KiB, "mib": MiB, "gib": GiB, "tib": 1 << 40}
_SIZE = re.compile(r"^\s*([0-9]*\.?[0-9]+(?:[eE][+-]?[0-9]+)?)\s*([A-Za-z]*)\s*$")


def parse_size(text) -> int:
    """``"8GiB"``, ``"500MiB"``, ``"1.5G"`` (decimal: 1.5e9), ``"2000000"`` (bytes) -> bytes (int > 0).

    Raises ``ValueError`` naming the value and the accepted forms.
    """
    m = _SIZE.match(str(text))
    unit = m.group(2).lower() if m else None
    if not m or unit not in _UNITS:
        raise ValueError(f"cannot read {text!r} as a size; use e.g. 8GiB, 500MiB, 2G or a number of bytes")
    n = float(m.group(1)) * _UNITS[unit]
    if not (math.isfinite(n) and n >= 1):
        raise ValueError(f"a memory size must be at least 1 byte; got {text!r}")
    return int(n)


def format_size(n: float) -> str:
    """Bytes as ``"1.23 GiB"`` / ``"512 MiB"`` (binary units, as ``--max-memory`` reads them)."""
    n = float(n)
    if n >= GiB:
        return f"{n / GiB:.2f} GiB"
    if n >= MiB:
        return f"{n / MiB:.0f} MiB"
    return f"{n / KiB:.0f} KiB"


# --------------------------------------------------------------------------------------------
# the budget


@dataclass(frozen=True)
class Budget:
    """What a run may use: ``bytes`` for the whole process, and where the figure comes from."""

    bytes: int
    source: str

    def as_dict(self) -> dict:
        return {"bytes": int(self.bytes), "source": self.source}


def cgroup_root(environ=None) -> str:
    environ = os.environ if environ is None else environ
    return environ.get("FERTILITY_CGROUP_ROOT") or "/sys/fs/cgroup"


def _read_text(path):
    try:
        with open(path, encoding="ascii", errors="replace") as fh:
            return fh.read()
    except OSError:
        return None


def _own_cgroups(proc_cgroup: str | None) -> tuple[str | None, str | None]:
    """``(v2 path, v1 memory path)`` of this process from ``/proc/self/cgroup`` (or None)."""
    v2 = v1 = None
    for line in (proc_cgroup or "").splitlines():
        parts = line.strip().split(":", 2)
        if len(parts) != 3:
            continue
        if parts[0] == "0" and parts[1] == "":
            v2 = parts[2]
        elif "memory" in parts[1].split(","):
            v1 = parts[2]
    return v2, v1


def cgroup_limit(root: str | None = None, proc_cgroup: str | None = None) -> tuple[int | None, str | None]:
    """The tightest cgroup memory limit found under ``root``: ``(bytes, file)`` or ``(None, None)``.

    Looks at v2 ``memory.max`` and v1 ``memory/memory.limit_in_bytes`` (or ``memory.limit_in_bytes``
    when ``root`` is the v1 memory hierarchy itself), at ``root`` and at the process's own cgroup
    below it (``proc_cgroup``: the text of ``/proc/self/cgroup``, read when None). In a container
    the process's cgroup usually *is* the root it sees; outside one, the own path finds the limit
    of a systemd slice or a job scheduler's cgroup.
    """
    root = cgroup_root() if root is None else os.fspath(root)
    if proc_cgroup is None:
        proc_cgroup = _read_text("/proc/self/cgroup")
    v2, v1 = _own_cgroups(proc_cgroup)
    candidates = [os.path.join(root, "memory.max"), os.path.join(root, "memory", "memory.limit_in_bytes"),
                  os.path.join(root, "memory.limit_in_bytes")]
    if v2 and v2 != "/":
        candidates.append(os.path.join(root, v2.lstrip("/"), "memory.max"))
    if v1 and v1 != "/":
        candidates.append(os.path.join(root, "memory", v1.lstrip("/"), "memory.limit_in_bytes"))
    best = (None, None)
    for path in candidates:
        text = _read_text(path)
        if text is None:
            continue
        text = text.strip()
        if not text or text == "max":
            continue
        try:
            value = int(text)
        except ValueError:
            continue
        if value <= 0 or value >= 1 << 62:  # v1 writes "no limit" as a huge page-rounded number
            continue
        if best[0] is None or value < best[0]:
            best = (value, path)
    return best


def mem_available(meminfo: str | None = None) -> int | None:
    """``MemAvailable`` of ``/proc/meminfo`` (or the file ``FERTILITY_MEMINFO`` names), bytes or None."""
    path = meminfo or os.environ.get("FERTILITY_MEMINFO") or "/proc/meminfo"
    text = _read_text(path)
    m = re.search(r"^MemAvailable:\s+(\d+)\s*kB", text or "", re.M)
    return int(m.group(1)) * KiB if m else None


# --------------------------------------------------------------------------------------------
# the output on disk

#: bytes on disk per point of a hair as the layer stores it (float32 points) and per hair (ids,
#: counts, widths, the proxy's tenth): measured 150-168 B a hair at 10 layer points and 275 B
#: at 20 (1M-67M hairs, usdc); a little over those, as a plan should be
LAYER_PER_POINT = 12
LAYER_PER_HAIR = 48
#: what is kept free on the output's disk: this share of the free space, at least OUTPUT_MARGIN_MIN
OUTPUT_MARGIN_SHARE = 0.05
OUTPUT_MARGIN_MIN = 256 * MiB


#: bytes on disk per stored point of one frame of a shot (float32 points; measured 13.2 B in
#: per-frame layers, 14.2 B in a layer of time samples)
FRAME_PER_LAYER_POINT = 15


def shot_output_bytes(bind_plan: "RunPlan", frames: int) -> int:
    """Estimated bytes on disk of a shot: its binding (:func:`layer_bytes`) and ``frames`` frames."""
    per_frame = sum(FRAME_PER_LAYER_POINT * g.hairs * (g.layer_points or g.points_per_curve) for g in bind_plan.grooms)
    return int(bind_plan.output_bytes + int(frames) * per_frame)


def check_shot_output(bind_plan: "RunPlan", frames: int, budget: Budget) -> int:
    """OutputError (one line) when a shot's layers would not fit ``budget``; returns the estimate."""
    need = shot_output_bytes(bind_plan, frames)
    if need > budget.bytes:
        from fertility_usd.errors import OutputError

        hairs = sum(g.hairs for g in bind_plan.grooms)
        C = max((g.layer_points or g.points_per_curve for g in bind_plan.grooms), default=0)
        raise OutputError(f"output plan (shot): {hairs} hairs x {C} stored points per hair over {int(frames)} frame(s) "
                          f"make an estimated {format_size(need)} of fur layers, over the {format_size(budget.bytes)} "
                          f"they may take ({budget.source}); fewer frames a job (--chunk), lower --density or --cvs, "
                          f"write where there is more room, or raise --max-output")
    return need


def layer_bytes(hairs: int, layer_points: int) -> int:
    """Estimated bytes on disk of ``hairs`` hairs of ``layer_points`` points each."""
    return int(hairs) * (LAYER_PER_POINT * int(layer_points) + LAYER_PER_HAIR)


def output_budget(max_output=None, folder: str = ".", *, free: int | None = None) -> Budget:
    """What the layers of a run may take on disk: ``max_output`` (bytes or a size string) when
    given, else the free space of ``folder`` (``free``: that figure, for tests) less a margin."""
    if max_output is not None:
        n = parse_size(max_output) if isinstance(max_output, str) else int(max_output)
        return Budget(n, "--max-output")
    if free is None:
        try:
            free = shutil.disk_usage(folder).free
        except OSError:
            return Budget(1 << 62, f"free space of {folder} unknown")
    margin = max(int(OUTPUT_MARGIN_SHARE * free), OUTPUT_MARGIN_MIN)
    return Budget(max(int(free) - margin, 0), f"free space {format_size(free)} in {folder} less a "
                                              f"{format_size(margin)} margin")


_LIBC = []


def release_free_memory() -> None:
    """Give the heap's free pages back to the OS (glibc ``malloc_trim``; elsewhere nothing).

    Between the parts of a groom: the command line keeps freed heap for speed (``cli.tune_memory``),
    and over dozens of parts its fragments added up to a third over the planned peak (66.7M hairs
    on the hand: 1.13 GiB against 804 MiB planned). One trim a part keeps every part's peak the
    first part's.
    """
    if not _LIBC:
        try:
            import ctypes

            _LIBC.append(ctypes.CDLL("libc.so.6").malloc_trim)
        except (OSError, AttributeError):
            _LIBC.append(None)
    if _LIBC[0] is not None:
        _LIBC[0](0)


def current_rss() -> int:
    """Resident bytes of this process now (``/proc/self/statm``; 0 where there is none)."""
    text = _read_text("/proc/self/statm")
    try:
        return int(text.split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, IndexError, ValueError, OSError):
        return 0


def memory_budget(max_memory=None, *, root: str | None = None, meminfo: str | None = None,
                  proc_cgroup: str | None = None, rss_now: int | None = None) -> Budget:
    """The budget of this process (see the module doc for the order of the sources).

    ``max_memory``: bytes (int) or a size string; ``root``: the cgroup root (default
    ``FERTILITY_CGROUP_ROOT`` or ``/sys/fs/cgroup``); ``meminfo``: the meminfo file;
    ``proc_cgroup``: the text of ``/proc/self/cgroup``; ``rss_now``: what this process holds
    (added to ``MemAvailable``, which does not count it).
    """
    if max_memory is not None:
        n = parse_size(max_memory) if isinstance(max_memory, str) else int(max_memory)
        return Budget(n, "--max-memory")
    limits = []
    limit, path = cgroup_limit(root, proc_cgroup)
    if limit is not None:
        limits.append((limit, f"container limit {format_size(limit)} ({path})"))
    avail = mem_available(meminfo)
    if avail is not None:
        held = current_rss() if rss_now is None else int(rss_now)
        limits.append((avail + held, f"memory available {format_size(avail + held)}"))
    if not limits:
        return Budget(1 << 62, "no limit found")
    value, source = min(limits)
    margin = max(int(MARGIN_SHARE * value), MARGIN_MIN)
    return Budget(max(value - margin, 0), f"{source} less a {format_size(margin)} margin")


# --------------------------------------------------------------------------------------------
# the estimate

# The coefficients: bytes per hair, per hair point and per triangle beyond what the process
# holds when it plans (the interpreter, the libraries, the open stage, the read skin and
# guides), counted from the arrays each stage keeps, then fitted to whole runs of the command
# (one malloc arena, freed heap kept: ``fertility_usd.process``): 0.3M-10M hairs x 6-32 points
# on 120k- and 1M-triangle skins and on the hand (4.4k triangles, 1M-20M hairs in 1-20 parts);
# ``benchmarks/bench_memory_plan.py`` prints the estimate against the measured peak. Fitted a
# little over (5-12% on the spheres, 5-11% under on the hand's many parts, whose hairs cost more
# a hair): a plan that fits is not refused by much and a run never peaks far beyond its plan.
#: per hair: roots (int64 id and triangle, float64 barycentrics), guide indices and weights,
#: root points and normals (float64), the layer content (face, fan triangle, face uv) and the
#: layer's own int32/float32 copies; the measure (~230-320 B) is below the sum of everything
#: made, because sampling's and the weights' scratch is freed before the fur is grown
PER_HAIR = 280
#: per hair point: float32 points and widths in the fur, the layer's Vt copies written in
#: place (no numpy copy between) and the proxy's tenth (measured: 25-30 B a point with the next)
PER_HAIR_POINT = 23
#: per triangle of the triangulated skin: the refined skin, its edge graph, the colouring and
#: the style mesh (what is left of them once built, and their peak while building; measured
#: ~145 B)
PER_TRIANGLE = 160
#: what a run loads after planning whatever its size: scipy (the plan is made before it is
#: imported), the writer, the validators
RUN_OVERHEAD = 32 * MiB
#: per point of a hair as the layer stores it, when that is longer than the fur (cubic fur in
#: the explicit form: root and tip repeated, C + 4 points): written straight into the layer's
#: buffer, so only the widths' and the proxy's share of it is extra
EXPANDED_PER_LAYER_POINT = 5
#: MeshStyle's largest temporary per hair point of a block: rotated guides, gathered offsets, sums
MESH_STYLE_BLOCK_PER_POINT = 48
#: hairs per MeshStyle block (gops.mesh_style); blocks in flight at once: the worker threads
MESH_STYLE_BLOCK = 16384


#: a shot's frames, per hair: the stored binding read back (ids, face, triangle, face uv, guides,
#: weights, rest normal and tangent), the rest frames (float64 3x3) and the evaluator's columns
SHOT_PER_HAIR = 300
#: per hair point as stored (explicit cubic fur: C + 4): the rest points in float64 while the
#: rest shapes are made (the largest temporary), the rest shapes (float32), one frame's points
#: and their layer copy (measured: 1M hairs x 6 and x 16 points, 0.96-1.02x)
SHOT_PER_HAIR_POINT = 80
#: per hair point of a fur layer of time samples, once: the layer read back, given its samples
#: and written again by USD (measured: 0.8-1.1 KB per point on 0.2M-1M hairs x 6 points)
TIME_SAMPLES_LAYER_PER_HAIR_POINT = 900
#: per hair point and frame of it: the frame's points, kept until the layer is written, and
#: their samples on the layer (measured: ~65 B)
TIME_SAMPLE_PER_HAIR_POINT = 65


def shot_terms(hairs: int, points_per_curve: int, triangles: int, time_samples: int = 0) -> dict:
    """The terms of one process evaluating a shot's frames from a stored binding (``farm``).

    ``time_samples``: frames kept in memory for one layer of time samples (0: one layer a frame).
    """
    H, C = int(hairs), int(points_per_curve)
    terms = {"skin": PER_TRIANGLE * int(triangles) // 2, "frame_hairs": SHOT_PER_HAIR * H,
             "frame_points": SHOT_PER_HAIR_POINT * H * C}
    if time_samples:
        terms["time_samples"] = (TIME_SAMPLES_LAYER_PER_HAIR_POINT + TIME_SAMPLE_PER_HAIR_POINT * int(time_samples)) * H * C
    return terms


#: a preview picture, per pixel: depth, hit, normal and colour buffers, fur sample sums
#: (measured: 172 B, 800x600 against 3000x3000 on the hand)
PER_PIXEL = 176


@dataclass
class GroomPlan:
    """One groom's estimate. ``hairs`` is ``density x area (x map mean)``, before bald islands."""

    name: str
    hairs: int
    points_per_curve: int
    triangles: int
    clump_centres: int = 0
    part_hairs: int | None = None     # hairs per part when the groom runs part by part
    layer_points: int | None = None   # points per hair on the layer, when more than points_per_curve
    terms: dict = field(default_factory=dict)

    @property
    def peak_bytes(self) -> int:
        return int(sum(self.terms.values()))

    @property
    def output_bytes(self) -> int:
        """The estimated bytes of this groom's fur on disk (:func:`layer_bytes`)."""
        return layer_bytes(self.hairs, self.layer_points or self.points_per_curve)

    def as_dict(self) -> dict:
        d = {"name": self.name, "hairs": int(self.hairs), "points_per_curve": int(self.points_per_curve),
             "triangles": int(self.triangles), "estimated_peak_bytes": self.peak_bytes,
             "estimated_output_bytes": self.output_bytes,
             "terms": {k: int(v) for k, v in self.terms.items()}}
        if self.clump_centres:
            d["clump_centres"] = int(self.clump_centres)
        if self.part_hairs:
            d["part_hairs"] = int(self.part_hairs)
        return d


def expected_hairs(area: float, density: float, map_mean: float = 1.0) -> int:
    """``density x area x map_mean``, rounded (what ``core.sampling`` places, to a few hairs)."""
    e = float(density) * float(area) * float(map_mean)
    if not math.isfinite(e):
        return 1 << 62
    return int(min(round(e), 1 << 62))


def plan_groom(name: str, *, hairs: int, points_per_curve: int, triangles: int, gops=(), area: float = 0.0,
               threads: int = 2, part_hairs: int | None = None, skin_shared: bool = False,
               layer_points: int | None = None) -> GroomPlan:
    """The estimated bytes of one groom over what the process holds when the skin is read.

    Parameters
    ----------
    hairs, points_per_curve, triangles : the groom's ``H``, ``C`` and ``T``.
    gops : ``[(name, params)]`` the chain; Clump adds its centres (``density x area``).
    area : skin area (for the Clump centres).
    threads : blocks MeshStyle works on at once.
    part_hairs : hairs per part when bind/grow/write run part by part: the per-hair terms then
        count one part, not the groom.
    skin_shared : an earlier groom of the run has the same skin and guides (one style mesh).
    layer_points : points per hair on the layer when more than ``points_per_curve`` (cubic
        fur in the explicit form: ``C + 4``).
    """
    H, C, T = int(hairs), max(int(points_per_curve), 1), int(triangles)
    Hp = min(H, int(part_hairs)) if part_hairs else H
    terms = {
        "skin_and_style_mesh": 0 if skin_shared else PER_TRIANGLE * T,
        "hairs": PER_HAIR * Hp,
        "hair_points": PER_HAIR_POINT * Hp * C,
        "mesh_style_blocks": MESH_STYLE_BLOCK_PER_POINT * C * min(Hp, MESH_STYLE_BLOCK * max(int(threads), 1)),
    }
    if layer_points and int(layer_points) > C:
        terms["expanded_layer_points"] = EXPANDED_PER_LAYER_POINT * Hp * int(layer_points)
    centres = 0
    for gop, params in gops:
        if gop != "Clump":
            continue
        d = (params or {}).get("density", 50.0)
        try:
            centres_here = expected_hairs(area, float(d))
        except (TypeError, ValueError):  # a painted map: at most one centre per skin vertex
            centres_here = T
        centres_here = min(centres_here, T)  # one centre per vertex after dedup (~T/2 vertices)
        centres = max(centres, centres_here)
        # membership (ids, distances, labels per hair and per centre), the centre hairs' points
        terms["clump"] = max(terms.get("clump", 0), 56 * Hp + 64 * centres_here + 12 * C * min(centres_here, Hp))
    return GroomPlan(name=name, hairs=H, points_per_curve=C, triangles=T, clump_centres=centres,
                     part_hairs=part_hairs, terms=terms,
                     layer_points=int(layer_points) if layer_points and int(layer_points) > C else None)


@dataclass
class RunPlan:
    """The plan of a run: its grooms, what the process held when it planned, and the budget."""

    grooms: list
    held_bytes: int
    budget: Budget | None = None
    what: str = "groom"
    extra: dict = field(default_factory=dict)   # other terms of the run (frames, workers), name -> bytes
    workers: int = 1                              # processes of this plan at once on this machine
    output_budget: Budget | None = None           # disk for the layers (None: not planned)

    @property
    def peak_bytes(self) -> int:
        # grooms of one run are held together until the layer is written
        per_process = (self.held_bytes + RUN_OVERHEAD + sum(g.peak_bytes for g in self.grooms)
                       + sum(self.extra.values()))
        return int(per_process * max(self.workers, 1))

    @property
    def fits(self) -> bool:
        """Memory and, where planned, the disk."""
        return self.fits_memory and self.fits_output

    @property
    def fits_memory(self) -> bool:
        return self.budget is None or self.peak_bytes <= self.budget.bytes

    @property
    def output_bytes(self) -> int:
        return int(sum(g.output_bytes for g in self.grooms))

    @property
    def fits_output(self) -> bool:
        return self.output_budget is None or self.output_bytes <= self.output_budget.bytes

    def as_dict(self) -> dict:
        d = {"hairs": int(sum(g.hairs for g in self.grooms)),
             "points_per_curve": max((int(g.points_per_curve) for g in self.grooms), default=0),
             "estimated_peak_bytes": self.peak_bytes, "held_bytes": int(self.held_bytes),
             "budget": None if self.budget is None else self.budget.as_dict(), "fits": self.fits,
             "grooms": [g.as_dict() for g in self.grooms]}
        if self.output_budget is not None:
            d["estimated_output_bytes"] = self.output_bytes
            d["output_budget"] = self.output_budget.as_dict()
            d["fits_memory"], d["fits_output"] = self.fits_memory, self.fits_output
        if self.extra:
            d["extra"] = {k: int(v) for k, v in self.extra.items()}
        if self.workers > 1:
            d["workers"] = int(self.workers)
        return d

    def summary(self) -> str:
        """One line: hairs, points, estimated peak, budget."""
        hairs = sum(g.hairs for g in self.grooms)
        C = max((g.points_per_curve for g in self.grooms), default=0)
        b = "no budget" if self.budget is None else f"budget {format_size(self.budget.bytes)} ({self.budget.source})"
        w = f" over {self.workers} worker processes" if self.workers > 1 else ""
        out = ""
        if self.output_budget is not None:
            out = (f"; fur on disk ~{format_size(self.output_bytes)}, room {format_size(self.output_budget.bytes)} "
                   f"({self.output_budget.source})")
        return (f"plan: {hairs} hairs x {C} points per hair, estimated peak {format_size(self.peak_bytes)}{w}; {b}"
                + out)

    def output_refusal(self) -> str:
        """The one-line message of a plan whose layers would not fit their disk budget."""
        hairs = sum(g.hairs for g in self.grooms)
        C = max((g.points_per_curve for g in self.grooms), default=0)
        b = self.output_budget
        scale = b.bytes / max(self.output_bytes, 1)
        advice = f"lower --density to {scale:.2g}x or less" if scale > 0 else "lower --density"
        return (f"output plan: {hairs} hairs x {C} points per hair make an estimated {format_size(self.output_bytes)} "
                f"of fur layers, over the {format_size(b.bytes)} they may take ({b.source}); {advice} or --cvs, "
                f"write where there is more room, or raise --max-output")

    def refusal(self) -> str:
        """The one-line message of a plan over its budget: the sizes, and what to change."""
        big = max(self.grooms, key=lambda g: g.peak_bytes) if self.grooms else None
        hairs = sum(g.hairs for g in self.grooms)
        C = max((g.points_per_curve for g in self.grooms), default=0)
        budget = self.budget.bytes if self.budget else 0
        est = self.peak_bytes
        advice = []
        w = max(self.workers, 1)
        extra = sum(self.extra.values())
        base = self.held_bytes + RUN_OVERHEAD
        if extra > 0.5 * (est / w - base) and "picture" in self.extra:
            advice.append("lower --size")
        elif budget / w <= base:
            advice.append(f"the process already holds {format_size(self.held_bytes)} before any hair")
        elif big is not None and big.hairs:
            room = budget / w - base - extra
            fixed = sum(g.terms.get("skin_and_style_mesh", 0) + g.terms.get("skin", 0) for g in self.grooms)
            variable = max(est / w - base - extra - fixed, 1)
            scale = max(room - fixed, 0) / variable   # the hair terms scale with the hairs
            point_terms = sum(g.terms.get(k, 0) for g in self.grooms
                              for k in ("hair_points", "mesh_style_blocks", "expanded_layer_points", "frame_points",
                                        "time_samples"))
            if point_terms > 0.5 * variable and C > 16:
                other = variable - point_terms
                c_fit = int(C * max(room - fixed - other, 0) / point_terms)
                advice.append(f"lower --cvs to {c_fit} or less (now {C})" if c_fit >= 2 else f"lower --cvs (now {C})")
            advice.append(f"lower --density to {scale:.2g}x or less" if scale > 0 else "lower --density")
        if any("time_samples" in g.terms for g in self.grooms):
            advice.append("write one layer a frame (--per-frame-layers DIR: far less memory than time samples)")
        if w > 1:
            advice.append(f"use fewer workers (now {w})")
        advice.append("or raise --max-memory")
        where = f" ({self.what})" if self.what else ""
        return (f"memory plan{where}: {hairs} hairs x {C} points per hair need an estimated "
                f"{est / GiB:.2f} GiB, over the budget of {budget / GiB:.2f} GiB ({self.budget.source}); "
                + ", ".join(advice))

    def check(self) -> None:
        """Raise :class:`~fertility_usd.errors.MemoryBudgetError` when the plan is over budget."""
        if not self.fits_memory:
            from fertility_usd.errors import MemoryBudgetError

            raise MemoryBudgetError(self.refusal(), plan=self)
        if not self.fits_output:
            from fertility_usd.errors import OutputError

            raise OutputError(self.output_refusal())


def out_of_memory(stage: str, detail: str = "") -> "Exception":
    """The error for an allocation that failed anyway (the plan was too low, or memory went
    to a neighbour meanwhile): one line naming the stage."""
    from fertility_usd.errors import MemoryBudgetError

    more = f" ({detail})" if detail else ""
    return MemoryBudgetError(f"out of memory while {stage}{more}; nothing was written; lower --density or --cvs, "
                             f"or run where more memory is free")


@contextmanager
def memory_errors(stage: str, run_plan: "RunPlan | None" = None):
    """A ``MemoryError`` inside becomes one ``MemoryBudgetError`` line naming ``stage`` (exit 2).

    The failed stage's arrays are released as the exception leaves it (the error keeps no
    frames), and the writers remove their temporary files on the way out: nothing is left.
    """
    try:
        yield
    except MemoryError:
        detail = ""
        if run_plan is not None and run_plan.grooms:
            detail = (f"{sum(g.hairs for g in run_plan.grooms)} hairs x "
                      f"{max(g.points_per_curve for g in run_plan.grooms)} points per hair, "
                      f"estimated {format_size(run_plan.peak_bytes)}")
        raise out_of_memory(stage, detail) from None
