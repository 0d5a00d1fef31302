"""The write-side kernels (core/native/write.c): the skin's primvars at triangle corners, the
per-root arrays of a layer, bit for bit against numpy; the flushing thread of an export; and a
groom writing the same bytes with and without them."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fertility_usd import pipeline
from fertility_usd.core import native
from fertility_usd.core.skin import corner_values, interpolate_corners, triangle_bary_to_face_uv, triangulate
from fertility_usd.errors import InputError
from fertility_usd.usd import write
from fertility_usd.usd.read import PrimvarData

_LIBRARY = native.library  # as imported: a test that swaps it out puts this one back

pytestmark = pytest.mark.skipif(native.library() is None and os.environ.get("CI") != "true",
                                reason=native.status())



def same(a, b):
    if a is None or b is None:
        return a is None and b is None
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def mesh(seed, faces=40, left_handed=False, holes=False):
    """A random polygon soup: triangles, quads and n-gons, some degenerate faces and holes."""
    rng = np.random.default_rng(seed)
    counts = rng.choice([1, 3, 3, 4, 4, 5, 7], faces)
    points = rng.normal(size=(faces * 2 + 5, 3))
    indices = rng.integers(0, points.shape[0], int(counts.sum()))
    hole = rng.choice(faces, 3, replace=False) if holes else None
    return triangulate(points, counts, indices, hole, left_handed=left_handed), counts, rng


def numpy_corner_values(monkeypatch, *args):
    monkeypatch.setenv("FERTILITY_NATIVE", "0")
    try:
        return corner_values(*args)
    finally:
        monkeypatch.setenv("FERTILITY_NATIVE", "1")


def raised(fn, *args):
    try:
        return fn(*args)
    except InputError as exc:
        return ("raised", str(exc))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), interp=st.sampled_from(["faceVarying", "vertex", "varying", "uniform"]),
       dtype=st.sampled_from([np.float32, np.float64]), width=st.sampled_from([0, 1, 2, 3]),
       indexed=st.booleans(), columns=st.booleans(), threads=st.sampled_from([1, 2]),
       left_handed=st.booleans())
def test_corner_values_kernel_gives_numpy_bits(seed, interp, dtype, width, indexed, columns, threads, left_handed):
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("FERTILITY_THREADS", str(threads))
        skin, counts, rng = mesh(seed, left_handed=left_handed, holes=bool(seed % 2))
        n = {"faceVarying": int(counts.sum()), "uniform": counts.size}.get(interp, skin.n_points)
        rows = rng.integers(1, 2 * n + 1) if indexed else n
        shape = (rows,) if width == 0 else (rows, width + (1 if columns else 0))
        values = (rng.normal(size=shape) * 10.0 ** rng.integers(-3, 3, shape)).astype(dtype)
        values[rng.random(shape) < 0.1] = -0.0
        if columns and width:
            values = values[:, :width]  # a view of some columns, as _skin_primvar_corners passes them
        idx = rng.integers(0, rows, n) if indexed else None
        ref = numpy_corner_values(mp, skin, values, interp, idx)
        got = corner_values(skin, values, interp, idx)
        assert same(got, ref)


def test_corner_values_kernel_refuses_what_numpy_refuses(monkeypatch):
    skin, counts, rng = mesh(3)
    fv = int(counts.sum())
    cases = [
        (np.ones((fv - 1, 2), np.float32), "faceVarying", None),          # too few values
        (np.ones((5, 2), np.float32), "faceVarying", np.full(fv - 1, 2)),  # too few indices
        (np.ones((5, 2), np.float32), "faceVarying", np.full(fv, 5)),      # an index out of range
        (np.ones((5, 2), np.float32), "faceVarying", np.full(fv, -1)),
        (np.ones(skin.n_points + 1), "vertex", None),
        (np.ones(counts.size - 1, np.float32), "uniform", None),
        (np.ones(3), "bogus", None),
    ]
    for values, interp, idx in cases:
        monkeypatch.setenv("FERTILITY_NATIVE", "0")
        ref = raised(corner_values, skin, values, interp, idx)
        monkeypatch.setenv("FERTILITY_NATIVE", "1")
        got = raised(corner_values, skin, values, interp, idx)
        assert isinstance(ref, tuple) and got == ref
    # more values than faceVarying needs, and types the kernel does not read: numpy's answer
    for values in (np.arange(2 * fv + 8, dtype=np.float32).reshape(-1, 2), np.arange(fv, dtype=np.int32),
                   np.arange(fv, dtype=np.float16), np.ones(1), np.ones((fv, 2))[::-1]):
        monkeypatch.setenv("FERTILITY_NATIVE", "0")
        ref = raised(corner_values, skin, values, "faceVarying", None)
        monkeypatch.setenv("FERTILITY_NATIVE", "1")
        got = raised(corner_values, skin, values, "faceVarying", None)
        assert got == ref if isinstance(ref, tuple) else same(got, ref)
    for interp in ("constant",):
        ref = numpy_corner_values(monkeypatch, skin, np.ones(2, np.float32), interp, None)
        assert same(corner_values(skin, np.ones(2, np.float32), interp, None), ref)


class _Skin:
    """The fields of a Skin the per-root arrays read."""

    def __init__(self, T, left_handed, rng):
        self.n_triangles = T
        self.tri_face = rng.integers(0, 10**9, T)
        self.tri_fan = rng.integers(0, 9, T).astype(np.int32)
        self.left_handed = left_handed


def numpy_roots(skin, tri, bary, corners):
    st_ = None if corners is None else interpolate_corners(corners, tri, bary)
    return (skin.tri_face[tri], skin.tri_fan[tri], triangle_bary_to_face_uv(skin, tri, bary), st_)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), H=st.sampled_from([0, 1, 7, 1000, 300_000]), T=st.sampled_from([1, 5, 5000]),
       left_handed=st.booleans(), uv=st.booleans(), zeros=st.booleans(), threads=st.sampled_from([1, 2]))
def test_root_arrays_kernel_gives_numpy_bits(seed, H, T, left_handed, uv, zeros, threads):
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("FERTILITY_THREADS", str(threads))
        rng = np.random.default_rng(seed)
        skin = _Skin(T, left_handed, rng)
        tri = rng.integers(0, T, H)
        bary = rng.dirichlet(np.ones(3), H)
        corners = rng.normal(size=(T, 3, 2)) * 10.0 ** rng.integers(-4, 4, (T, 3, 2)) if uv else None
        if zeros:  # signed zeros: np.einsum sums from +0.0
            bary[rng.random((H, 3)) < 0.3] = 0.0
            bary[rng.random((H, 3)) < 0.2] = -0.0
            if corners is not None:
                corners[rng.random((T, 3, 2)) < 0.3] = -0.0
        got = pipeline._native_root_arrays(skin, tri, bary, corners)
        ref = numpy_roots(skin, tri, bary, corners)
        assert got is not None
        for a, b in zip(got, ref):
            assert same(a, b)


def test_root_arrays_kernel_leaves_the_odd_cases_to_numpy():
    rng = np.random.default_rng(0)
    skin = _Skin(10, False, rng)
    bary = rng.dirichlet(np.ones(3), 4)
    assert pipeline._native_root_arrays(skin, np.array([0, 10, 2, 3]), bary, None) is None   # out of range
    assert pipeline._native_root_arrays(skin, np.array([0, -1, 2, 3]), bary, None) is None   # numpy wraps
    assert pipeline._native_root_arrays(skin, np.arange(4, dtype=np.int32), bary, None) is None
    assert pipeline._native_root_arrays(skin, np.arange(4), bary.astype(np.float32), None) is None
    assert pipeline._native_root_arrays(skin, np.arange(4), bary, np.zeros((10, 3, 3))) is None
    got = pipeline._native_root_arrays(skin, np.arange(4), np.asfortranarray(bary), None)  # not contiguous
    for a, b in zip(got, numpy_roots(skin, np.arange(4), bary, None)):
        assert same(a, b)


def test_primvar_data_converts_on_first_use():
    raw = np.arange(12, dtype=np.float32).reshape(6, 2) / 7
    pv = PrimvarData(values=raw, interpolation="vertex", indices=None, type_name="texCoord2f[]")
    assert pv.raw is raw and pv._values is None
    assert same(pv.values, raw.astype(np.float64)) and pv.values is pv.values
    d = np.ones(3)
    assert PrimvarData(d, "vertex", None, "double[]").values is d


# ---------------------------------------------------------------------- the flushing thread

def _open_fds_to(path: Path) -> int:
    n = 0
    for fd in os.listdir("/proc/self/fd"):
        try:
            n += os.readlink(f"/proc/self/fd/{fd}") == str(path)
        except OSError:
            pass
    return n


@pytest.mark.skipif(not os.path.isdir("/proc/self/fd"), reason="needs Linux")
def test_flusher_finds_the_export_file_and_lets_it_go(tmp_path, monkeypatch):
    monkeypatch.setattr(write, "FLUSH_WHILE_EXPORTING", True)
    tmp = tmp_path / ".Fur.part0000.tmp-host-1.usdc"
    handle = write._start_flushing(str(tmp))
    assert handle is not None
    usd_temp = tmp_path / ".Fur.part0000.tmp-host-1.AbC123"   # what USD writes, then renames
    (tmp_path / ".Fur.part0001.tmp-host-1.XyZ789").write_bytes(b"not this one")
    with open(usd_temp, "wb") as f:
        for _ in range(24):
            f.write(os.urandom(1 << 20))
            f.flush()
            import time

            time.sleep(0.005)
    os.rename(usd_temp, tmp)
    import time

    time.sleep(0.05)
    flushes = write._stop_flushing(handle)
    assert flushes > 0
    assert _open_fds_to(tmp) == 0
    write._fsync_file(str(tmp))


def test_flusher_without_a_file_stops_at_once(tmp_path, monkeypatch):
    monkeypatch.setattr(write, "FLUSH_WHILE_EXPORTING", True)
    import time

    for folder in (tmp_path, tmp_path / "missing"):
        handle = write._start_flushing(str(folder / ".x.tmp-h-1.usdc"))
        time.sleep(0.02)
        t = time.perf_counter()
        assert write._stop_flushing(handle) == 0
        assert time.perf_counter() - t < 0.5
    assert write._stop_flushing(None) == 0


def test_flusher_off_without_kernels_or_when_not_asked(monkeypatch, tmp_path):
    monkeypatch.setattr(write, "FLUSH_WHILE_EXPORTING", True)
    monkeypatch.setenv("FERTILITY_NATIVE", "0")
    assert write._start_flushing(str(tmp_path / "x.usdc")) is None
    monkeypatch.setenv("FERTILITY_NATIVE", "1")
    monkeypatch.setattr(write, "FLUSH_WHILE_EXPORTING", False)
    assert write._start_flushing(str(tmp_path / "x.usdc")) is None


def test_export_checked_with_the_flusher_writes_the_layer(tmp_path, monkeypatch):
    from pxr import Sdf, Vt

    monkeypatch.setattr(write, "FLUSH_WHILE_EXPORTING", True)
    layer = Sdf.Layer.CreateAnonymous("x.usdc")
    prim = Sdf.CreatePrimInLayer(layer, "/X")
    prim.specifier = Sdf.SpecifierDef
    a = Sdf.AttributeSpec(prim, "points", Sdf.ValueTypeNames.Point3fArray)
    a.default = Vt.Vec3fArray.FromNumpy(np.random.default_rng(0).random((400_000, 3), dtype=np.float32))
    target = tmp_path / "x.usdc"
    tmp = write.temp_path(str(target))
    write._export_checked(layer, tmp, str(target), ["/X"])
    assert _open_fds_to(Path(tmp)) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == [os.path.basename(tmp)]
    back = Sdf.Layer.FindOrOpen(tmp)
    assert np.array_equal(np.asarray(back.GetAttributeAtPath("/X.points").default), np.asarray(a.default))


# ---------------------------------------------------------------------- end to end


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(h=st.integers(1, 300), c=st.integers(2, 9), curve=st.sampled_from([("cubic", "explicit"), ("cubic", "pinned"),
                                                                         ("linear", "explicit")]),
       seed=st.integers(0, 2**32 - 1), compiled=st.booleans(), block=st.integers(1, 70))
def test_curve_form_made_in_place_is_the_copy_s(monkeypatch, h, c, curve, seed, compiled, block):
    """layer_points_buffer + _pin_in_place (the hairs grown in the front of the layer's buffer,
    the form made inside it, compiled or numpy) write the bytes _pinned_vt makes from a copy."""
    from fertility_usd.usd.fur_curves import phantoms_for

    monkeypatch.setattr(native, "library", _LIBRARY if compiled else (lambda: None))
    rng = np.random.default_rng(seed)
    values = rng.normal(size=(h, c, 3)).astype(np.float32)
    values[rng.random((h, c)) < 0.05] = np.float32(-0.0)
    buffer, front = write.layer_points_buffer(h, c, *curve)
    assert front.shape == (h, c, 3) and front.flags.c_contiguous and front.dtype == np.float32
    front[...] = values
    phantoms = phantoms_for(*curve)
    assert len(buffer) == h * (c + 2 * phantoms)
    seen = write._pin_in_place(buffer, h, c, phantoms, block=block)  # numpy: several blocks, the last first
    want = write._pinned_vt(type(buffer), values, phantoms)
    assert np.asarray(buffer).tobytes() == np.asarray(want).tobytes()
    assert seen == (-1 if compiled and phantoms else None)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(h=st.integers(1, 300), c=st.integers(2, 9), phantoms=st.integers(0, 2), seed=st.integers(0, 2**32 - 1),
       compiled=st.booleans(), block=st.integers(1, 70), unpin_block=st.integers(1, 70))
def test_the_front_made_again_holds_the_bytes_it_held(monkeypatch, h, c, phantoms, seed, compiled, block, unpin_block):
    """_unpin_in_place after _pin_in_place (a session's write): the buffer's front holds the
    hairs' bytes again, -0.0 and all, whatever the blocks of either pass."""
    monkeypatch.setattr(native, "library", _LIBRARY if compiled else (lambda: None))
    rng = np.random.default_rng(seed)
    values = rng.normal(size=(h, c, 3)).astype(np.float32)
    values[rng.random((h, c)) < 0.05] = np.float32(-0.0)
    buffer = write.Vt.Vec3fArray(h * (c + 2 * phantoms))
    front = write._vt_view(buffer, owned=True)[: h * c].reshape(h, c, 3)
    front[...] = values
    write._pin_in_place(buffer, h, c, phantoms, block=block)
    assert np.asarray(buffer).tobytes() == np.asarray(write._pinned_vt(type(buffer), values, phantoms)).tobytes()
    write._unpin_in_place(buffer, h, c, phantoms, block=unpin_block)
    assert front.tobytes() == values.tobytes()


def test_an_owned_front_keeps_its_buffer_alive():
    """layer_points_buffer(owned=True): the front's base chain holds the Vt array, so the hairs
    stay readable after every other reference to the buffer is gone (a session's fur handed out)."""
    import gc

    def exporter(a):  # the object under a view's chain of bases: the memory's holder
        while isinstance(a, np.ndarray):
            a = a.base
        return a

    want = np.arange(50 * 4 * 3, dtype=np.float32).reshape(50, 4, 3)
    buffer, front = write.layer_points_buffer(50, 4, "cubic", "explicit", owned=True)
    front[...] = want
    assert exporter(front).owner is buffer
    del buffer
    gc.collect()
    assert np.array_equal(front, want)
    _, loose = write.layer_points_buffer(50, 4, "cubic", "explicit")  # the groom's: the caller holds the buffer
    assert not hasattr(exporter(loose), "owner")


@settings(max_examples=40, deadline=None)
@given(h=st.integers(1, 200), c=st.integers(2, 7), phantoms=st.integers(0, 2), seed=st.integers(0, 2**32 - 1))
def test_the_in_place_form_finds_the_first_hair_that_is_not_finite(h, c, phantoms, seed):
    """The kernel's look at the points on the way: the first hair holding a NaN or an infinity
    (-1: none), whatever the other hairs hold, and the same moved bytes."""
    lib = _LIBRARY()
    if lib is None:
        pytest.skip("needs the kernels")
    rng = np.random.default_rng(seed)
    values = rng.normal(size=(h, c, 3)).astype(np.float32)
    bad = rng.random((h, c, 3)) < rng.choice([0.0, 0.01, 0.2])
    values[bad] = rng.choice(np.array([np.nan, np.inf, -np.inf], np.float32), size=int(bad.sum()))
    values[rng.random((h, c, 3)) < 0.05] = np.float32(3.0e38)  # large, finite
    k = c + 2 * phantoms
    buf = np.zeros(h * k * 3, np.float32)
    buf[: h * c * 3] = values.reshape(-1)
    got = lib.fu_pin_ends_in_place_f32(h, c, 3, phantoms, buf.ctypes.data)
    rows = np.flatnonzero(~np.isfinite(values).all(axis=(1, 2)))
    assert got == (int(rows[0]) if rows.size else -1)
    want = np.asarray(write._pinned_vt(write.Vt.Vec3fArray, values, phantoms))
    assert buf.tobytes() == want.tobytes()


@pytest.mark.parametrize("compiled", [True, False])
def test_a_hair_that_is_not_finite_fails_the_write_with_one_message(tmp_path, monkeypatch, compiled):
    """Grown in the layer's buffer or not, with the kernels or not: the same error, naming the
    count and the first hair, and nothing written."""
    from fertility_usd.errors import FertilityError

    if compiled and _LIBRARY() is None:
        pytest.skip("needs the kernels")
    monkeypatch.setattr(native, "library", _LIBRARY if compiled else (lambda: None))
    sample = Path(__file__).resolve().parents[1] / "samples" / "creature_groomed.usda"
    grow = pipeline.grow_fur

    def poisoned(*a, **k):
        fur = grow(*a, **k)
        fur.points[3, 1, 0] = np.nan
        fur.points[7, 0, 2] = np.inf
        return fur

    monkeypatch.setattr(pipeline, "grow_fur", poisoned)
    with pytest.raises(FertilityError, match=r"points has 2 non-finite hair\(s\), first at hair 3"):
        pipeline.groom(str(sample), str(tmp_path / "fur.usdc"), quiet=True)
    assert not list(tmp_path.iterdir())


def test_a_groom_grows_in_the_layer_buffer_and_writes_the_same_bytes(tmp_path, monkeypatch):
    """The one-shot groom's points go straight into the layer's buffer; a groom whose chain
    gives its points in another array (here: the buffer refused) writes the same files."""
    import hashlib

    sample = Path(__file__).resolve().parents[1] / "samples" / "creature_groomed.usda"
    used = []
    made = write.layer_points_buffer

    def spy(*a):
        out = made(*a)
        used.append(out is not None)
        return out

    def digest(folder):
        return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
                for p in sorted(folder.rglob("*")) if p.is_file()}

    monkeypatch.setattr(write, "layer_points_buffer", spy)
    (tmp_path / "a").mkdir()
    pipeline.groom(str(sample), str(tmp_path / "a" / "fur.usdc"), quiet=True)
    assert used and all(used)
    monkeypatch.setattr(write, "layer_points_buffer", lambda *a: None)
    (tmp_path / "b").mkdir()
    pipeline.groom(str(sample), str(tmp_path / "b" / "fur.usdc"), quiet=True)
    assert digest(tmp_path / "a") == digest(tmp_path / "b")


@pytest.mark.parametrize("sample, calls", [("hand.usda", ["beside"]),
                                           # a bald island's hairs go after the buffer is made: made again
                                           ("creature_head.usda", ["beside", "main"])])
def test_a_one_part_groom_s_buffer_is_made_beside_the_style_mesh(tmp_path, monkeypatch, sample, calls):
    """A plain-density groom of one part gets its layer buffer from the work beside the style
    mesh (its zero-fill off the main thread), and takes it when it fits the hairs kept."""
    import threading

    made, where = write.layer_points_buffer, []

    def spy(*a):
        where.append("main" if threading.current_thread() is threading.main_thread() else "beside")
        return made(*a)

    monkeypatch.setattr(write, "layer_points_buffer", spy)
    path = Path(__file__).resolve().parents[1] / "samples" / sample
    pipeline.groom(str(path), str(tmp_path / "fur.usdc"), quiet=True)
    assert where == calls
