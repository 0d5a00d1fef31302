"""``fertility-usd watch``: groom once, then follow every save of the asset's layer files.

The layer files are the stage's used layers (``Usd.Stage.GetUsedLayers``: the root layer, its
sublayers, references and payloads), and beside them the image files of the painted maps (every
UDIM tile read), polled for modification times every ``interval`` seconds
(a file system watcher gains nothing at this rate and needs no extra package). A save reloads
the layers that changed, the :class:`~fertility_usd.session.GroomSession` follows the edit
(recomputing only what it touched) and the fur layer is written again through the atomic writer
(temporary file, validated, moved into place), so a viewer's *Reload All Layers* shows it.

One line per update on ``out``: the time, what changed, hairs grown again, seconds to update and
to write. A save that breaks the asset (a layer USD cannot parse, or a groom that is no longer
valid) gives one ``fertility-usd: error: ...`` line on ``err`` and keeps the last good fur
on disk; the next save is tried again. Ctrl-C stops watching (exit status 0).
"""

from __future__ import annotations

import os
import sys
import time as _time

from fertility_usd.errors import FertilityError


def layer_stamps(stage) -> dict:
    """``{real path: (mtime_ns, size)}`` of every layer file the stage uses."""
    from fertility_usd.usd.changes import layer_files

    return file_stamps(layer_files(stage))


def file_stamps(paths) -> dict:
    """``{path: (mtime_ns, size)}`` of the files that exist now."""
    stamps = {}
    for path in paths:
        try:
            st = os.stat(path)
        except OSError:  # mid-save
            continue
        stamps[path] = (st.st_mtime_ns, st.st_size)
    return stamps


def _changed(stamps: dict) -> list:
    out = []
    for path, stamp in stamps.items():
        try:
            st = os.stat(path)
        except OSError:  # mid-save (removed then renamed into place): looked at next round
            continue
        if (st.st_mtime_ns, st.st_size) != stamp:
            out.append(path)
    return out


def watch(input, output, *, interval: float = 0.25, out=None, err=None, max_updates: int | None = None,
          validate: bool = True, **groom_kwargs) -> int:
    """Groom ``input`` into ``output``, then rewrite ``output`` after every save; returns 0.

    ``groom_kwargs``: as :class:`~fertility_usd.session.GroomSession` takes them. An error in the
    first groom raises (nothing to keep yet); later ones are reported and watching goes on.
    ``max_updates``: stop after that many saves were handled (tests); default: until Ctrl-C.
    """
    from fertility_usd.session import GroomSession
    from fertility_usd.usd import write
    from fertility_usd.usd.changes import reload_layer_files

    out = out or sys.stdout
    err = err or sys.stderr
    clock = _time.perf_counter

    def say(line, stream=out):
        print(line, file=stream, flush=True)

    write.check_output_path(output, os.fspath(input))
    t = clock()
    session = GroomSession(input, **groom_kwargs)
    t_bind = clock() - t
    t = clock()
    session.write(output, validate=validate)
    stamps = layer_stamps(session.stage)
    textures = file_stamps(session.texture_files())
    hairs = sum(session.fur(n).count for n in session.grooms)
    say(f"{_now()} groomed {hairs} hairs ({', '.join(session.grooms)}) in {t_bind:.3f}s, wrote {output} in "
        f"{clock() - t:.3f}s; watching {len(stamps)} layer file(s)"
        + (f" and {len(textures)} texture file(s)" if textures else "") + ", Ctrl-C stops")
    stamps.update(textures)
    handled = 0
    try:
        while max_updates is None or handled < max_updates:
            _time.sleep(interval)
            paths = _changed(stamps)
            if not paths:
                continue
            _time.sleep(min(interval, 0.05))  # let a save in several writes finish
            paths = _changed(stamps)
            for p in paths:  # a file removed for good keeps its old stamp out of the way
                if os.path.isfile(p):
                    st = os.stat(p)
                    stamps[p] = (st.st_mtime_ns, st.st_size)
            handled += 1
            names = ", ".join(os.path.basename(p) for p in paths)
            try:
                t = clock()
                texture_paths = set(session.texture_files())
                layer_paths = [p for p in paths if p not in texture_paths]
                if layer_paths:
                    reload_layer_files(layer_paths)
                session.textures_changed([p for p in paths if p in texture_paths])
                report = session.update()
                t_update = clock() - t
                if not report["changes"]:
                    say(f"{_now()} {names} saved: no change to the fur")
                    continue
                t = clock()
                session.write(output, validate=validate)
                t_write = clock() - t
            except FertilityError as exc:
                msg = " ".join(str(exc).split("\n"))
                say(f"fertility-usd: error: {names}: {msg} (the last good fur is kept)", err)
                continue
            # a new sublayer, reference or texture file is watched too
            for p, s in {**layer_stamps(session.stage), **file_stamps(session.texture_files())}.items():
                stamps.setdefault(p, s)
            say(f"{_now()} {names}: {'; '.join(report['changes'])}; {report['hairs']} hairs grown again; "
                f"update {t_update:.3f}s, write {t_write:.3f}s")
    except KeyboardInterrupt:
        say(f"{_now()} stopped")
    finally:
        session.close()
    return 0


def _now() -> str:
    return _time.strftime("%H:%M:%S")
