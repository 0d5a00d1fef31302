"""Shots on a farm: frame ranges, per-frame layers, chunks, the assemble step, dask.

    fertility-usd groom shot.usda -o fur.usdc --frames 1001-1024                 # time samples
    fertility-usd groom shot.usda -o cache.usda --frames 1001-1100 --per-frame-layers cache/
    fertility-usd groom shot.usda -o cache.usda --frames 1001-1100 --per-frame-layers cache/ --chunk 3/10
    fertility-usd assemble cache/ -o cache.usda
    fertility-usd groom shot.usda -o cache.usda --frames 1001-1100 --per-frame-layers cache/ --workers 4

The groom is bound once at the rest time (``--rest-time``; default: the stage's
``startTimeCode``, else the first frame; a skin bound to a skeleton is bound at its bind pose
unless ``--rest-time`` is given, and skinned every frame by UsdSkel) and stored (``DIR/bind.usdc``, see ``usd.clips``);
every frame is then evaluated from the stored binding (``animate.FrameEvaluator``). A chunk that
finds no binding in ``DIR`` computes it (every chunk computes the same bytes, and files are
replaced atomically under unique temporary names, so concurrent chunks are safe). A chunk or a
dask task writes its frames only; the stitch layer is written by ``assemble`` (or by the serial
run, or by a chunk that finds every frame present when it ends).

Chunks: ``--chunk I/N`` runs the I-th (0-based) of N contiguous slices of the frame list;
``--chunk N`` takes I from the scheduler's environment (:data:`INDEX_VARIABLES`). A retried chunk
rewrites the same bytes.
"""

from __future__ import annotations

import os
import re
import socket
import sys
import time as _time
import uuid
from dataclasses import dataclass, field

import numpy as np

from fertility_usd.core.curves import pin_ends
from fertility_usd.errors import InputError, MemoryBudgetError, OutputError, UsageError
from fertility_usd.plan import memory_errors

#: environment variables holding a job array index (0-based), first found wins
INDEX_VARIABLES = ("FERTILITY_CHUNK_INDEX", "JOB_COMPLETION_INDEX", "AWS_BATCH_JOB_ARRAY_INDEX",
                   "CLOUD_RUN_TASK_INDEX", "SLURM_ARRAY_TASK_ID")

_PART = re.compile(r"^\s*(-?\d+)(?:\s*-\s*(-?\d+)(?:\s*[:x]\s*(\d+))?)?\s*$")


def parse_frames(spec) -> list[int]:
    """``"1001-1100"``, ``"1001-1100:2"`` (step), ``"1001"``, or comma-separated parts: sorted frames."""
    if isinstance(spec, (list, tuple)):
        frames = [int(f) for f in spec]
    else:
        frames = []
        for part in str(spec).split(","):
            m = _PART.match(part)
            if not m:
                raise UsageError(f"--frames: cannot read {part.strip()!r}; use FIRST-LAST[:STEP], e.g. 1001-1100:2")
            a = int(m.group(1))
            b = int(m.group(2)) if m.group(2) is not None else a
            step = int(m.group(3)) if m.group(3) else 1
            if step < 1 or b < a:
                raise UsageError(f"--frames: {part.strip()!r} is empty (last < first or step < 1)")
            frames.extend(range(a, b + 1, step))
    frames = sorted(set(frames))
    if not frames:
        raise UsageError("--frames: no frame")
    return frames


def parse_chunk(spec, environ=None) -> tuple[int, int]:
    """``"I/N"`` -> ``(I, N)``; ``"N"`` -> the index from the scheduler's environment."""
    environ = os.environ if environ is None else environ
    s = str(spec).strip()
    if "/" in s:
        i_s, n_s = s.split("/", 1)
    else:
        n_s = s
        i_s = next((environ[v] for v in INDEX_VARIABLES if environ.get(v, "").strip()), None)
        if i_s is None:
            raise UsageError(f"--chunk {s}: no chunk index given and none of {', '.join(INDEX_VARIABLES)} is set "
                             f"(use --chunk I/{s})")
    try:
        i, n = int(i_s), int(n_s)
    except ValueError:
        raise UsageError(f"--chunk: {spec!r} is not I/N (e.g. 2/10) or N") from None
    if n < 1 or not 0 <= i < n:
        raise UsageError(f"--chunk: index {i} is not in 0..{n - 1} (chunks are numbered from 0)")
    return i, n


def default_frames(input, skin=None, guides=None) -> list[int]:
    """The frames of ``--frames`` given alone: the stage's ``startTimeCode``-``endTimeCode`` when
    authored, else the range of the skeleton animation posing the groomed skins."""
    from fertility_usd import pipeline
    from fertility_usd.usd import skel
    from fertility_usd.usd.stage import open_stage

    stage, _ = open_stage(input)
    if stage.HasAuthoredMetadata("startTimeCode") and stage.HasAuthoredMetadata("endTimeCode"):
        a, b = stage.GetStartTimeCode(), stage.GetEndTimeCode()
        what = "the stage's startTimeCode-endTimeCode"
    else:
        requests = pipeline._requests(stage, skin, guides, _overrides({}))
        span = skel.animation_range(stage, sorted({r.skin for r in requests}))
        if span is None:
            raise UsageError(f"--frames: {input} authors no startTimeCode/endTimeCode and its skins have no "
                             f"skeleton animation; give the frames (FIRST-LAST)")
        a, b = span
        what = "the skeleton animation's range"
    first, last = int(np.ceil(a - 1e-9)), int(np.floor(b + 1e-9))
    if last < first:
        raise UsageError(f"--frames: {what} ({a:g}-{b:g}) holds no whole frame")
    print(f"fertility-usd: --frames: {first}-{last} ({what})", file=sys.stderr, flush=True)
    return list(range(first, last + 1))


def chunk_frames(frames: list[int], index: int, count: int) -> list[int]:
    """The ``index``-th of ``count`` contiguous, nearly equal slices of ``frames``."""
    n = len(frames)
    return frames[(index * n) // count:((index + 1) * n) // count]


@dataclass(frozen=True)
class ShotJob:
    """Everything a process needs to evaluate frames of a shot (picklable, for dask workers)."""

    input: str                      # absolute path of the shot
    frames: tuple                   # every frame of the shot (ints)
    folder: str | None = None       # per-frame layers (absolute), or None: time samples in the output
    output: str | None = None       # absolute path of the fur layer / the stitch layer
    rest_time: float | None = None
    groom: dict = field(default_factory=dict)   # groom() overrides: skin, guides, density, seed, ...
    quiet: bool = False
    #: skins (and guides) bound to a skeleton are bound at their bind pose, unskinned (no
    #: --rest-time given); else skinned at the rest time
    bind_pose: bool = True
    max_memory: int | None = None   # bytes a process of this shot may use (None: its machine's budget)

    @property
    def bind_path(self) -> str:
        from fertility_usd.usd.clips import BIND_NAME
        return os.path.join(self.folder, BIND_NAME) if self.folder else self.output

    def key(self) -> dict:
        """The settings a stored binding must have been made with (JSON-friendly)."""
        g = {k: (list(v) if isinstance(v, tuple) else v) for k, v in sorted(self.groom.items()) if v is not None}
        return {"frames": [int(f) for f in self.frames],
                "restTime": None if self.rest_time is None else float(self.rest_time),
                "bindPose": bool(self.bind_pose),
                "settings": repr(sorted(g.items()))}


def _log(job, msg):
    if not job.quiet:
        print(f"fertility-usd: {msg}", file=sys.stderr, flush=True)


def _token() -> str:
    return f"{socket.gethostname()}-{os.getpid()}-{uuid.uuid4().hex[:8]}"


# --------------------------------------------------------------------------------------------
# the binding


def _rest_time(stage, rest_time, frames):
    if rest_time is not None:
        return float(rest_time)
    if stage.HasAuthoredMetadata("startTimeCode"):
        return float(stage.GetStartTimeCode())
    return float(frames[0])


def _write_binding(job: ShotJob, target: str) -> None:
    """Groom at rest into a private file beside ``target``, add the rest frames, move it in place."""
    from fertility_usd import pipeline
    from fertility_usd.core.skin import triangulate
    from fertility_usd.usd import clips, read

    from fertility_usd.usd.write import parts_folder_for

    folder = os.path.dirname(target)
    tmp = os.path.join(folder, f".bind-{_token()}.usdc")
    groom_kw = {k: v for k, v in job.groom.items() if v is not None}
    try:
        # the parts go straight to the binding's own parts folder (the temporary fur layer and
        # the binding are in one folder: the payload paths hold for both)
        report = pipeline.groom(job.input, tmp, time=job.rest_time, quiet=True, rest_primvar=True,
                                parts_folder=parts_folder_for(target), bind_pose=job.bind_pose,
                                max_memory=job.max_memory, **groom_kw)
        for rep in report["grooms"]:
            _log(job, f"bound {rep['name']}: {rep['fur']['count']} hairs x {rep['fur']['points_per_curve']} points "
                      f"on {rep['skin']['path']} at rest (time {job.rest_time:g})")
        info, stored = clips.read_binding(tmp)
        from fertility_usd.usd.stage import open_stage
        from fertility_usd import animate
        stage, _ = open_stage(job.input)
        frames, p2w_rest, skins = {}, {}, {}
        for g in stored:
            if g.skin_path not in skins:  # the parts of a groom share their skin
                src = read.read_skin(stage, g.skin_path, job.rest_time, rest_primvar=True, bind_pose=job.bind_pose)
                skins[g.skin_path] = (src, triangulate(src.points, src.face_counts, src.face_indices, src.hole_indices,
                                                       left_handed=src.world_left_handed, name=src.prim_path))
            src, skin = skins[g.skin_path]
            # rest frames from the stored (float32) locations: the same inputs every frame uses
            tri = animate.triangles_of(skin, g.surface_face, g.surface_triangle)
            bary = animate.face_uv_to_bary(g.surface_bary, skin.left_handed)
            _, F = animate.root_frames(skin.points, skin.triangles,
                                       animate.vertex_normals(skin.points, skin.triangles), tri, bary)
            frames[g.fur_path] = (F[:, 2], F[:, 0])
            p2w_rest[g.groom_path or g.fur_path] = [float(x) for x in np.asarray(src.parent_to_world).reshape(-1)]
        shot = dict(job.key(), parentToWorldAtRest=p2w_rest)
        clips.add_binding(tmp, target, frames, shot)
    finally:
        for p in (tmp, tmp[:-len(".usdc")] + ".entry.usda"):
            if os.path.exists(p) and os.path.abspath(p) != os.path.abspath(target):
                os.unlink(p)


def ensure_binding(job: ShotJob) -> str:
    """``DIR/bind.usdc``, computed if missing; refuses one made with other settings."""
    from fertility_usd.usd import clips

    path = job.bind_path
    if os.path.exists(path):
        info, _ = clips.read_binding(path)
        shot = info.get("shot") or {}
        want = job.key()
        have = {k: shot.get(k) for k in want}
        have["frames"] = [int(f) for f in (have["frames"] or [])]
        if have != want:
            diff = [k for k in want if have.get(k) != want[k]]
            raise OutputError(f"{path} was bound for other settings ({', '.join(diff)} differ); "
                              f"use a new --per-frame-layers folder or delete it")
        _log(job, f"reusing the binding {path}")
        return path
    _log(job, f"binding the groom at rest (time {job.rest_time:g}) into {path}")
    _write_binding(job, path)
    return path


# --------------------------------------------------------------------------------------------
# evaluating frames


@dataclass(eq=False)
class _Groom:
    """One part of a groom, ready for per-frame evaluation."""

    fur_path: str
    skin_path: str
    evaluator: object
    widths: object
    rest_frames: np.ndarray            # (H, 3, 3) stored rest frames
    groom_path: str = ""
    proxy_path: str | None = None      # on the groom's first part
    proxy_rows: np.ndarray | None = None
    proxy_widths: object = None
    phantoms: int = 0                  # phantom points per hair end in the layer's curve form
    reblend: object = None             # _Reblend of the groom when its guides are time-sampled


@dataclass(eq=False)
class _Reblend:
    """What re-blends a groom's time-sampled guides every frame: its setup and part bindings."""

    setup: object                      # pipeline.GroomSetup
    bindings: list                     # pipeline.Binding per part
    guide_frames: object
    guide_paths: tuple


@dataclass(eq=False)
class LoadedShot:
    job: ShotJob
    stage: object
    grooms: list                       # _Groom per part, the parts of a groom together and in order
    metadata: dict
    posers: dict = field(default_factory=dict)   # skin path -> clips.SkinPoser (UsdSkel cache built once)

    def evaluate(self, frame: float) -> list:
        """``[(fur path, points (H*C, 3) float32 parent space, widths)]`` at ``frame``: every part,
        then its groom's proxy (the proxy's hairs of every part, in part order)."""
        from fertility_usd import pipeline
        from fertility_usd.usd import read

        out = []
        by_groom: dict = {}
        for g in self.grooms:
            by_groom.setdefault(g.groom_path or g.fur_path, []).append(g)
        for parts in by_groom.values():
            poser = self.posers.get(parts[0].skin_path)
            if poser is None:
                from fertility_usd.usd import clips
                poser = self.posers[parts[0].skin_path] = clips.SkinPoser(self.stage, parts[0].skin_path)
            pts, p2w = poser(frame)
            grown = None
            rb = parts[0].reblend
            if rb is not None:
                gsrc = read.read_guides(self.stage, list(rb.guide_paths), frame)
                rest_guides = rb.guide_frames.to_rest(gsrc.points, gsrc.counts, pts)
                grown = pipeline.grow_parts(rb.setup, guide_points=rest_guides, bindings=rb.bindings)
            proxy = []
            for g in parts:
                local = None
                if grown is not None:
                    _, _, fur = next(grown)
                    d = fur.points - fur.points[:, :1, :]
                    local = np.matmul(d, np.transpose(g.rest_frames, (0, 2, 1))).astype(np.float32)
                    del fur, d
                hairs = g.evaluator.evaluate(pts, p2w, local=local)
                if g.phantoms:  # the frame's points in the binding's curve form
                    hairs = pin_ends(hairs, g.phantoms)
                out.append((g.fur_path, hairs.reshape(-1, 3), g.widths))
                if g.proxy_rows is not None and g.proxy_rows.size:
                    proxy.append(hairs[g.proxy_rows])
            head = parts[0]
            if head.proxy_path and proxy:
                out.append((head.proxy_path, np.concatenate(proxy).reshape(-1, 3), head.proxy_widths))
        return out


def clips_pose(stage, skin_path, frame):
    from fertility_usd.usd import clips

    return clips.skin_pose(stage, skin_path, frame)


def frames_plan(grooms, *, held_bytes, budget, time_samples=0, workers=1, what="evaluating frames"):
    """The plan of a process (or ``workers`` processes) evaluating frames of these grooms.

    ``grooms``: ``[(name, hairs, points per hair, triangles)]``.
    """
    from fertility_usd import plan

    plans = [plan.GroomPlan(name=n, hairs=h, points_per_curve=c, triangles=t,
                            terms=plan.shot_terms(h, c, t, time_samples)) for n, h, c, t in grooms]
    return plan.RunPlan(plans, held_bytes=held_bytes, budget=budget, what=what, workers=workers)


def plan_shot(job: ShotJob, *, time_samples=0, workers=1):
    """``(binding plan, frames plan)`` of ``job``, before any work: the groom at rest (one
    process) and the frames (each of ``workers`` processes), from the skin and guides alone."""
    from fertility_usd import pipeline
    from fertility_usd.usd.stage import open_stage

    stage, _ = open_stage(job.input)
    reqs = pipeline._requests(stage, job.groom.get("skin"), job.groom.get("guides"), _overrides(job.groom))
    for r in reqs:
        pipeline._validate_request(r)
    bind = pipeline.plan_run(stage, reqs, time=job.rest_time, rest_primvar=True, shared={},
                             max_memory=job.max_memory, what="binding the shot at rest", bind_pose=job.bind_pose)
    # the frames carry the hairs as the binding stores them (explicit cubic fur: C + 4 points)
    frames = frames_plan([(g.name, g.hairs, g.layer_points or g.points_per_curve, g.triangles) for g in bind.grooms],
                         held_bytes=bind.held_bytes, budget=bind.budget, time_samples=time_samples,
                         workers=workers,
                         what=f"frames, {workers} worker processes" if workers > 1 else "evaluating frames")
    return bind, frames


def load_shot(job: ShotJob, *, check_memory=True) -> LoadedShot:
    """Open the shot and the stored binding; prepare every groom for per-frame evaluation.

    ``check_memory``: refuse (``MemoryBudgetError``) when this process's budget cannot hold the
    frames of the stored hairs (a dask worker checks on its own machine); the serial run, which
    planned the whole shot before binding it, skips it.
    """
    from fertility_usd import animate, pipeline, plan
    from fertility_usd.core.skin import triangulate
    from fertility_usd.usd import clips, read
    from fertility_usd.usd.stage import open_stage

    info, stored = clips.read_binding(job.bind_path)
    shot = info.get("shot") or {}
    if check_memory:
        frames_plan([(g.fur_path, g.points.shape[0], g.points.shape[1], 0) for g in stored],
                    held_bytes=plan.current_rss(), budget=plan.memory_budget(job.max_memory),
                    what=f"evaluating frames on {socket.gethostname()}").check()
    stage, _ = open_stage(job.input)
    requests = None
    grooms = []
    skins = {}
    reblends = {}
    for g in stored:
        if g.rest_normal is None:
            raise InputError(f"{job.bind_path}: {g.fur_path} has no rest frames (not a shot binding)")
        if g.skin_path not in skins:  # the parts of a groom share their skin
            src = read.read_skin(stage, g.skin_path, job.rest_time, rest_primvar=True, bind_pose=job.bind_pose)
            skins[g.skin_path] = triangulate(src.points, src.face_counts, src.face_indices, src.hole_indices,
                                             left_handed=src.world_left_handed, name=src.prim_path)
        skin = skins[g.skin_path]
        tri = animate.triangles_of(skin, g.surface_face, g.surface_triangle)
        bary = animate.face_uv_to_bary(g.surface_bary, skin.left_handed)
        n = g.rest_normal.astype(np.float64)
        t = g.rest_tangent.astype(np.float64)
        F = np.stack([t, np.cross(n, t), n], axis=1)
        p2w_all = shot.get("parentToWorldAtRest", {})
        p2w = np.asarray(p2w_all.get(g.fur_path, p2w_all.get(g.groom_path, np.eye(4).reshape(-1))),
                         np.float64).reshape(4, 4)
        rest = g.points.astype(np.float64).reshape(-1, 3) @ p2w[:3, :3] + p2w[3, :3]
        ev = animate.FrameEvaluator.from_rest(skin, tri, bary, rest.reshape(g.points.shape), F)
        item = _Groom(g.fur_path, g.skin_path, ev, g.widths, F, groom_path=g.groom_path, proxy_path=g.proxy_path,
                      proxy_rows=g.proxy_rows, proxy_widths=g.proxy_widths, phantoms=g.phantoms)
        # time-sampled guides: the full binding, to re-blend them every frame
        if requests is None:
            requests = pipeline._requests(stage, job.groom.get("skin"), job.groom.get("guides"),
                                          _overrides(job.groom))
        key = g.groom_path or g.fur_path
        if key not in reblends:
            req = next((r for r in requests
                        if f"{r.skin.rsplit('/', 1)[0] or ''}/{r.name}".replace("//", "/") == key), None)
            reblends[key] = None
            if req is not None and clips.points_time_sampled(stage, req.guides):
                setup = pipeline.bind_setup(stage, req, time=job.rest_time, rest_primvar=True,
                                            hairs_per_part=job.groom.get("hairs_per_part"), bind_pose=job.bind_pose)
                bindings = [pipeline.bind_part(setup, p) for p in range(setup.n_parts)]
                reblends[key] = _Reblend(setup=setup, bindings=bindings,
                                         guide_frames=animate.GuideFrames.from_style(setup.skin, setup.style),
                                         guide_paths=tuple(req.guides))
        rb = reblends[key]
        if rb is not None:
            k = sum(1 for x in grooms if (x.groom_path or x.fur_path) == key)
            if k >= len(rb.bindings) or not np.array_equal(rb.bindings[k].roots.ids.astype(np.int32), g.ids):
                raise InputError(f"{g.fur_path}: re-binding at rest gave other hairs than {job.bind_path}")
            item.reblend = rb
        grooms.append(item)
    md = clips.layer_metadata(job.bind_path)
    return LoadedShot(job=job, stage=stage, grooms=grooms, metadata=md)


def _overrides(g: dict) -> dict:
    return {"density": None if g.get("density") is None else float(g["density"]),
            "seed": None if g.get("seed") is None else int(g["seed"]),
            "points_per_curve": None if g.get("cvs") is None else int(g["cvs"]),
            "curve_type": g.get("curve_type"), "curve_form": g.get("curve_form"), "islands": g.get("islands"),
            "method": g.get("method")}


_LOADED: dict = {}


def _loaded(job: ShotJob) -> LoadedShot:
    """One loaded shot per process and binding file (dask workers evaluate many frames)."""
    st = os.stat(job.bind_path)
    key = (repr(job), st.st_mtime_ns, st.st_size)
    if key not in _LOADED:
        _LOADED.clear()
        _LOADED[key] = load_shot(job)
    return _LOADED[key]


def write_frame(job: ShotJob, frame: int, shot: LoadedShot | None = None) -> str:
    """Evaluate ``frame`` and write ``DIR/frame.<frame>.usdc``; returns its path."""
    from fertility_usd.usd import clips

    shot = shot or _loaded(job)
    path = os.path.join(job.folder, clips.frame_name(frame))
    clips.write_frame_layer(path, frame, shot.evaluate(float(frame)), shot.metadata)
    return path


def frame_task(job: ShotJob, frame: int) -> str:
    """The dask task: one frame (the shot is loaded once per worker process)."""
    return write_frame(job, frame)


# --------------------------------------------------------------------------------------------
# assemble


def missing_frames(folder, frames, fur_paths) -> list[tuple[int, str]]:
    from fertility_usd.usd import clips
    out = []
    for f in frames:
        why = clips.check_frame_layer(os.path.join(folder, clips.frame_name(f)), f, fur_paths)
        if why:
            out.append((int(f), why))
    return out


def assemble(folder, output, *, quiet=False) -> dict:
    """Write the stitch layer ``output`` over the per-frame layers in ``folder``.

    Raises ``OutputError`` (exit 2) naming every missing or unusable frame.
    """
    from fertility_usd.usd import clips, write

    folder = os.path.abspath(os.fspath(folder))
    bind = os.path.join(folder, clips.BIND_NAME)
    if not os.path.isfile(bind):
        raise InputError(f"{folder}: no {clips.BIND_NAME} here (run the groom with --per-frame-layers {folder} first)")
    out, _ = write.check_output_path(output)
    info, stored = clips.read_binding(bind)
    frames = [int(f) for f in (info.get("shot") or {}).get("frames") or []]
    if not frames:
        raise InputError(f"{bind}: records no frame list (not a shot binding)")
    fur_paths = [p for g in stored for p in g.clip_paths]
    missing = missing_frames(folder, frames, fur_paths)
    if missing:
        listed = ", ".join(f"{f} ({why})" if why != "missing" else str(f) for f, why in missing[:20])
        more = f" and {len(missing) - 20} more" if len(missing) > 20 else ""
        raise OutputError(f"{folder}: {len(missing)} of {len(frames)} frame(s) not written yet: {listed}{more}")
    input_asset = None
    if info.get("input"):
        input_abs = os.path.normpath(os.path.join(folder, str(info["input"])))
        input_asset = clips.relative_asset(input_abs, os.path.dirname(out))
    paths = [os.path.join(folder, clips.frame_name(f)) for f in frames]
    clips.write_clip_cache(out, bind, frames, paths, fur_paths, input_asset)
    if not quiet:
        print(f"fertility-usd: assembled {len(frames)} frames ({frames[0]}-{frames[-1]}) into {out}",
              file=sys.stderr, flush=True)
    return {"output": out, "frames": frames, "bind": bind}


# --------------------------------------------------------------------------------------------
# the shot


def run_shot(input, output, *, frames, rest_time=None, per_frame_layers=None, chunk=None, dask_address=None,
             workers=None, quiet=False, retries=2, max_memory=None, max_output=None, **groom) -> dict:
    """Bind once at rest, then write ``frames`` (see the module docstring). Returns a summary.

    ``max_memory``: bytes each process may use (see ``pipeline.groom``); the shot is planned
    before the binding: the groom at rest, then the frames (times ``workers`` local processes).
    ``max_output``: what the binding and the frames this run writes may take on disk (default:
    the free space where they go, less a margin; ``plan.output_budget``).
    """
    from fertility_usd import plan as plan_mod
    from fertility_usd.usd import clips, write
    from fertility_usd.usd.stage import open_stage

    t0 = _time.perf_counter()
    if not isinstance(input, (str, os.PathLike)):
        raise UsageError("a shot needs its input as a file path")
    input = os.path.abspath(os.fspath(input))
    if frames is None or str(frames).strip() == "":
        frame_list = default_frames(input, groom.get("skin"), groom.get("guides"))
    else:
        frame_list = parse_frames(frames)
    distributed = dask_address is not None or workers is not None
    if per_frame_layers is None and (chunk is not None or distributed):
        raise UsageError("--chunk, --dask and --workers need --per-frame-layers DIR (a folder every worker can reach)")
    if chunk is not None and distributed:
        raise UsageError("use either --chunk (a farm job array) or --dask/--workers, not both")
    if workers is not None and int(workers) < 1:
        raise UsageError(f"--workers must be >= 1; got {workers}")
    out, _ = write.check_output_path(output, input)
    stage, _ = open_stage(input)
    rest = _rest_time(stage, rest_time, frame_list)
    del stage
    folder = None
    if per_frame_layers is not None:
        folder = os.path.abspath(os.fspath(per_frame_layers))
        if not os.path.isdir(folder) and not os.path.isdir(os.path.dirname(folder)):
            raise OutputError(f"--per-frame-layers: {os.path.dirname(folder)} does not exist")
    job = ShotJob(input=input, frames=tuple(frame_list), folder=folder, output=out, rest_time=rest,
                  groom=dict(groom), quiet=quiet, bind_pose=rest_time is None,
                  max_memory=max_memory)
    # the plan before any work: the binding at rest, then the frames in this process (or in
    # each local worker process, all on this machine); a remote dask worker checks its own
    local_workers = int(workers) if workers is not None and dask_address is None else 1
    bind_plan, frame_plan = plan_shot(job, time_samples=len(frame_list) if folder is None else 0,
                                      workers=local_workers)
    bind_plan.check()
    frame_plan.check()
    n_out = len(frame_list)
    if chunk is not None:   # a chunk writes its own frames
        n_out = len(chunk_frames(frame_list, *parse_chunk(chunk)))
    disk = folder if folder is not None and os.path.isdir(folder) else (os.path.dirname(folder) if folder else
                                                                        os.path.dirname(out))
    need = plan_mod.check_shot_output(bind_plan, n_out, plan_mod.output_budget(max_output, disk))
    _log(job, f"plan of the shot's layers: ~{plan_mod.format_size(need)} on disk for the binding and {n_out} frame(s)")
    _log(job, bind_plan.summary().replace("plan:", "plan of the binding:", 1))
    _log(job, frame_plan.summary().replace("plan:", "plan of the frames:", 1))
    if folder is not None:
        os.makedirs(folder, exist_ok=True)  # once the plan fits: a refused shot leaves nothing

    if folder is None:  # time samples on the fur layer itself
        _log(job, f"binding at rest (time {rest:g}), then {len(frame_list)} frame(s) as time samples in {out}")
        _write_binding(job, out)
        try:
            with memory_errors("evaluating the frames", frame_plan):
                shot = load_shot(job, check_memory=False)
                samples: dict = {}
                widths: dict = {}
                for f in frame_list:
                    for fur_path, pts, w in shot.evaluate(float(f)):
                        samples.setdefault(fur_path, []).append((f, pts))
                        widths[fur_path] = w
                del shot
                clips.add_time_samples(out, samples, (frame_list[0], frame_list[-1]), widths)
        except MemoryBudgetError:
            # the rest layer of this run has no frames: no output rather than a still one
            for p in (out, write.entry_path_for(out)):
                if os.path.exists(p):
                    os.unlink(p)
            raise
        clips.write_entry(write.entry_path_for(out), out, input)  # the fur over the input
        return {"output": out, "frames": frame_list, "seconds": _time.perf_counter() - t0}

    ensure_binding(job)
    todo = frame_list
    if chunk is not None:
        i, n = parse_chunk(chunk)
        todo = chunk_frames(frame_list, i, n)
        _log(job, f"chunk {i}/{n}: {len(todo)} frame(s)" + (f" {todo[0]}-{todo[-1]}" if todo else ""))
    if distributed:
        with memory_errors("evaluating the frames on the dask workers", frame_plan):
            written = _run_dask(job, todo, dask_address, workers, retries)
    else:
        with memory_errors("evaluating the frames", frame_plan):
            shot = load_shot(job, check_memory=False) if todo else None
            written = []
            for f in todo:
                written.append(write_frame(job, f, shot))
                _log(job, f"frame {f}: {written[-1]}")
    result = {"output": None, "frames": todo, "written": written, "bind": job.bind_path}
    if chunk is None or not missing_frames(folder, frame_list, [g for g in _fur_paths(job)]):
        result["output"] = assemble(folder, out, quiet=quiet)["output"]
    result["seconds"] = _time.perf_counter() - t0
    return result


def _fur_paths(job):
    from fertility_usd.usd import clips
    _, stored = clips.read_binding(job.bind_path)
    return [p for g in stored for p in g.clip_paths]


def _run_dask(job: ShotJob, frames, address, workers, retries) -> list[str]:
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise UsageError("--dask/--workers need the dask extra: pip install 'fertility-usd[dask]'") from None
    cluster = None
    if address is None:
        cluster = LocalCluster(n_workers=int(workers), threads_per_worker=1, processes=True,
                               dashboard_address=None)
        client = Client(cluster)
    else:
        client = Client(address)
    try:
        _log(job, f"dask: {len(frames)} frame(s) on {address or f'a local cluster of {workers} worker(s)'}")
        futures = client.map(frame_task, [job] * len(frames), frames, retries=int(retries), pure=False,
                             key=[f"fertility-frame-{f}-{uuid.uuid4().hex[:6]}" for f in frames])
        return list(client.gather(futures))
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
