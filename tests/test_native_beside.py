"""The beside kernels (native/beside.c) against their numpy counterparts, bit for bit.

Each check runs the public function twice, with ``FERTILITY_NATIVE=0`` (numpy) and without
(the kernel), on hand cases and random inputs with the awkward ones: ties, degenerate and
repeated-corner triangles, duplicate points, empty input, one row, 1 and 2 worker threads.
"""

from __future__ import annotations

import hashlib
import os

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from fertility_usd.core import graph, native, parts, sampling, topology
from fertility_usd.core.skin import Skin, triangulate

if native.library() is None and os.environ.get("CI") != "true":
    pytest.skip(f"compiled kernels not built: {native.status()}", allow_module_level=True)


def both(monkeypatch, fn):
    """``(numpy result, kernel result)`` of ``fn()``."""
    monkeypatch.setenv("FERTILITY_NATIVE", "0")
    ref = fn()
    monkeypatch.delenv("FERTILITY_NATIVE")
    assert native.library() is not None
    return ref, fn()


def same(a, b):
    if isinstance(a, (tuple, list)):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            same(x, y)
        return
    if isinstance(a, dict):
        assert a == b
        return
    if isinstance(a, sampling.Roots):
        same((a.ids, a.tri, a.bary), (b.ids, b.tri, b.bary))
        return
    a, b = np.asarray(a), np.asarray(b)
    assert a.dtype == b.dtype and a.shape == b.shape
    assert a.tobytes() == b.tobytes()


def fresh(skin):
    """The skin without its caches (each run computes its normals and counts anew)."""
    return Skin(points=skin.points, triangles=skin.triangles, tri_face=skin.tri_face, tri_fan=skin.tri_fan,
                n_faces=skin.n_faces, name=skin.name)


def random_skin(rng, V=60, T=120, dup=0, repeat_corners=True):
    """A messy random skin: random corners (so non-manifold edges and opposite windings),
    optionally repeated corners, duplicate points and a -0.0 coordinate."""
    p = rng.normal(size=(V, 3))
    if dup:
        p[rng.integers(0, V, dup)] = p[rng.integers(0, V, dup)]
    if V > 3:
        p[0] = (0.0, 1.0, 2.0)
        p[1] = (-0.0, 1.0, 2.0)     # the same point as p[0]
        p[2] = np.round(p[2])       # round coordinates
        p[3] = np.round(p[3])
    tri = rng.integers(0, V, size=(T, 3))
    if repeat_corners and T > 2:
        tri[0, 1] = tri[0, 0]
        tri[1] = tri[1, 0]
    return triangulate(p, np.full(T, 3), tri.ravel())


def grid_skin(n=12):
    """A clean, coherent grid with one fold (back-to-back triangles: cancelling normals)."""
    g = np.linspace(0, 1, n + 1)
    u, v = np.meshgrid(g, g, indexing="ij")
    p = np.stack([u.ravel(), v.ravel(), np.sin(3 * u.ravel()) * 0.1], axis=1)
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    q = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], -1).reshape(-1, 4)
    extra = np.array([[0, 1, n + 2], [0, n + 2, 1]])  # a triangle and its reverse on the same corners
    counts = np.concatenate([np.full(len(q), 4), [3, 3]])
    return triangulate(p, counts, np.concatenate([q.ravel(), extra.ravel()]))


# ------------------------------------------------------------------------------------ hashes

@pytest.mark.parametrize("dtype", [np.int64, np.uint64, np.int32, np.uint32, np.int16])
def test_hashes_match(monkeypatch, dtype):
    rng = np.random.default_rng(1)
    info = np.iinfo(dtype)
    v = rng.integers(info.min, info.max, size=(7, 11), dtype=dtype, endpoint=True)
    v.flat[:2] = (info.min, info.max)
    key = sampling.key_of("test", 3)
    for stream in (0, 5, 2**63 + 7, (2, 3, 4)):
        same(*both(monkeypatch, lambda: sampling.hash_u64(key, v, stream)))
        same(*both(monkeypatch, lambda: sampling.hash_u64(key, v[:, ::2], stream)))   # not contiguous
    for stream in (0, 9):
        same(*both(monkeypatch, lambda: sampling.hash_uniform(key, v, stream)))
    same(*both(monkeypatch, lambda: sampling.hash_uniform(key, np.zeros(0, dtype))))
    for scalar in (dtype(5), np.array(7, dtype), 9):                         # scalars stay scalars
        for f in (lambda: sampling.hash_u64(key, scalar), lambda: sampling.hash_uniform(key, scalar),
                  lambda: sampling.hash_u64(key, scalar, (1, 2))):
            with np.errstate(over="ignore"):   # numpy's scalar arithmetic warns where arrays wrap
                ref, got = both(monkeypatch, f)
            assert type(ref) is type(got)
            same(ref, got)
    same(*both(monkeypatch, lambda: sampling.hash_uniform(key, np.zeros(1, dtype), stream=3)))


@given(st.lists(st.integers(-2**63, 2**63 - 1), max_size=50), st.integers(0, 2**64 - 1),
       st.floats(0, 1))
@settings(max_examples=60, deadline=None)
def test_proxy_mask_and_hashes_random(values, key, share):
    v = np.array(values, np.int64)
    os.environ["FERTILITY_NATIVE"] = "0"
    try:
        ref = (sampling.hash_u64(key, v, 1), sampling.hash_uniform(key, v, 2), parts.proxy_mask(v, share))
    finally:
        del os.environ["FERTILITY_NATIVE"]
    got = (sampling.hash_u64(key, v, 1), sampling.hash_uniform(key, v, 2), parts.proxy_mask(v, share))
    same(ref, got)


def test_proxy_mask_matches(monkeypatch):
    ids = np.arange(200_000, dtype=np.int64) * 7 - 5
    for share in (0.0, 0.1, 0.5, 1.0):
        same(*both(monkeypatch, lambda: parts.proxy_mask(ids, share)))
    same(*both(monkeypatch, lambda: parts.proxy_mask(np.zeros(0, np.int64), 0.1)))
    same(*both(monkeypatch, lambda: parts.proxy_mask(list(range(10)), 0.3)))


# ------------------------------------------------------------------------------------ sampling

@pytest.mark.parametrize("T", [0, 1, 2, 3, 1000, 70_001])
def test_triangle_offsets_match(monkeypatch, T):
    for seed in (0, 12345):
        key = sampling.key_of("fertility.sample_roots", seed)
        same(*both(monkeypatch, lambda: sampling._triangle_offsets(key, T)))


def test_counts_and_roots_match(monkeypatch):
    rng = np.random.default_rng(2)
    for sk in (random_skin(rng, 300, 800), grid_skin(20)):
        for density, seed in ((50.0, 0), (3000.0, 7), (1e-3, 1)):
            same(*both(monkeypatch, lambda: sampling.triangle_counts(fresh(sk), density, seed)))
            same(*both(monkeypatch, lambda: sampling.sample_roots(fresh(sk), density, seed)))


@pytest.mark.parametrize("threads", ["1", "2"])
def test_sample_points_and_roots_at_match(monkeypatch, threads):
    monkeypatch.setenv("FERTILITY_THREADS", threads)
    rng = np.random.default_rng(3)
    sk = grid_skin(8)
    T = sk.n_triangles
    for n in (0, 1, 5, (1 << 18) + 3):       # the last one in more than one block
        tri = rng.integers(0, T, n)
        j = rng.integers(0, 5000, n)
        j[:min(n, 2)] = 0
        same(*both(monkeypatch, lambda: sampling.sample_points(sk, 11, tri, j)))
        same(*both(monkeypatch, lambda: sampling.roots_at(sk, 11, tri, j)))
    counts = rng.integers(0, 4, T)
    tri = np.repeat(np.arange(T), counts)
    j = np.arange(tri.size) - np.repeat(np.cumsum(counts) - counts, counts)
    same(*both(monkeypatch, lambda: sampling.sample_points(sk, 5, tri, j, counts=counts)))
    same(*both(monkeypatch, lambda: sampling.sample_points(sk, 5, tri.astype(np.int32), j.astype(np.int32))))


def test_too_many_hairs_raise_the_same(monkeypatch):
    from fertility_usd.errors import InputError

    sk = grid_skin(3)
    msgs = []
    for mode in ("0", None):
        if mode:
            monkeypatch.setenv("FERTILITY_NATIVE", mode)
        else:
            monkeypatch.delenv("FERTILITY_NATIVE")
        with pytest.raises(InputError) as err:
            sampling.triangle_counts(fresh(sk), 1e12, 0)
        msgs.append(str(err.value))
    assert msgs[0] == msgs[1]


def test_painted_sampler_matches(monkeypatch):
    sk = grid_skin(16)

    def field(tri, bary):
        return 0.5 + 0.5 * np.sin(7 * bary[:, 0] + tri * 0.1)

    same(*both(monkeypatch, lambda: sampling.sample_roots_field(fresh(sk), 5000.0, 3, field, 1.0)))


# ------------------------------------------------------------------------------------ parts

@given(st.lists(st.integers(0, 9), min_size=1, max_size=300), st.integers(1, 400), st.integers(0, 2**31))
@settings(max_examples=60, deadline=None)
def test_plan_and_part_hairs_match(counts, n, seed):
    counts = np.array(counts, np.int64)
    rng = np.random.default_rng(seed)
    centroids = rng.random((counts.size, 3))
    centroids[rng.integers(0, counts.size, counts.size // 3)] = centroids[0]   # equal keys: ties by triangle
    if counts.size > 4:
        centroids[2] = np.inf                                                    # a non-finite point
    out = []
    for mode in ("0", "1"):
        os.environ["FERTILITY_NATIVE"] = mode
        try:
            plan = parts.plan_parts(centroids, counts, n)
            out.append([plan.order, plan.counts, plan.starts, plan.bounds]
                       + [parts.part_hairs(plan, p) for p in range(plan.n_parts)])
        finally:
            del os.environ["FERTILITY_NATIVE"]
    same(out[0], out[1])


def test_morton_keys_match(monkeypatch):
    rng = np.random.default_rng(7)
    for p in (rng.normal(size=(5000, 3)), np.zeros((3, 3)), rng.random((1, 3)),
              np.stack([rng.random(100), np.full(100, 2.0), -rng.random(100)], axis=1),
              np.array([[0.0, -0.0, 1.0], [-0.0, 0.0, 1.0], [1.0, 1.0, 1.0]])):
        same(*both(monkeypatch, lambda: parts.morton_keys(p)))
        same(*both(monkeypatch, lambda: parts.morton_keys(p.astype(np.float32))))
    same(*both(monkeypatch, lambda: parts.morton_keys(np.zeros((0, 3)))))


def test_plan_parts_large_match(monkeypatch):
    rng = np.random.default_rng(4)
    counts = rng.integers(0, 3, 200_000)
    centroids = rng.normal(size=(counts.size, 3))
    ref, got = both(monkeypatch, lambda: parts.plan_parts(centroids, counts, 50_000))
    same((ref.order, ref.starts, ref.bounds), (got.order, got.starts, got.bounds))
    for p in range(ref.n_parts):
        same(parts.part_hairs(ref, p), parts.part_hairs(got, p))


# ------------------------------------------------------------------------------------ normals

@pytest.mark.parametrize("threads", ["1", "2"])
def test_vertex_and_smooth_normals_match(monkeypatch, threads):
    monkeypatch.setenv("FERTILITY_THREADS", threads)
    rng = np.random.default_rng(5)
    for sk in (grid_skin(12), random_skin(rng, 200, 500, dup=20)):
        same(*both(monkeypatch, lambda: fresh(sk).vertex_normals()))
        for n in (0, 1, 1000, 300_000):
            tri = rng.integers(0, sk.n_triangles, n)
            bary = rng.dirichlet((1, 1, 1), n)
            if n:
                bary[0] = (1.0, 0.0, 0.0)
            same(*both(monkeypatch, lambda: fresh(sk).smooth_normals_at(tri, bary)))


@pytest.mark.parametrize("threads", ["1", "2"])
def test_areas_and_face_normals_match(monkeypatch, threads):
    monkeypatch.setenv("FERTILITY_THREADS", threads)
    rng = np.random.default_rng(8)
    # repeated corners: zero-area rows; the large one in more than one block
    for sk in (grid_skin(6), random_skin(rng, 50, 300), random_skin(rng, 3000, 300_000)):
        same(*both(monkeypatch, lambda: fresh(sk)._area_vectors()))
        same(*both(monkeypatch, lambda: fresh(sk).triangle_areas()))
        same(*both(monkeypatch, lambda: fresh(sk).face_normals()))


def test_smooth_normals_fall_back_to_face_normals(monkeypatch):
    # a fold in a grid (its neighbours keep the normals from cancelling), then a lone pair of
    # opposite windings: its vertex normals cancel, so the face normals are taken there
    sk = grid_skin(4)
    T = sk.n_triangles
    tri = np.array([T - 2, T - 1, T - 2, 0])
    bary = np.array([[0.5, 0.5, 0.0], [0.5, 0.0, 0.5], [1 / 3, 1 / 3, 1 / 3], [0.2, 0.3, 0.5]])
    ref, got = both(monkeypatch, lambda: fresh(sk).smooth_normals_at(tri, bary))
    same(ref, got)
    lone = triangulate(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 5, 5.0]]), [3, 3], [0, 1, 2, 0, 2, 1])
    same(*both(monkeypatch, lambda: fresh(lone).vertex_normals()))          # cancelled and lone points: zero
    ref, got = both(monkeypatch, lambda: fresh(lone).smooth_normals_at(np.array([0, 1]), np.full((2, 3), 1 / 3)))
    same(ref, got)
    assert np.array_equal(got, fresh(lone).face_normals())                  # the fallback was taken


# ------------------------------------------------------------------------------------ topology

def test_half_edges_and_topology_match(monkeypatch):
    rng = np.random.default_rng(6)
    skins = [random_skin(rng, 30, 200, dup=10), random_skin(rng, 500, 900), grid_skin(10),
             random_skin(rng, 4, 3), random_skin(rng, 40, 1, repeat_corners=False)]
    # one point in many triangles (a fan: a long run for one low end)
    fan = np.stack([np.zeros(300, np.int64), np.arange(1, 301), np.arange(2, 302)], axis=1)
    skins.append(triangulate(rng.normal(size=(302, 3)), np.full(300, 3), fan.ravel()))
    # more than 4096 points: a coherent grid (one counting sort) and the same grid shuffled
    # (ranges of points first), and random corners over many points
    grid = grid_skin(70)
    skins.append(grid)
    order = rng.permutation(grid.n_triangles)
    skins.append(triangulate(grid.points, np.full(grid.n_triangles, 3), grid.triangles[order].ravel()))
    skins.append(random_skin(rng, 20_000, 30_000, dup=50))
    for sk in skins:
        same(*both(monkeypatch, lambda: graph.sorted_half_edges(sk.triangles, sk.n_points)))
        same(*both(monkeypatch, lambda: topology.topology_counts(fresh(sk))))


def test_duplicate_points_hand_case(monkeypatch):
    p = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.0, 0, 0], [-0.0, 0, 0], [1, 0, 0], [0, 0, -0.0]])
    sk = triangulate(p, [3, 3], [0, 1, 2, 3, 5, 2])
    ref, got = both(monkeypatch, lambda: topology.topology_counts(fresh(sk)))
    assert ref == got and got["duplicate_points"] == 4


@given(st.integers(2, 60), st.integers(1, 80), st.integers(0, 2**31))
@settings(max_examples=60, deadline=None)
def test_topology_random(V, T, seed):
    sk = random_skin(np.random.default_rng(seed), V, T, dup=V // 3)
    out = []
    for mode in ("0", "1"):
        os.environ["FERTILITY_NATIVE"] = mode
        try:
            out.append((graph.sorted_half_edges(sk.triangles, sk.n_points), topology.topology_counts(fresh(sk))))
        finally:
            del os.environ["FERTILITY_NATIVE"]
    same(out[0][0], out[1][0])
    assert out[0][1] == out[1][1]


# ------------------------------------------------------------------------------------ end to end

def _sha(path):
    return hashlib.sha256(open(path, "rb").read()).hexdigest()
