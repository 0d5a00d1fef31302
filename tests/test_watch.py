"""``fertility-usd watch`` through the installed command: a guide layer edited on disk."""

from __future__ import annotations

import os
import signal
import subprocess
import time

import numpy as np

import session_stage as ss
from fertility_usd.pipeline import groom
from installed import exe


def _wait_for(pred, proc, timeout=120.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.05)
    return False


def _save_guides(folder, curves):
    from pxr import Sdf, Usd

    path = os.path.join(folder, "guides.usda")
    layer = Sdf.Layer.CreateAnonymous(".usda")
    stage = Usd.Stage.Open(layer)
    ss.set_guides(stage, "/Ball/Guides", curves)
    text = layer.ExportToString()
    tmp = path + ".tmp"
    with open(tmp, "w") as fh:  # as editors save: a new file moved over the old one
        fh.write(text)
    os.replace(tmp, path)


def _part(fur):
    """The bytes of the one part layer beside the fur layer ``fur`` (where the hairs are)."""
    with open(os.path.join(os.path.dirname(fur), "fur.parts", "Fur.part0000.usdc"), "rb") as fh:
        return fh.read()


def _lines(proc_out):
    with open(proc_out) as fh:
        return [line for line in fh.read().splitlines() if line.strip()]


def _start_watch(tmp_path, path):
    """The installed ``watch`` on ``path`` into ``tmp_path/out/fur.usdc``, once it watches:
    ``(process, out folder, fur layer, stdout file, stderr file)``."""
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    fur = str(out_dir / "fur.usdc")
    stdout, stderr = str(tmp_path / "stdout"), str(tmp_path / "stderr")
    with open(stdout, "w") as so, open(stderr, "w") as se:
        proc = subprocess.Popen([exe(), "watch", path, "-o", fur, "--interval", "0.05"], stdout=so, stderr=se)
    if not _wait_for(lambda: any("watching" in l for l in _lines(stdout)), proc):
        proc.kill()
        raise AssertionError(_lines(stderr))
    return proc, out_dir, fur, stdout, stderr


def test_watch_follows_a_guide_layer_saved_on_disk(tmp_path):
    folder = str(tmp_path / "asset")
    os.makedirs(folder)
    path, curves = ss.build(folder, n=8, guides=30, density=900.0, points=6)
    proc, out_dir, fur, stdout, stderr = _start_watch(tmp_path, path)
    try:
        assert "watching 3 layer file(s)" in _lines(stdout)[0]
        first = open(fur, "rb").read()

        # a shape edit of two guides, saved on disk
        c = curves.copy()
        c[3, 2:] += 0.03
        c[9, 1:] -= 0.02
        time.sleep(0.02)
        _save_guides(folder, c)
        assert _wait_for(lambda: len(_lines(stdout)) >= 2, proc), _lines(stderr)
        line = _lines(stdout)[1]
        assert "guides.usda: Fur:" in line and "guide shape(s) changed" in line and "hairs grown again" in line
        after = open(fur, "rb").read()
        assert after != first
        fresh = str(tmp_path / "fresh" / "fur.usdc")
        os.makedirs(os.path.dirname(fresh))
        groom(path, fresh, quiet=True)
        assert open(fresh, "rb").read() == after  # what a fresh groom of the saved asset writes
        assert _part(fresh) == _part(fur)

        # a save USD cannot parse: one error line, the fur on disk stays
        with open(os.path.join(folder, "guides.usda"), "a") as fh:
            fh.write("\ndef Xform \"Broken\" {\n")
        assert _wait_for(lambda: len(_lines(stderr)) >= 1, proc)
        err = _lines(stderr)
        assert len(err) == 1 and err[0].startswith("fertility-usd: error: guides.usda:") and "last good fur" in err[0]
        assert open(fur, "rb").read() == after
        assert _part(fur) == _part(fresh)
        assert proc.poll() is None

        # fixed again: a root moved
        c[5] += np.array([0.0, 0.05, 0.0])
        _save_guides(folder, c)
        assert _wait_for(lambda: len(_lines(stdout)) >= 3, proc), _lines(stderr)
        assert "guide roots changed" in _lines(stdout)[2]
        groom(path, fresh, quiet=True)
        assert open(fresh, "rb").read() == open(fur, "rb").read()
        assert _part(fresh) == _part(fur)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)  # Ctrl-C
        rc = proc.wait(timeout=60)
    assert rc == 0
    assert _lines(stdout)[-1].endswith("stopped")
    assert not [f for f in os.listdir(out_dir) if f not in ("fur.usdc", "fur.entry.usda", "fur.parts")]
    assert os.listdir(out_dir / "fur.parts") == ["Fur.part0000.usdc"]


def test_watch_follows_a_map_repainted_on_disk(tmp_path, samples_dir):
    """The painted sample: saving one of its map files again (the asset untouched) rewrites the
    fur, equal to a fresh groom of the asset with the new map."""
    import shutil

    from fertility_usd.maps.texture import write_image

    folder = tmp_path / "asset"
    shutil.copytree(samples_dir, folder, ignore=shutil.ignore_patterns("*.py", "suzanne*", "tail*", "hand*"))
    path = str(folder / "creature_painted.usda")
    proc, _, fur, stdout, stderr = _start_watch(tmp_path, path)
    try:
        assert "texture file(s)" in _lines(stdout)[0]
        first = open(fur, "rb").read()
        parts = os.path.join(os.path.dirname(fur), "fur.parts")
        part_name = sorted(os.listdir(parts))[0]
        first_part = open(os.path.join(parts, part_name), "rb").read()
        time.sleep(0.02)
        write_image(str(folder / "maps" / "clump.png"), np.random.default_rng(3).random((64, 64)).astype(np.float32))
        assert _wait_for(lambda: len(_lines(stdout)) >= 2, proc), _lines(stderr)
        line = _lines(stdout)[1]
        assert "clump.png" in line and "map(s) saved again" in line and "hairs grown again" in line, line
        fresh = str(tmp_path / "fresh" / "fur.usdc")
        os.makedirs(os.path.dirname(fresh))
        groom(path, fresh, quiet=True)
        now_part = open(os.path.join(parts, part_name), "rb").read()
        assert now_part != first_part
        assert open(fresh, "rb").read() == open(fur, "rb").read()
        assert open(os.path.join(os.path.dirname(fresh), "fur.parts", part_name), "rb").read() == now_part
        assert first is not None
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        rc = proc.wait(timeout=60)
    assert rc == 0
