"""GOP registry, context and operators: each operator's defining property, measured."""

import sys

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import fertility_usd.gops as gops
from fertility_usd import shapes
from fertility_usd.core.curves import dense_arc
from fertility_usd.core.sampling import Roots, sample_roots
from fertility_usd.core.skin import triangulate
from fertility_usd.errors import FertilityError, UsageError
from fertility_usd.gops import GroomContext, bind_params, run, straight_fur
from fertility_usd.gops.registry import PrimvarRef


def grid(n=20, size=1.0, z=0.0, flip=False):
    x, y = np.meshgrid(np.linspace(0, size, n + 1), np.linspace(0, size, n + 1))
    pts = np.c_[x.ravel(), y.ravel(), np.full(x.size, z)]
    i = np.arange(n * n)
    v = (i // n) * (n + 1) + i % n
    quads = np.stack([v, v + 1, v + n + 2, v + n + 1], 1)
    if flip:
        quads = quads[:, ::-1]
    return pts, np.full(n * n, 4), quads.ravel()


def grid_skin(n=20):
    return triangulate(*grid(n))


def uv_sphere(nu=48, nv=24, r=1.0):
    return triangulate(*shapes.uv_sphere(nu, nv, r))


GRID = grid_skin()
SPHERE = uv_sphere()


def fur_on(skin, density=2000.0, length=0.2, C=16, seed=1):
    return straight_fur(skin, sample_roots(skin, density, seed), length, C)


def lengths(fur):
    return dense_arc(fur.points)[:, -1]


# ---------------------------------------------------------------------- registry

def test_every_operator_is_registered():
    assert {"Length", "Cut", "Width", "Clump", "Curl", "Frizz", "Collide"} <= set(gops.list_gops())
    for name in gops.list_gops():
        spec = gops.get(name)
        assert spec.doc and all(p.doc for p in spec.params)
        bind_params(name, {})


def test_unknown_operator_lists_names():
    with pytest.raises(UsageError) as e:
        gops.get("Curly")
    assert "Curl" in str(e.value) and "Frizz" in str(e.value)


def test_unknown_parameter_lists_names():
    with pytest.raises(UsageError) as e:
        bind_params("Curl", {"radious": 1.0})
    assert "radius" in str(e.value) and "frequency" in str(e.value)


def test_out_of_range_gives_the_range():
    with pytest.raises(UsageError, match=r"\[0, 1\]"):
        bind_params("Clump", {"amount": 1.5})
    with pytest.raises(UsageError, match="out of range"):
        bind_params("Length", {"scale": -1})
    with pytest.raises(UsageError):
        bind_params("Length", {"scale": "long"})


def test_defaults_and_primvar_syntax():
    b = bind_params("Curl", {"radius": 0.2, "frequency": {"primvar": "curlFreq"}})
    assert b["radius"] == 0.2 and b["frequency"] == PrimvarRef("curlFreq") and b["random_phase"] == 1.0
    assert bind_params("Curl", {"radius": "primvar:r"})["radius"] == PrimvarRef("r")


def test_primvar_replaces_the_scalar_per_hair():
    fur = fur_on(GRID, 1000.0, length=1.0)
    ctx = GroomContext(GRID, primvars={"len": GRID.points[:, 0] + 0.5})
    out = run("Length", fur, ctx, {"scale": "primvar:len"})
    np.testing.assert_allclose(lengths(out), fur.root_position[:, 0] + 0.5, rtol=1e-6)
    # per-corner primvar
    fv = np.full((GRID.n_triangles, 3), 2.0)
    out = run("Length", fur, GroomContext(GRID, primvars={"fv": fv}), {"scale": {"primvar": "fv"}})
    np.testing.assert_allclose(lengths(out), 2.0)


def test_primvar_errors():
    fur = fur_on(GRID, 200.0)
    with pytest.raises(UsageError, match="available"):
        run("Length", fur, GroomContext(GRID, primvars={"a": np.ones(GRID.n_points)}),
            {"scale": "primvar:b"})
    bad = GroomContext(GRID, primvars={"a": np.full(GRID.n_points, 3.0)})
    with pytest.raises(UsageError, match=r"primvar 'a'.*\[0, 1\]"):
        run("Clump", fur, bad, {"amount": "primvar:a"})


def test_array_parameter_equals_scalar():
    fur = fur_on(GRID, 500.0)
    ctx = GroomContext(GRID, seed=2)
    H = fur.count
    for name, params in [("Curl", {"radius": 0.03, "frequency": 2.0}), ("Frizz", {"amount": 0.2}),
                         ("Width", {"root": 0.02, "tip": 0.005, "profile": 2.0}),
                         ("Length", {"scale": 1.5, "random": 0.2}), ("Cut", {"amount": 0.3})]:
        a = run(name, fur, ctx, params)
        b = run(name, fur, ctx, {k: np.full(H, v) for k, v in params.items()})
        np.testing.assert_allclose(a.points, b.points, atol=1e-12, err_msg=name)
        np.testing.assert_allclose(a.widths, b.widths, atol=1e-7, err_msg=name)


def test_in_place_matches_pure():
    ctx_pure = GroomContext(SPHERE, seed=4)
    ctx_inpl = GroomContext(SPHERE, seed=4, in_place=True)
    for name, params in [("Length", {"random": 0.5}), ("Clump", {"density": 10.0}), ("Curl", {}),
                         ("Frizz", {"fraction": 0.5}), ("Width", {}), ("Cut", {"amount": 0.2}),
                         ("Collide", {})]:
        fur = fur_on(SPHERE, 300.0)
        before = fur.points.copy()
        a = run(name, fur, ctx_pure, params)
        np.testing.assert_array_equal(fur.points, before, err_msg=f"{name} changed its input")
        b = run(name, fur, ctx_inpl, params)
        np.testing.assert_allclose(a.points, b.points, atol=1e-12, err_msg=name)


@pytest.mark.parametrize("name,params", [("Length", {"random": 0.7}), ("Curl", {}),
                                         ("Frizz", {"fraction": 0.4})])
def test_random_values_follow_hair_ids_not_positions(name, params):
    fur = fur_on(SPHERE, 1000.0)
    ctx = GroomContext(SPHERE, seed=8)
    full = run(name, fur, ctx, params)
    rows = np.arange(fur.count)[::3][::-1]            # a reordered subset
    part = run(name, fur.subset(rows), ctx, params)
    np.testing.assert_allclose(part.points, full.points[rows], atol=1e-12)


# ---------------------------------------------------------------------- Length / Cut / Width

@settings(max_examples=20, deadline=None)
@given(scale=st.floats(0.0, 5.0), random=st.floats(0.0, 1.0), seed=st.integers(0, 2**40))
def test_length_scales_about_the_root(scale, random, seed):
    fur = fur_on(GRID, 300.0, length=0.3)
    out = run("Length", fur, GroomContext(GRID, seed=seed), {"scale": scale, "random": random})
    np.testing.assert_allclose(out.points[:, 0], fur.points[:, 0], atol=1e-6)
    f = lengths(out) / 0.3
    tol = 1e-5 * (1 + scale)  # float32 points
    assert (f >= scale * (1 - random) - tol).all() and (f <= scale * (1 + random) + tol).all()
    # shape kept: segment vectors are parallel to the original ones
    seg_a, seg_b = np.diff(fur.points, axis=1), np.diff(out.points, axis=1)
    np.testing.assert_allclose(np.cross(seg_a, seg_b), 0.0, atol=1e-6 * (1 + scale))


@settings(max_examples=20, deadline=None)
@given(amount=st.floats(0.0, 1.0))
def test_cut_trims_the_tip(amount):
    straight = fur_on(GRID, 200.0, length=0.5, C=32)
    out = run("Cut", straight, GroomContext(GRID), {"amount": amount})
    assert out.points.shape == straight.points.shape
    np.testing.assert_allclose(lengths(out), (1 - amount) * 0.5, rtol=1e-6, atol=1e-6)
    seg = np.linalg.norm(np.diff(out.points, axis=1), axis=2)      # evenly resampled
    np.testing.assert_allclose(seg, (1 - amount) * 0.5 / 31, atol=1e-6)
    # a curled hair: resampling a polyline cuts its corners a little (< 0.5% here)
    fur = run("Curl", straight, GroomContext(GRID), {"radius": 0.02})
    out = run("Cut", fur, GroomContext(GRID), {"amount": amount})
    np.testing.assert_allclose(lengths(out), (1 - amount) * lengths(fur), rtol=5e-3, atol=1e-6)
    np.testing.assert_allclose(out.points[:, 0], fur.points[:, 0], atol=1e-6)


def test_width_root_to_tip():
    fur = fur_on(GRID, 300.0, C=11)
    out = run("Width", fur, GroomContext(GRID), {"root": 0.02, "tip": 0.004})
    np.testing.assert_allclose(out.widths[:, 0], 0.02)
    np.testing.assert_allclose(out.widths[:, -1], 0.004, rtol=1e-6)
    np.testing.assert_allclose(out.widths[:, 5], 0.012)          # linear: half way
    assert (np.diff(out.widths, axis=1) < 0).all()
    sq = run("Width", fur, GroomContext(GRID), {"root": 1.0, "tip": 0.0, "profile": 2.0})
    np.testing.assert_allclose(sq.widths[0], 1 - np.linspace(0, 1, 11) ** 2, atol=1e-6)


# ---------------------------------------------------------------------- Clump

@settings(max_examples=10, deadline=None)
@given(amount=st.floats(0.0, 1.0), profile=st.floats(0.2, 4.0), seed=st.integers(0, 10**6))
def test_clumped_tips_converge_by_the_amount(amount, profile, seed):
    ctx = GroomContext(SPHERE, seed=seed)
    fur = run("Frizz", fur_on(SPHERE, 800.0, length=0.3), ctx, {"amount": 0.3})
    out = run("Clump", fur, ctx, {"density": 3.0, "amount": amount, "profile": profile})
    cid = out.extra["clump"]
    assert (cid >= 0).all() and cid.max() >= 5
    # centre hair of each clump: the one that did not move and is the clump's nearest to itself
    moved = np.abs(out.points - fur.points).max(axis=(1, 2))
    np.testing.assert_allclose(out.points[:, 0], fur.points[:, 0], atol=1e-6)
    centre = {}
    for c in np.unique(cid):  # per clump, in the test only
        members = np.flatnonzero(cid == c)
        centre[c] = members[np.argmin(moved[members])]
        assert moved[centre[c]] == 0.0
    if amount == 0:
        np.testing.assert_allclose(out.points, fur.points)
        return
    c_tip = np.array([fur.points[centre[c], -1] for c in cid])
    before = np.linalg.norm(fur.points[:, -1] - c_tip, axis=1)
    after = np.linalg.norm(out.points[:, -1] - c_tip, axis=1)
    np.testing.assert_allclose(after, (1 - amount) * before, rtol=1e-5, atol=1e-6)


def test_clumps_follow_the_surface_not_space():
    # two parallel sheets 0.01 apart, facing away from each other: close in space, far over
    # the surface (not connected at all): no clump may hold hairs from both
    p1, c1, i1 = grid(16, z=0.0, flip=True)
    p2, c2, i2 = grid(16, z=0.01)
    sk = triangulate(np.vstack([p1, p2]), np.concatenate([c1, c2]),
                     np.concatenate([i1, i2 + len(p1)]))
    fur = fur_on(sk, 3000.0, length=0.1)
    out = run("Clump", fur, GroomContext(sk, seed=3), {"density": 20.0, "amount": 1.0})
    cid = out.extra["clump"]
    lower = fur.root_position[:, 2] < 0.005
    hairs_lower = set(cid[lower & (cid >= 0)].tolist())
    hairs_upper = set(cid[~lower & (cid >= 0)].tolist())
    assert hairs_lower and hairs_upper and not (hairs_lower & hairs_upper)


def test_clump_density_from_a_primvar_map():
    from fertility_usd.gops.clump import clump_membership

    fur = fur_on(GRID, 3000.0)
    m = np.where(GRID.points[:, 0] < 0.5, 0.0, 40.0)   # per skin point: 0 on the left half, 40 right
    ctx = GroomContext(GRID, seed=1, primvars={"cd": m})
    out = run("Clump", fur, ctx, {"density": "primvar:cd"})
    cid = out.extra["clump"]
    _, centre = clump_membership(fur, ctx, PrimvarRef("cd"))
    # the map's count: 40 per unit area over the right half (0.5) plus the column of triangles
    # that straddles x = 0.5 (~1): ~21 clumps, where a constant density gives 1 (density 1), 40
    # (the map's 40 everywhere) or 50 (the default)
    assert 14 <= cid.max() + 1 <= 28, cid.max() + 1
    # every centre hair is on the painted half (one edge of slack for the straddling triangles)
    x = fur.root_position[centre, 0]
    assert x.min() >= 0.5 - 0.05 - 0.02, x.min()
    # and the hairs on the unpainted half join those clumps anyway
    assert (cid >= 0).all()
    left = fur.root_position[:, 0] < 0.2
    assert np.isin(cid[left], cid[fur.root_position[:, 0] > 0.5]).all()


# ---------------------------------------------------------------------- Curl

@pytest.mark.parametrize("radius,frequency", [(0.02, 3.0), (0.05, 1.5), (0.01, 5.0)])
def test_curl_radius_and_turns_measured(radius, frequency):
    C = 96
    fur = fur_on(GRID, 300.0, length=1.0, C=C)
    out = run("Curl", fur, GroomContext(GRID, seed=5), {"radius": radius, "frequency": frequency})
    np.testing.assert_allclose(out.points[:, 0], fur.points[:, 0], atol=1e-12)   # root on the skin
    off = out.points - fur.points          # straight +z hairs: the offset is the distance from the path
    np.testing.assert_allclose(off[..., 2], 0.0, atol=1e-12)
    u = np.linspace(0, 1, C)
    r = np.linalg.norm(off, axis=2)
    np.testing.assert_allclose(r[:, u >= 0.1], radius, rtol=1e-6, atol=1e-6)   # float32 angles
    assert (r[:, u < 0.1] < radius).all()
    ang = np.unwrap(np.arctan2(off[:, u >= 0.1, 1], off[:, u >= 0.1, 0]), axis=1)
    turns = np.abs(ang[:, -1] - ang[:, 0]) / (2 * np.pi)
    np.testing.assert_allclose(turns, frequency * (1 - u[u >= 0.1][0]), rtol=1e-5)


def test_curl_phase_zero_winds_in_step():
    fur = fur_on(GRID, 300.0, length=1.0, C=32)
    out = run("Curl", fur, GroomContext(GRID), {"random_phase": 0.0})
    off = out.points - fur.points
    np.testing.assert_allclose(off, np.broadcast_to(off[:1], off.shape), atol=1e-6)


def test_curl_on_a_bent_path_keeps_radius():
    C = 64
    fur = run("Frizz", fur_on(SPHERE, 200.0, length=0.5, C=C), GroomContext(SPHERE), {"amount": 0.1,
                                                                                        "frequency": 0.5})
    out = run("Curl", fur, GroomContext(SPHERE), {"radius": 0.01, "frequency": 3.0})
    d = np.linalg.norm(out.points - fur.points, axis=2)
    s = dense_arc(fur.points)
    np.testing.assert_allclose(d[s / s[:, -1:] >= 0.1], 0.01, rtol=1e-6, atol=1e-6)


# ---------------------------------------------------------------------- Frizz

def test_frizz_zero_at_root_and_growing():
    C = 16
    fur = fur_on(SPHERE, 2000.0, length=0.4, C=C)
    out = run("Frizz", fur, GroomContext(SPHERE, seed=2), {"amount": 0.2, "frequency": 2.0})
    d = np.linalg.norm(out.points - fur.points, axis=2)
    np.testing.assert_allclose(d[:, 0], 0.0, atol=1e-15)
    assert (np.diff(d.mean(axis=0)) > 0).all()
    t = np.linspace(0, 1, C)
    assert (d <= 0.2 * 0.4 * t ** 2 * np.sqrt(3) + 1e-12).all()
    assert d[:, -1].mean() > 0.2 * 0.4 * 0.2


def test_frizz_fraction():
    fur = fur_on(SPHERE, 4000.0)
    out = run("Frizz", fur, GroomContext(SPHERE, seed=6), {"fraction": 0.3})
    moved = np.abs(out.points - fur.points).max(axis=(1, 2)) > 0
    assert abs(moved.mean() - 0.3) < 0.03


def test_frizz_per_hair_frequency_matches_scalar_path():
    fur = fur_on(GRID, 300.0)
    ctx = GroomContext(GRID, seed=1)
    a = run("Frizz", fur, ctx, {"frequency": 2.5})
    b = run("Frizz", fur, ctx, {"frequency": np.full(fur.count, 2.5)})
    np.testing.assert_allclose(a.points, b.points, atol=1e-6)


# ---------------------------------------------------------------------- Collide

def _inside_convex(skin, pts, margin=1e-9):
    """Strictly inside a convex closed skin (below every face plane by more than ``margin``)."""
    a = skin.points[skin.triangles[:, 0]]
    n = skin.face_normals()
    return ((pts @ n.T) - np.einsum("ij,ij->i", a, n)[None, :] < -margin).all(axis=1)


def test_collide_leaves_no_point_inside_a_sphere():
    C = 16
    fur = fur_on(SPHERE, 60.0, length=0.5, C=C)
    t = np.linspace(0, 1, C)[None, :, None]
    n = fur.root_normal[:, None, :]
    side = np.cross(fur.root_normal, [0.3, 0.5, 0.8])
    side /= np.linalg.norm(side, axis=1, keepdims=True)
    # out along the normal, then bent back through the skin deep into the sphere
    fur.points = fur.root_position[:, None, :] + n * (0.3 * t - 1.2 * t ** 2) + side[:, None, :] * t * 0.4
    inside_before = _inside_convex(SPHERE, fur.points[:, 1:].reshape(-1, 3))
    assert inside_before.mean() > 0.3
    out = run("Collide", fur, GroomContext(SPHERE), {"offset": 1e-3})
    # points are float32 (as the layer stores them): roots on the skin round to within ~1e-7
    assert not _inside_convex(SPHERE, out.points.reshape(-1, 3), margin=1e-6).any()
    pushed = out.points[:, 1:].reshape(-1, 3)[inside_before]
    assert not _inside_convex(SPHERE, pushed, margin=-0.5e-3).any()   # at about `offset` out
    # every point before a hair's first inside point stays where it was
    ins = np.c_[np.zeros((fur.count, 1), bool), inside_before.reshape(fur.count, C - 1)]
    first_in = np.where(ins.any(axis=1), np.argmax(ins, axis=1), C)
    before = np.arange(C)[None, :] < first_in[:, None]
    # (fur.points here are float64 made by the test; the output is float32)
    np.testing.assert_array_equal(out.points[before], fur.points[before].astype(np.float32))


def test_collide_keeps_outside_hairs():
    fur = fur_on(SPHERE, 200.0)
    out = run("Collide", fur, GroomContext(SPHERE), {})
    np.testing.assert_array_equal(out.points, fur.points)


def test_missing_embreex_is_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "embreex", None)
    with pytest.raises(FertilityError, match="embreex"):
        GroomContext(SPHERE).ray_scene()


# ---------------------------------------------------------------------- context

def test_hair_values_interpolate_at_roots():
    fur = fur_on(GRID, 500.0)
    ctx = GroomContext(GRID, primvars={"x": GRID.points[:, 0], "fv": np.tile([1.0, 2.0, 3.0],
                                                                            (GRID.n_triangles, 1))})
    np.testing.assert_allclose(ctx.hair_values(fur, "x"), fur.root_position[:, 0], atol=1e-12)
    np.testing.assert_allclose(ctx.hair_values(fur, "fv"), fur.root_bary @ [1.0, 2.0, 3.0])


def test_empty_fur_passes_through():
    fur = straight_fur(GRID, Roots(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3))),
                       0.1, 8)
    ctx = GroomContext(GRID)
    for name in ["Length", "Cut", "Width", "Clump", "Curl", "Frizz", "Collide"]:
        assert run(name, fur, ctx, {}).points.shape == (0, 8, 3)


def test_clump_without_any_centre_leaves_fur_alone():
    fur = fur_on(GRID, 300.0)
    out = run("Clump", fur, GroomContext(GRID, seed=1), {"density": 1e-6})
    np.testing.assert_array_equal(out.points, fur.points)
    assert (out.extra["clump"] == -1).all()


def test_thread_count_does_not_change_results():
    fur = fur_on(SPHERE, 3000.0)
    for name in ["Clump", "Curl", "Frizz", "Length", "Width", "Cut"]:
        a = run(name, fur, GroomContext(SPHERE, seed=3, threads=1), {})
        b = run(name, fur, GroomContext(SPHERE, seed=3, threads=2), {})
        np.testing.assert_array_equal(a.points, b.points, err_msg=name)
        np.testing.assert_array_equal(a.widths, b.widths, err_msg=name)


# ---------------------------------------------------------------------- chains

CHAIN = [("Clump", {"density": 10.0, "amount": 0.5}), ("Curl", {"radius": 0.01, "frequency": 2.0}),
         ("Frizz", {"amount": 0.1, "fraction": 0.5}), ("Length", {"scale": 1.2, "random": 0.3}),
         ("Width", {"root": 0.02, "tip": 0.002}), ("Cut", {"amount": 0.1}), ("Curl", {"radius": 0.003})]


@pytest.mark.parametrize("in_place", [False, True])
def test_chain_equals_operator_after_operator(in_place):
    # run_chain groups Curl + Frizz + Length + Width over shared blocks; the fur must be the one
    # the operators give one at a time (float32 rounding of the root-relative copy aside)
    fur = fur_on(SPHERE, 3000.0)
    step = fur
    for name, params in CHAIN:
        step = run(name, step, GroomContext(SPHERE, seed=7), params)
    timings = []
    chained = gops.run_chain(fur, GroomContext(SPHERE, seed=7, in_place=in_place), CHAIN, timings=timings)
    np.testing.assert_allclose(chained.points, step.points, rtol=0, atol=1e-6)
    np.testing.assert_allclose(chained.widths, step.widths, rtol=0, atol=5e-8)
    np.testing.assert_array_equal(chained.extra["clump"], step.extra["clump"])
    names = [n for n, _ in timings]
    assert names == ["Clump", "Curl", "Frizz", "Length", "Width", gops.registry.BLOCKS_STAGE, "Cut", "Curl",
                     gops.registry.BLOCKS_STAGE]
    assert all(t >= 0 for _, t in timings)


def test_chain_reports_an_unknown_operator_and_leaves_the_input_alone():
    fur = fur_on(GRID, 300.0)
    before = fur.points.copy()
    with pytest.raises(UsageError, match="unknown operator 'Curly'"):
        gops.run_chain(fur, GroomContext(GRID), [("Curl", {}), ("Curly", {})])
    np.testing.assert_array_equal(fur.points, before)


def test_width_alone_does_not_rewrite_points():
    fur = fur_on(GRID, 300.0)
    out = run("Width", fur, GroomContext(GRID, in_place=True), {"root": 0.03, "tip": 0.01})
    assert out.points is fur.points
    np.testing.assert_allclose(out.widths[:, 0], 0.03, rtol=1e-6)
    np.testing.assert_allclose(out.widths[:, -1], 0.01, rtol=1e-6)
